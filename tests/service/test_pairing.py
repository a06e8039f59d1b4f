"""Stereo file pairing by name (else by order)."""
from __future__ import annotations

import pytest

from service.pairing import pair_files, pairing_key


def test_keys() -> None:
    assert pairing_key("left01.jpg") == pairing_key("right01.jpg") == "01"
    assert pairing_key("img_L_003.png") == pairing_key("img_R_003.png")
    assert pairing_key("cam0-0007.png") == pairing_key("cam1-0007.png")
    assert pairing_key("lamp_05.png") != pairing_key("amp_05.png")  # 'l' inside a word is not a side token


def test_pair_by_name_reorders() -> None:
    assert pair_files(["left01.jpg", "left02.jpg", "left10.jpg"],
                      ["right10.jpg", "right01.jpg", "right02.jpg"]) == [(0, 1), (1, 2), (2, 0)]


def test_pair_by_order_when_names_do_not_match() -> None:
    assert pair_files(["a.png", "b.png"], ["c.png", "d.png"]) == [(0, 0), (1, 1)]
    assert pair_files(["left1.png", "left2.png"], ["right1.png", "right3.png"]) == [(0, 0), (1, 1)]


def test_counts_must_match() -> None:
    with pytest.raises(ValueError, match="cam0 has 2"):
        pair_files(["a", "b"], ["c"])
