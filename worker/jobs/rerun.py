"""A re-run: a stored calibration's corners re-solved with a merged config
(a calibration job with a parent). No detection unless the board changed
or the stored corners cannot be split back into views; the report compares
parent and child (config diff, results side by side, mrcal.projection_diff
map per camera)."""
from __future__ import annotations

import io
import logging
from typing import Any

import numpy as np

from calib.boards import BoardSpec
from calib.config import CalibrationConfig
from calib.io.corners_vnl import vnl_name
from calib.pipeline import run_pipeline, run_pipeline_from_observations
from calib.types import ViewObservation
from report.sections.derived import config_changes, projection_diff_map, rerun_link_section, rerun_section
from store.blobs import BlobStore
from store.db import Conn
from store.followups import FollowupCompletion, FollowupInfo, complete_followup_job
from store.jobs import Claim, JobInput, job_inputs
from store.results import ResultSet
from worker.artifacts import jsonable
from worker.jobs.common import (
    Outcome,
    ThrottledProgress,
    load_corners,
    load_images,
    parent_models,
    parent_of,
    require_followup,
    run_to_terminal,
    store_artifacts,
)
from worker.provenance import provenance

log = logging.getLogger(__name__)


def run_rerun(conn: Conn, blobs: BlobStore, claim: Claim, progress: ThrottledProgress,
              detect_threads: int | None = None) -> Outcome:
    def body():
        rs, extra = _rerun(conn, blobs, claim, require_followup(conn, claim), progress, detect_threads)
        return lambda: complete_followup_job(conn, claim, rs, extra)

    return run_to_terminal(conn, claim, body)


def observations_from_corners(text: str, board: BoardSpec, inputs: list[JobInput]) -> list[list[ViewObservation]]:
    """Split a job's stored corners.vnl (all cameras, written camera after
    camera in input order) back into per-camera observations.

    inputs: the job's image inputs (their names, order and sizes). A view is
    n_corners rows of its name, or one '- - -' row (not detected). Names are
    unique within a camera, so a run of rows with one name holds at most two
    views (the last of a camera and the first of the next); a run of
    n_corners + 1 rows is split where the lone '- - -' row must be. Views
    whose image size differs from their camera's majority get the detector's
    "wrong image size" reason again. Raises ValueError when the file does not
    match the inputs or cannot be split unambiguously (then the caller
    detects again).
    """
    from calib.detect import mark_wrong_sizes

    rows: list[tuple[str, float, float]] = []
    for line in io.StringIO(text):
        f = line.split()
        if not f or f[0].startswith("#"):
            continue
        x = float("nan") if f[1] == "-" else float(f[1])
        y = float("nan") if f[2] == "-" else float(f[2])
        if len(f) > 3 and f[3] == "-":
            x = y = float("nan")
        rows.append((f[0], x, y))
    n = board.n_corners
    expected = sorted(inputs, key=lambda i: (i.camera, i.idx))
    lengths: list[int] = []  # rows per expected view
    pos = e = 0
    while e < len(expected):
        name = vnl_name(expected[e].name)
        k = 2 if e + 1 < len(expected) and vnl_name(expected[e + 1].name) == name else 1
        run = 0
        while pos + run < len(rows) and rows[pos + run][0] == name:
            run += 1
        if k == 1 and run in (1, n):
            split = [run]
        elif k == 2 and run in (2, 2 * n):
            split = [run // 2, run // 2]
        elif k == 2 and run == n + 1:
            lone_first = not np.isfinite(rows[pos][1]) and np.isfinite(rows[pos + n][1])
            lone_last = np.isfinite(rows[pos][1]) and not np.isfinite(rows[pos + n][1])
            if lone_first == lone_last:
                raise ValueError(f"stored corners of {name!r} cannot be split between the cameras")
            split = [1, n] if lone_first else [n, 1]
        else:
            raise ValueError(f"stored corners do not match input {expected[e].name!r} of camera "
                             f"{expected[e].camera} ({run} row(s))")
        lengths += split
        pos += run
        e += k
    if pos != len(rows):
        raise ValueError(f"stored corners have {len(rows) - pos} row(s) beyond the inputs")
    out: dict[int, list[ViewObservation]] = {}
    pos = 0
    for inp, m in zip(expected, lengths, strict=False):
        size = (inp.width, inp.height) if inp.width and inp.height else None
        c = np.array([(x, y) for _, x, y in rows[pos:pos + m]], dtype=np.float64)
        pos += m
        if m == n and np.isfinite(c[:, 0]).any():
            view = ViewObservation(inp.name, size, c, None, "stored corners")
        else:
            view = ViewObservation(inp.name, size, None, "board not detected")
        out.setdefault(inp.camera, []).append(view)
    return [mark_wrong_sizes(out[cam]) for cam in sorted(out)]


def _rerun(conn: Conn, blobs: BlobStore, claim: Claim, info: FollowupInfo, progress: Any,
           detect_threads: int | None) -> tuple[ResultSet, FollowupCompletion]:

    config = CalibrationConfig.model_validate(claim.config)
    parent, presult = parent_of(conn, info.parent_id)
    inputs = job_inputs(conn, claim.job_id)
    images = load_images(blobs, inputs)
    progress("load", 1, 1)
    board_changed = parent.config.get("board") != config.board
    source = "detected"
    observations = None
    if claim.input_kind == "corners":
        observations, source = load_corners(blobs, inputs, config), "uploaded"
    elif not board_changed and presult is not None and presult.corners_sha256 is not None:
        try:
            observations = observations_from_corners(blobs.read_bytes(presult.corners_sha256).decode("ascii"),
                                                     config.board_spec, [i for i in inputs if i.kind == "image"])
            source = f"parent:{parent.id}"
        except ValueError as e:
            log.warning("job %s: parent corners unusable (%s); detecting again", claim.job_id, e)
    if observations is not None:
        result = run_pipeline_from_observations(config, observations, progress)
    else:
        result = run_pipeline(config, images, progress, workers=detect_threads)
    changes = config_changes(parent.config, config.model_dump(mode="json"))
    diff_maps: list[Any] = []
    diff_doc: list[dict[str, Any]] = []
    if presult is not None:
        pmodels = parent_models(blobs, presult, parent.id)
        for i, cam in enumerate(result.cameras):
            m = None
            if i < len(pmodels) and tuple(pmodels[i].imagersize()) == tuple(cam.model.imagersize()):
                try:
                    m = projection_diff_map(pmodels[i], cam.model)
                except Exception as e:  # noqa: BLE001 - the comparison is extra: never fail the re-run for it
                    log.warning("projection_diff camera %d failed: %s", i, e)
            diff_maps.append(m)
            diff_doc.append({"camera": i, **(m.stats() if m is not None else {})})
    result.document["rerun"] = {"parent_id": parent.id, "config_changes": jsonable(changes),
                                "corners_source": source, "projection_diff_px": diff_doc}
    result.document["provenance"] = provenance(conn, claim, config, inputs, parent_id=parent.id,
                                               corners_source=source, options=info.options)
    progress("report", 0, 1)
    rs = store_artifacts(blobs, result, images)
    if presult is not None:
        rs.sections.append(("rerun-comparison", rerun_section(parent.id, presult.document, result.document,
                                                              changes, diff_maps, source)))
    progress("report", 1, 1)
    link = rerun_link_section(claim.job_id, changes, result.document)
    return rs, FollowupCompletion(parent_sections=[(f"rerun-{claim.job_id}", link, 400)])
