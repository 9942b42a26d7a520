"""Unit constants shared by every module (one home)."""

from __future__ import annotations

__all__ = ["NS_PER_S"]

NS_PER_S = 1_000_000_000
"""Nanoseconds per second: ROS stamps and bag log times are integer nanoseconds."""
