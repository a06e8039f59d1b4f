"""The pieces of follow-up jobs that need no server: config merge and diff,
splitting stored corners back into cameras, correspondence tables, the
store's versions and error-model rows."""
from __future__ import annotations

import numpy as np
import pytest

from calib.boards import parse_board
from calib.config import CalibrationConfig
from calib.io.corners_vnl import write_corners_vnl
from calib.types import ViewObservation
from report.sections.derived import config_changes
from service.errors import ApiError
from service.followup_submit import parse_correspondences
from service.job_config import merge_config
from store import open_data_dir
from store.followups import (
    FollowupCompletion,
    NewFollowupJob,
    complete_followup_job,
    create_followup_job,
    followup_info,
    latest_error_model,
    version_info,
)
from store.jobs import JobInput, NewJob, claim_job, create_job
from store.results import ResultSet
from worker.jobs.rerun import observations_from_corners

BOARD = parse_board("chessboard:4x3:0.02")


def test_merge_and_changes() -> None:
    base = CalibrationConfig(board="chessboard:9x6:0.025").model_dump(mode="json")
    base["subset"].update(method="none", r=250)
    merged = merge_config(base, {"lensmodel": "LENSMODEL_OPENCV4", "subset": {"method": "mcm", "r": 50}})
    assert merged["subset"] == {**base["subset"], "method": "mcm", "r": 50}
    assert base["lensmodel"] == "LENSMODEL_OPENCV8" and base["subset"]["r"] == 250  # the parent's is unchanged
    assert config_changes(base, merged) == [
        {"key": "lensmodel", "before": "LENSMODEL_OPENCV8", "after": "LENSMODEL_OPENCV4"},
        {"key": "subset.method", "before": "none", "after": "mcm"},
        {"key": "subset.r", "before": 250, "after": 50}]


def _inp(cam: int, idx: int, name: str, w: int = 640, h: int = 480) -> JobInput:
    return JobInput(cam, idx, "image", name, "0" * 64, 1, w, h)


def test_stored_corners_split_by_camera_even_with_equal_names() -> None:
    rng = np.random.default_rng(0)
    c = [rng.uniform(0, 600, (12, 2)) for _ in range(4)]
    c[1][[0, 5]] = np.nan  # a partial view whose FIRST corner is unseen
    cam0 = [ViewObservation("a.png", (640, 480), c[0]), ViewObservation("b.png", (640, 480), c[1]),
            ViewObservation("c.png", (640, 480), None, "board not detected")]
    cam1 = [ViewObservation("c.png", (640, 480), c[2]), ViewObservation("d.png", (640, 480), c[3])]
    text = write_corners_vnl(cam0 + cam1, BOARD)  # as the worker stores them: camera after camera
    inputs = [_inp(0, 0, "a.png"), _inp(0, 1, "b.png"), _inp(0, 2, "c.png"), _inp(1, 0, "c.png"), _inp(1, 1, "d.png")]
    obs = observations_from_corners(text, BOARD, inputs)
    assert [len(o) for o in obs] == [3, 2]
    np.testing.assert_array_equal(obs[0][0].corners, c[0])
    np.testing.assert_array_equal(obs[0][1].corners, c[1])  # NaN rows kept, bit for bit
    assert not obs[0][2].usable and obs[0][2].reason == "board not detected"
    np.testing.assert_array_equal(obs[1][0].corners, c[2])  # the same name in camera 1: its own view
    assert obs[1][1].imagersize == (640, 480)
    with pytest.raises(ValueError):  # the inputs do not match the file: the worker detects again
        observations_from_corners(text, BOARD, inputs[:4])
    with pytest.raises(ValueError):
        observations_from_corners(text, BOARD, [_inp(0, 0, "zz.png")] + inputs[1:])


def test_wrong_size_views_keep_their_reason() -> None:
    c = np.random.default_rng(1).uniform(0, 600, (12, 2))
    views = [ViewObservation(n, (640, 480), c) for n in ("a", "b", "c")]
    inputs = [_inp(0, 0, "a"), _inp(0, 1, "b", 320, 240), _inp(0, 2, "c")]
    obs = observations_from_corners(write_corners_vnl(views, BOARD), BOARD, inputs)
    assert [o.usable for o in obs[0]] == [True, False, True]
    assert obs[0][1].reason == "wrong image size 320x240, expected 640x480"


@pytest.mark.parametrize("text", [
    "u_l,v_l,u_r,v_r\n1,2,3,4\n5,6,7,8\n9,10,11,12\n13,14,15,16\n",
    "# comment\n1 2 3 4\n5 6 7 8\n\n9\t10\t11\t12\n13;14;15;16\n",
])
def test_correspondence_tables(text: str) -> None:
    rows = parse_correspondences(text.encode(), "t.csv")
    assert rows == [[1, 2, 3, 4], [5, 6, 7, 8], [9, 10, 11, 12], [13, 14, 15, 16]]


@pytest.mark.parametrize("text,where", [
    ("1,2,3,4\n5,6,7\n", "line 2"), ("1,2,3,4\nx,6,7,8\n", "line 2"), ("1,2,3,4\n", "at least 4"),
    ("1,2,3,nan\n" * 4, "line 1"),
])
def test_bad_correspondence_tables(text: str, where: str) -> None:
    with pytest.raises(ApiError) as e:
        parse_correspondences(text.encode(), "t.csv")
    assert e.value.status == 422 and e.value.code == "invalid_correspondences" and where in e.value.message


def test_versions_and_error_models_in_the_store(tmp_path) -> None:
    conn, _ = open_data_dir(tmp_path)
    cfg = CalibrationConfig(board="chessboard:9x6:0.025", mode="stereo").model_dump(mode="json")
    root, _ = create_job(conn, NewJob("stereo", "images", cfg, []))
    claim_job(conn, "w", 60)  # the root is not the queue's business here: take it out of the way
    ids = []
    parent = root
    for k in range(2):  # selfcal of the root, then selfcal of that version
        jid = create_followup_job(conn, NewFollowupJob("selfcal", parent, "stereo", "corners", cfg, [],
                                                     options={"seed": k}, correspondences=[[1, 2, 3, 4]],
                                                     input_source="correspondences"))
        claim = claim_job(conn, "w", 60)
        assert claim is not None and claim.job_id == jid  # the kind does not change the queue order
        info = followup_info(conn, jid)
        assert info.kind == "selfcal" and info.parent_id == parent and info.correspondences == [[1, 2, 3, 4]]
        rs = ResultSet(document={"k": k}, models={}, blob_sizes={})
        assert complete_followup_job(conn, claim, rs, FollowupCompletion(new_version_of=parent))
        assert not complete_followup_job(conn, claim, rs, FollowupCompletion(new_version_of=parent))  # done once
        assert rs.document["calibration_version"] == {"root_id": root, "version": 2 + k, "parent_id": parent}
        ids.append(jid)
        parent = jid
    vi = version_info(conn, ids[1])
    assert vi["root_id"] == root and vi["version"] == 3 and vi["parent_id"] == ids[0]
    assert [v["job_id"] for v in vi["versions"]] == [root, *ids]
    assert version_info(conn, root)["version"] == 1
    sem = create_followup_job(conn, NewFollowupJob("stereo_error_model", root, "stereo", "images", cfg, []))
    claim = claim_job(conn, "w", 60)
    assert latest_error_model(conn, root) is None
    assert complete_followup_job(conn, claim, ResultSet({}, {}, {}), FollowupCompletion(error_model=(root, {"a": 1})))
    assert latest_error_model(conn, root)[:2] == (sem, {"a": 1})
    conn.close()
