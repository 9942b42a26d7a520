"""The one exception type raised by msg_adapters."""

from __future__ import annotations

from gem_occ_ros.errors import InputError

__all__ = ["AdapterError"]


class AdapterError(InputError):
    """A ROS message (or array) cannot be converted; ``field`` names the offending field.

    The message reads ``"<field>: <problem>"``, e.g. ``"Image.data: 100 bytes, expected step*height = 120"``.
    """

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f"{field}: {problem}")
        self.field = field
        self.problem = problem
