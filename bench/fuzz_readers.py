"""Fuzz every file reader with many seeded damaged files; write counts per category to bench/results/fuzz.json.

Each case damages a real file written in its true format (see ``test/fuzz_cases.py``) and
runs the project's reader on it under a deadline. A case ends as ``ok`` (read fine), ``clean``
(MvposeError), ``crash`` (any other exception) or ``hang`` (deadline passed); crashes and hangs
must be zero. Usage::

    .venv/bin/python bench/fuzz_readers.py [--cases 400] [--seeds 3] [--only rig_yaml bag_mcap]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "test"))
sys.path.insert(0, str(REPO))

from fuzz_cases import CATEGORIES, run_category  # noqa: E402

#: Slow categories (a bag written or a dataset converted per case) get this share of --cases.
_SLOW = {"bag_sqlite3": 0.5, "bag_mcap": 0.5, "h36m_annotation": 0.5, "lift_npz": 0.5, "checkpoint": 0.5,
         "checkpoint_official": 0.5}


def main() -> int:
    """Run the categories and write the JSON; exit 1 when any crash or hang was seen."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", type=int, default=400, help="cases per category and seed (default 400)")
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 (default 3)")
    parser.add_argument("--timeout", type=float, default=20.0, help="seconds per case before it counts as a hang")
    parser.add_argument("--only", nargs="+", choices=sorted(CATEGORIES), help="run only these categories")
    parser.add_argument("--out", type=Path, default=REPO / "bench" / "results" / "fuzz.json")
    args = parser.parse_args()
    results, skipped = {}, []
    for name in args.only or sorted(CATEGORIES):
        category = CATEGORIES[name]
        if not category.available():
            skipped.append({"category": name, "reason": f"needs {category.needs}"})
            continue
        cases = max(1, int(args.cases * _SLOW.get(name, 1.0)))
        total = {"tried": 0, "ok": 0, "clean": 0, "crash": 0, "hang": 0, "crashes": []}
        start = time.perf_counter()
        for seed in range(args.seeds):
            with tempfile.TemporaryDirectory() as folder:
                counts = run_category(category, Path(folder), cases, seed=seed, timeout_s=args.timeout)
            if counts["clean_file"] != "ok":
                total["crashes"].append({"seed": seed, "what": f"undamaged file ended as {counts['clean_file']}"})
            for key in ("tried", "ok", "clean", "crash", "hang"):
                total[key] += counts[key]
            total["crashes"] += counts["crashes"]
        total["seconds"] = round(time.perf_counter() - start, 2)
        total["crashes"] = total["crashes"][:20]
        results[name] = total
        print(f"{name:22s} tried {total['tried']:5d}  ok {total['ok']:5d}  clean errors {total['clean']:5d}  "
              f"crashes {total['crash']}  hangs {total['hang']}  ({total['seconds']} s)", flush=True)
    report = {
        "benchmark": "fuzz_readers",
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": platform.node(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "torch": torch.__version__,
        "cases_per_seed": args.cases,
        "seeds": args.seeds,
        "timeout_s": args.timeout,
        "outcomes": "ok = read fine; clean = MvposeError; crash = any other exception; hang = past timeout_s",
        "categories": results,
        "skipped": skipped,
        "totals": {key: sum(r[key] for r in results.values()) for key in ("tried", "ok", "clean", "crash", "hang")},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"totals {report['totals']} -> {args.out}")
    return 1 if report["totals"]["crash"] or report["totals"]["hang"] else 0


if __name__ == "__main__":
    sys.exit(main())
