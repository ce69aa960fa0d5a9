"""`mvpose calib`: convert calibration files between formats and show what a rig holds.

Usage::

  mvpose calib convert INPUT --out OUT [--format rig|toml|camera_info] [--subject S9] ...
  mvpose calib show INPUT [--json]
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

from mvpose_ros.core.calibration import LOAD_FORMATS, SAVE_FORMATS, detect_format, load_rig, save_rig, with_image_sizes
from mvpose_ros.core.calibration.h36m import H36M_DISTORTIONS
from mvpose_ros.core.calibration.summary import rig_summary
from mvpose_ros.core.calibration.totalcapture import BOUNDS_ORDERS
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.errors import MvposeError

__all__ = ["register", "run"]

_SIZE = re.compile(r"^(?P<name>[^=]+)=(?P<width>\d+)x(?P<height>\d+)$")


def _add_input_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", help="calibration file (.yaml rig or camera_info, .json, .cal, .qca.txt, .toml)")
    parser.add_argument("--input-format", choices=LOAD_FORMATS, help="override format detection")
    parser.add_argument("--subject", help="Human3.6M subject (S1, S5, ..., S11; default S1)")
    parser.add_argument("--distortion", choices=H36M_DISTORTIONS, help="Human3.6M distortion model (default h36m)")
    parser.add_argument("--z-up", action="store_true", help="Total Capture: express the rig in a Z-up world")
    parser.add_argument("--bounds-order", choices=BOUNDS_ORDERS, help="Total Capture image-bounds order")
    parser.add_argument("--pose", metavar="RIG", help="camera_info input: rig file giving the cameras' world poses")
    parser.add_argument("--image-size", action="append", default=[], metavar="NAME=WxH",
                        help="replace a camera's image size, keeping K (image cropped at right/bottom); repeatable")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``calib`` with its ``convert`` and ``show`` actions."""
    parser = subparsers.add_parser("calib", help="convert and inspect camera calibration files",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    actions = parser.add_subparsers(dest="calib_action", metavar="ACTION", required=True)
    convert = actions.add_parser("convert", help="convert a calibration to a rig YAML, TOML or camera_info files")
    _add_input_options(convert)
    convert.add_argument("--out", required=True, help="output file (.yaml, .toml) or folder (camera_info)")
    convert.add_argument("--format", choices=SAVE_FORMATS, help="output format (default from --out's extension)")
    show = actions.add_parser("show", help="print each camera's size, intrinsics and position in the world")
    _add_input_options(show)
    show.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.set_defaults(func=run)


def _reader_options(args: argparse.Namespace, fmt: str) -> dict[str, Any]:
    given = {
        "subject": (args.subject, "--subject", "h36m"),
        "distortion": (args.distortion, "--distortion", "h36m"),
        "z_up": (args.z_up or None, "--z-up", "totalcapture"),
        "bounds_order": (args.bounds_order, "--bounds-order", "totalcapture"),
        "pose_rig": (args.pose, "--pose", "camera_info"),
    }
    options = {}
    for key, (value, flag, wanted) in given.items():
        if value is None:
            continue
        if fmt != wanted:
            raise MvposeError(f"{flag} applies to {wanted} input, but '{args.input}' is {fmt}")
        options[key] = value
    return options


def _image_sizes(values: list[str]) -> dict[str, tuple[int, int]]:
    sizes = {}
    for value in values:
        match = _SIZE.match(value)
        if not match or int(match["width"]) < 1 or int(match["height"]) < 1:
            raise MvposeError(f"--image-size '{value}' must look like NAME=WIDTHxHEIGHT, e.g. cam01=1080x1920")
        sizes[match["name"]] = (int(match["width"]), int(match["height"]))
    return sizes


def _load(args: argparse.Namespace) -> CameraRig:
    fmt = args.input_format or detect_format(args.input)
    rig = load_rig(args.input, format=fmt, **_reader_options(args, fmt))
    sizes = _image_sizes(args.image_size)
    return with_image_sizes(rig, sizes) if sizes else rig


def _table(summary: dict[str, Any]) -> str:
    lines = [f"{summary['source']}: {len(summary['cameras'])} camera(s), world frame '{summary['world_frame']}'"]
    for s in summary["cameras"]:
        centre = ", ".join(f"{v:+.3f}" for v in s["centre_world_m"])
        axis = ", ".join(f"{v:+.3f}" for v in s["optical_axis_world"])
        dist = " ".join(f"{v:.4g}" for v in s["D"]) or "-"
        lines += [
            f"  {s['name']} ({s['frame_id']}): {s['width']}x{s['height']} px, "
            f"fov {s['fov_deg'][0]:.1f} x {s['fov_deg'][1]:.1f} deg",
            f"    fx {s['fx']:.2f}  fy {s['fy']:.2f}  cx {s['cx']:.2f}  cy {s['cy']:.2f}  "
            f"distortion {s['distortion_model']} [{dist}]",
            f"    centre in world ({centre}) m, {s['distance_to_origin_m']:.3f} m from origin; looks along ({axis})",
        ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Do the chosen ``calib`` action; returns the exit code."""
    rig = _load(args)
    if args.calib_action == "show":
        summary = rig_summary(rig, str(args.input))
        print(json.dumps(summary, indent=2) if args.json else _table(summary))
        return 0
    header = f"Converted by `mvpose calib convert` from {Path(args.input).name}"
    if args.subject:
        header += f", subject {args.subject}"
    if args.image_size:
        header += f", image sizes set to {' '.join(args.image_size)} (K kept)"
    header += ".\nMetres; x_cam = R_world_to_cam @ x_world + t_world_to_cam."
    written = save_rig(rig, args.out, format=args.format, header=header)
    for path in written:
        print(path)
    return 0
