"""`mvpose quality RECORDED_BAG`: label-free quality of recorded 3D poses against 2D evidence.

The recorded bag holds ``/human_pose_3d`` (PoseArray, world metres, header stamp = capture stamp). Images,
2D topics and the rig come from the recorded bag or from ``--input`` (the dataset bag that was played):
images are ``/cam_<i>/image_raw`` or, in a graph recording, ``/cam_<i>/sync/image_raw``, matched to poses
by header stamp. The 2D evidence (``--detections``):

``auto``       ``/cam_<i>/keypoints_2d_gt`` when every camera has it (synthetic bags), else BlazePose;
``bag``        those 2D topics (visibility = confidence);
``blazepose``  MediaPipe BlazePose run on the images (static image mode), cached in ``--cache`` (.npz);
``people_2d``  a recording of the people graph: the recorded ``/cam_<i>/people_2d`` detections matched to
               ``/human_pose_3d`` (``auto`` picks it when every camera has them).

A recording of the people graph also gets ``persons``: per track (``/humans_3d/ids``) and run the same
figures against that person's own detections (those people_node's ``/humans_3d/detections`` says each took;
in recordings without that topic each view's ``people_2d`` matched to the set's people by optimal
assignment on reprojection distance, as labelled or left-right mirrored, gated at ``--people-gate`` x the
larger image side: ``people_association_sets`` counts both), ``persons_per_frame_median``,
``unmatched_detections_per_view`` and ``people_runs`` (a looping recording: stamps going back start a run,
ids restart at 0, each run's tracks apart); ``persons_unavailable`` says what a recording lacks for them.

Figures: see ``core.evaluation.quality`` (the bags are read by ``io.evidence``). ``--out DIR`` writes
per-view overlays of a few frames (reprojected skeleton over the image, detections joined to it by red
residual lines) and a 3D plot (matplotlib, Agg).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mvpose_ros.errors import MvposeError

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``quality`` subcommand."""
    p = subparsers.add_parser("quality", help="label-free quality of recorded 3D poses (reprojection, bones, LOO)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("bag", type=Path, metavar="RECORDED_BAG", help="bag with /human_pose_3d")
    p.add_argument("--input", type=Path, default=None, help="dataset bag with the images / 2D topics / rig")
    p.add_argument("--rig", type=Path, default=None, help="calibration file when no bag holds /rig/calibration")
    p.add_argument("--detections", choices=("auto", "bag", "blazepose", "people_2d"), default="auto")
    p.add_argument("--cache", type=Path, default=None, help="BlazePose detections cache (.npz)")
    p.add_argument("--joints", choices=("limbs", "all"), default="limbs",
                   help="joints the pixel figures use (default: the 12 limb joints)")
    p.add_argument("--min-confidence", type=float, default=0.5)
    p.add_argument("--people-gate", type=float, default=0.1,
                   help="people: a detection matches a person under this share of the larger image side")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", type=Path, default=None, help="folder for overlay PNGs, a 3D plot and quality.json")
    p.set_defaults(func=run)


def _num(report: dict, key: str) -> str:
    return "n/a" if report[key] is None else f"{report[key]:.1f}"


def _print_persons(report: dict) -> None:
    if report["persons"] is None:
        print(f"people         n/a ({report['persons_unavailable']})")
        return
    left = " / ".join(str(n) for n in report["unmatched_detections_per_view"].values())
    source = report["people_association_sets"]
    print(f"people         median {_num(report, 'persons_per_frame_median')} per set, detections no one took "
          f"per view {left}; association recorded in {source['recorded']} sets, matched in {source['reprojection']}"
          + (f"; {report['people_runs']} runs (the tracker restarted)" if report["people_runs"] > 1 else ""))
    for person in report["persons"]:
        per_view = person["reprojection_px_median_per_view"].values()
        views = " / ".join("n/a" if v is None else f"{v:.1f}" for v in per_view)
        run = f" run {person['run']}" if report["people_runs"] > 1 else ""
        print(f"  track {person['track']:<4}{run} {person['frames']} sets, reprojection "
              f"{_num(person, 'reprojection_px_median')} px (per view {views}), "
              f"bone std {_num(person, 'bone_length_std_mm_median')} mm, "
              f"LOO {_num(person, 'loo_px_median')} px, left-right swapped "
              f"{' / '.join(str(n) for n in person['left_right_swapped_per_view'].values())}")


def run(args: argparse.Namespace) -> int:
    """Assess the recorded bag, print the figures (text or JSON)."""
    from mvpose_ros.io.recorded_quality import assess_recording

    if not 0.0 <= args.min_confidence <= 1.0:
        raise MvposeError(f"--min-confidence must be in [0, 1], got {args.min_confidence}")
    if not 0.0 < args.people_gate:
        raise MvposeError(f"--people-gate must be positive, got {args.people_gate}")
    report = assess_recording(args.bag, args.input, args.rig, args.detections, args.cache, args.joints,
                              args.min_confidence, args.out, args.people_gate)
    if args.json:
        print(json.dumps(report))
        return 0
    print(f"{report['frames']} frames, {report['views']} views, 2D from {report['detections']}, {args.joints} joints")
    print(f"reprojection   median {_num(report, 'reprojection_px_median')} px "
          f"(p90 {_num(report, 'reprojection_px_p90')} px)")
    print(f"bone length    median std {_num(report, 'bone_length_std_mm_median')} mm")
    print(f"leave-one-out  median {_num(report, 'loo_px_median')} px")
    print(f"pose rate      {_num(report, 'pose_rate')}")
    _print_persons(report)
    return 0
