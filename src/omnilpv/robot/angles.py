"""Headings: wrapping into ``(-pi, pi]``, and the yaw of a quaternion about z and back, as IMUs, ROS messages,
bags and MuJoCo's free joint carry them (one definition for every layer above)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["wrap_angle", "yaw_of", "quaternion_of"]


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles mapped to ``(-pi, pi]``."""
    return -((-np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi)


def yaw_of(x: float, y: float, z: float, w: float) -> float:
    """The heading of a unit quaternion ``(x, y, z, w)`` about z (its yaw), in (-pi, pi]."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_of(yaw: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of a rotation by ``yaw`` about z."""
    return 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)
