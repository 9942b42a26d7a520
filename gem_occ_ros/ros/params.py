"""ROS 2 parameters of ``gem_occ_node``, declared from the config dataclasses (one source of truth).

Every leaf of :class:`~gem_occ_ros.config.MapperConfig` becomes a read-only parameter with its
description and range; the values (defaults, ``--params-file``, ``-p``) are read back and validated by
``MapperConfig.from_flat``. Any problem raises ConfigError naming the parameter, before the node creates
a single topic.
"""

from __future__ import annotations

import math
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from gem_occ_ros.config import MapperConfig, ParamSpec
from gem_occ_ros.errors import ConfigError

__all__ = ["declare_config", "descriptor_for"]

_INT64_MAX = 2**63 - 1
_TYPES: dict[Any, int] = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
    list[str]: ParameterType.PARAMETER_STRING_ARRAY,
    list[int]: ParameterType.PARAMETER_INTEGER_ARRAY,
    list[float]: ParameterType.PARAMETER_DOUBLE_ARRAY,
    list[bool]: ParameterType.PARAMETER_BOOL_ARRAY,
}
# Parameters every rclpy node declares itself.
_BUILTIN = {"use_sim_time", "start_type_description_service"}


def descriptor_for(spec: ParamSpec) -> ParameterDescriptor:
    """A read-only ParameterDescriptor with the spec's type, description and range."""
    if spec.type not in _TYPES:
        raise ConfigError(f"{spec.name}: type {spec.type} has no ROS parameter type")
    d = ParameterDescriptor(name=spec.name, type=_TYPES[spec.type], description=spec.description, read_only=True)
    if spec.choices:
        d.additional_constraints = f"one of: {', '.join(spec.choices)}"
    if spec.type is float and (spec.min is not None or spec.max is not None):
        lo = -math.inf if spec.min is None else float(spec.min)
        hi = math.inf if spec.max is None else float(spec.max)
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    elif spec.type is int and (spec.min is not None or spec.max is not None):
        lo = -_INT64_MAX - 1 if spec.min is None else int(spec.min)
        hi = _INT64_MAX if spec.max is None else int(spec.max)
        d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    return d


def _coerce_override(node: Node, spec: ParamSpec) -> None:
    # YAML ``rate: 1`` is an INTEGER to rcl, which a DOUBLE parameter refuses; accept it as 1.0, as users expect.
    overrides = getattr(node, "_parameter_overrides", None)
    if not isinstance(overrides, dict) or spec.name not in overrides:
        return
    p = overrides[spec.name]
    if spec.type is float and p.type_ == Parameter.Type.INTEGER:
        overrides[spec.name] = Parameter(spec.name, Parameter.Type.DOUBLE, float(p.value))
    elif spec.type == list[float] and p.type_ == Parameter.Type.INTEGER_ARRAY:
        overrides[spec.name] = Parameter(spec.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in p.value])


def _type_name(value: Any) -> str:
    return type(value).__name__


def declare_config(node: Node, *, defaults: MapperConfig | None = None) -> MapperConfig:
    """Declare every config leaf on ``node``, read the values back and validate them.

    Raises:
        ConfigError: a value of the wrong type, out of range, not one of the choices, failing a cross-field
            check, or a parameter in the file that the node does not have; the message names the parameter.
    """
    defaults = defaults or MapperConfig()
    flat: dict[str, Any] = {}
    for spec in defaults.iter_parameters():
        _coerce_override(node, spec)
        try:
            p = node.declare_parameter(spec.name, spec.value, descriptor_for(spec))
        except InvalidParameterTypeException as exc:
            raise ConfigError(f"parameter {spec.name}: wrong type ({exc}); expected {spec.type}") from exc
        except InvalidParameterValueException as exc:
            raise ConfigError(f"parameter {spec.name}: {exc}") from exc
        except ParameterException as exc:
            raise ConfigError(f"parameter {spec.name}: {exc}") from exc
        value = p.value
        if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
            value = list(value)
        flat[spec.name] = value
    unknown = sorted(set(getattr(node, "_parameter_overrides", {})) - set(flat) - _BUILTIN)
    unknown = [n for n in unknown if not n.startswith("qos_overrides.")]
    if unknown:
        raise ConfigError(f"unknown parameter(s): {', '.join(unknown)} (a typo in the parameters file?)")
    try:
        return MapperConfig.from_flat(flat)
    except ConfigError as exc:
        raise ConfigError(f"parameter {exc}") from exc
