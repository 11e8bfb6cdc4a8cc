"""Planar rigid transforms (SE(2)) as poses ``(x, y, theta)``.

A pose ``a_from_b`` maps coordinates in frame ``b`` to frame ``a``: ``p_a = R(theta) p_b + t``.
Poses are ``NDArray[np.float64]`` of shape ``(3,)``; point sets are ``(N, 2)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["compose", "invert", "pose", "rotation", "transform_points", "wrap_angle"]

FloatArray = NDArray[np.float64]


def pose(x: float, y: float, theta: float) -> FloatArray:
    """A pose ``(3,)`` with its angle wrapped to ``[-pi, pi)``."""
    return np.array([x, y, wrap_angle(theta)], dtype=np.float64)


def wrap_angle(theta: float | FloatArray) -> float | FloatArray:
    """Angles wrapped to ``[-pi, pi)``; a float for a scalar, else an array of the same shape."""
    wrapped = (np.asarray(theta, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi
    return float(wrapped) if wrapped.ndim == 0 else wrapped


def rotation(theta: float) -> FloatArray:
    """The rotation matrix ``(2, 2)`` of angle ``theta`` (radians, counter-clockwise)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]], dtype=np.float64)


def transform_points(a_from_b: FloatArray, points_in_b: FloatArray) -> FloatArray:
    """Points ``(N, 2)`` in frame ``b`` expressed in frame ``a``: ``(N, 2)``."""
    return points_in_b @ rotation(a_from_b[2]).T + a_from_b[:2]


def compose(a_from_b: FloatArray, b_from_c: FloatArray) -> FloatArray:
    """``a_from_c = a_from_b * b_from_c``, shape ``(3,)``."""
    xy = rotation(a_from_b[2]) @ b_from_c[:2] + a_from_b[:2]
    return np.array([xy[0], xy[1], wrap_angle(a_from_b[2] + b_from_c[2])], dtype=np.float64)


def invert(a_from_b: FloatArray) -> FloatArray:
    """``b_from_a``, shape ``(3,)``."""
    xy = -(rotation(a_from_b[2]).T @ a_from_b[:2])
    return np.array([xy[0], xy[1], wrap_angle(-a_from_b[2])], dtype=np.float64)
