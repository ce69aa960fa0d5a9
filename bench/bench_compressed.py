"""What JPEG CompressedImage bags save and cost on the shared 4-camera clip (1080x1920 and 1088x1920 views).

1. Bag size: ``mvpose convert video`` of the first ``--frames`` frames (100 = the whole clip) with
   ``--raw-images`` and with JPEG at each quality (the raw bag is deleted once measured).
2. Codec time per image (cv2, one thread): JPEG encode and decode, wall and this thread's CPU time,
   medians over a sample of frames of every camera. The machine is shared: CPU time is the figure that
   does not count the other processes' turns, wall time the one a lone process would see at this load.
3. The 2D effect: MediaPipe BlazePose (static image mode) on the raw frames and on their decoded JPEG,
   every ``--detect-every``-th frame of every camera: pixel distance of each joint both runs found with
   confidence >= 0.5 (median, p95, max, share beyond 20 px), and joints found in one run only. A second
   raw run is the detector's repeatability; raw plus +-1 grey level of seeded noise is its sensitivity to
   any change of the pixels at all (the floor a lossy image cannot beat).
4. H.264 for comparison: the clip's own mp4 files (bytes, and cv2's FFmpeg decode per frame).

Run: ``.venv/bin/python bench/bench_compressed.py`` (a few minutes on 2 cores). Writes
``bench/results/compressed_images.json``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import write_result  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CLIP = REPO.parent / "shared" / "data" / "video" / "pose2sim_single"
OUT = Path(__file__).resolve().parent / "results" / "compressed_images.json"
QUALITIES = (75, 90, 95)
MIN_CONFIDENCE = 0.5


def bag_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def read_frames(videos: list[str], indices: set[int]) -> dict[int, list[np.ndarray]]:
    """{frame: [RGB image per camera]} for the frame numbers ``indices``."""
    frames: dict[int, list[np.ndarray]] = {}
    for video in videos:
        capture = cv2.VideoCapture(video)
        for k in range(max(indices) + 1):
            ok, frame = capture.read()
            if not ok:
                break
            if k in indices:
                frames.setdefault(k, []).append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
        capture.release()
    return frames


def bag_sizes(videos: list[str], frames: int, work: Path) -> dict:
    from mvpose_ros.io.video import convert_videos

    sizes = {}
    calibration = CLIP / "Calib.qca.txt"
    for name, options in [("raw", {"image_format": "raw"})] + [(f"jpeg_q{q}", {"jpeg_quality": q})
                                                                for q in QUALITIES]:
        out = work / name
        start = time.perf_counter()
        count, _ = convert_videos(calibration, videos, out, max_frames=frames, **options)
        seconds = time.perf_counter() - start
        sizes[name] = {"frames": count, "bytes": bag_bytes(out), "mb": round(bag_bytes(out) / 1e6, 1),
                       "convert_s": round(seconds, 1)}
        shutil.rmtree(out)
        print(name, sizes[name], flush=True)
    for name in sizes:
        sizes[name]["raw_over_this"] = round(sizes["raw"]["bytes"] / sizes[name]["bytes"], 1)
    return sizes


def timed(fn) -> tuple[float, float]:
    """(wall ms, this thread's CPU ms) of one call."""
    wall, cpu = time.perf_counter(), time.thread_time()
    fn()
    return (time.perf_counter() - wall) * 1e3, (time.thread_time() - cpu) * 1e3


def codec_times(images: list[np.ndarray]) -> dict:
    from mvpose_ros.io.image_codec import JPEG_FORMAT, decode_compressed, encode_jpeg

    cv2.setNumThreads(1)
    results = {}
    for q in QUALITIES:
        encoded = [encode_jpeg(im, q) for im in images]
        enc = np.array([timed(lambda im=im, q=q: encode_jpeg(im, q)) for im in images for _ in range(3)])
        dec = np.array([timed(lambda d=d: decode_compressed(d, JPEG_FORMAT, "bench")) for d in encoded
                        for _ in range(3)])
        results[f"jpeg_q{q}"] = {
            "images": len(images), "kb_per_image_median": round(float(np.median([len(d) for d in encoded])) / 1e3, 1),
            "encode_ms_wall_median": round(float(np.median(enc[:, 0])), 2),
            "encode_ms_cpu_median": round(float(np.median(enc[:, 1])), 2),
            "decode_ms_wall_median": round(float(np.median(dec[:, 0])), 2),
            "decode_ms_cpu_median": round(float(np.median(dec[:, 1])), 2),
            "decode_ms_cpu_p95": round(float(np.percentile(dec[:, 1], 95)), 2),
        }
        print(f"q{q}", results[f"jpeg_q{q}"], flush=True)
    return results


def keypoint_effect(frames: dict[int, list[np.ndarray]]) -> dict:
    from mvpose_ros.core.detectors.blazepose import BlazePoseDetector
    from mvpose_ros.io.image_codec import JPEG_FORMAT, decode_compressed, encode_jpeg

    rng = np.random.default_rng(0)
    variants = {"raw_repeat": lambda im: im,
                "raw_plus_1_level_noise": lambda im: np.clip(im.astype(np.int16) + rng.integers(-1, 2, im.shape),
                                                             0, 255).astype(np.uint8)}
    variants |= {f"jpeg_q{q}": (lambda im, q=q: decode_compressed(encode_jpeg(im, q), JPEG_FORMAT)) for q in QUALITIES}
    found: dict[str, list] = {name: [] for name in ("raw", *variants)}
    with BlazePoseDetector(static_image_mode=True) as detector:
        for images in frames.values():
            for image in images:
                det = detector.detect(image)
                found["raw"].append((det.keypoints, det.confidence))
                for name, make in variants.items():
                    det = detector.detect(make(image))
                    found[name].append((det.keypoints, det.confidence))
    results = {}
    for name in variants:
        dist, only_one = [], 0
        for (uv_a, c_a), (uv_b, c_b) in zip(found["raw"], found[name]):
            a, b = np.nan_to_num(c_a) >= MIN_CONFIDENCE, np.nan_to_num(c_b) >= MIN_CONFIDENCE
            both = a & b & np.isfinite(uv_a).all(-1) & np.isfinite(uv_b).all(-1)
            dist += list(np.linalg.norm(uv_a[both] - uv_b[both], axis=-1))
            only_one += int((a ^ b).sum())
        dist = np.asarray(dist)
        results[name] = {"joints_compared": int(dist.size), "joints_found_in_one_run_only": only_one,
                         "px_median": round(float(np.median(dist)), 3) if dist.size else None,
                         "px_p95": round(float(np.percentile(dist, 95)), 3) if dist.size else None,
                         "px_max": round(float(dist.max()), 3) if dist.size else None,
                         "share_beyond_20px": round(float((dist > 20).mean()), 4) if dist.size else None}
        print(name, results[name], flush=True)
    return results


def h264_reference(videos: list[str], frames: int) -> dict:
    """The source mp4s (H.264): their bytes and cv2's decode time per frame (wall and CPU, medians)."""
    cv2.setNumThreads(1)
    times = []
    for video in videos:
        capture = cv2.VideoCapture(video)
        for _ in range(frames):
            wall, cpu = time.perf_counter(), time.thread_time()
            ok, _ = capture.read()
            if not ok:
                break
            times.append(((time.perf_counter() - wall) * 1e3, (time.thread_time() - cpu) * 1e3))
        capture.release()
    times = np.asarray(times)
    return {"bytes": sum(Path(v).stat().st_size for v in videos), "frames_decoded": len(times),
            "decode_ms_wall_median": round(float(np.median(times[:, 0])), 2),
            "decode_ms_cpu_median": round(float(np.median(times[:, 1])), 2),
            "note": "cv2 may decode with FFmpeg threads of its own: CPU time of this thread undercounts"}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=100, help="frames converted for the bag sizes")
    parser.add_argument("--codec-frames", type=int, default=6, help="frames (x 4 cameras) timed")
    parser.add_argument("--detect-every", type=int, default=10, help="BlazePose on every K-th frame")
    parser.add_argument("--skip-sizes", action="store_true", help="codec and keypoints only")
    args = parser.parse_args()
    if not (CLIP / "Calib.qca.txt").is_file():
        print(f"shared clip {CLIP} is absent", file=sys.stderr)
        return 1
    videos = [str(CLIP / f"cam0{i}.mp4") for i in range(1, 5)]
    payload = {"benchmark": "compressed_images", "clip": str(CLIP.relative_to(REPO.parent)), "cameras": 4,
               "qualities": list(QUALITIES), "codec": f"cv2 {cv2.__version__} imencode/imdecode, 1 thread"}
    if not args.skip_sizes:
        with tempfile.TemporaryDirectory() as t:
            payload["bag_sizes"] = bag_sizes(videos, args.frames, Path(t))
    sample = read_frames(videos, set(range(0, args.frames, max(1, args.frames // args.codec_frames))))
    images = [im for views in sample.values() for im in views]
    payload["image_sizes"] = sorted({f"{im.shape[1]}x{im.shape[0]}" for im in images})
    payload["codec"] = {"library": payload["codec"], **codec_times(images)}
    detect = read_frames(videos, set(range(0, args.frames, args.detect_every)))
    payload["blazepose_vs_raw"] = {"detector": "BlazePose full, static image mode", "min_confidence": MIN_CONFIDENCE,
                                   "images": sum(len(v) for v in detect.values()), **keypoint_effect(detect)}
    payload["h264_source_mp4"] = h264_reference(videos, args.frames)
    write_result(OUT, payload)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
