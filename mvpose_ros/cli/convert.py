"""`mvpose convert`: write datasets as ROS 2 bags in the mvpose layout (``mvpose_ros.io.bag_schema``).

mvpose convert synthetic --motion builtin|FILE.npz [MORE.npz ...] --rig h36m:S9|FILE --frames N --stride K --scale 0.5
[--occluders N] --out BAG [--storage sqlite3|mcap] [--compression ...]
mvpose convert video --calibration FILE --videos A.mp4 B.mp4 ... --out BAG [--offsets 0,0,3,0]
[--max-frames N]
mvpose convert h36m --root RELEASE --out DIR [--subjects S9,S11] [--actions Walking,Eating] [--stride 5]
(the Human3.6M release: S*/Videos/*.mp4 + S*/MyPoseFeatures/D3_Positions/*.cdf; one bag per subject, DIR/S9 ...)

Images are written as JPEG ``sensor_msgs/CompressedImage`` on ``/cam_<i>/image_raw/compressed``
(image_transport's ``compressed`` transport; ``--jpeg-quality``, default 90), or as raw rgb8 ``Image`` on
``/cam_<i>/image_raw`` with ``--raw-images`` (23 times larger than quality 90 on the shared clip,
bench/results/compressed_images.json).
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["register", "run"]


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _offsets(text: str) -> list[int]:
    try:
        return [int(part) for part in text.split(",")]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated frame counts, got '{text}'") from exc


def _quality(text: str) -> int:
    value = int(text)
    if not 1 <= value <= 100:
        raise argparse.ArgumentTypeError(f"must be in [1, 100], got {value}")
    return value


def _images(args: argparse.Namespace) -> dict:
    """The writer's image options from ``--raw-images`` / ``--jpeg-quality``."""
    return {"image_format": "raw" if args.raw_images else "jpeg", "jpeg_quality": args.jpeg_quality}


def _add_bag_options(parser: argparse.ArgumentParser) -> None:
    from mvpose_ros.io.bag_writer import COMPRESSIONS, STORAGES
    from mvpose_ros.io.image_codec import DEFAULT_JPEG_QUALITY

    parser.add_argument("--out", required=True, help="output bag folder (must not exist)")
    parser.add_argument("--storage", choices=list(STORAGES), default="sqlite3", help="bag storage (default sqlite3)")
    parser.add_argument("--compression", choices=list(COMPRESSIONS), default="none",
                        help="zstd compression: per message, whole file, or mcap chunks ('storage'); default none")
    parser.add_argument("--raw-images", action="store_true",
                        help="raw rgb8 sensor_msgs/Image on /cam_<i>/image_raw instead of JPEG CompressedImage")
    parser.add_argument("--jpeg-quality", type=_quality, default=DEFAULT_JPEG_QUALITY,
                        help=f"JPEG quality 1-100 of the compressed images (default {DEFAULT_JPEG_QUALITY})")
    parser.add_argument("--start-time", type=float, default=0.0, help="stamp of the first frame, seconds")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``convert`` with its ``synthetic`` and ``video`` sources."""
    parser = subparsers.add_parser("convert", help="convert datasets (synthetic scenes, videos) to ROS 2 bags",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sources = parser.add_subparsers(dest="convert_source", metavar="SOURCE", required=True)

    synthetic = sources.add_parser("synthetic", help="render a motion clip through a calibrated rig")
    synthetic.add_argument("--motion", nargs="+", default=["builtin"],
                           help="motion .npz (joints_3d_mm) or 'builtin'; several: one person per clip, placed apart")
    synthetic.add_argument("--rig", default="h36m:S9", help="calibration file or shipped rig (default h36m:S9)")
    synthetic.add_argument("--frames", type=_positive_int, help="number of frames to write (default all)")
    synthetic.add_argument("--stride", type=_positive_int, default=1, help="use every K-th motion frame")
    synthetic.add_argument("--start", type=int, default=0, help="first motion frame")
    synthetic.add_argument("--scale", type=float, default=1.0, help="image size scale, e.g. 0.5 (default 1)")
    synthetic.add_argument("--occluders", type=int, default=0, help="number of box occluders (default 0)")
    synthetic.add_argument("--seed", type=int, default=0, help="seed for occluder placement")
    _add_bag_options(synthetic)

    video = sources.add_parser("video", help="synchronized videos plus their calibration")
    video.add_argument("--calibration", required=True, help="calibration file of any supported format")
    video.add_argument("--videos", nargs="+", required=True, help="one video per camera, in the rig's order")
    video.add_argument("--offsets", type=_offsets, help="per-video frames to skip, e.g. 0,0,3,0")
    video.add_argument("--max-frames", type=_positive_int, help="stop after N frames")
    video.add_argument("--fps", type=float, help="frame rate (default: the first video's)")
    _add_bag_options(video)

    tc = sources.add_parser("totalcapture", help="Total Capture videos, calibration.cal and gt_skel_gbl_pos.txt")
    tc.add_argument("--calibration", required=True, help="the dataset's calibration.cal")
    tc.add_argument("--videos", nargs="+", required=True, help="one video per camera, in --cameras order")
    tc.add_argument("--gt", help="gt_skel_gbl_pos.txt (inches); omit for no ground truth")
    tc.add_argument("--cameras", type=lambda text: text.split(","), help="camera names the videos show (cam1,...)")
    tc.add_argument("--gt-offset", type=int, default=0, help="ground-truth row of bag frame 0 (default 0)")
    tc.add_argument("--y-up", action="store_true", help="keep Total Capture's Y-up world (default: Z up)")
    tc.add_argument("--offsets", type=_offsets, help="per-video frames to skip")
    tc.add_argument("--max-frames", type=_positive_int, help="stop after N frames")
    tc.add_argument("--split", choices=["train", "test"],
                    help="refuse a sequence outside the standard split (train: S1-3 ROM1-3, walking1,3, "
                         "freestyle1-2, acting1-2; test: S1-5 walking2, freestyle3, acting3), named by the videos")
    _add_bag_options(tc)

    h36m = sources.add_parser("h36m", help="Human3.6M: the release (videos + D3_Positions CDF) or the official "
                                           "cross-view fusion code's images + annotation pickle")
    h36m.add_argument("--root", required=True, help="the release folder (S1/, S9/, ... with Videos/ and "
                                                    "MyPoseFeatures/), or a folder holding images/ (and annot/)")
    h36m.add_argument("--annotation", help="images layout: annotation pickle (default ROOT/annot/h36m_validation.pkl)")
    h36m.add_argument("--subject", type=int,
                      help="images layout: subject number (needed when the pickle holds several)")
    h36m.add_argument("--subjects", type=lambda text: text.split(","),
                      help="release: subjects to convert, e.g. S9,S11 (default all); --out is then a folder of bags")
    h36m.add_argument("--actions", type=lambda text: [a for a in text.split(",") if a],
                      help="actions to keep: names in any spelling (Walking, WalkDog, 'Walking 1') or the official "
                           "code's numbers 2..16, e.g. 2,15")
    h36m.add_argument("--stride", type=_positive_int, default=1, help="release: keep every K-th 50 Hz frame")
    h36m.add_argument("--calibration", help="release: camera file (h36m_cameras.json or a rig; default the "
                                            "shipped rig of each subject)")
    h36m.add_argument("--max-frames", type=_positive_int, help="stop after N frames (per subject)")
    _add_bag_options(h36m)
    parser.set_defaults(func=run)


def _run_synthetic(args: argparse.Namespace) -> int:
    from mvpose_ros.io.synthetic import convert_synthetic

    count, rig = convert_synthetic(args.out, args.motion, args.rig, args.frames, args.stride, args.start, args.scale,
                                   args.occluders, args.seed, args.start_time, storage=args.storage,
                                   compression=args.compression, progress=not args.quiet, **_images(args))
    print(f"wrote {count} frames x {len(rig)} cameras to {args.out}", file=sys.stderr)
    return 0


def _run_video(args: argparse.Namespace) -> int:
    from mvpose_ros.io.video import convert_videos

    count, rig = convert_videos(args.calibration, args.videos, args.out, offsets=args.offsets,
                                max_frames=args.max_frames, fps=args.fps, start_time=args.start_time,
                                storage=args.storage, compression=args.compression, progress=not args.quiet,
                                **_images(args))
    print(f"wrote {count} frames x {len(rig)} cameras to {args.out}", file=sys.stderr)
    return 0


def _run_h36m(args: argparse.Namespace) -> int:
    from pathlib import Path

    from mvpose_ros.errors import MvposeError
    from mvpose_ros.io.h36m import action_numbers, convert_h36m
    from mvpose_ros.io.h36m_raw import convert_h36m_release, is_release_layout

    if is_release_layout(args.root):
        if args.annotation or args.subject is not None:
            raise MvposeError("options --annotation and --subject apply to the images layout; the release takes "
                              "--subjects")
        counts = convert_h36m_release(args.root, args.out, subjects=args.subjects, actions=args.actions,
                                      stride=args.stride, max_frames=args.max_frames, calibration=args.calibration,
                                      storage=args.storage, compression=args.compression, progress=not args.quiet,
                                      **_images(args))
        for subject, count in counts.items():
            print(f"wrote {count} frames to {Path(args.out) / subject}", file=sys.stderr)
        return 0
    if args.subjects or args.stride != 1 or args.calibration:
        raise MvposeError(f"options --subjects, --stride and --calibration apply to the Human3.6M release layout; "
                          f"'{args.root}' has no S*/MyPoseFeatures/D3_Positions")
    annotation = args.annotation or Path(args.root) / "annot" / "h36m_validation.pkl"
    count = convert_h36m(args.root, annotation, args.out, subject=args.subject, actions=action_numbers(args.actions),
                         max_frames=args.max_frames, storage=args.storage, compression=args.compression,
                         progress=not args.quiet, **_images(args))
    print(f"wrote {count} frames to {args.out}", file=sys.stderr)
    return 0


def _run_totalcapture(args: argparse.Namespace) -> int:
    from mvpose_ros.io.totalcapture import convert_totalcapture

    count = convert_totalcapture(args.calibration, args.videos, args.gt, args.out, cameras=args.cameras,
                                 z_up=not args.y_up, gt_offset=args.gt_offset, offsets=args.offsets,
                                 max_frames=args.max_frames, storage=args.storage, compression=args.compression,
                                 progress=not args.quiet, split=args.split, **_images(args))
    print(f"wrote {count} frames to {args.out}", file=sys.stderr)
    return 0


_RUNNERS = {"synthetic": _run_synthetic, "video": _run_video, "totalcapture": _run_totalcapture, "h36m": _run_h36m}


def run(args: argparse.Namespace) -> int:
    """Dispatch to the chosen source."""
    return _RUNNERS[args.convert_source](args)
