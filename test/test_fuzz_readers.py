"""Every file reader, given seeded damaged copies of real files in their true formats, succeeds or raises MvposeError.

The cases (byte flips, truncation, deleted or odd-valued fields; see ``fuzz_cases``)
are few here to stay fast; ``bench/fuzz_readers.py`` runs many more.
"""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fuzz_cases import CATEGORIES, run_category  # noqa: E402

#: Cases per category (bags and dataset conversions are slower per case).
_CASES = {"bag_sqlite3": 12, "bag_mcap": 12, "h36m_annotation": 10, "lift_npz": 15, "checkpoint": 12,
          "checkpoint_official": 12}


@pytest.mark.parametrize("name", sorted(CATEGORIES))
def test_damaged_files_end_as_success_or_mvpose_error(name, tmp_path):
    category = CATEGORIES[name]
    if not category.available():
        pytest.skip(f"needs {category.needs} (the shared data folder beside the repository)")
    counts = run_category(category, tmp_path, _CASES.get(name, 25), seed=7, timeout_s=20.0)
    assert counts["clean_file"] == "ok", f"{name}: the undamaged file does not load"
    assert counts["crash"] == 0 and counts["hang"] == 0, f"{name}: {counts['crashes']}"
    assert counts["clean"] > 0, f"{name}: no damaged case was refused; the mutators did nothing"
