"""Evaluation straight from bags: find them, stream their frames through ``core.evaluation.methods``, report.

The bag side of ``mvpose eval`` and ``mvpose demo``; the figures themselves are computed in the core.
A ``progress`` argument is a callable ``(text, force=False)`` with a ``done()`` method (the CLI's
progress line); it only reports, so any such object works. A ``stage`` argument is the 2D stage of an image
source (``blazepose``, ``network``), built above io (``stages.evaluation_stage``) and handed in: see
``core.evaluation.methods.evaluate``.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["find_bags", "frames_in_split", "evaluate_bags", "report_frame", "evaluate_dataset"]


def find_bags(path: str | Path) -> list[Path]:
    """``path`` if it is a bag (holds metadata.yaml), else every bag below it, sorted; MvposeError if none."""
    root = Path(path)
    if not root.exists():
        raise MvposeError(f"bag or folder '{root}' does not exist")
    if (root / "metadata.yaml").is_file():
        return [root]
    bags = sorted({p.parent for p in root.rglob("metadata.yaml")})
    if not bags:
        raise MvposeError(f"folder '{root}' holds no bag (no metadata.yaml below it)")
    return bags


def _keep_frame(frames: Iterator, store: dict, index: int) -> Iterator:
    """Pass frames through; keep the ``index``-th with ground truth (of all bags) in ``store``."""
    for frame in frames:
        if frame.joints_3d is not None:
            if store.get("seen", 0) == index:
                store["frame"], store["index"] = frame, index
            store["seen"] = store.get("seen", 0) + 1
        yield frame


def _with_bag_labels(frames: Iterator, bag: Path) -> Iterator:
    """Frames whose metadata lacks subject/action get the bag's name (e.g. 's1_acting3') there."""
    for frame in frames:
        if not frame.metadata.get("subject") or not frame.metadata.get("action"):
            frame.metadata = {"subject": bag.name, "action": bag.name} | {
                k: v for k, v in frame.metadata.items() if v not in ("", None)}
        yield frame


def frames_in_split(frames: Iterator, dataset: str, split: str | None) -> Iterator:
    """The frames of ``dataset``'s ``split`` ('train' | 'test', ``core.evaluation.splits``); all with None."""
    from mvpose_ros.core.evaluation.splits import split_of

    for frame in frames:
        if split is None or split_of(dataset, frame.metadata.get("subject", ""),
                                     frame.metadata.get("action", "")) == split:
            yield frame


def _nonempty(frames: Iterator) -> Iterator | None:
    """``frames`` unchanged, or None when there is none."""
    first = next(frames, None)
    return None if first is None else itertools.chain([first], frames)


def evaluate_bags(bags: list[Path], options, priors, max_frames: int | None, progress,
                  keep: int = 0, stage=None, split: tuple[str, str] | None = None) -> tuple:
    """Evaluate every bag; returns (merged EvalResult, {'frame', 'index', 'rig'} of the ``keep``-th frame).

    ``stage``: the 2D stage of an image source (None for ``ground_truth`` / ``keypoints``). ``split``:
    (dataset, 'train' | 'test'): only frames of that split count, bags with none are left out; MvposeError
    when no bag has any.
    """
    from mvpose_ros.core.evaluation.methods import evaluate, merge_results
    from mvpose_ros.io.bag_reader import BagReader

    results, kept, total = [], {}, 0
    for k, bag in enumerate(bags):
        with BagReader(bag) as reader:
            frames = _with_bag_labels(reader.frames(), bag)
            if split is not None:
                frames = _nonempty(frames_in_split(frames, *split))
                if frames is None:
                    continue
            frames = _keep_frame(frames, kept, keep)
            if max_frames is not None:
                frames = itertools.islice(frames, max(0, max_frames))
            known = reader.num_frames if max_frames is None else min(reader.num_frames, max_frames)

            def report(done: int, k=k, bag=bag, known=known, before=total) -> None:
                progress(f"eval: bag {k + 1}/{len(bags)} {bag.name}: {done}/{known} frames, {before + done} in all")

            try:
                results.append(evaluate(frames, reader.rig, options, priors, progress=report, stage=stage))
            except MvposeError as exc:
                raise MvposeError(f"bag '{bag}': {exc}") from exc
            total += results[-1].num_frames
            if "frame" in kept and "rig" not in kept:
                kept["rig"] = reader.rig
    if not results:
        from mvpose_ros.core.evaluation.splits import describe_split

        raise MvposeError(f"no frame of {', '.join(str(b) for b in bags)} is in the split ({describe_split(*split)})")
    progress(f"eval: {total} frames from {len(results)} bag(s)", force=True)
    progress.done()
    return merge_results(results), kept


def report_frame(result, kept: dict, method: str, view: int = 0) -> dict | None:
    """The report's example frame (``evaluate_bags``' kept one): GT, ``method``'s estimate, a view's image."""
    if "frame" not in kept:
        return None
    k = kept["index"]
    return {"gt": result.gt[k], "estimate": result.predictions[method][k], "method": method,
            "title": f"frame {k} (stamp {int(result.stamps_ns[k]) / 1e9:.2f} s), {method}",
            "image": kept["frame"].images[view], "camera": kept["rig"][view]}


def evaluate_dataset(path: str | Path, dataset: str, options, max_frames: int | None, progress,
                     out: str | Path | None = None, stage=None, stage_info: dict | None = None,
                     split: str | None = None) -> dict:
    """``mvpose eval``: every bag at ``path`` with the default limb priors; the summary, report written to ``out``.

    The summary is ``core.evaluation.methods.summary``'s plus ``bags``, ``seconds`` and, with ``out``,
    ``report`` (the markdown file). ``stage``: the 2D stage of an image source (see ``evaluate_bags``);
    ``stage_info`` what the report's options record about it (checkpoint, crop, sizes). ``split``: only the
    frames of ``dataset``'s standard 'train' or 'test' split (``core.evaluation.splits``).
    """
    from mvpose_ros.core.evaluation.methods import summary as make_summary
    from mvpose_ros.core.evaluation.metrics import mpjpe
    from mvpose_ros.core.evaluation.report import write_report
    from mvpose_ros.core.pose3d.limb_priors import LimbPriors

    start = time.perf_counter()
    bags = find_bags(path)
    if split is not None:
        from mvpose_ros.core.evaluation.splits import SPLIT_DATASETS, SPLITS

        if dataset not in SPLIT_DATASETS or split not in SPLITS:
            raise MvposeError(f"option --split {split}: splits {list(SPLITS)} exist for --dataset "
                              f"{' / '.join(SPLIT_DATASETS)}, got --dataset {dataset}")
    result, kept = evaluate_bags(bags, options, LimbPriors.default(), max_frames, progress, stage=stage,
                                 split=None if split is None else (dataset, split))
    summary = make_summary(result, dataset, options)
    summary["options"].update(stage_info or {})
    summary["options"]["split"] = split
    summary["bags"] = [str(b) for b in bags]
    summary["seconds"] = round(time.perf_counter() - start, 3)
    if out:
        history = None if result.history is None else np.array([1000 * mpjpe(h, result.gt) for h in result.history])
        method = options.methods[-1]
        paths = write_report(out, summary, history, report_frame(result, kept, method),
                             title=f"mvpose eval: {dataset}", notes=[f"bags: {', '.join(b.name for b in bags)}"])
        summary["report"] = str(paths[-1])
    return summary
