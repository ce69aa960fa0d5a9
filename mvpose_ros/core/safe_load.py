"""Reading untrusted files without running their code, and file names from input that stay in their folder.

Every reader of a file a user may have downloaded goes through one of these:
``load_npz`` (``np.load`` with ``allow_pickle=False``, damage as MvposeError),
``restricted_unpickle`` (dataset pickles: numpy arrays and builtin containers
only) and, for names taken from file content (camera names, image paths),
``child_path`` / ``relative_path`` (no path separators, no ``..``, no absolute
paths). Checkpoints use ``torch.load(weights_only=True)`` in
``mvpose_ros.core.fusion.checkpoints``; YAML is always ``yaml.safe_load``.
"""

from __future__ import annotations

import io
import pickle
import struct
import zipfile
import zlib
from pathlib import Path, PurePosixPath, PureWindowsPath

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["NUMPY_PICKLE_GLOBALS", "load_npz", "restricted_unpickle", "child_path", "relative_path"]

#: What a damaged .npz makes numpy, zipfile or zlib raise.
_NPZ_DAMAGE = (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, NotImplementedError, KeyError,
               struct.error, OverflowError, MemoryError)
#: What a damaged pickle makes the unpickler raise (beyond the refusals, which are MvposeError).
_PICKLE_DAMAGE = (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, IndexError, KeyError,
                  OverflowError, MemoryError, RecursionError, struct.error, ImportError)

#: (module, name) pairs a dataset pickle may build: numpy arrays, scalars and dtypes, ordered dicts.
NUMPY_PICKLE_GLOBALS = frozenset({
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "scalar"),
    ("collections", "OrderedDict"), ("_codecs", "encode"),
})


def load_npz(path: str | Path, what: str = "input") -> dict[str, np.ndarray]:
    """Every array of the .npz at ``path``, read without pickles.

    Raises MvposeError naming ``what`` and the file for a missing, empty, damaged or
    truncated archive, a plain .npy, or a field that needs pickle (object arrays).
    """
    path = Path(path)
    if not path.is_file():
        raise MvposeError(f"{what} file '{path}' does not exist")
    if path.stat().st_size == 0:  # numpy says only "No data left in file"
        raise MvposeError(f"{what} file '{path}' is empty (0 bytes), not an .npz archive")
    try:
        archive = np.load(path, allow_pickle=False)
        if not isinstance(archive, np.lib.npyio.NpzFile):
            raise MvposeError(f"{what} file '{path}' holds a single array, not an .npz archive of named fields")
        with archive:
            arrays = {}
            for name in archive.files:
                try:
                    arrays[name] = archive[name]
                except ValueError as exc:
                    if "pickle" not in str(exc):
                        raise
                    raise MvposeError(f"{what} file '{path}': field '{name}' needs pickle to read; "
                                      "refusing (object arrays can run code)") from exc
            return arrays
    except MvposeError:
        raise
    except _NPZ_DAMAGE as exc:
        raise MvposeError(f"{what} file '{path}' is not a readable .npz ({type(exc).__name__}: {exc})") from exc


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, stream: io.BytesIO, source: str, allowed: frozenset[tuple[str, str]]) -> None:
        super().__init__(stream, encoding="latin1")
        self.source, self.allowed = source, allowed

    def find_class(self, module: str, name: str):
        if (module, name) not in self.allowed:
            raise MvposeError(f"{self.source} asks to build {module}.{name}; only numpy arrays and builtin "
                              "containers are allowed (refusing to run code from a pickle)")
        return super().find_class(module, name)


def restricted_unpickle(data: bytes, source: str,
                        allowed: frozenset[tuple[str, str]] = NUMPY_PICKLE_GLOBALS) -> object:
    """Unpickle ``data`` building only the ``allowed`` globals; ``source`` names the file in errors.

    No other class or function is ever looked up, so a ``__reduce__`` payload
    cannot run. Raises MvposeError for a refused global or a damaged pickle.
    """
    try:
        return _RestrictedUnpickler(io.BytesIO(data), source, allowed).load()
    except MvposeError:
        raise
    except _PICKLE_DAMAGE as exc:
        raise MvposeError(f"{source} is not a readable pickle ({type(exc).__name__}: {exc})") from exc


def child_path(folder: str | Path, name: str, suffix: str = "", what: str = "file name") -> Path:
    """``folder / (name + suffix)`` for a ``name`` taken from input; it can only name a file in ``folder``.

    Raises MvposeError when ``name`` is empty, ``.``/``..``, or holds a path
    separator or NUL (a camera named ``../../etc/x`` must not write elsewhere).
    """
    text = str(name)
    bad = (not text or text in (".", "..") or "\0" in text or "/" in text or "\\" in text
           or PureWindowsPath(text).drive)
    if bad:
        raise MvposeError(f"{what} {text!r} cannot be used as a file name in '{folder}' "
                          "(no path separators, '..', or empty names)")
    return Path(folder) / f"{text}{suffix}"


def relative_path(base: str | Path, relative: str, what: str = "path") -> Path:
    """``base / relative`` for a relative path taken from input; it cannot leave ``base``.

    Raises MvposeError for an absolute path or one with a ``..`` component.
    Symbolic links inside ``base`` are followed as usual (the check is on the name).
    """
    text = str(relative)
    parts = PurePosixPath(text.replace("\\", "/")).parts
    if not text or "\0" in text or PurePosixPath(text).is_absolute() or PureWindowsPath(text).drive \
            or text.startswith("\\") or ".." in parts:
        raise MvposeError(f"{what} {text!r} must be a relative path inside '{base}' (no '..', not absolute)")
    return Path(base) / text
