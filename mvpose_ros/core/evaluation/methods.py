"""Offline evaluation, pure: the graph's 2D and 3D stages run over recorded frames, and paper-style tables.

``evaluate`` takes frames (anything with ``stamp_ns``, ``joints_3d`` (J, 3) metres, a ``metadata``
dict, optionally ``visibility`` (V, J) and ``keypoints_2d`` (V, J, 2), e.g. ``io.bag_reader.BagFrame``)
and the rig, renders each set's heatmaps the way fusion_node does (``heatmap_sources.render_ground_truth``
on the same grids, or its seeded corruption ``heatmap_corruption``; or at the bag's 2D keypoints) and
lifts them with the same core calls as rpsm_node (``estimate.triangulate_heatmaps`` for triangulation,
``pictorial.estimate_psm`` batched for the PSM and RPSM: per frame it gives the same numbers as the
per-set call). No DDS. A real 2D stage (``blazepose``, ``network``) is passed in as ``stage``: the graph's
2D-stage choice lives above the core (``stages.heatmap_sources.SetHeatmapSource``), and it runs on each
frame's images.

Tables (millimetres): ``h36m_table`` (the paper's Table 1 columns), ``passes_table`` (Table 2, MPJPE
after RPSM pass t), ``jdr_table`` (Table 3, the 2D stage's joint detection rate), ``totalcapture_table``
(Table 5: W2, FS3, A3 for seen subjects 1-3 and unseen 4-5) and ``summary`` (all of them, JSON-ready).
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from mvpose_ros.core.evaluation.metrics import head_size_from_joints, jdr, jdr_report, mpjpe, mpjpe_per_joint
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.heatmaps.corruption import Corruption, render_corrupted, render_points_corrupted
from mvpose_ros.core.heatmaps.grid import heatmap_camera
from mvpose_ros.core.heatmaps.maps import argmax_subpixel
from mvpose_ros.core.pose3d.estimate import triangulate_heatmaps
from mvpose_ros.core.pose3d.limb_online import LimbTracker
from mvpose_ros.core.pose3d.pictorial import RpsmConfig, estimate_psm
from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.errors import MvposeError

__all__ = [
    "METHODS", "DATASETS", "SOURCES", "IMAGE_SOURCES", "PASS_STEPS", "H36M_COLUMNS", "TC_ACTIONS", "TC_GROUPS",
    "EvalOptions", "EvalResult", "evaluate", "merge_results", "h36m_column", "totalcapture_labels",
    "h36m_table", "passes_table", "jdr_table", "totalcapture_table", "per_action_table", "summary",
]

#: 3D methods, named as rpsm_node's ``method`` parameter.
METHODS = ("triangulation", "psm", "rpsm")
DATASETS = ("h36m", "totalcapture", "generic")
#: 2D stages: Gaussians at the 3D ground truth's projections (fusion_node's ``ground_truth``), or at the
#: bag's 2D keypoints (``/cam_<i>/keypoints_2d_gt`` or recorded detections; amplitude = visibility).
SOURCES = ("ground_truth", "keypoints")
#: 2D stages that run on the frames' images; ``evaluate`` gets them as its ``stage`` argument.
IMAGE_SOURCES = ("blazepose", "network")
#: RPSM passes reported in the passes table (the paper's Table 2).
PASS_STEPS = (0, 1, 3, 5, 10)
#: The paper's Table 1 columns, then the mean over the actions present.
H36M_COLUMNS = ("Direction", "Discuss", "Eating", "Greet", "Phone", "Photo", "Posing", "Purchase", "Sitting",
                "SittingDown", "Smoke", "Wait", "WalkDog", "Walking", "WalkTogether")
#: Normalized H36M action names (lower case, no digits, spaces or punctuation) -> Table 1 column.
_H36M_ALIASES = {
    "direction": "Direction", "directions": "Direction", "discuss": "Discuss", "discussion": "Discuss",
    "eating": "Eating", "eat": "Eating", "greet": "Greet", "greeting": "Greet", "phone": "Phone",
    "phoning": "Phone", "photo": "Photo", "takingphoto": "Photo", "posing": "Posing", "pose": "Posing",
    "purchase": "Purchase", "purchases": "Purchase", "sitting": "Sitting", "sittingdown": "SittingDown",
    "smoke": "Smoke", "smoking": "Smoke", "wait": "Wait", "waiting": "Wait", "walkdog": "WalkDog",
    "walkingdog": "WalkDog", "walking": "Walking", "walk": "Walking", "walktogether": "WalkTogether",
    "walkingtogether": "WalkTogether",
}
#: Total Capture test sequences of the paper's Table 5 and their subject groups.
TC_ACTIONS = ("W2", "FS3", "A3")
TC_GROUPS = {"S1,2,3": ("S1", "S2", "S3"), "S4,5": ("S4", "S5")}
_TC_ACTION_ALIASES = {"walking2": "W2", "w2": "W2", "freestyle3": "FS3", "fs3": "FS3", "acting3": "A3", "a3": "A3"}
_UNLABELLED = "(none)"
Progress = Callable[[int], None]


@dataclass(frozen=True)
class EvalOptions:
    """How to evaluate: 3D methods, 2D stage, PSM settings.

    methods : among ``METHODS``; source : among ``SOURCES`` or ``IMAGE_SOURCES``; heatmap_size (w, h) and sigma (heatmap
    px) as fusion_node's ``heatmap_width``/``heatmap_height``/``sigma``; corruption of the 2D stage;
    config : the PSM/RPSM settings (its ``passes`` is the RPSM's); chunk : frames solved at once.
    """

    methods: tuple[str, ...] = METHODS
    source: str = "ground_truth"
    heatmap_size: tuple[int, int] = (64, 64)
    sigma: float = 2.0
    corruption: Corruption = field(default_factory=Corruption)
    config: RpsmConfig = field(default_factory=RpsmConfig)
    chunk: int = 32

    def __post_init__(self) -> None:
        bad = [m for m in self.methods if m not in METHODS]
        if bad or not self.methods:
            raise MvposeError(f"evaluation methods must be among {list(METHODS)}, got {list(self.methods)}")
        if self.source not in SOURCES + IMAGE_SOURCES:
            raise MvposeError(f"evaluation source must be one of {list(SOURCES + IMAGE_SOURCES)}, got '{self.source}'")
        if self.chunk < 1 or min(self.heatmap_size) < 2 or not self.sigma > 0:
            raise MvposeError(f"evaluation: chunk >= 1, heatmap size >= 2 and sigma > 0 needed, got chunk={self.chunk}"
                              f" heatmap_size={self.heatmap_size} sigma={self.sigma}")


@dataclass
class EvalResult:
    """Per-frame outcome of ``evaluate`` (F frames, J joints, V views, metres).

    gt (F, J, 3); predictions {method: (F, J, 3)}; history (T + 1, F, J, 3) the RPSM estimate after
    each pass (None without rpsm); actions, subjects (F,) labels from the metadata; uv_2d / uv_gt
    (F, V, J, 2) heatmap-grid peaks of the 2D stage and true projections, head (F, V) head sizes,
    visible (F, V, J); seconds {method: compute s}, plus 'heatmaps' (2D stage s); occluded (F, V, J): inside
    the view's image but not visible there (a rendered bag's occluders), all False without visibility.
    """

    skeleton: Skeleton
    stamps_ns: np.ndarray
    gt: np.ndarray
    predictions: dict[str, np.ndarray]
    history: np.ndarray | None
    actions: np.ndarray
    subjects: np.ndarray
    uv_2d: np.ndarray
    uv_gt: np.ndarray
    head: np.ndarray
    visible: np.ndarray
    seconds: dict[str, float]
    occluded: np.ndarray | None = None

    @property
    def num_frames(self) -> int:
        return int(self.gt.shape[0])


def h36m_column(action: object) -> str | None:
    """The Table 1 column of an H36M action name ('Directions 1', 'TakingPhoto', 'WalkingDog_2', ...), or None."""
    key = re.sub(r"[^a-z]", "", str(action).lower())
    return _H36M_ALIASES.get(key)


def totalcapture_labels(subject: object, action: object) -> tuple[str | None, str | None]:
    """('S1'..'S5' or None, 'W2'/'FS3'/'A3' or None) from metadata or a bag name such as 's1_acting3'."""
    text = f"{subject} {action}".lower()
    found = re.search(r"(?:^|[^a-z0-9])(?:s|subject)[ _]?([1-5])(?![0-9])", " " + text)
    subj = f"S{found.group(1)}" if found else None
    act = None
    for alias, name in _TC_ACTION_ALIASES.items():
        if re.search(rf"(?:^|[^a-z0-9]){alias}(?![0-9])", text):
            act = name
            break
    return subj, act


def _labels(frame: object) -> tuple[str, str]:
    meta = getattr(frame, "metadata", None) or {}
    action = str(meta.get("action", "")) or _UNLABELLED
    sub = meta.get("subaction", "")
    if sub not in ("", None) and not str(action).endswith(str(sub)):
        action = f"{action} {sub}"
    return action, str(meta.get("subject", "")) or _UNLABELLED


class _Accumulator:
    """Chunks of frames -> heatmaps -> estimates; kept per chunk, joined at the end."""

    def __init__(self, rig: CameraRig, options: EvalOptions, priors: object, skeleton: Skeleton,
                 stage: object | None = None) -> None:
        self.rig, self.options, self.priors, self.skeleton, self.stage = rig, options, priors, skeleton, stage
        w, h = options.heatmap_size
        if stage is not None:
            self.grids = [stage.grid_camera(camera) for camera in rig]
        else:
            self.grids = [heatmap_camera(camera, w, h) for camera in rig]
        self.grid_rig = CameraRig(tuple(self.grids))
        self.parts: dict[str, list[np.ndarray]] = {}
        self.seconds = dict.fromkeys(("heatmaps",) + tuple(options.methods), 0.0)
        # One person's limb lengths, online over the frames in order, as rpsm_node keeps them (same numbers).
        self.limbs = {m: LimbTracker(priors, skeleton) for m in options.methods if m != "triangulation"}

    def _keep(self, name: str, value: np.ndarray) -> None:
        self.parts.setdefault(name, []).append(value)

    def _grid_points(self, frame: object) -> np.ndarray:
        """The frame's 2D keypoints (V, J, 2) image pixels -> heatmap-grid pixels (centres stay centres)."""
        uv = getattr(frame, "keypoints_2d", None)
        if uv is None:
            raise MvposeError(f"evaluation source 'keypoints': the frame at stamp {frame.stamp_ns} ns has no 2D "
                              "keypoints (topics /cam_<i>/keypoints_2d_gt)")
        scale = np.array([[g.width / c.width, g.height / c.height] for g, c in zip(self.grids, self.rig)])
        return (np.asarray(uv, dtype=np.float64) + 0.5) * scale[:, None, :] - 0.5

    def _stage_maps(self, frame: object, gt: np.ndarray) -> np.ndarray:
        """The real 2D stage on one frame's images -> (V, J, h, w)."""
        images = getattr(frame, "images", ())
        if len(images) != len(self.rig):
            raise MvposeError(f"evaluation source '{self.options.source}': the frame at stamp {frame.stamp_ns} ns "
                              f"has {len(images)} images for {len(self.rig)} cameras")
        return np.asarray(self.stage(self.grids, images, gt, int(frame.stamp_ns)), dtype=np.float32)

    def add(self, frames: list) -> None:
        o, J, V = self.options, self.skeleton.num_joints, len(self.rig)
        gt = np.stack([np.asarray(f.joints_3d, dtype=np.float64).reshape(J, 3) for f in frames])
        start = time.perf_counter()
        if self.stage is not None:
            maps = np.stack([self._stage_maps(f, g) for f, g in zip(frames, gt)])
        elif o.source == "keypoints":
            maps = np.stack([render_points_corrupted(self._grid_points(f), getattr(f, "visibility", None),
                                                     o.heatmap_size, o.sigma, o.corruption, f.stamp_ns, self.skeleton)
                             for f in frames])
        else:
            maps = np.stack([render_corrupted(g, list(self.rig), o.heatmap_size, o.sigma, o.corruption, f.stamp_ns,
                                              self.skeleton) for g, f in zip(gt, frames)])  # (B, V, J, h, w)
        self.seconds["heatmaps"] += time.perf_counter() - start
        uv_gt = np.stack([grid.project(gt) for grid in self.grids], axis=1)  # (B, V, J, 2)
        self._keep("uv_2d", argmax_subpixel(maps, o.config.peak_method)[0])
        self._keep("uv_gt", uv_gt)
        self._keep("head", head_size_from_joints(uv_gt, self.skeleton))
        vis = [np.asarray(f.visibility, dtype=bool) if getattr(f, "visibility", None) is not None
               else np.ones((V, J), bool) for f in frames]
        self._keep("visible", np.stack(vis))
        inside = np.stack([grid.in_image(uv_gt[:, v]) for v, grid in enumerate(self.grids)], axis=1)
        self._keep("occluded", inside & np.isfinite(uv_gt).all(-1) & ~np.stack(vis))
        self._keep("gt", gt)
        self._keep("stamps", np.array([int(f.stamp_ns) for f in frames], dtype=np.int64))
        labels = [_labels(f) for f in frames]
        self._keep("actions", np.array([a for a, _ in labels], dtype=object))
        self._keep("subjects", np.array([s for _, s in labels], dtype=object))
        for method in o.methods:
            start = time.perf_counter()
            if method == "triangulation":
                joints = triangulate_heatmaps(maps, self.grid_rig, o.config)[0]  # the chunk at once
            else:
                config = replace(o.config, passes=0) if method == "psm" else o.config
                result = estimate_psm(maps, self.grids, self.priors, config, self.skeleton, tracker=self.limbs[method])
                joints = result.joints
                if method == "rpsm":
                    self._keep("history", np.moveaxis(result.history, 1, 0))  # (B, T + 1, J, 3)
            self.seconds[method] += time.perf_counter() - start
            self._keep(f"pred:{method}", joints)

    def result(self) -> EvalResult:
        if "gt" not in self.parts:
            raise MvposeError("evaluation: no frame with 3D ground truth to evaluate")
        cat = {name: np.concatenate(parts) for name, parts in self.parts.items()}
        history = np.moveaxis(cat["history"], 0, 1) if "history" in cat else None
        preds = {m: cat[f"pred:{m}"] for m in self.options.methods}
        return EvalResult(self.skeleton, cat["stamps"], cat["gt"], preds, history, cat["actions"], cat["subjects"],
                          cat["uv_2d"], cat["uv_gt"], cat["head"], cat["visible"], dict(self.seconds), cat["occluded"])


def evaluate(
    frames: Iterable,
    rig: CameraRig,
    options: EvalOptions,
    priors: object,
    skeleton: Skeleton = H36M17,
    progress: Progress | None = None,
    stage: object | None = None,
) -> EvalResult:
    """Run the 2D stage and ``options.methods`` over ``frames`` of ``rig``; frames without 3D GT are skipped.

    priors : ``LimbPriors`` or (E,) lengths (metres). progress(frames done) is called after each chunk.
    stage : the 2D stage for an ``IMAGE_SOURCES`` source (None otherwise): ``grid_camera(camera)`` gives a
    view's heatmap-grid camera and ``stage(grids, images, ground_truth, stamp_ns)`` a set's (V, J, h, w)
    heatmaps from its RGB images (``stages.heatmap_sources.SetHeatmapSource``).
    Raises MvposeError when no frame has ground truth, a frame's views disagree with the rig, or an image
    source comes without its stage.
    """
    if (options.source in IMAGE_SOURCES) != (stage is not None):
        raise MvposeError(f"evaluation source '{options.source}': a 2D stage is given exactly for the image "
                          f"sources {list(IMAGE_SOURCES)}")
    acc = _Accumulator(rig, options, priors, skeleton, stage)
    chunk, done = [], 0
    for frame in frames:
        if getattr(frame, "joints_3d", None) is None:
            continue
        chunk.append(frame)
        if len(chunk) == options.chunk:
            acc.add(chunk)
            done, chunk = done + len(chunk), []
            if progress is not None:
                progress(done)
    if chunk:
        acc.add(chunk)
        if progress is not None:
            progress(done + len(chunk))
    return acc.result()


def merge_results(results: Sequence[EvalResult]) -> EvalResult:
    """Join the results of several bags (same skeleton, methods and view count) into one."""
    if not results:
        raise MvposeError("evaluation: nothing to merge")
    if len(results) == 1:
        return results[0]
    methods = set(results[0].predictions)
    views = results[0].uv_2d.shape[1]
    if any(set(r.predictions) != methods or r.uv_2d.shape[1] != views for r in results):
        raise MvposeError("evaluation: bags differ in methods or camera count and cannot be pooled")

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(r, name) for r in results])

    history = None
    if all(r.history is not None for r in results):
        history = np.concatenate([r.history for r in results], axis=1)
    seconds = {k: float(sum(r.seconds.get(k, 0.0) for r in results)) for k in results[0].seconds}
    return EvalResult(results[0].skeleton, cat("stamps_ns"), cat("gt"),
                      {m: np.concatenate([r.predictions[m] for r in results]) for m in results[0].predictions},
                      history, cat("actions"), cat("subjects"), cat("uv_2d"), cat("uv_gt"), cat("head"),
                      cat("visible"), seconds,
                      None if any(r.occluded is None for r in results) else cat("occluded"))


def _mm(value: float) -> float | None:
    return round(float(value) * 1000.0, 2) if np.isfinite(value) else None


def _mean_mm(values: Iterable[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return round(float(np.mean(kept)), 2) if kept else None


def per_action_table(result: EvalResult, method: str) -> dict[str, float | None]:
    """MPJPE (mm) of ``method`` per action label (first-appearance order) and 'Average' over the actions."""
    pred, table = result.predictions[method], {}
    for action in dict.fromkeys(result.actions):
        rows = result.actions == action
        table[str(action)] = _mm(mpjpe(pred[rows], result.gt[rows]))
    table["Average"] = _mean_mm(table.values())
    return table


def h36m_table(result: EvalResult, method: str) -> tuple[dict[str, float | None], list[str]]:
    """Table 1 row of ``method`` and the action labels that map to no column (left out of the row).

    The row: MPJPE (mm) per column, None where no frame has that action, 'Average' over the columns present.
    """
    columns = np.array([h36m_column(a) for a in result.actions], dtype=object)
    pred, row = result.predictions[method], {}
    for column in H36M_COLUMNS:
        rows = columns == column
        row[column] = _mm(mpjpe(pred[rows], result.gt[rows])) if np.any(rows) else None
    row["Average"] = _mean_mm(row.values())
    unmapped = sorted({str(a) for a, c in zip(result.actions, columns) if c is None})
    return row, unmapped


def totalcapture_table(result: EvalResult, method: str) -> dict[str, dict[str, float | None] | float | None]:
    """Table 5 row: {'S1,2,3': {W2, FS3, A3}, 'S4,5': {...}} MPJPE (mm), and 'Mean' over every frame."""
    labels = [totalcapture_labels(s, a) for s, a in zip(result.subjects, result.actions)]
    subjects = np.array([s for s, _ in labels], dtype=object)
    actions = np.array([a for _, a in labels], dtype=object)
    pred, table = result.predictions[method], {}
    for group, members in TC_GROUPS.items():
        table[group] = {}
        for action in TC_ACTIONS:
            rows = np.isin(subjects, members) & (actions == action)
            table[group][action] = _mm(mpjpe(pred[rows], result.gt[rows])) if np.any(rows) else None
    table["Mean"] = _mm(mpjpe(pred, result.gt))
    return table


def passes_table(result: EvalResult, steps: Sequence[int] = PASS_STEPS) -> dict[str, float | None]:
    """MPJPE (mm) of the RPSM after pass t for each t in ``steps`` that was run ({} without rpsm)."""
    if result.history is None:
        return {}
    return {str(t): _mm(mpjpe(result.history[t], result.gt)) for t in steps if t < result.history.shape[0]}


def jdr_table(result: EvalResult, threshold: float = 0.5, occluded: bool = False) -> dict[str, float | None]:
    """JDR (%) of the 2D stage's heatmap peaks per joint group (Table 3), visible joints only.

    occluded: count only the joints occluded in that view instead (``EvalResult.occluded``; None per group
    where none is).
    """
    mask = result.visible
    if occluded:
        mask = result.occluded if result.occluded is not None else np.zeros_like(result.visible)
    rates = jdr(result.uv_2d, result.uv_gt, result.head, mask, threshold)
    report = jdr_report(rates, result.skeleton)
    return {k: (round(100.0 * v, 2) if np.isfinite(v) else None) for k, v in report.items()}


def summary(result: EvalResult, dataset: str, options: EvalOptions) -> dict:
    """Every table of ``result`` for ``dataset`` (``DATASETS``) as one JSON-ready dict (mm, %, s)."""
    if dataset not in DATASETS:
        raise MvposeError(f"option --dataset must be one of {list(DATASETS)}, got '{dataset}'")
    F = result.num_frames
    methods = {}
    for method, pred in result.predictions.items():
        seconds = result.seconds.get(method, 0.0)
        methods[method] = {
            "mpjpe_mm": _mm(mpjpe(pred, result.gt)),
            "per_joint_mm": {n: _mm(v) for n, v in zip(result.skeleton.joint_names, mpjpe_per_joint(pred, result.gt))},
            "missing": int(np.sum(~np.all(np.isfinite(pred), axis=-1))),
            "seconds": round(seconds, 4),
            "frames_per_second": round(F / seconds, 2) if seconds > 0 else None,
        }
    out = {"dataset": dataset, "frames": F, "methods": methods, "passes_mm": passes_table(result),
           "jdr_percent": jdr_table(result), "jdr_percent_occluded": jdr_table(result, occluded=True),
           "jdr_joint_views": {"visible": int(np.sum(result.visible)),
                               "occluded": int(np.sum(result.occluded)) if result.occluded is not None else 0},
           "heatmap_seconds": round(result.seconds.get("heatmaps", 0.0), 4),
           "options": {"source": options.source, "heatmap_size": list(options.heatmap_size), "sigma": options.sigma,
                       "corruption": options.corruption.as_dict(), "rpsm_passes": options.config.passes,
                       "bins": options.config.bins}}
    if dataset == "h36m":
        rows = {m: h36m_table(result, m) for m in result.predictions}
        out["table1_mm"] = {m: row for m, (row, _) in rows.items()}
        out["unmapped_actions"] = next(iter(rows.values()))[1]
    elif dataset == "totalcapture":
        out["totalcapture_mm"] = {m: totalcapture_table(result, m) for m in result.predictions}
    else:
        out["per_action_mm"] = {m: per_action_table(result, m) for m in result.predictions}
    return out
