"""BlazePose's own models run directly (LiteRT) against the legacy MediaPipe path, on the shared 4-camera clip.

    .venv/bin/python bench/bench_blazepose_direct.py [--frames N] [--two-person-frames N]

Speed, all in one process and interleaved frame by frame so that the shared machine's load hits every
variant alike: the detector (ms per image), the landmark model (ms per person crop), the heatmaps on a
108x192 grid (ms per person), a 4-view set with tracking (``tracked``: detector every 10 frames or when
a track is lost) against the detector on every frame with crops from it (``static``, no tracking), and
the legacy ``solutions.pose`` graph (static image mode, as the graph's source runs it); ``tracked_tiles``
adds the small-people search (one tile every 2 frames) and counts people per view. LiteRT runs on
1 thread, MediaPipe's graph on its own threads.
A two-person image (cam01 and cam03 side by side) gives the frame cost with two people.

Quality, label-free as ``bench_real_clip`` (``core.quality`` on the 12 limb joints, each path judged
against its own detections): DLT and RPSM (Gaussian heatmaps at the keypoints, and for the direct path
also the landmark model's own heatmaps), plus the px agreement of the two paths' keypoints.
Writes bench/results/blazepose_direct.json.
"""

from __future__ import annotations

import argparse
import itertools
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from _common import write_result  # noqa: E402

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.core.detectors.blazepose import BlazePoseDetector, iter_video_frames, keypoints_to_heatmaps  # noqa: E402
from mvpose_ros.core.detectors.multi_person import MultiPersonPose  # noqa: E402
from mvpose_ros.core.detectors.pose_landmarks import grid_heatmaps  # noqa: E402
from mvpose_ros.core.evaluation.quality import LIMB_JOINTS, assess, json_ready  # noqa: E402
from mvpose_ros.core.geometry.triangulation import triangulate  # noqa: E402
from mvpose_ros.core.heatmaps.grid import heatmap_camera  # noqa: E402
from mvpose_ros.core.pose3d.limb_priors import LimbPriors  # noqa: E402
from mvpose_ros.core.pose3d.pictorial import RpsmConfig, estimate_psm  # noqa: E402

VIDEO_DIR = ROOT.parent / "shared" / "data" / "video" / "pose2sim_single"
RESULT = ROOT / "bench" / "results" / "blazepose_direct.json"
GRID = (108, 192)  # as bench_real_clip: 10 image px per cell
SIGMA = 2.0
MIN_CONFIDENCE = 0.5
TILE_EVERY = 2  # tracked_tiles: one tile (of 15 per 1080x1920 view) every 2 frames
CHUNK = 20  # frames per RPSM call (heatmaps of 20 frames x 4 views: 113 MB)
VARIANTS = ("tracked", "static", "tracked_tiles", "legacy")
FIGURES = ("reprojection_px_median", "reprojection_px_median_30_70", "reprojection_px_median_per_view",
           "bone_length_std_mm_median", "loo_px_median", "pose_rate", "detection_rate")


def _code_state() -> dict:
    """HEAD and the files under mvpose_ros/core changed beside it (the 3D stage moves while this runs)."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True).stdout.strip()

    return {"git_head": git("rev-parse", "--short", "HEAD"),
            "core_files_changed_in_tree": git("status", "--short", "mvpose_ros/core").splitlines()}


def _ms(start: float) -> float:
    return (time.perf_counter() - start) * 1e3


def _main_person(people) -> object | None:
    """The largest tracked body of a view (the clip has one performer; the bystander is far and small)."""
    if not people:
        return None
    return max(people, key=lambda p: np.prod(np.ptp(p.landmarks.body_box().reshape(2, 2), axis=0)))


def run_clip(frames, V: int, two_person_frames: int) -> dict:
    """Every variant on every frame (an iterator of V images), interleaved; keypoints, people and times."""
    tracked = [MultiPersonPose(detect_every=10) for _ in range(V)]
    shared = (tracked[0].detector, tracked[0].landmark_model)
    direct = {"tracked": tracked,
              "static": [MultiPersonPose(track=False, detector=shared[0], landmark_model=shared[1]) for _ in range(V)],
              "tracked_tiles": [MultiPersonPose(detect_every=10, tile_every=TILE_EVERY, detector=shared[0],
                                                landmark_model=shared[1]) for _ in range(V)]}
    legacy = [BlazePoseDetector(static_image_mode=True) for _ in range(V)]
    out = {name: {"points": [], "conf": [], "people": [], "set_ms": [], "counts": []} for name in (*direct, "legacy")}
    per_call = {"detector_ms": [], "landmark_ms": [], "grid_heatmaps_ms": [], "legacy_ms": []}
    two = TwoPersonSpeed()
    try:
        for k, images in enumerate(frames):
            if k == 0:
                out["sizes"] = [(im.shape[1], im.shape[0]) for im in images]
            if k < two_person_frames:
                two.step(images)
            for name, trackers in direct.items():
                start = time.perf_counter()
                found = [t(im) for t, im in zip(trackers, images)]
                out[name]["set_ms"].append(_ms(start))
                out[name]["people"].append([_main_person(people) for people in found])
                out[name]["counts"].append([len(people) for people in found])
            start = time.perf_counter()
            found = []
            for d, im in zip(legacy, images):
                t0 = time.perf_counter()
                found.append(d.detect(im))
                per_call["legacy_ms"].append(_ms(t0))
            out["legacy"]["set_ms"].append(_ms(start))
            out["legacy"]["points"].append(np.stack([f.keypoints for f in found]))
            out["legacy"]["conf"].append(np.stack([f.confidence for f in found]))
            for im in images:  # the parts alone, on this frame
                t0 = time.perf_counter()
                detections = shared[0].detect(im)
                per_call["detector_ms"].append(_ms(t0))
                if detections:
                    t0 = time.perf_counter()
                    person = shared[1].run(im, detections[0].roi())
                    per_call["landmark_ms"].append(_ms(t0))
                    t0 = time.perf_counter()
                    grid_heatmaps(person, (im.shape[1], im.shape[0]), GRID)
                    per_call["grid_heatmaps_ms"].append(_ms(t0))
    finally:
        for d in legacy:
            d.close()
    for name in direct:
        nan = (np.full((17, 2), np.nan), np.zeros(17))
        pairs = [[p.landmarks.h36m17 if p is not None else nan for p in people] for people in out[name]["people"]]
        out[name]["points"] = [np.stack([kp for kp, _ in views]) for views in pairs]
        out[name]["conf"] = [np.stack([c for _, c in views]) for views in pairs]
    out["counters"] = {name: [vars(t.counters) for t in trackers] for name, trackers in direct.items()}
    out["people_per_view"] = {name: {f"{n}_people_frames": np.bincount(np.asarray(out[name]["counts"]).ravel(),
                                                                      minlength=3).tolist()[n]
                                     for n in range(3)} for name in direct}
    out["per_call"] = per_call
    out["two_person"] = two.summary()
    return out


def _median(values) -> float:
    return float(np.median(values)) if len(values) else float("nan")


def _rpsm(maps_of_chunk, rig, F: int) -> np.ndarray:
    """RPSM poses (F, 17, 3) from heatmaps built ``CHUNK`` frames at a time by ``maps_of_chunk(a, b)``."""
    cams = [heatmap_camera(c, *GRID) for c in rig]
    priors = LimbPriors.default()
    return np.concatenate([estimate_psm(maps_of_chunk(a, min(a + CHUNK, F)), cams, priors, RpsmConfig()).joints
                           for a in range(0, F, CHUNK)])


def quality(results: dict, rig) -> dict:
    """DLT and RPSM figures per path (each against its own detections), and the paths' agreement."""
    sizes = results["sizes"]
    F, V = len(results["legacy"]["points"]), len(rig)
    report = {}
    for name in ("legacy", "tracked", "static"):
        points, conf = np.stack(results[name]["points"]), np.stack(results[name]["conf"])
        usable = np.where((conf >= MIN_CONFIDENCE)[..., None], points, np.nan)
        weights = np.where(conf >= MIN_CONFIDENCE, conf, 0.0)
        dlt = triangulate(usable, rig, weights)
        report[f"{name}/dlt"] = assess(dlt, points, conf, rig, joints=LIMB_JOINTS, min_confidence=MIN_CONFIDENCE)

        def gaussians(a, b, points=points, conf=conf):
            amp = np.where(conf[a:b] >= MIN_CONFIDENCE, conf[a:b], 0.0)
            return np.stack([keypoints_to_heatmaps(points[a:b, v], amp[:, v], sizes[v], GRID, SIGMA)
                             for v in range(V)], axis=1)

        poses = _rpsm(gaussians, rig, F)
        report[f"{name}/rpsm_gaussian"] = assess(poses, points, conf, rig, joints=LIMB_JOINTS,
                                                 min_confidence=MIN_CONFIDENCE)
        if name != "legacy":
            people = results[name]["people"]

            def model_maps(a, b, people=people):
                empty = np.zeros((17, GRID[1], GRID[0]), np.float32)
                return np.stack([np.stack([grid_heatmaps(p.landmarks, sizes[v], GRID, min_confidence=MIN_CONFIDENCE)
                                           if p is not None else empty for v, p in enumerate(people[f])])
                                 for f in range(a, b)])

            poses = _rpsm(model_maps, rig, F)
            report[f"{name}/rpsm_model_heatmaps"] = assess(poses, points, conf, rig, joints=LIMB_JOINTS,
                                                           min_confidence=MIN_CONFIDENCE)
    figures = {k: {f: v[f] for f in FIGURES} for k, v in report.items()}
    ref_p, ref_c = np.stack(results["legacy"]["points"]), np.stack(results["legacy"]["conf"])
    for name in ("tracked", "static"):
        p, c = np.stack(results[name]["points"]), np.stack(results[name]["conf"])
        both = (ref_c >= MIN_CONFIDENCE) & (c >= MIN_CONFIDENCE)
        gap = np.linalg.norm(p - ref_p, axis=-1)[both]
        figures[f"{name}/vs_legacy_keypoints_px"] = {"median": _median(gap), "p90": float(np.percentile(gap, 90)),
                                                     "joints_compared": int(both.sum())}
    return figures


class TwoPersonSpeed:
    """Frame ms of cam01 | cam03 side by side (two people), tracking vs the detector on every frame."""

    def __init__(self) -> None:
        self.tracked, self.every = MultiPersonPose(detect_every=10), MultiPersonPose(track=False)
        self.times: dict[str, list] = {"tracked_ms": [], "every_ms": [], "people": []}

    def step(self, images: list[np.ndarray]) -> None:
        image = np.ascontiguousarray(np.concatenate([images[0], images[2][:, :images[0].shape[1]]], axis=1))
        start = time.perf_counter()
        found = self.tracked(image)
        self.times["tracked_ms"].append(_ms(start))
        start = time.perf_counter()
        self.every(image)
        self.times["every_ms"].append(_ms(start))
        self.times["people"].append(len(found))

    def summary(self) -> dict:
        people = self.times["people"] or [0]
        return {"frames": len(self.times["people"]), "image": "cam01 | cam03 (2160x1920)",
                "frame_ms_tracked_median": _median(self.times["tracked_ms"]),
                "frame_ms_detector_every_frame_median": _median(self.times["every_ms"]),
                "people_found_min": int(min(people)), "people_found_max": int(max(people)),
                "counters_tracked": vars(self.tracked.counters),
                "counters_detector_every_frame": vars(self.every.counters)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--two-person-frames", type=int, default=30)
    args = parser.parse_args()
    if not VIDEO_DIR.exists():
        print(f"skipped: {VIDEO_DIR} is missing")
        return 0
    torch.set_num_threads(1)
    code = _code_state()
    rig = load_shipped_rig("pose2sim_single")
    frames = itertools.islice(iter_video_frames([VIDEO_DIR / f"{c.name}.mp4" for c in rig]), args.frames)
    results = run_clip(frames, len(rig), args.two_person_frames)
    F = len(results["legacy"]["points"])
    per_call = results["per_call"]
    speed = {
        "detector_ms_median": _median(per_call["detector_ms"]),
        "landmark_ms_per_person_median": _median(per_call["landmark_ms"]),
        "grid_heatmaps_ms_per_person_median": _median(per_call["grid_heatmaps_ms"]),
        "legacy_ms_per_image_median": _median(per_call["legacy_ms"]),
        "set_ms_median": {name: _median(results[name]["set_ms"]) for name in VARIANTS},
        "set_ms_mean": {name: float(np.mean(results[name]["set_ms"])) for name in VARIANTS},
        "counters": results["counters"],
        "people_per_view_frames": results["people_per_view"],
    }
    speed["tracked_over_static_set_ms_ratio"] = speed["set_ms_median"]["tracked"] / speed["set_ms_median"]["static"]
    speed["tracked_over_legacy_set_ms_ratio"] = speed["set_ms_median"]["tracked"] / speed["set_ms_median"]["legacy"]
    for key, value in speed.items():
        print(f"{key}: {value}", flush=True)
    two = results["two_person"]
    print(f"two people: {two}", flush=True)
    figures = quality(results, rig)
    for key, value in figures.items():
        print(f"{key}: {value}", flush=True)
    write_result(RESULT, json_ready({
        "name": "blazepose_direct", "code": code,
        "clip": "pose2sim_single (4 views, 1080x1920 / 1088x1920, 60 fps)", "frames": F,
        "litert_threads": 1, "torch_threads": 1, "os_cpu_count": os.cpu_count(),
        "variants": {"legacy": "mediapipe solutions.pose, static_image_mode=True (the graph's blazepose source)",
                     "tracked": "direct LiteRT path, detector every 10 frames or when a track is lost",
                     "static": "direct LiteRT path, detector on every frame and crops from it (no tracking)",
                     "tracked_tiles": f"as tracked, plus one tile of the frame every {TILE_EVERY} frames "
                                      "(finds the small bystander of cam01/cam02)"},
        "heatmaps": {"grid": list(GRID), "sigma_px": SIGMA, "min_confidence": MIN_CONFIDENCE,
                     "model": "landmark model heatmaps resampled onto the grid (pose_landmarks.grid_heatmaps)"},
        "speed": speed, "two_person": two, "quality": figures,
    }))
    print(f"wrote {RESULT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
