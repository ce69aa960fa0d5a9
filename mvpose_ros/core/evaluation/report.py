"""Evaluation reports: markdown for people, JSON for machines, PNG plots (matplotlib, Agg, no display).

``write_report(folder, summary, ...)`` writes ``report.md``, ``report.json`` and the plots of an
``evaluation.summary`` dict: per-joint error, error over RPSM passes, per-action error and, given a
frame, one 3D skeleton beside its ground truth and the estimate reprojected on a camera image.
Figures are built with ``matplotlib.figure.Figure`` directly, so no global pyplot state is touched.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.errors import MvposeError

__all__ = ["markdown", "write_report", "plot_per_joint", "plot_passes", "plot_per_action", "plot_skeletons",
           "draw_overlay"]

_COLOURS = {"triangulation": "#d62728", "psm": "#ff7f0e", "rpsm": "#1f77b4"}
_GT_BGR, _EST_BGR = (60, 230, 60), (230, 60, 230)


def _cell(value: object, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def _dataset_tables(summary: dict) -> list[str]:
    lines: list[str] = []
    if "table1_mm" in summary:
        rows = summary["table1_mm"]
        columns = list(next(iter(rows.values())))
        lines += ["## MPJPE per action (mm), Human3.6M (Table 1 layout)", ""]
        lines += _table(["Method"] + columns, [[m] + [_cell(row[c]) for c in columns] for m, row in rows.items()])
        if summary.get("unmapped_actions"):
            lines += ["", f"Actions with no Table 1 column (left out): {', '.join(summary['unmapped_actions'])}"]
    if "totalcapture_mm" in summary:
        lines += ["## MPJPE (mm), Total Capture (Table 5 layout)", ""]
        header = ["Method"] + [f"{g} {a}" for g in ("S1,2,3", "S4,5") for a in ("W2", "FS3", "A3")] + ["Mean"]
        rows = [[m] + [_cell(t[g][a]) for g in ("S1,2,3", "S4,5") for a in ("W2", "FS3", "A3")] + [_cell(t["Mean"])]
                for m, t in summary["totalcapture_mm"].items()]
        lines += _table(header, rows)
    if "per_action_mm" in summary:
        rows = summary["per_action_mm"]
        columns = list(next(iter(rows.values())))
        lines += ["## MPJPE per action (mm)", ""]
        lines += _table(["Method"] + columns, [[m] + [_cell(row[c]) for c in columns] for m, row in rows.items()])
    return lines


def markdown(summary: dict, title: str = "3D pose evaluation", notes: Sequence[str] = (),
             images: Sequence[str] = ()) -> str:
    """The ``evaluation.summary`` dict as a markdown page; ``images`` are PNG names to embed."""
    methods = summary["methods"]
    lines = [f"# {title}", "", f"- dataset: {summary['dataset']}, frames: {summary['frames']}"]
    lines += [f"- {note}" for note in notes]
    opts = summary.get("options", {})
    if opts:
        size = "x".join(str(n) for n in opts["heatmap_size"])
        lines.append(f"- 2D source {opts.get('source', 'ground_truth')}, heatmaps {size}, sigma {opts['sigma']} px, "
                     f"RPSM {opts['rpsm_passes']} passes, {opts['bins']}^3 bins, corruption {opts['corruption']}")
    lines += ["", "## Summary", ""]
    lines += _table(["Method", "MPJPE (mm)", "missing joints", "compute (s)", "frames/s"],
                    [[m, _cell(v["mpjpe_mm"]), str(v["missing"]), _cell(v["seconds"], 3), _cell(v["frames_per_second"])]
                     for m, v in methods.items()])
    lines += [""] + _dataset_tables(summary)
    if summary.get("passes_mm"):
        passes = summary["passes_mm"]
        lines += ["", "## MPJPE (mm) after RPSM pass t (Table 2 layout)", ""]
        lines += _table(["t"] + list(passes), [["MPJPE"] + [_cell(v) for v in passes.values()]])
    if summary.get("jdr_percent"):
        jdr = summary["jdr_percent"]
        lines += ["", "## JDR (%) of the 2D stage (Table 3 layout)", ""]
        rows = [["visible"] + [_cell(v) for v in jdr.values()]]
        occluded = summary.get("jdr_percent_occluded") or {}
        if any(v is not None for v in occluded.values()):  # joints hidden in that view (e.g. by an occluder)
            rows.append(["occluded"] + [_cell(occluded.get(k)) for k in jdr])
        lines += _table(["joints"] + list(jdr), rows)
    joints = list(next(iter(methods.values()))["per_joint_mm"])
    lines += ["", "## MPJPE per joint (mm)", ""]
    lines += _table(["Joint"] + list(methods), [[j] + [_cell(methods[m]["per_joint_mm"][j]) for m in methods]
                                                  for j in joints])
    if images:
        lines += ["", "## Plots", ""] + [f"![{Path(name).stem}]({name})" for name in images]
    return "\n".join(lines) + "\n"


def _figure(width: float, height: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=100, layout="constrained")


def _grouped_bars(rows: dict[str, dict[str, float | None]], path: Path, title: str, width_in: float,
                  rotation: int) -> Path:
    """Bars of MPJPE (mm): one group per column of ``rows`` {method: {column: value}}, one bar per method."""
    columns = list(next(iter(rows.values())))
    fig = _figure(width_in, 4)
    ax = fig.add_subplot()
    x, width = np.arange(len(columns)), 0.8 / len(rows)
    for k, (method, row) in enumerate(rows.items()):
        values = [np.nan if row.get(c) is None else row[c] for c in columns]
        ax.bar(x + (k - (len(rows) - 1) / 2) * width, values, width, label=method, color=_COLOURS.get(method))
    ax.set_xticks(x, columns, rotation=rotation, ha="right")
    ax.set_ylabel("MPJPE (mm)")
    ax.set_title(title)
    ax.legend(fontsize=8, framealpha=0.8)
    ax.grid(axis="y", alpha=0.3)
    fig.savefig(path)
    return path


def plot_per_joint(summary: dict, path: Path) -> Path:
    """Grouped bars: MPJPE (mm) of each joint for each method."""
    rows = {m: v["per_joint_mm"] for m, v in summary["methods"].items()}
    return _grouped_bars(rows, path, "Error per joint", 10, 45)


def plot_passes(history_mm: np.ndarray, path: Path, baselines: dict[str, float | None] | None = None) -> Path:
    """MPJPE (mm) after RPSM pass t = 0 (the PSM) ... T, with other methods as horizontal lines."""
    fig = _figure(6, 4)
    ax = fig.add_subplot()
    ax.plot(np.arange(len(history_mm)), history_mm, "o-", color=_COLOURS["rpsm"], label="RPSM after pass t")
    for method, value in (baselines or {}).items():
        if value is not None and method != "rpsm":
            ax.axhline(value, linestyle="--", color=_COLOURS.get(method, "grey"), label=method)
    ax.set_xlabel("RPSM pass t (0 = PSM)")
    ax.set_ylabel("MPJPE (mm)")
    ax.set_title("Error over RPSM passes")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.savefig(path)
    return path


def plot_per_action(summary: dict, path: Path) -> Path | None:
    """Grouped bars of the dataset's action table (Table 1 columns, Table 5 cells, or labels); None if empty."""
    if "table1_mm" in summary:
        rows = {m: {k: v for k, v in row.items() if v is not None} for m, row in summary["table1_mm"].items()}
    elif "totalcapture_mm" in summary:
        rows = {m: {f"{g} {a}": t[g][a] for g in ("S1,2,3", "S4,5") for a in ("W2", "FS3", "A3")} | {"Mean": t["Mean"]}
                for m, t in summary["totalcapture_mm"].items()}
    else:
        rows = summary.get("per_action_mm", {})
    if not rows or not next(iter(rows.values())):
        return None
    return _grouped_bars(rows, path, "Error per action", max(6, 0.7 * len(next(iter(rows.values()))) * len(rows)), 30)


def _draw_3d(ax, joints: np.ndarray, skeleton: Skeleton, colour: str, label: str) -> None:
    for parent, child in skeleton.edges:
        seg = joints[[parent, child]]
        if np.all(np.isfinite(seg)):
            ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color=colour, linewidth=2)
    ax.scatter(*joints.T, color=colour, s=10, label=label)


def plot_skeletons(gt: np.ndarray, estimate: np.ndarray, path: Path, skeleton: Skeleton = H36M17,
                   title: str = "", label: str = "estimate") -> Path:
    """Two 3D views side by side, same axes: the ground truth (J, 3) m, and the estimate over it (faint GT)."""
    fig = _figure(10, 5)
    both = np.concatenate([gt, estimate])
    both = both[np.all(np.isfinite(both), axis=-1)]
    centre, half = both.mean(axis=0), max(float(np.ptp(both, axis=0).max()) / 2, 0.1) * 1.1
    for k, (name, joints) in enumerate((("ground truth", gt), (label, estimate))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        if k == 1:
            _draw_3d(ax, gt, skeleton, "#bbbbbb", "ground truth")
        _draw_3d(ax, joints, skeleton, "#2ca02c" if k == 0 else _COLOURS.get(label, "#1f77b4"), name)
        for axis, c in zip("xyz", centre):
            getattr(ax, f"set_{axis}lim")(c - half, c + half)
            getattr(ax, f"set_{axis}label")(f"{axis} (m)")
        ax.set_box_aspect((1, 1, 1))
        ax.set_title(name)
        ax.legend(loc="upper left", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.savefig(path)
    return path


def draw_overlay(image: np.ndarray, camera: Camera, gt: np.ndarray, estimate: np.ndarray,
                 skeleton: Skeleton = H36M17, side: int = 480, margin: float = 0.3) -> np.ndarray:
    """The person's part of the image, enlarged, with the ground truth (green) and estimate (magenta) reprojected.

    image (H, W, 3) RGB of ``camera``; gt, estimate (J, 3) world metres. The crop is the ground truth's
    2D box grown by ``margin`` of its size on each side (square, clipped to the image), scaled so its
    longer side is about ``side`` pixels. Returns (h, w, 3) uint8 RGB.
    """
    if image.ndim != 3 or image.shape[:2] != (camera.height, camera.width):
        raise MvposeError(f"overlay: image {image.shape} does not match camera '{camera.name}' "
                          f"{camera.width}x{camera.height}")
    uv_gt, uv_est = camera.project(gt), camera.project(estimate)
    seen = uv_gt[np.all(np.isfinite(uv_gt), axis=-1)]
    x0, y0, x1, y1 = 0, 0, camera.width, camera.height
    if len(seen):
        centre, half = (seen.min(0) + seen.max(0)) / 2, (1 + 2 * margin) * np.ptp(seen, axis=0).max() / 2 + 4
        x0, y0 = (max(0, int(np.floor(c - half))) for c in centre)
        x1, y1 = min(camera.width, int(np.ceil(centre[0] + half))), min(camera.height, int(np.ceil(centre[1] + half)))
    crop = cv2.cvtColor(np.ascontiguousarray(image[y0:y1, x0:x1]), cv2.COLOR_RGB2BGR)
    scale = max(1.0, side / max(crop.shape[:2]))
    canvas = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
    for uv, colour in ((uv_gt, _GT_BGR), (uv_est, _EST_BGR)):
        px = (uv - [x0, y0] + 0.5) * scale - 0.5
        ok = np.all(np.isfinite(px), axis=-1) & np.all(np.abs(px) < 1e5, axis=-1)
        for parent, child in skeleton.edges:
            if ok[parent] and ok[child]:
                cv2.line(canvas, tuple(np.round(px[parent]).astype(int)), tuple(np.round(px[child]).astype(int)),
                         colour, 2, cv2.LINE_AA)
        for point in px[ok]:
            cv2.circle(canvas, tuple(np.round(point).astype(int)), 4, colour, -1, cv2.LINE_AA)
    cv2.putText(canvas, "ground truth", (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, _GT_BGR, 2, cv2.LINE_AA)
    cv2.putText(canvas, "estimate", (8, 44), cv2.FONT_HERSHEY_SIMPLEX, 0.6, _EST_BGR, 2, cv2.LINE_AA)
    return cv2.cvtColor(canvas, cv2.COLOR_BGR2RGB)


def write_report(
    folder: str | Path,
    summary: dict,
    history_mm: np.ndarray | None = None,
    frame: dict | None = None,
    title: str = "3D pose evaluation",
    notes: Sequence[str] = (),
    skeleton: Skeleton = H36M17,
) -> list[Path]:
    """Write report.json, the PNG plots and report.md (which embeds them) into ``folder``; returns the paths.

    history_mm : (T + 1,) MPJPE after each RPSM pass (the passes plot). frame : optional dict with
    ``gt``, ``estimate`` (J, 3) m, ``method``, ``title`` and, for the overlay, ``image`` (H, W, 3) RGB and
    ``camera``. Raises MvposeError when the folder cannot be written.
    """
    out = Path(folder)
    try:
        out.mkdir(parents=True, exist_ok=True)
        paths = [out / "report.json"]
        paths[0].write_text(json.dumps(summary, indent=2) + "\n")
        plots = [plot_per_joint(summary, out / "per_joint.png")]
        if history_mm is not None and len(history_mm):
            plots.append(plot_passes(np.asarray(history_mm), out / "rpsm_passes.png",
                                     {m: v["mpjpe_mm"] for m, v in summary["methods"].items()}))
        action_plot = plot_per_action(summary, out / "per_action.png")
        plots += [action_plot] if action_plot is not None else []
        if frame is not None:
            plots.append(plot_skeletons(frame["gt"], frame["estimate"], out / "skeleton_3d.png", skeleton,
                                        frame.get("title", ""), frame.get("method", "estimate")))
            if frame.get("image") is not None:
                overlay = draw_overlay(frame["image"], frame["camera"], frame["gt"], frame["estimate"], skeleton)
                cv2.imwrite(str(out / "overlay.png"), cv2.cvtColor(overlay, cv2.COLOR_RGB2BGR))
                plots.append(out / "overlay.png")
        md = out / "report.md"
        md.write_text(markdown(summary, title, notes, [p.name for p in plots]))
    except OSError as exc:
        raise MvposeError(f"report folder '{out}': cannot write ({exc})") from exc
    return paths + plots + [md]
