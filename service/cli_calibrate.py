"""``calsvc calibrate``: run the calibration pipeline on local files, no server.

Contract (kept stable, acceptance checks rely on it): with ``--json`` the
result document (``calib.pipeline`` docstring; the same document the
service stores, ``provenance`` included, with the same defaults: subset
search ``mcm+det``) is printed to stdout as ONE JSON document and nothing
else goes to stdout. ``--out DIR`` writes ``camera-0.cameramodel`` (and
``camera-1.cameramodel`` for stereo), ``result.json`` and ``report.html``;
``--formats opencv-yaml,ros,kalibr`` adds those exports (``*.yml`` /
``*.yaml`` files, calib.io.exports). stderr carries a progress bar on a
terminal (one line per stage otherwise) and errors; everything else
(library chatter, mrcal's C code included) only with ``--verbose``.
Exit status: 0 success, 1 calibration error (``CalibError``: too few views,
bad images, ...) or an internal error, 2 bad command line or configuration.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time
import traceback
from pathlib import Path
from typing import Any

from service.cli_console import Console

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm"}
SUBSET_METHODS = ("none", "mcm", "mcm+det", "exhaustive", "auto")


class UsageError(Exception):
    """A problem with the command line (exit status 2)."""


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``calibrate`` on an ``argparse`` subparsers object."""
    p = subparsers.add_parser(
        "calibrate",
        help="calibrate from local images (or a corners.vnl file), without a server",
        description=__doc__.split("\n\n")[0].replace("``", ""),
    )
    p.add_argument("images", nargs="*", metavar="IMAGE",
                   help="image files, directories or glob patterns (mono)")
    p.add_argument("--board", default=None, help="board string, e.g. chessboard:9x6:0.025 (required unless "
                   "--profile gives it)")
    p.add_argument("--profile", default=None, metavar="NAME[@VERSION]",
                   help="acceptance profile from the --data-dir database (`calsvc profiles`): its keys, with "
                        "the flags given here over them, as a job's config.profile")
    p.add_argument("--lensmodel", default=None, help="mrcal lens model (default LENSMODEL_OPENCV8)")
    p.add_argument("--backend", choices=("mrcal", "opencv"), default=None, help="solver (default mrcal)")
    p.add_argument("--json", action="store_true", help="print the result document as JSON to stdout")
    p.add_argument("--out", metavar="DIR", help="write camera-N.cameramodel, result.json, report.html here")
    p.add_argument("--formats", default="", metavar="LIST",
                   help="with --out: also write these exports, comma-separated: opencv-yaml, ros, kalibr")
    p.add_argument("--rostopic", action="append", default=None, metavar="TOPIC",
                   help="kalibr exports: the camera's rostopic, once per camera (default /camN/image_raw)")
    p.add_argument("--serial", action="append", default=None, metavar="SERIAL",
                   help="camera serial, once per camera (recorded in the config; ROS camera_name)")
    p.add_argument("--no-report", action="store_true", help="with --out: skip report.html")
    p.add_argument("--data-dir", default=os.environ.get("CALSVC_DATA_DIR", "./var"),
                   help="data directory (env CALSVC_DATA_DIR): read for --profile only")
    st = p.add_argument_group("stereo")
    st.add_argument("--cam0", nargs="+", metavar="GLOB_OR_DIR", help="camera-0 images (stereo)")
    st.add_argument("--cam1", nargs="+", metavar="GLOB_OR_DIR", help="camera-1 images (stereo)")
    st.add_argument("--pairing", choices=("name", "order"), default=None,
                    help="pair cam0/cam1 images by view number in the file names (default) or by order")
    ss = p.add_argument_group("subset search")
    ss.add_argument("--subset", choices=SUBSET_METHODS, default=None,
                    help="best-subset search (default mcm+det, as the service)")
    ss.add_argument("--subset-r", type=int, default=None, metavar="N", help="Monte-Carlo subsets r")
    ss.add_argument("--seed", type=int, default=None, metavar="N", help="random seed (subset search, solver)")
    co = p.add_argument_group("corners input")
    co.add_argument("--corners", metavar="FILE", help="mrcal corners.vnl file instead of images")
    co.add_argument("--imagersize", nargs=2, type=int, metavar=("W", "H"), help="imager size for --corners")
    q = p.add_argument_group("quality")
    q.add_argument("--sigma-px", type=float, default=None, help="pixel-noise prior (px, 1 sigma)")
    q.add_argument("--working-distance", type=float, default=None, metavar="M",
                   help="working distance (m) for the uncertainty figures")
    q.add_argument("--gate", action="append", default=[], metavar="NAME=VALUE",
                   help="pass/fail gate, repeatable, e.g. --gate mpe_px=0.5")
    q.add_argument("--roi", default=None, metavar="SPEC",
                   help="region of interest the verdict's figures are taken over: full, circle:R "
                        "(R = fraction of the half-diagonal, about the image centre; default circle:0.5), "
                        "rect:X,Y,W,H (fractions of the image), polygon:x1,y1,x2,y2,... (px)")
    q.add_argument("--confidence", type=float, default=None, metavar="P",
                   help="level of the prediction band the MPE is the half-width of (default 0.95)")
    q.add_argument("--cross-validate", action="store_true",
                   help="also calibrate two interleaved halves of the views and compare them "
                        "(quality.cross_validation)")
    p.add_argument("--station", default=None, help="station id recorded in the config")
    p.add_argument("--no-reseed", action="store_true",
                   help="keep the first solve even when it fails a plausibility check (no re-seeding)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="also show what the libraries print (mrcal, OpenCV), timings and tracebacks")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Execute ``calsvc calibrate``; returns the process exit status."""
    from calib.errors import CalibError

    t0 = time.perf_counter()
    try:
        config = build_config(args)
        formats = parse_formats(args)
        images = None if args.corners else collect_images(args)
    except UsageError as e:
        _err(f"error: {e}")
        return 2
    except CalibError as e:
        _err(f"error: {e.code}: {e.message}")
        return 2

    console = Console("calsvc calibrate", quiet=args.quiet, verbose=args.verbose)
    try:
        with console.libraries_quiet():
            result = _run_pipeline(args, config, images, console)
            t_solve = time.perf_counter() - t0
            if args.out:
                _write_outputs(Path(args.out), result, images, console, formats=formats, args=args)
        console.close()
    except CalibError as e:
        console.close()
        console.message(f"error: {e.code}: {e.message}")
        for r in (e.detail or {}).get("rejected", []) if isinstance(e.detail, dict) else []:
            cam = f"camera {r['camera']} " if "camera" in r else ""
            console.message(f"  {cam}{r.get('image')}: {r.get('reason')}")
        return 1
    except OSError as e:
        console.close()
        console.message(f"error: cannot write to {args.out}: {e}")
        return 1
    except Exception as e:  # noqa: BLE001 - a bug of ours: said in one line, the traceback with --verbose
        console.close()
        if args.verbose:
            console.message("internal error:\n" + traceback.format_exc().rstrip())
        else:
            console.message(f"internal error: {type(e).__name__}: {e} (--verbose shows the traceback)")
        return 1

    if args.json:
        sys.stdout.write(json.dumps(jsonable(result.document), allow_nan=False) + "\n")
    else:
        sys.stdout.write(summary_text(result.document))
    sys.stdout.flush()
    console.info(f"done in {time.perf_counter() - t0:.2f} s (pipeline {t_solve:.2f} s)")
    return 0


def parse_formats(args: argparse.Namespace) -> list[str]:
    """--formats "opencv-yaml,ros" -> the export formats to write (the
    .cameramodel is always written). Raises UsageError."""
    from calib.io.exports import EXPORT_FORMATS

    items = [f.strip() for f in (args.formats or "").split(",") if f.strip()]
    unknown = [f for f in items if f not in (*EXPORT_FORMATS, "cameramodel")]
    if unknown:
        raise UsageError(f"--formats: unknown format(s) {', '.join(unknown)}; one of {', '.join(EXPORT_FORMATS)}")
    if items and not args.out:
        raise UsageError("--formats writes files: give --out DIR as well")
    return [f for f in dict.fromkeys(items) if f != "cameramodel"]


def build_config(args: argparse.Namespace):
    """The CalibrationConfig the flags describe. Raises UsageError."""
    from pydantic import ValidationError

    from calib.config import CalibrationConfig

    stereo = bool(args.cam0 or args.cam1)
    if stereo and not (args.cam0 and args.cam1):
        raise UsageError("stereo needs both --cam0 and --cam1")
    if stereo and args.images:
        raise UsageError("give images either as IMAGE... (mono) or with --cam0/--cam1 (stereo), not both")
    if args.corners and (args.images or stereo):
        raise UsageError("--corners replaces the images: do not give images as well")
    if args.corners and not args.imagersize:
        raise UsageError("--corners needs --imagersize W H")
    if not (args.corners or args.images or stereo):
        raise UsageError("no input: give IMAGE... (files, directories or globs), --cam0/--cam1, or --corners")
    if args.board is None and args.profile is None:
        raise UsageError("--board is required (or a --profile that gives it)")
    cfg: dict[str, Any] = {"mode": "stereo" if stereo else "mono"}
    if args.board is not None:
        cfg["board"] = args.board
    if args.backend is not None:
        cfg["backend"] = args.backend
    if args.lensmodel:
        cfg["lensmodel"] = args.lensmodel
    subset: dict[str, Any] = {}  # unset: CalibrationConfig's defaults, the same as the service's
    if args.subset is not None:
        subset["method"] = args.subset
    if args.subset_r is not None:
        subset["r"] = args.subset_r
    if args.seed is not None:
        subset["seed"] = args.seed
        cfg["seed"] = args.seed
    if subset:
        cfg["subset"] = subset
    if args.sigma_px is not None:
        cfg["sigma_px"] = args.sigma_px
    if args.working_distance is not None:
        cfg["working_distance_m"] = args.working_distance
    if args.gate:
        cfg["gates"] = parse_gates(args.gate)
    if args.roi is not None:
        from calib.errors import ConfigError
        from calib.roi import parse_roi_spelling

        try:
            cfg["roi"] = parse_roi_spelling(args.roi)
        except ConfigError as e:
            raise UsageError(e.message) from None
    if args.confidence is not None:
        cfg["confidence"] = args.confidence
    if args.cross_validate:
        cfg["cross_validate"] = True
    if args.imagersize:
        cfg["imagersize"] = tuple(args.imagersize)
    if args.station:
        cfg["station"] = args.station
    if args.serial:
        cfg["camera_serials"] = list(args.serial)
    if args.pairing:
        cfg["pairing"] = args.pairing
    if args.no_reseed:
        cfg["reseed"] = False
    if args.profile is not None:
        cfg = _with_profile(args, cfg)
    try:
        return CalibrationConfig(**cfg)
    except ValidationError as e:
        msgs = "; ".join(f"{'.'.join(str(x) for x in err['loc'])}: {err['msg']}" for err in e.errors())
        raise UsageError(f"invalid configuration: {msgs}") from None


def _with_profile(args: argparse.Namespace, cfg: dict[str, Any]) -> dict[str, Any]:
    """``cfg`` (the flags given) over the profile ``--profile`` names, read
    from the ``--data-dir`` database, exactly as the service resolves a job's
    config.profile (service.job_config). Raises UsageError."""
    from service.api_error import ApiError
    from service.job_config import apply_profile
    from store import connect, database_url, db_path
    from store.db import dialect_of
    from store.migrate import check_schema, migrate

    url = database_url(args.data_dir)
    path = db_path(args.data_dir)
    if dialect_of(url) == "sqlite" and not path.is_file():
        raise UsageError(f"--profile: no database at {path} (set --data-dir or CALSVC_DATA_DIR)")
    conn = connect(url)
    try:
        if dialect_of(url) == "sqlite":
            migrate(conn)
        else:
            check_schema(conn)  # a shared database is upgraded by `calsvc migrate` only
        return apply_profile(conn, {}, {**cfg, "profile": args.profile})
    except ApiError as e:
        raise UsageError(f"--profile: {e.message.removeprefix('config.profile: ')}") from None
    finally:
        conn.close()


def parse_gates(items: list[str]) -> dict[str, float]:
    """["mpe_px=0.5", ...] -> {"mpe_px": 0.5}. Raises UsageError."""
    gates: dict[str, float] = {}
    for it in items:
        name, sep, value = it.partition("=")
        if not sep or not name.strip():
            raise UsageError(f"--gate {it!r}: expected NAME=VALUE")
        try:
            gates[name.strip()] = float(value)
        except ValueError:
            raise UsageError(f"--gate {it!r}: {value!r} is not a number") from None
    return gates


def expand_inputs(items: list[str]) -> list[Path]:
    """Files, directories (their image files, sorted) and glob patterns ->
    image paths in order, duplicates removed. Raises UsageError for an
    item that matches nothing."""
    out: list[Path] = []
    for it in items:
        p = Path(it)
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES)
            if not found:
                raise UsageError(f"{it}: directory holds no image files ({', '.join(sorted(IMAGE_SUFFIXES))})")
            out += found
        elif p.is_file():
            out.append(p)
        elif glob.has_magic(it):
            found = sorted(Path(f) for f in glob.glob(it) if Path(f).is_file())
            if not found:
                raise UsageError(f"{it}: pattern matches no files")
            out += found
        else:
            raise UsageError(f"{it}: no such file or directory")
    seen: set[Path] = set()
    uniq = []
    for f in out:
        r = f.resolve()
        if r not in seen:
            seen.add(r)
            uniq.append(f)
    return uniq


def _image_inputs(paths: list[Path]) -> list:
    """ImageInput per path, named by base name (by the path when base names
    collide, so per-image results stay distinguishable)."""
    from calib.types import ImageInput

    names = [p.name for p in paths]
    dup = {n for n in names if names.count(n) > 1}
    out = []
    for p in paths:
        try:
            data = p.read_bytes()
        except OSError as e:
            raise UsageError(f"{p}: cannot read: {e.strerror}") from None
        out.append(ImageInput(name=str(p) if p.name in dup else p.name, data=data))
    return out


def collect_images(args: argparse.Namespace) -> list[list]:
    """Per camera, the ImageInput list (stereo: paired index by index by
    calib.stereo.pairing, as the HTTP upload is). Raises UnpairedImagesError
    (a CalibError) when an image has no partner."""
    from calib.stereo.pairing import pair_files

    if not (args.cam0 or args.cam1):
        return [_image_inputs(expand_inputs(args.images))]
    c0, c1 = _image_inputs(expand_inputs(args.cam0)), _image_inputs(expand_inputs(args.cam1))
    pairs = pair_files([i.name for i in c0], [i.name for i in c1], args.pairing or "name")
    return [[c0[i] for i, _ in pairs], [c1[j] for _, j in pairs]]


def _run_pipeline(args: argparse.Namespace, config, images, console: Console):
    """The pipeline's result, with the ``provenance`` key the worker adds
    (calib.provenance: the same keys; no job id or attempt here)."""
    from calib.pipeline import run_pipeline, run_pipeline_from_observations
    from calib.provenance import InputRecord, build_provenance

    detected = [0]

    def progress(stage: str, done: int, total: int) -> None:
        if stage == "detect":
            detected[0] = max(detected[0], int(done))
        console.progress(stage, done, total)

    if images is not None:
        result = run_pipeline(config, images, progress)
        inputs = [InputRecord.of_bytes(cam, idx, "image", im.name, im.data or b"")
                  for cam, imgs in enumerate(images) for idx, im in enumerate(imgs)]
        source = "detected"
    else:
        path = Path(args.corners)
        try:
            views = read_corners_file(path, config)
        except UsageError as e:
            from calib.errors import ConfigError

            raise ConfigError(str(e)) from None
        result = run_pipeline_from_observations(config, [views], progress)
        inputs = [InputRecord.of_bytes(0, 0, "corners", path.name, path.read_bytes())]
        source = "uploaded"
    result.document["provenance"] = build_provenance(config, inputs, job_id=None, attempt=None,
                                                     detector_calls=detected[0], corners_source=source)
    return result


def read_corners_file(path: Path, config) -> list:
    """The views in a corners.vnl file (calib.io.corners_vnl.read_corners_vnl),
    each given config.imagersize. Raises UsageError when unreadable,
    CalibError (CornersFileError) when malformed."""
    from calib.io.corners_vnl import read_corners_vnl

    try:
        text = path.read_text(encoding="ascii", errors="replace")
    except OSError as e:
        raise UsageError(f"{path}: cannot read: {e.strerror}") from None
    size = tuple(config.imagersize) if config.imagersize else None
    return read_corners_vnl(text if "\n" in text else text + "\n", config.board_spec, size)


def _write_outputs(out: Path, result, images: list[list] | None, console: Console, *, formats: list[str],
                   args: argparse.Namespace) -> None:
    """camera-N.cameramodel, result.json, report.html (unless --no-report)
    and the --formats exports (calib.io.exports file names) under ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    for i, cam in enumerate(result.cameras):
        model = cam.model
        if model is not None:
            model.write(str(out / f"camera-{i}.cameramodel"))
    (out / "result.json").write_text(json.dumps(jsonable(result.document), indent=1, allow_nan=False) + "\n")
    if formats:
        console.progress("exports", 0, len(formats))
        for name, text in export_files(result, formats, serials=args.serial, rostopics=args.rostopic).items():
            (out / name).write_text(text, encoding="utf-8")
        console.progress("exports", len(formats), len(formats))
    if not args.no_report:
        from report.render import render_report

        imgs = {(ci, im.name): im.data for ci, cam in enumerate(images or []) for im in cam if im.data}
        console.progress("report", 0, 1)
        (out / "report.html").write_text(render_report(result, imgs), encoding="utf-8")
        console.progress("report", 1, 1)
        console.info(f"report written: {out / 'report.html'}")


def export_files(result, formats: list[str], *, serials: list[str] | None = None,
                 rostopics: list[str] | None = None) -> dict[str, str]:
    """{file name: text} of the result's cameras in ``formats`` (mono: one
    file per format; stereo: the rig files, ROS one per camera)."""
    from calib.io.exports import mono_exports, stereo_exports

    docs = result.document.get("cameras") or []
    if len(result.cameras) == 2:
        rms = (result.document.get("stereo") or {}).get("rms_px")
        return stereo_exports(result.cameras[0], result.cameras[1], formats, serials=serials, rms=rms,
                              rostopics=rostopics)
    serial = serials[0] if serials else None
    rostopic = rostopics[0] if rostopics else None
    return mono_exports(result.cameras[0], formats, camera=0, serial=serial,
                        rms=docs[0].get("rms_px") if docs else None, rostopic=rostopic)


def summary_text(doc: dict[str, Any]) -> str:
    """A few human lines about the result (stdout without --json)."""
    lines = []
    for i, c in enumerate(doc.get("cameras") or []):
        k = c.get("intrinsics") or []
        lines.append(f"camera {i}: {c.get('lensmodel')}  rms {c.get('rms_px', float('nan')):.4f} px  "
                     f"images {len(c.get('images_used') or [])} used, {len(c.get('images_rejected') or [])} rejected")
        if len(k) >= 4:
            lines.append(f"  fx {k[0]:.3f}  fy {k[1]:.3f}  cx {k[2]:.3f}  cy {k[3]:.3f}  (px)")
        for r in c.get("images_rejected") or []:
            lines.append(f"  rejected {r.get('image')}: {r.get('reason')}")
        q = c.get("quality") or {}
        v = q.get("verdict")
        if isinstance(v, dict):
            failed = [g.get("name") for g in v.get("gates") or [] if g.get("applicable", True) and not g.get("pass")]
            skipped = [g.get("name") for g in v.get("gates") or [] if g.get("applicable") is False]
            lines.append(f"  verdict: {'PASS' if v.get('pass') else 'FAIL'}"
                         + (f"  failed: {', '.join(map(str, failed))}" if failed else "")
                         + (f"  not applicable: {', '.join(map(str, skipped))}" if skipped else "")
                         + (f"  (over {q['roi_description']})" if q.get("roi_description") else ""))
        vr = q.get("valid_intrinsics_region")
        if isinstance(vr, dict) and vr.get("description"):
            lines.append(f"  {vr['description']}")
    st = doc.get("stereo")
    if isinstance(st, dict) and "baseline_m" in st:
        lines.append(f"stereo: baseline {st['baseline_m'] * 1000:.2f} mm  rms {st.get('rms_px', float('nan')):.4f} px")
    sub = doc.get("subset")
    if isinstance(sub, dict):
        lines.append(f"subset ({sub.get('method')}): e_all {sub.get('e_all_px')} px -> e_chosen "
                     f"{sub.get('e_chosen_px')} px, dropped {[d.get('image') for d in sub.get('dropped') or []]}")
    return "\n".join(lines) + "\n"


def jsonable(o: Any) -> Any:
    """The document with numpy values as Python ones and NaN/inf as None
    (strict JSON: every parser reads it)."""
    import math

    import numpy as np

    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return jsonable(o.tolist())
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def _err(msg: str) -> None:
    print(f"calsvc calibrate: {msg}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m service.cli_calibrate``), same flags."""
    parser = argparse.ArgumentParser(prog="calsvc")
    sub = parser.add_subparsers(dest="command", required=True)
    add_parser(sub)
    args = parser.parse_args(["calibrate", *(sys.argv[1:] if argv is None else argv)])
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
