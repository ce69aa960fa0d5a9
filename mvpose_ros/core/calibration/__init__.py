"""Calibration import and export: every supported file format to and from a CameraRig in metres.

``load_rig(path, format=None, **options)`` reads any supported file, choosing
the reader from the extension and, where that is ambiguous, the content:

=============  =====================================  ==========================================
format         files                                  options
=============  =====================================  ==========================================
rig            ``.yaml``/``.yml`` with ``cameras:``   (none)
camera_info    ``.yaml`` with ``camera_matrix:``,     ``pose_rig`` (CameraRig or rig path), or
               or a folder of them                    ``R`` and ``t``
h36m           ``.json`` (Human3.6M)                  ``subject`` (default S1), ``distortion``
totalcapture   ``.cal``                               ``z_up``, ``bounds_order``, ``names``
qualisys       ``.qca.txt``, ``.qca``, ``.xml``       ``include_inactive``
toml           ``.toml`` (OpenCV / Pose2Sim)          (none)
=============  =====================================  ==========================================

``save_rig(rig, path, format=None)`` writes ``rig`` (``.yaml``), ``toml``
(``.toml``) or ``camera_info`` (a folder of ``<name>.yaml``).
The rig files shipped with the package are under ``SHIPPED_RIG_DIR``
(``load_shipped_rig('h36m_S9')``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mvpose_ros.core.calibration._fields import parse_json, parse_yaml, read_text
from mvpose_ros.core.calibration.camera_info_yaml import (
    camera_from_camera_info_yaml,
    is_camera_info_dict,
    load_camera_info_rig,
    save_camera_info_dir,
)
from mvpose_ros.core.calibration.h36m import is_h36m_dict, load_h36m
from mvpose_ros.core.calibration.opencv_toml import load_opencv_toml, save_opencv_toml
from mvpose_ros.core.calibration.qualisys import load_qualisys, looks_like_qualisys
from mvpose_ros.core.calibration.rig_edit import change_world, with_image_sizes
from mvpose_ros.core.calibration.rig_yaml import is_rig_dict, load_rig_yaml, save_rig_yaml
from mvpose_ros.core.calibration.totalcapture import load_totalcapture, looks_like_totalcapture
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.errors import MvposeError

__all__ = [
    "LOAD_FORMATS",
    "SAVE_FORMATS",
    "SHIPPED_RIG_DIR",
    "load_rig",
    "save_rig",
    "detect_format",
    "shipped_rig_path",
    "load_shipped_rig",
    "change_world",
    "with_image_sizes",
]

LOAD_FORMATS = ("rig", "camera_info", "h36m", "totalcapture", "qualisys", "toml")
SAVE_FORMATS = ("rig", "toml", "camera_info")
#: Options each reader takes (anything else is a user error, not silently ignored).
_OPTIONS = {
    "rig": (),
    "camera_info": ("pose_rig", "R", "t"),
    "h36m": ("subject", "distortion"),
    "totalcapture": ("z_up", "bounds_order", "names"),
    "qualisys": ("include_inactive",),
    "toml": (),
}
SHIPPED_RIG_DIR = Path(__file__).resolve().parents[2] / "data" / "rigs"


def _yaml_kind(path: Path, text: str) -> str:
    data = parse_yaml(text, str(path))
    if is_rig_dict(data):
        return "rig"
    if is_camera_info_dict(data):
        return "camera_info"
    raise MvposeError(
        f"{path}: YAML is neither a rig file (top-level 'cameras' list) nor a camera_info file "
        "('image_width', 'camera_matrix')"
    )


def detect_format(path: str | Path) -> str:
    """The format name of ``path`` (one of ``LOAD_FORMATS``), from its extension and content.

    Raises MvposeError for a missing file or an unknown or unrecognizable format.
    """
    path = Path(path)
    if path.is_dir():
        return "camera_info"
    name = path.name.lower()
    text = read_text(path, "calibration")  # also reports a missing file
    if name.endswith((".yaml", ".yml")):
        return _yaml_kind(path, text)
    if name.endswith(".json"):
        if is_h36m_dict(parse_json(text, str(path))):
            return "h36m"
        raise MvposeError(f"{path}: JSON is not a Human3.6M calibration (no 'conventions'/'intrinsics'/'extrinsics')")
    if name.endswith(".cal"):
        return "totalcapture"
    if name.endswith((".qca.txt", ".qca", ".xml")):
        return "qualisys"
    if name.endswith(".toml"):
        return "toml"
    if looks_like_qualisys(text):
        return "qualisys"
    if looks_like_totalcapture(text):
        return "totalcapture"
    raise MvposeError(
        f"{path}: unknown calibration format (extension '{path.suffix}'); known: .yaml rig or camera_info, "
        ".json Human3.6M, .cal Total Capture, .qca.txt/.xml Qualisys, .toml OpenCV/Pose2Sim; "
        f"or pass format= one of {', '.join(LOAD_FORMATS)}"
    )


def _pose_rig(value: Any) -> CameraRig:
    if isinstance(value, CameraRig):
        return value
    return load_rig(value)


def load_rig(path: str | Path, format: str | None = None, **options: Any) -> CameraRig:
    """Read a calibration file of any supported format as a CameraRig (metres).

    ``format`` overrides detection; ``options`` go to that format's reader (see
    the module table). Raises MvposeError for a missing file, an unknown format,
    an option the format does not take, or bad content (naming file and field).
    """
    fmt = format or detect_format(path)
    if fmt not in LOAD_FORMATS:
        raise MvposeError(f"unknown calibration format '{fmt}' (known: {', '.join(LOAD_FORMATS)})")
    unknown = sorted(set(options) - set(_OPTIONS[fmt]))
    if unknown:
        takes = ", ".join(_OPTIONS[fmt]) or "no options"
        raise MvposeError(f"{path}: option(s) {', '.join(unknown)} do not apply to format '{fmt}' (it takes {takes})")
    if fmt == "rig":
        return load_rig_yaml(path)
    if fmt == "h36m":
        return load_h36m(path, **options)
    if fmt == "totalcapture":
        return load_totalcapture(path, **options)
    if fmt == "qualisys":
        return load_qualisys(path, **options)
    if fmt == "toml":
        return load_opencv_toml(path)
    pose_rig = _pose_rig(options["pose_rig"]) if options.get("pose_rig") is not None else None
    if Path(path).is_dir():
        if pose_rig is None:
            raise MvposeError(f"{path}: a folder of camera_info files needs pose_rig= (a rig with the cameras' poses)")
        return load_camera_info_rig(path, pose_rig)
    camera = camera_from_camera_info_yaml(path, R=options.get("R"), t=options.get("t"), pose_rig=pose_rig)
    return CameraRig((camera,), world_frame=pose_rig.world_frame if pose_rig else "world")


def _save_format(path: Path) -> str:
    name = path.name.lower()
    if name.endswith((".yaml", ".yml")):
        return "rig"
    if name.endswith(".toml"):
        return "toml"
    raise MvposeError(
        f"cannot tell the output format of '{path}' from its extension; name one of {', '.join(SAVE_FORMATS)}"
    )


def save_rig(rig: CameraRig, path: str | Path, format: str | None = None, header: str | None = None) -> list[Path]:
    """Write ``rig`` as ``rig`` YAML, ``toml``, or ``camera_info`` (``path`` is then a folder).

    ``header`` (rig YAML only) is written as leading comment lines. Returns the
    paths written. Raises MvposeError for an unknown format or an unwritable path.
    """
    path = Path(path)
    fmt = format or _save_format(path)
    if fmt == "rig":
        return [save_rig_yaml(rig, path, header=header)]
    if fmt == "toml":
        return [save_opencv_toml(rig, path)]
    if fmt == "camera_info":
        return save_camera_info_dir(rig, path)
    raise MvposeError(f"unknown output format '{fmt}' (known: {', '.join(SAVE_FORMATS)})")


def shipped_rig_path(name: str) -> Path:
    """Path of a rig file shipped in ``mvpose_ros/data/rigs`` (``h36m_S9``, ``pose2sim_single``, ...)."""
    path = SHIPPED_RIG_DIR / f"{name.removesuffix('.yaml')}.yaml"
    if not path.is_file():
        available = sorted(p.stem for p in SHIPPED_RIG_DIR.glob("*.yaml"))
        raise MvposeError(f"no shipped rig '{name}' (available: {', '.join(available) or 'none'})")
    return path


def load_shipped_rig(name: str) -> CameraRig:
    """A rig shipped with the package, by name (see ``shipped_rig_path``)."""
    return load_rig_yaml(shipped_rig_path(name))
