"""The parameter machinery under every config section: ``param()``, ``ConfigSection`` and ``ParamSpec``.

Every field carries its description and range in its metadata, so the node declares its ROS parameters from
the sections: one source of truth for names, defaults, descriptions and limits. The sections live next to the
code they configure (``core/config.py``, ``predictor/config.py``, ``hierarchy/config.py``, ``node_config.py``)
and import only this module; ``gem_occ_ros.config.MapperConfig`` composes them.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import yaml

from gem_occ_ros.errors import ConfigError

__all__ = ["ConfigSection", "ParamSpec", "load_ros_params", "param"]

T = TypeVar("T", bound="ConfigSection")


def param(
    default: Any,
    description: str,
    *,
    min: float | None = None,
    max: float | None = None,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """Declare a config field with a description and an optional range or choice set."""
    meta = {"description": description, "min": min, "max": max, "choices": choices}
    if isinstance(default, (list, dict)):
        container: list[Any] | dict[Any, Any] = default

        def fresh_copy() -> list[Any] | dict[Any, Any]:
            # Each instance gets its own container of the default's type, so no two configs share one.
            return type(container)(container)

        return field(default_factory=fresh_copy, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class ParamSpec:
    """One leaf parameter: dotted name, value, Python type, description and limits."""

    name: str
    value: Any
    type: type
    description: str
    min: float | None
    max: float | None
    choices: tuple[str, ...] | None


def _check_value(key: str, value: Any, typ: Any, meta: Mapping[str, Any]) -> Any:
    origin = typing.get_origin(typ)
    if origin is list:
        (item_type,) = typing.get_args(typ)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list of {item_type.__name__}, got {value!r}")
        return [_check_value(f"{key}[{i}]", v, item_type, meta) for i, v in enumerate(value)]
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
    elif typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        value = float(value)
        if value != value:  # NaN
            raise ConfigError(f"{key}: must not be NaN")
    elif typ is str and not isinstance(value, str):
        raise ConfigError(f"{key}: expected a string, got {value!r}")
    lo, hi, choices = meta.get("min"), meta.get("max"), meta.get("choices")
    if lo is not None and value < lo:
        raise ConfigError(f"{key}: {value} is below the minimum {lo}")
    if hi is not None and value > hi:
        raise ConfigError(f"{key}: {value} is above the maximum {hi}")
    if choices is not None and value not in choices:
        raise ConfigError(f"{key}: {value!r} is not one of {', '.join(choices)}")
    return value


class ConfigSection:
    """Base of the config dataclasses: validation from nested dicts, flattening to ROS parameters.

    A section lists in ``RETIRED`` the keys it no longer has, each with the reason: a parameters file that sets
    one is refused with that reason, and a stored configuration (a map file written before) that has one loads
    without it.
    """

    RETIRED: ClassVar[dict[str, str]] = {}

    if TYPE_CHECKING:
        # Every section is a dataclass: this tells the type checker so, as ``dataclasses.fields`` requires.
        __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]

    @classmethod
    def _hints(cls) -> dict[str, Any]:
        return typing.get_type_hints(cls)

    @classmethod
    def from_dict(cls: type[T], data: Mapping[str, Any] | None, *, prefix: str = "", stored: bool = False) -> T:
        """Build from a (nested) dict; unknown keys and bad values raise ConfigError naming the dotted key.

        Args:
            data: The values, nested by section.
            prefix: Dotted name of this section (for messages).
            stored: The values come from a file this package wrote (a map): retired keys are dropped instead of
                refused.
        """
        data = dict(data or {})
        for name in sorted(set(data) & set(cls.RETIRED)):
            if not stored:
                raise ConfigError(f"{prefix}{name}: this parameter was removed ({cls.RETIRED[name]}); delete it")
            del data[name]
        hints = cls._hints()
        kwargs: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            key = f"{prefix}{f.name}"
            typ = hints[f.name]
            if isinstance(typ, type) and issubclass(typ, ConfigSection):
                sub = data.pop(f.name, None)
                if sub is not None and not isinstance(sub, Mapping):
                    raise ConfigError(f"{key}: expected a section (mapping), got {sub!r}")
                kwargs[f.name] = typ.from_dict(sub, prefix=f"{key}.", stored=stored)
            elif f.name in data:
                kwargs[f.name] = _check_value(key, data.pop(f.name), typ, f.metadata)
        if data:
            names = ", ".join(f"{prefix}{k}" for k in sorted(data))
            raise ConfigError(f"unknown configuration key(s): {names}")
        obj = cls(**kwargs)
        obj.validate(prefix=prefix)
        return obj

    def validate(self, *, prefix: str = "") -> None:
        """Cross-field checks; override in sections. Raise ConfigError naming the key."""

    def to_dict(self) -> dict[str, Any]:
        """Nested plain dict (YAML/JSON-serializable)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.to_dict() if isinstance(v, ConfigSection) else (list(v) if isinstance(v, list) else v)
        return out

    def iter_parameters(self, *, prefix: str = "") -> Iterator[ParamSpec]:
        """Yield every leaf as a ParamSpec with its dotted ROS parameter name."""
        hints = self._hints()
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, ConfigSection):
                yield from v.iter_parameters(prefix=f"{prefix}{f.name}.")
                continue
            yield ParamSpec(
                name=f"{prefix}{f.name}",
                value=v,
                type=hints[f.name],
                description=f.metadata.get("description", ""),
                min=f.metadata.get("min"),
                max=f.metadata.get("max"),
                choices=f.metadata.get("choices"),
            )

    @classmethod
    def from_flat(cls: type[T], flat: Mapping[str, Any]) -> T:
        """Build from dotted names (``{"mapper.tau_m": 9.0}``), as ROS parameters come."""
        nested: dict[str, Any] = {}
        for name, value in flat.items():
            node = nested
            *parents, leaf = name.split(".")
            for p in parents:
                node = node.setdefault(p, {})
            node[leaf] = value
        return cls.from_dict(nested)


def load_ros_params(path: Path, node_name: str) -> dict[str, Any]:
    """The ``ros__parameters`` of ``node_name`` (or ``/node_name``, ``/**``) in a ROS 2 parameters file."""
    try:
        doc = yaml.safe_load(path.read_text())
    except FileNotFoundError as exc:
        raise ConfigError(f"{path}: configuration file not found") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from exc
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{path}: expected '{node_name}: ros__parameters: ...' at the top")
    for key in (node_name, f"/{node_name}", "/**"):
        section = doc.get(key)
        if isinstance(section, Mapping) and "ros__parameters" in section:
            params = section["ros__parameters"]
            if not isinstance(params, Mapping):
                raise ConfigError(f"{path}: {key}.ros__parameters must be a mapping")
            return dict(params)
    raise ConfigError(f"{path}: no '{node_name}: ros__parameters:' section")
