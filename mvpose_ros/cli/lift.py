"""`mvpose lift`: 3D joints from multi-view 2D keypoints or heatmaps (triangulation, PSM or RPSM).

    mvpose lift INPUT.npz --method {triangulate,psm,rpsm} [--iterations T] [--bins N] [--limb-prior FILE]
                [--subject NAME] [--calibration FILE] --out OUT.npz [--json]

INPUT fields (F frames, V >= 2 views, J joints; see ``mvpose_ros.core.pose3d.lift`` for every detail):
``keypoints_2d`` (F, V, J, 2) pixels (NaN: missing) with optional ``confidences`` (F, V, J), or ``heatmaps``
(F, V, J, H, W) with optional ``heatmap_to_image`` (F, V, 2, 3); cameras as ``projections`` (V or F,V, 3, 4),
or ``K``, ``dist``, ``R``, ``t`` (x_cam = R x + t), or --calibration; optional ``image_sizes`` (V, 2),
``keypoints_3d_gt`` (F, J, 3), ``world_unit`` ('m' or 'mm'), ``joint_names`` (default H36M 17).
OUT holds ``keypoints_3d`` (F, J, 3) in the input's world unit, ``scores`` (F, J) (psm/rpsm: mean heatmap
value at the estimate; triangulate: mean confidence of the views used), ``keypoints_3d_std`` (F, J) each
joint's per-axis standard deviation in the world unit (psm/rpsm; NaN for triangulate), ``joint_names``,
``world_unit``. A view is out for a frame where its projection or keypoints are NaN or its confidence 0.
Limb priors default to the shipped H36M training-subject priors; --limb-prior takes a priors YAML
(`mvpose priors`) or a bone-length JSON (training subjects), --subject picks a subject's own lengths.
"""

from __future__ import annotations

import argparse
import json
import sys

from mvpose_ros.errors import MvposeError

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``lift``."""
    parser = subparsers.add_parser("lift", help="lift multi-view 2D keypoints or heatmaps to 3D (triangulate/PSM/RPSM)",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("input", help="input .npz (see above)")
    parser.add_argument("--method", choices=["triangulate", "psm", "rpsm"], default="rpsm", help="default rpsm")
    parser.add_argument("--iterations", type=int, default=10, help="RPSM refinement passes (default 10)")
    parser.add_argument("--bins", type=int, default=16, help="PSM grid points per axis (default 16)")
    parser.add_argument("--cube-size", type=float, default=2.0, help="PSM cube edge around the root, m (default 2)")
    parser.add_argument("--epsilon", type=float, default=0.15, help="limb-length tolerance, m (default 0.15)")
    parser.add_argument("--grid", type=int, choices=[2, 3], default=3, help="RPSM candidates per axis (default 3)")
    parser.add_argument("--outside-policy", choices=["zero", "visible"], default="zero",
                        help="a view missing a point counts 0 (default) or is left out of the mean")
    parser.add_argument("--sigma", type=float, default=2.0, help="heatmaps rendered from keypoints: sigma, px")
    parser.add_argument("--heatmap-size", type=int, default=64, help="heatmaps rendered from keypoints: size, px")
    parser.add_argument("--limb-prior", help="limb priors: YAML (mvpose priors) or bone-length JSON")
    parser.add_argument("--subject", help="use this subject's own limb lengths from the priors")
    parser.add_argument("--calibration", help="camera calibration file in any supported format (overrides INPUT)")
    parser.add_argument("--out", required=True, help="output .npz")
    parser.add_argument("--json", action="store_true", help="print one JSON object with timing and errors")
    parser.set_defaults(func=run)


def _options(args: argparse.Namespace):
    """``LiftOptions`` from the options; MvposeError naming the bad ones."""
    from mvpose_ros.core.pose3d.lift import LiftOptions
    from mvpose_ros.core.pose3d.pictorial import RpsmConfig

    try:
        config = RpsmConfig(bins=args.bins, cube_size=args.cube_size, epsilon=args.epsilon, passes=args.iterations,
                            refine_grid=args.grid, outside_policy=args.outside_policy)
    except MvposeError as exc:
        raise MvposeError(f"{exc} (set by --bins, --cube-size, --epsilon, --iterations, --grid)") from exc
    if args.sigma <= 0 or args.heatmap_size < 2:
        raise MvposeError("options --sigma must be > 0 and --heatmap-size >= 2")
    return LiftOptions(method=args.method, config=config, sigma=args.sigma, heatmap_size=args.heatmap_size)


def run(args: argparse.Namespace) -> int:
    """Check the options, lift the file, report."""
    from mvpose_ros.io.lift_files import lift_file

    report = lift_file(args.input, args.out, _options(args), args.calibration, args.limb_prior, args.subject)
    if args.json:
        print(json.dumps(report))
    else:
        extra = f", MPJPE {report['mpjpe_mm']} mm" if "mpjpe_mm" in report else ""
        print(f"lifted {report['frames']} frames with {args.method} in {report['seconds']:.2f} s "
              f"({report['frames_per_second']} frames/s){extra} -> {args.out}", file=sys.stderr)
    return 0
