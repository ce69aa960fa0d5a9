"""Typed ROS parameters: one spec per parameter (type, default, description, range) and validation.

Nodes list their parameters as ``ParamSpec`` tuples, declare them with ``declare_parameters`` (the
description and range reach ``ros2 param describe``), and reject bad runtime changes with
``reject_invalid_updates``. ``validate`` and ``load_params_file`` are plain Python, so a parameter file
can be checked without starting ROS. Every error is an MvposeError naming the node and parameter.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from mvpose_ros.errors import MvposeError

__all__ = ["ParamSpec", "validate", "validate_all", "load_params_file", "declare_parameters",
           "reject_invalid_updates"]

#: Parameter kinds -> (Python element type, is a list).
_KINDS = {
    "bool": (bool, False),
    "int": (int, False),
    "float": (float, False),
    "str": (str, False),
    "str_list": (str, True),
    "int_list": (int, True),
    "float_list": (float, True),
}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: ``kind`` is one of bool, int, float, str, str_list, int_list, float_list.

    ``minimum``/``maximum`` bound numbers (and each element of numeric lists); ``min_items`` bounds list
    length; ``choices`` lists the allowed strings; ``read_only`` parameters cannot change after start.
    """

    name: str
    kind: str
    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] | None = None
    min_items: int = 0
    read_only: bool = True

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise MvposeError(f"parameter '{self.name}': unknown kind '{self.kind}' (one of {sorted(_KINDS)})")


def _check_scalar(spec: ParamSpec, value: Any, where: str) -> Any:
    element, _ = _KINDS[spec.kind]
    if element is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if element is bool:
        ok = isinstance(value, bool)
    else:
        ok = isinstance(value, element) and not isinstance(value, bool)
    if not ok:
        raise MvposeError(f"{where}: expected {element.__name__}, got {value!r}")
    if element is float and not math.isfinite(value):
        raise MvposeError(f"{where}: must be finite, got {value}")
    if spec.minimum is not None and value < spec.minimum:
        raise MvposeError(f"{where}: {value} is below the minimum {spec.minimum}")
    if spec.maximum is not None and value > spec.maximum:
        raise MvposeError(f"{where}: {value} is above the maximum {spec.maximum}")
    if spec.choices is not None and value not in spec.choices:
        raise MvposeError(f"{where}: {value!r} is not one of {list(spec.choices)}")
    return value


def validate(spec: ParamSpec, value: Any, node: str = "node") -> Any:
    """Check ``value`` against ``spec``; return it normalized (ints promoted for float kinds, lists).

    Raises MvposeError naming ``node`` and the parameter.
    """
    where = f"{node}: parameter '{spec.name}'"
    _, is_list = _KINDS[spec.kind]
    if not is_list:
        return _check_scalar(spec, value, where)
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise MvposeError(f"{where}: expected a list, got {value!r}")
    items = [_check_scalar(spec, v, f"{where}[{k}]") for k, v in enumerate(value)]
    if len(items) < spec.min_items:
        raise MvposeError(f"{where}: needs at least {spec.min_items} entries, got {len(items)}")
    return items


def validate_all(specs: Iterable[ParamSpec], values: dict, node: str = "node") -> dict:
    """Validate a parameter dict (unknown names rejected, missing ones take defaults)."""
    specs = {spec.name: spec for spec in specs}
    unknown = sorted(set(values) - set(specs))
    if unknown:
        raise MvposeError(f"{node}: unknown parameter(s) {unknown} (known: {sorted(specs)})")
    return {name: validate(spec, values.get(name, spec.default), node) for name, spec in specs.items()}


def load_params_file(path: str | Path, node: str) -> dict:
    """The ``ros__parameters`` of ``node`` in a ROS 2 parameter YAML file (``{}`` when it has none).

    Accepts the node name with or without a leading '/'. Raises MvposeError naming the file.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise MvposeError(f"{path}: cannot read parameter file ({exc})") from exc
    if not isinstance(data, dict):
        raise MvposeError(f"{path}: a parameter file maps node names to 'ros__parameters'")
    section = data.get(node, data.get(f"/{node}", {})) or {}
    if not isinstance(section, dict) or not isinstance(section.get("ros__parameters", {}), dict):
        raise MvposeError(f"{path}: section '{node}' must hold a 'ros__parameters' mapping")
    return dict(section.get("ros__parameters", {}))


def _descriptor(spec: ParamSpec):
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    notes = []
    if spec.choices:
        notes.append(f"one of {list(spec.choices)}")
    if spec.min_items:
        notes.append(f"at least {spec.min_items} entries")
    descriptor = ParameterDescriptor(name=spec.name, description=spec.description, read_only=spec.read_only,
                                     additional_constraints="; ".join(notes))
    if spec.kind in ("float", "int") and (spec.minimum is not None or spec.maximum is not None):
        if spec.kind == "float":
            low = -math.inf if spec.minimum is None else float(spec.minimum)
            high = math.inf if spec.maximum is None else float(spec.maximum)
            descriptor.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
        else:
            low = -(2**63) if spec.minimum is None else int(spec.minimum)
            high = 2**63 - 1 if spec.maximum is None else int(spec.maximum)
            descriptor.integer_range = [IntegerRange(from_value=low, to_value=high, step=0)]
    return descriptor


def declare_parameters(node, specs: Sequence[ParamSpec]) -> dict:
    """Declare ``specs`` on an rclpy ``node`` and return their validated values by name.

    Raises MvposeError naming the node and parameter when an override has the wrong type or range.
    """
    from rclpy.exceptions import ParameterException
    from rclpy.parameter import Parameter

    types = {"bool": Parameter.Type.BOOL, "int": Parameter.Type.INTEGER, "float": Parameter.Type.DOUBLE,
             "str": Parameter.Type.STRING, "str_list": Parameter.Type.STRING_ARRAY,
             "int_list": Parameter.Type.INTEGER_ARRAY, "float_list": Parameter.Type.DOUBLE_ARRAY}
    name = node.get_name()
    values = {}
    for spec in specs:
        default = spec.default
        if default is None or (isinstance(default, list) and not default):
            default = types[spec.kind]  # typed declaration: an empty list default carries no type
        try:
            value = node.declare_parameter(spec.name, default, _descriptor(spec)).value
        except (ParameterException, TypeError, ValueError) as exc:
            raise MvposeError(f"{name}: parameter '{spec.name}' ({spec.kind}): {exc}") from exc
        values[spec.name] = validate(spec, _plain(spec, value), name)
    return values


def _plain(spec: ParamSpec, value):
    """Rclpy's value as a plain Python value: arrays as lists, an unset typed list as []."""
    if not _KINDS[spec.kind][1]:
        return value
    return [] if value is None else list(value)


def reject_invalid_updates(node, specs: Sequence[ParamSpec], on_change=None) -> None:
    """Validate runtime ``set_parameters`` calls against ``specs``; call ``on_change(dict)`` when accepted."""
    from rcl_interfaces.msg import SetParametersResult

    by_name = {spec.name: spec for spec in specs}

    def callback(parameters) -> SetParametersResult:
        changed = {}
        try:
            for parameter in parameters:
                spec = by_name.get(parameter.name)
                if spec is not None:
                    value = parameter.value
                    changed[spec.name] = validate(spec, _plain(spec, value), node.get_name())
        except MvposeError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if on_change is not None and changed:
            on_change(changed)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(callback)
