"""Exception types of gem_occ_ros. Every user-facing failure is one of these, with a message naming the problem."""

from __future__ import annotations

__all__ = ["BusyError", "ConfigError", "DataError", "GemOccError", "InputError", "MapFormatError", "WeightsError"]


class GemOccError(Exception):
    """Base class of all gem_occ_ros errors."""


class ConfigError(GemOccError, ValueError):
    """A configuration value is missing, of the wrong type or out of range; the message names the key."""


class InputError(GemOccError, ValueError):
    """An observation or query is malformed (shapes, dtypes, non-finite poses ...); nothing was changed."""


class MapFormatError(GemOccError):
    """A saved map file is truncated, tampered with, or of an unsupported version."""


class DataError(GemOccError):
    """A dataset / sequence / bag on disk cannot be read as expected."""


class WeightsError(GemOccError):
    """A predictor weights file is missing, of the wrong version, or has the wrong shapes."""


class BusyError(GemOccError):
    """A request was refused because the node is busy with others; calling again later can succeed."""
