"""Checked access to calibration-file content, shared by every reader.

Each helper takes a ``where`` string (file, camera and field) so that the
MvposeError it raises tells the user exactly which value is wrong.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.errors import MvposeError

__all__ = [
    "read_text",
    "write_text",
    "parse_yaml",
    "parse_json",
    "number",
    "integer",
    "number_matrix",
    "text",
    "checked_rotation",
    "camera_or_error",
]


def read_text(path: str | Path, what: str) -> str:
    """The text of ``path``; MvposeError naming the file when it is missing, a folder, or not text."""
    path = Path(path)
    if not path.exists():
        raise MvposeError(f"{what} file '{path}' does not exist")
    if not path.is_file():
        raise MvposeError(f"{what} file '{path}' is not a regular file")
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise MvposeError(f"{what} file '{path}' is not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    except OSError as exc:
        raise MvposeError(f"{what} file '{path}' cannot be read: {exc.strerror}") from exc


def write_text(path: str | Path, content: str, what: str) -> Path:
    """Write ``content`` to ``path`` (creating parent folders); MvposeError naming the file on failure."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(content, encoding="utf-8")
    except OSError as exc:
        raise MvposeError(f"cannot write {what} file '{path}': {exc.strerror}") from exc
    return path


def parse_yaml(text: str, source: str) -> Any:
    """``yaml.safe_load`` of ``text``; MvposeError naming ``source`` for invalid or unsafe YAML."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or " ".join(str(exc).split())
        raise MvposeError(f"{source}: not valid YAML{where} ({problem})") from exc


def parse_json(text: str, source: str) -> Any:
    """``json.loads`` of ``text``; MvposeError naming ``source`` and the line for invalid JSON."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise MvposeError(f"{source}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from exc


def number(value: Any, where: str) -> float:
    """A finite real number (int or float, never bool or string)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MvposeError(f"{where} must be a number, got {type(value).__name__} {value!r}")
    result = float(value)
    if not np.isfinite(result):
        raise MvposeError(f"{where} must be finite, got {value!r}")
    return result


def integer(value: Any, where: str, minimum: int = 1) -> int:
    """An integer >= ``minimum``; integral floats (``1088.0``) are accepted, as TOML files hold them."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise MvposeError(f"{where} must be an integer, got {type(value).__name__} {value!r}")
    if value < minimum:
        raise MvposeError(f"{where} must be >= {minimum}, got {value}")
    return value


def number_matrix(value: Any, shape: tuple[int, ...], where: str) -> np.ndarray:
    """A nested list of finite numbers of exactly ``shape`` (``()`` = a scalar), as float64."""
    if not shape:
        return np.asarray(number(value, where))
    if not isinstance(value, (list, tuple)):
        raise MvposeError(f"{where} must be a list of {shape[0]}, got {type(value).__name__}")
    if len(value) != shape[0]:
        kind = "x".join(str(s) for s in shape)
        raise MvposeError(f"{where} must have shape {kind}, got {len(value)} entries instead of {shape[0]}")
    rows = [number_matrix(item, shape[1:], f"{where}[{i}]") for i, item in enumerate(value)]
    return np.stack(rows) if rows else np.zeros(shape)


def text(value: Any, where: str, allow_int: bool = False) -> str:
    """A non-empty string; with ``allow_int`` an integer becomes its decimal text (camera serials)."""
    if allow_int and isinstance(value, int) and not isinstance(value, bool):
        value = str(value)
    if not isinstance(value, str) or not value.strip():
        raise MvposeError(f"{where} must be a non-empty string, got {value!r}")
    return value


def checked_rotation(R: np.ndarray, where: str, tolerance: float = 1e-6) -> np.ndarray:
    """``R`` if it is a proper rotation within ``tolerance``, else MvposeError naming ``where``."""
    R = np.asarray(R, dtype=np.float64)
    error = float(np.abs(R @ R.T - np.eye(3)).max())
    if error > tolerance or np.linalg.det(R) <= 0:
        raise MvposeError(
            f"{where} is not a rotation matrix (|R R^T - I| = {error:.2e}, det = {np.linalg.det(R):.4f})"
        )
    return R


def camera_or_error(where: str, **fields: Any) -> Camera:
    """``Camera(**fields)`` with any MvposeError it raises prefixed by ``where``."""
    try:
        return Camera(**fields)
    except MvposeError as exc:
        raise MvposeError(f"{where}: {exc}") from exc
