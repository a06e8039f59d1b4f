"""``calsvc stereo-errors``: the stereo error model of a rig from local files.

Wire it into the main CLI with::

    from service import cli_stereo_errors
    cli_stereo_errors.add_parser(subparsers)   # sets func=cli_stereo_errors.run
    ...
    return args.func(args)
"""
from __future__ import annotations

import argparse
import json
import sys

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``stereo-errors`` sub-command to an argparse sub-parser set."""
    p = subparsers.add_parser(
        "stereo-errors",
        help="stereo error model (misalignment field, sensitivity, bias, predicted errors) of a rig",
        description="Compute the stereo error model from scene pairs. With --model0/--model1 the pairs are raw "
        "camera images and are rectified with mrcal; with --rectified they are taken as rectified already.",
    )
    p.add_argument("--model0", help="left camera .cameramodel")
    p.add_argument("--model1", help="right camera .cameramodel")
    p.add_argument("--pair", nargs=2, action="append", metavar=("LEFT", "RIGHT"), required=True,
                   help="a scene pair (repeatable)")
    p.add_argument("--rectified", action="store_true", help="the pairs are already rectified")
    p.add_argument("--focal-px", type=float, help="rectified focal length (px), without models")
    p.add_argument("--baseline-m", type=float, help="baseline (m), without models")
    p.add_argument("--num-disparities", type=int, default=64)
    p.add_argument("--camera-height-m", type=float, help="ground-plane pre-warp: camera height (m)")
    p.add_argument("--pitch-deg", type=float, default=0.0, help="ground-plane pre-warp: downward pitch (deg)")
    p.add_argument("--options", help="JSON object of further build_error_model options")
    p.add_argument("--json", action="store_true", help="print the JSON document (default: a short summary)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the command; prints the document to stdout. Returns the exit code
    (0 ok, 2 bad input)."""
    from calib.errors import CalibError
    from calib.stereo_errors import run_stereo_errors_cli

    opts: dict = json.loads(args.options) if args.options else {}
    if args.rectified:
        opts["rectified"] = True
    if args.focal_px is not None:
        opts["focal_px"] = args.focal_px
    if args.baseline_m is not None:
        opts["baseline_m"] = args.baseline_m
    opts.setdefault("num_disparities", args.num_disparities)
    if args.camera_height_m is not None:
        opts["ground_plane"] = {"camera_height_m": args.camera_height_m, "pitch_deg": args.pitch_deg}
    try:
        doc = run_stereo_errors_cli(args.model0, args.model1, [tuple(p) for p in args.pair], opts)
    except (ValueError, FileNotFoundError, CalibError) as exc:
        print(f"stereo-errors: {exc}", file=sys.stderr)
        return 2
    if args.json:
        json.dump(doc, sys.stdout, indent=1, allow_nan=False)
        sys.stdout.write("\n")
    else:
        mf = doc["misalignment_field"]
        pde = doc["predicted_disparity_error_px"]
        print(f"misalignment field: rms {mf['rms_px']:.3f} px, max {mf['max_abs_px']:.3f} px, "
              f"after compensation {mf['after_compensation']['rms_px']:.3f} px")
        print(f"sensitivity F std {doc['sensitivity']['foreshortening']['std']:.2f}, "
              f"M std {doc['sensitivity']['misalignment']['std']:.2f}")
        print(f"predicted disparity error: {pde['uncorrected']['mean']:.3f} px uncorrected, "
              f"{pde['corrected']['mean']:.3f} px corrected")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone: ``python -m service.cli_stereo_errors stereo-errors ...``."""
    parser = argparse.ArgumentParser(prog="calsvc")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
