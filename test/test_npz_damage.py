"""Empty, truncated and cut-short .npz files end as MvposeError naming the file, in the loader and in `mvpose lift`.

Regression for the fuzz run of 2026-12-13 (bench/results/history/fuzz_2026-12-13T0142.json): seven
``lift_npz`` cases were zero-byte files, on which numpy raises a bare ``EOFError: No data left in file``.
"""

import contextlib
import io
import sys
from pathlib import Path

import numpy as np
import pytest

from mvpose_ros.cli import main
from mvpose_ros.core.safe_load import load_npz
from mvpose_ros.errors import MvposeError

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fuzz_binary_files import _run_lift, make_lift  # noqa: E402
from fuzz_mutators import run_case  # noqa: E402


@pytest.fixture()
def lift_file(tmp_path) -> Path:
    return make_lift(tmp_path)


def _lift(path: Path, out: Path) -> tuple[int, str]:
    stderr = io.StringIO()
    with contextlib.redirect_stderr(stderr):
        code = main(["lift", str(path), "--method", "triangulate", "--out", str(out)])
    return code, stderr.getvalue()


def test_empty_npz_is_refused_naming_the_file(tmp_path):
    path = tmp_path / "empty_input.npz"
    path.write_bytes(b"")
    with pytest.raises(MvposeError, match=r"empty_input\.npz.*empty \(0 bytes\)"):
        load_npz(path)
    code, stderr = _lift(path, tmp_path / "out.npz")
    assert code == 2, stderr
    assert "empty_input.npz" in stderr and "internal error" not in stderr


@pytest.mark.parametrize("keep", [1, 4, 22, 100, 0.5, 0.9, -22, -1])
def test_truncated_npz_is_refused_naming_the_file(lift_file, tmp_path, keep):
    data = lift_file.read_bytes()
    cut = keep if isinstance(keep, int) else int(len(data) * keep)
    path = tmp_path / "cut_input.npz"
    path.write_bytes(data[:cut])
    with pytest.raises(MvposeError, match=r"cut_input\.npz"):
        load_npz(path, "input")
    code, stderr = _lift(path, tmp_path / "out.npz")
    assert code == 2, stderr
    assert "cut_input.npz" in stderr and "internal error" not in stderr


def test_undamaged_lift_file_still_reads(lift_file, tmp_path):
    arrays = load_npz(lift_file, "input")
    assert arrays["keypoints_2d"].shape[-1] == 2
    code, stderr = _lift(lift_file, tmp_path / "out.npz")
    assert code == 0, stderr
    assert np.load(tmp_path / "out.npz")["keypoints_3d"].shape[-1] == 3


def test_fuzz_harness_counts_the_clis_internal_error_as_a_crash(lift_file, tmp_path, monkeypatch):
    """The CLI turns any exception into exit 1; the lift fuzz category must still see it as a crash."""
    import mvpose_ros.io.lift_files as lift_cli

    def broken(*_args, **_kwargs):
        raise ValueError("a bug, not bad input")

    monkeypatch.setattr(lift_cli, "load_npz", broken)
    outcome = run_case(lambda: _run_lift(lift_file, tmp_path), timeout_s=20.0)
    assert outcome.kind == "crash" and "a bug" in outcome.detail
