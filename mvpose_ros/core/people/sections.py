"""A parameter dataclass from one graph.yaml section: its keys are the dataclass's field names."""

from __future__ import annotations

from dataclasses import fields
from typing import TypeVar

from mvpose_ros.errors import MvposeError

__all__ = ["from_section"]

T = TypeVar("T")


def from_section(cls: type[T], section: dict | None, name: str) -> T:
    """``cls(**section)``; an unknown key or a section that is not a mapping is a MvposeError naming ``name``."""
    if section is None:
        return cls()
    if not isinstance(section, dict):
        raise MvposeError(f"{name}: the section must be a mapping of keys to values, got {type(section).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(section) - known)
    if unknown:
        raise MvposeError(f"{name}: unknown key(s) {unknown}; known: {sorted(known)}")
    return cls(**section)
