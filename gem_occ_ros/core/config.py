"""Configuration of the memory core (section ``mapper``)."""

from __future__ import annotations

from dataclasses import dataclass

from gem_occ_ros.config import ConfigSection, param

__all__ = ["CoreConfig"]


@dataclass
class CoreConfig(ConfigSection):
    """GEM-Occ memory core parameters (paper Appendix B)."""

    max_range: float = param(5.0, "Depth beyond this (m) is invalid", min=0.1, max=100.0)
    pixel_stride: int = param(1, "Use every n-th pixel in u and v", min=1, max=16)
