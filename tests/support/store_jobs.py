"""Jobs made straight in a data dir's store (no HTTP), for worker tests."""
from __future__ import annotations

from pathlib import Path

from calib.config import CalibrationConfig
from store import open_data_dir
from store.jobs import NewInput, NewJob, create_job, get_job


def make_image_job(data_dir: Path, datasets: Path, n_images: int, *, slow: bool = False, **config: object) -> str:
    """A queued mono job of ``n_images`` real images. ``slow``: 1280x960 wide-angle
    images whose detection alone takes ~0.1-0.8 s each on one thread, so the job
    is still running seconds after its first image is detected."""
    conn, blobs = open_data_dir(data_dir)
    inputs = []
    folder, pattern, board, (w, h) = (
        ("udacity_gopro_wide_8x6", "GOPR*.jpg", "chessboard:8x6:0.025", (1280, 960)) if slow
        else ("opencv_samples_stereo_9x6", "left*.jpg", "chessboard:9x6:0.025", (640, 480)))
    for i, p in enumerate(sorted((datasets / folder).glob(pattern))[:n_images]):
        data = p.read_bytes()
        inputs.append(NewInput(0, i, "image", p.name, blobs.put_bytes(data), len(data), w, h))
    cfg = CalibrationConfig(board=board, **config).model_dump(mode="json")
    jid, _ = create_job(conn, NewJob(mode="mono", input_kind="images", config=cfg, inputs=inputs))
    conn.close()
    return jid


def job_row(data_dir: Path, jid: str):
    conn, _ = open_data_dir(data_dir, apply_migrations=False)
    try:
        return get_job(conn, jid)
    finally:
        conn.close()
