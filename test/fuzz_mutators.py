"""Seeded mutators for fuzzing file readers, and a runner that classifies how one case ended.

Byte-level (flips, truncation, inserted or zeroed bytes, foreign content) and
structural (one node of a parsed YAML/JSON/TOML/XML document deleted or replaced
by an odd value; a text file's number token, line or tail changed). ``run_case``
runs a reader under a deadline: ``ok``, ``clean`` (MvposeError), ``crash``
(any other exception) or ``hang``.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import signal
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["BYTE_MUTATORS", "Outcome", "run_case", "mutate_tree", "mutate_tokens", "mutate_xml", "toml_text",
           "truncate"]


# --------------------------------------------------------------------------- mutators
_ODD_VALUES = (float("nan"), float("inf"), -1, 0, 1e308, 10**30, "x", "", None, True, [], {}, [1.0, 2.0],
               [[float("nan")] * 3] * 3, {"a": 1}, "../../etc/x", -1e-9, 3)


def flip_bytes(data: bytes, rng: np.random.Generator) -> bytes:
    """A copy with 1..8 random bytes set to random values."""
    buf = bytearray(data)
    for pos in rng.integers(0, len(buf), size=int(rng.integers(1, 9))):
        buf[pos] = int(rng.integers(0, 256))
    return bytes(buf)


def truncate(data: bytes, rng: np.random.Generator) -> bytes:
    """The first 0..len-1 bytes."""
    return data[: int(rng.integers(0, len(data)))]


def insert_bytes(data: bytes, rng: np.random.Generator) -> bytes:
    """1..64 random bytes inserted at a random place."""
    pos = int(rng.integers(0, len(data) + 1))
    return data[:pos] + rng.integers(0, 256, size=int(rng.integers(1, 65)), dtype=np.uint8).tobytes() + data[pos:]


def zero_region(data: bytes, rng: np.random.Generator) -> bytes:
    """A random run of up to 256 bytes set to zero."""
    start = int(rng.integers(0, len(data)))
    end = min(len(data), start + int(rng.integers(1, 257)))
    return data[:start] + bytes(end - start) + data[end:]


_FOREIGN = (b"", b"hello\n", b"\x80\x04\x95", b"\x89PNG\r\n\x1a\n" + bytes(64), b"PK\x03\x04" + bytes(40),
            b"SQLite format 3\x00" + bytes(100), b"\x89MCAP0\r\n", b"{}", b"[]", b"- - -", b"\xff\xfe\x00")


def foreign(data: bytes, rng: np.random.Generator) -> bytes:
    """Another kind of content entirely: empty, text, a pickle, PNG, zip, sqlite or mcap header, JSON, YAML."""
    return _FOREIGN[int(rng.integers(len(_FOREIGN)))]


BYTE_MUTATORS = (flip_bytes, truncate, insert_bytes, zero_region, foreign)


def _paths(tree, prefix=()):
    """Every (path, value) below ``tree`` (dict keys and list indices)."""
    items = tree.items() if isinstance(tree, dict) else enumerate(tree) if isinstance(tree, list) else ()
    for key, value in items:
        yield prefix + (key,)
        yield from _paths(value, prefix + (key,))


def mutate_tree(tree, rng: np.random.Generator):
    """A deep copy of a parsed document with one node deleted, replaced, or a list shortened/lengthened."""
    tree = json.loads(json.dumps(tree, default=str))  # deep copy as plain data (NaN survives)
    paths = list(_paths(tree))
    if not paths:
        return _ODD_VALUES[int(rng.integers(len(_ODD_VALUES)))]
    path = paths[int(rng.integers(len(paths)))]
    parent = tree
    for key in path[:-1]:
        parent = parent[key]
    key, op = path[-1], int(rng.integers(4))
    if op == 0:
        del parent[key]
    elif op == 1 and isinstance(parent[key], list) and parent[key]:
        parent[key] = parent[key][: int(rng.integers(0, len(parent[key])))]
    elif op == 2 and isinstance(parent[key], list):
        parent[key] = parent[key] + parent[key][:1] + [7]
    else:
        parent[key] = _ODD_VALUES[int(rng.integers(len(_ODD_VALUES)))]
    return tree


def mutate_tokens(text: str, rng: np.random.Generator) -> str:
    """Text with one number token replaced, one line deleted or duplicated, or cut at a line."""
    lines = text.splitlines()
    op = int(rng.integers(4))
    if op == 0 and lines:
        del lines[int(rng.integers(len(lines)))]
    elif op == 1 and lines:
        i = int(rng.integers(len(lines)))
        lines.insert(i, lines[i])
    elif op == 2:
        lines = lines[: int(rng.integers(0, len(lines) + 1))]
    else:
        tokens = list(re.finditer(r"-?\d+(\.\d+)?(e[-+]?\d+)?", text))
        if tokens:
            m = tokens[int(rng.integers(len(tokens)))]
            new = ["nan", "inf", "abc", "-1", "0", "1e400", "99999999999999999999", "", "1 2"][int(rng.integers(9))]
            return text[: m.start()] + new + text[m.end():]
    return "\n".join(lines) + "\n"


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return "nan" if isinstance(value, float) and math.isnan(value) else (
            ("inf" if value > 0 else "-inf") if isinstance(value, float) and math.isinf(value) else repr(value))
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value if v is not None) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(v)}" for k, v in value.items()
                               if v is not None) + "}"
    return '""'


def toml_text(doc: dict) -> str:
    """A minimal TOML writer for a table of tables (None values are left out: TOML has no null)."""
    lines = []
    for key, value in doc.items():
        if isinstance(value, dict):
            lines.append(f"[{json.dumps(str(key))}]")
            lines += [f"{json.dumps(str(k))} = {_toml_value(v)}" for k, v in value.items() if v is not None]
        elif value is not None:
            lines.insert(0, f"{json.dumps(str(key))} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def mutate_xml(text: str, rng: np.random.Generator) -> str:
    """XML with one attribute deleted or set to an odd value, or one element removed."""
    root = ET.fromstring(text)
    elements = list(root.iter())
    element = elements[int(rng.integers(len(elements)))]
    op = int(rng.integers(3))
    if op == 0 and element is not root:
        parent = next(p for p in root.iter() if element in list(p))
        parent.remove(element)
    elif element.attrib:
        key = sorted(element.attrib)[int(rng.integers(len(element.attrib)))]
        if op == 1:
            del element.attrib[key]
        else:
            element.attrib[key] = ["nan", "inf", "abc", "-1", "0", "1e400", "", "../../x", "1 2"][int(rng.integers(9))]
    return ET.tostring(root, encoding="unicode")


# --------------------------------------------------------------------------- outcomes
@dataclass
class Outcome:
    """How one case ended: 'ok', 'clean' (MvposeError), 'crash' (other exception) or 'hang'."""

    kind: str
    detail: str = ""


class _Hang(BaseException):
    """Raised by the alarm; a BaseException so that readers' ``except Exception`` cannot swallow it."""


@contextlib.contextmanager
def _deadline(seconds: float):
    def on_alarm(signum, frame):
        raise _Hang()

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def run_case(fn: Callable[[], object], timeout_s: float = 10.0) -> Outcome:
    """Run ``fn`` once under a deadline and classify how it ended."""
    try:
        with _deadline(timeout_s), contextlib.redirect_stdout(io.StringIO()), \
                contextlib.redirect_stderr(io.StringIO()):
            fn()
    except _Hang:
        return Outcome("hang", f"no result after {timeout_s} s")
    except MvposeError:
        return Outcome("clean")
    except SystemExit as exc:  # argparse rejecting a value: a clean usage error when the code is non-zero
        return Outcome("clean" if exc.code not in (0, None) else "ok")
    except Exception as exc:  # noqa: BLE001 - the point is to catch everything that is not MvposeError
        return Outcome("crash", f"{type(exc).__name__}: {str(exc)[:200]}")
    return Outcome("ok")
