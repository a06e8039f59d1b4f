"""calib.stereo.pairing.pair_files (the one pairing both the HTTP upload and
``calsvc calibrate`` use) and calib.stereo.rig.align_pairs."""
from __future__ import annotations

import pytest

from calib.stereo.pairing import UnpairedImagesError, number_key, pair_files
from calib.stereo.rig import NO_PARTNER, align_pairs
from calib.types import ViewObservation


def _named(left: list[str], right: list[str], mode: str = "name") -> set[tuple[str, str]]:
    return {(left[a], right[b]) for a, b in pair_files(left, right, mode)}


def test_view_numbers_match_numerically_whatever_the_order() -> None:
    # the mis-paired rig example: left1..left11 against right01..right11 uploaded in reverse
    left = [f"left{i}.jpg" for i in range(1, 12)]
    right = [f"right{i:02d}.jpg" for i in range(11, 0, -1)]
    assert _named(left, right) == {(f"left{i}.jpg", f"right{i:02d}.jpg") for i in range(1, 12)}
    # in cam0's order
    assert [a for a, _ in pair_files(left, right)] == list(range(11))


def test_cam_index_prefix_zero_padding_and_side_letters() -> None:
    assert sorted(pair_files(["cam0_3.png", "cam0_1.png", "cam0_2.png"],
                             ["cam1_01.png", "cam1_02.png", "cam1_03.png"])) == [(0, 2), (1, 0), (2, 1)]
    assert _named(["img_L_003.png", "img_L_004.png"], ["img_R_4.png", "img_R_3.png"]) == {
        ("img_L_003.png", "img_R_3.png"), ("img_L_004.png", "img_R_4.png")}
    assert number_key("cam1-0007.png") == (7,) and number_key("lamp_05.png") == (5,)


def test_different_name_structures_fall_back_to_the_view_numbers() -> None:
    assert _named(["left_1.png", "left_2_b.png"], ["right2.png", "right1.png"]) == {
        ("left_1.png", "right1.png"), ("left_2_b.png", "right2.png")}


def test_paths_use_base_names() -> None:
    assert pair_files(["/x/left/img5.png", "/x/left/img6.png"], ["/y/right/img6.png", "/y/right/img5.png"]) == [
        (0, 1), (1, 0)]


def test_a_file_without_partner_is_an_error_naming_it() -> None:
    with pytest.raises(UnpairedImagesError) as e:
        pair_files(["left01.jpg", "left02.jpg", "left04.jpg"], ["right01.jpg", "right02.jpg", "right03.jpg"])
    assert e.value.code == "unpaired_images"
    assert e.value.detail["unpaired_cam0"] == ["left04.jpg"] and e.value.detail["unpaired_cam1"] == ["right03.jpg"]
    assert "left04.jpg" in e.value.message and "pairing" in e.value.message


def test_no_guess_by_position_unless_asked_for() -> None:
    with pytest.raises(UnpairedImagesError):
        pair_files(["a.png", "b.png"], ["c.png", "d.png"])
    assert pair_files(["a.png", "b.png"], ["c.png", "d.png"], "order") == [(0, 0), (1, 1)]
    with pytest.raises(UnpairedImagesError, match="cam0 has 3, cam1 has 2"):
        pair_files(["a.png", "b.png", "c.png"], ["x.png", "y.png"], "order")
    assert pair_files(["only.png"], ["other.png"]) == [(0, 0)]  # one view each: nothing to guess
    with pytest.raises(ValueError, match="pairing mode"):
        pair_files(["a.png"], ["b.png"], "size")


def test_align_pairs_marks_missing_partner() -> None:
    a = [ViewObservation("left01.jpg", (4, 4), None, "board not detected")]
    b = [ViewObservation("right07.jpg", (4, 4), None, "board not detected")]
    a0, a1 = align_pairs([(0, None), (None, 0)], a, b)
    assert a0[0] is a[0] and a1[0].reason == NO_PARTNER
    assert a0[1].reason == NO_PARTNER and a1[1] is b[0]
