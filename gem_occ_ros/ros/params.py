"""ROS 2 parameters of ``gem_occ_node``, declared from the config dataclasses (one source of truth).

Every leaf of :class:`~gem_occ_ros.config.MapperConfig` becomes a parameter with its description and
range; the values (defaults, ``--params-file``, ``-p``) are read back and validated by
``MapperConfig.from_flat``. Any problem raises ConfigError naming the parameter, before the node creates
a single topic.

The parameters in :data:`RUNTIME_PARAMETERS` may change while the node runs (``ros2 param set``):
:func:`check_changes` validates a change with the configuration's own rules. Every other parameter is
read-only, its descriptor saying why.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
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

__all__ = ["RUNTIME_PARAMETERS", "check_changes", "declare_config", "descriptor_for", "read_only_reason"]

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

RUNTIME_PARAMETERS = frozenset(
    {
        "publish_rate",
        "node.publish_scope",
        "node.local_radius",
        "node.publish_resolution",
        "node.grid_scope",
        "node.grid_period",
        "node.grid_resolution",
        "node.grid_min_z",
        "node.grid_max_z",
        "node.queue_policy",
    }
)
"""Parameters that may change at run time: the outputs read them at every publish (the rate sets the publish
timer), the queue reads its policy at every frame; nothing is built from them at start."""

_RESTART = "restart the node to change it"
# (name prefixes, why they are read-only); the first match names the reason, the last entry matches all.
_READ_ONLY = (
    (("mapper.", "hierarchy."), "the memory is built from it at start"),
    (("predictor.",), "the predictor is loaded from it at start"),
    (
        ("cameras", "pose_source", "node.image_transport", "node.depth_transport", "node.input_"),
        "the subscriptions are made from it at start",
    ),
    (("node.sync_", "node.optional_timeout", "node.stream_idle", "node.camera_info", "node.max_pending"),
     "the stream synchronizer is made from it at start"),
    (("",), "the node is set up from it at start"),
)  # fmt: skip


def read_only_reason(name: str) -> str:
    """Why parameter ``name`` only takes effect at start (the text of its descriptor)."""
    reason = next(why for prefixes, why in _READ_ONLY if name.startswith(prefixes))
    return f"read-only: {reason}; {_RESTART}"


def descriptor_for(spec: ParamSpec) -> ParameterDescriptor:
    """A ParameterDescriptor with the spec's type, description and range; read-only (saying why) unless the
    parameter is one of :data:`RUNTIME_PARAMETERS`."""
    if spec.type not in _TYPES:
        raise ConfigError(f"{spec.name}: type {spec.type} has no ROS parameter type")
    runtime = spec.name in RUNTIME_PARAMETERS
    d = ParameterDescriptor(name=spec.name, type=_TYPES[spec.type], description=spec.description, read_only=not runtime)
    constraints = [f"one of: {', '.join(spec.choices)}"] if spec.choices else []
    constraints.append("can change at run time" if runtime else read_only_reason(spec.name))
    d.additional_constraints = "; ".join(constraints)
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
        flat[spec.name] = _value(p.value)
    unknown = sorted(set(getattr(node, "_parameter_overrides", {})) - set(flat) - _BUILTIN)
    unknown = [n for n in unknown if not n.startswith("qos_overrides.")]
    if unknown:
        raise ConfigError(f"unknown parameter(s): {', '.join(unknown)} (a typo in the parameters file?)")
    try:
        return MapperConfig.from_flat(flat)
    except ConfigError as exc:
        raise ConfigError(f"parameter {exc}") from exc


def _value(value: Any) -> Any:
    # rclpy hands array parameters over as array.array or tuples; the configuration checks plain lists.
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        return list(value)
    return value


def _leaf(config: MapperConfig, name: str) -> Any:
    *parents, leaf = name.split(".")
    section: Any = config
    for p in parents:
        section = getattr(section, p)
    return getattr(section, leaf)


def check_changes(config: MapperConfig, parameters: Sequence[Parameter]) -> dict[str, Any]:
    """The changes ``parameters`` make to ``config`` (dotted name -> value), checked by the configuration's rules.

    Parameters the configuration does not have (rclpy's ``use_sim_time`` ...) are left out: they are not ours
    to refuse. The values come back as the configuration holds them (an integer given for a float is a float).

    Raises:
        ConfigError: a read-only parameter, or a value the configuration refuses (out of range, not one of the
            choices, a band whose top is not above its bottom); the message names the parameter.
    """
    flat = {spec.name: spec.value for spec in config.iter_parameters()}
    changes: dict[str, Any] = {}
    for p in parameters:
        if p.name not in flat:
            continue
        if p.name not in RUNTIME_PARAMETERS:
            raise ConfigError(f"{p.name}: {read_only_reason(p.name)}")
        changes[p.name] = _value(p.value)
    if not changes:
        return changes
    updated = MapperConfig.from_flat(flat | changes)
    return {name: _leaf(updated, name) for name in changes}
