"""Vectorised signed-distance primitives and operators (µm, negative inside).

Every function takes the point coordinates as separate columns ``x, y, z`` (1-D arrays of
one float dtype): column-wise NumPy arithmetic is several times faster than reductions
over an ``(N, 3)`` array, and the renderer calls these tens of times per pixel. Results keep
the input dtype.

"Exact" below means the true Euclidean distance; "bound" means a lower bound of the distance
outside the solid with gradient norm ≤ 1 (still safe for sphere tracing, and its zero set is
the exact surface). Booleans of exact SDFs are bounds. Formulas follow Inigo Quilez's
catalogue of distance functions (iquilezles.org, "distance functions").
"""

from __future__ import annotations

import numpy as np

from semrecon.core.errors import ShapeError

__all__ = [
    "as_points",
    "box",
    "capped_cone",
    "halfspace",
    "intersection",
    "smooth_union",
    "sphere",
    "subtraction",
    "union",
    "vertical_cylinder",
]


def as_points(points_um) -> np.ndarray:
    """Validate points: an ``(N, 3)`` float32 or float64 array (other dtypes → float64).

    Raises
    ------
    ShapeError
        If the array is not two-dimensional with three columns.
    """
    points = np.asarray(points_um)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ShapeError(f"specimen points must have shape (N, 3), got {points.shape}.")
    if points.dtype not in (np.float32, np.float64):
        points = points.astype(np.float64)
    return points


def sphere(x, y, z, center, radius: float) -> np.ndarray:
    """Exact SDF of a ball of ``radius`` around ``center`` (3 floats)."""
    dx, dy, dz = x - float(center[0]), y - float(center[1]), z - float(center[2])
    return np.sqrt(dx * dx + dy * dy + dz * dz) - float(radius)


def box(x, y, z, center, half_size, rounding: float = 0.0) -> np.ndarray:
    """Exact SDF of an axis-aligned box with edge rounding (radius ``rounding`` ≥ 0).

    ``half_size`` (3 floats) includes the rounding: the box's outer faces stay where they are.
    """
    cx, cy, cz = (float(v) for v in center)  # Python floats keep float32 inputs float32
    hx, hy, hz = (float(v) - rounding for v in half_size)
    qx = np.abs(x - cx) - hx
    qy = np.abs(y - cy) - hy
    qz = np.abs(z - cz) - hz
    inner = np.minimum(np.maximum(np.maximum(qx, qy), qz), 0)
    np.maximum(qx, 0, out=qx)
    np.maximum(qy, 0, out=qy)
    np.maximum(qz, 0, out=qz)
    outer = np.sqrt(qx * qx + qy * qy + qz * qz)
    outer += inner
    if rounding:
        outer -= rounding
    return outer


def vertical_cylinder(x, y, z, cx: float, cy: float, radius: float, z0: float, z1: float,
                      rounding: float = 0.0) -> np.ndarray:
    """Exact SDF of a cylinder with axis ∥ z through (cx, cy), from ``z0`` to ``z1``.

    ``rounding`` rounds both circular edges (the outer dimensions stay the same).
    """
    dx, dy = x - cx, y - cy
    radial = np.sqrt(dx * dx + dy * dy) - (radius - rounding)
    half = 0.5 * (z1 - z0) - rounding
    axial = np.abs(z - 0.5 * (z0 + z1)) - half
    inner = np.minimum(np.maximum(radial, axial), 0)
    np.maximum(radial, 0, out=radial)
    np.maximum(axial, 0, out=axial)
    outer = np.sqrt(radial * radial + axial * axial)
    outer += inner
    if rounding:
        outer -= rounding
    return outer


def capped_cone(radial, z, z0, z1, r0, r1) -> np.ndarray:
    """Exact SDF of a vertical frustum from radius ``r0`` at ``z0`` to ``r1`` at ``z1``.

    ``radial`` is the horizontal distance of each point from the axis. Every argument may be
    an array broadcastable against ``radial`` (one frustum per point or per candidate).
    After Quilez's ``sdCappedCone``, written for the (radial, z) half-plane.
    """
    half = 0.5 * (z1 - z0)
    q_z = z - 0.5 * (z0 + z1)
    # Distance to the caps' discs.
    cap_r = np.where(q_z < 0, r0, r1).astype(radial.dtype, copy=False)
    ca_x = np.maximum(radial - cap_r, 0)
    ca_y = np.abs(q_z) - half
    # Distance to the slanted side segment from (r1, +half) (t = 0) to (r0, -half) (t = 1).
    # (In-place steps and minimum/maximum for np.clip: the same numbers, fewer temporaries.)
    k2_x = r1 - r0
    k2_y = 2.0 * half
    k2_dot = k2_x * k2_x + k2_y * k2_y
    t = (r1 - radial) * k2_x + (half - q_z) * k2_y
    t /= k2_dot
    np.maximum(t, 0.0, out=t)
    np.minimum(t, 1.0, out=t)
    cb_x = (radial - r1) + k2_x * t  # both as large as every argument broadcast: t is
    cb_y = (q_z - half) + k2_y * t
    inside = (cb_x < 0) & (ca_y < 0)
    cb_x *= cb_x
    cb_y *= cb_y
    cb_x += cb_y
    distance = np.minimum(ca_x * ca_x + ca_y * ca_y, cb_x, out=cb_x)
    np.sqrt(distance, out=distance)
    return np.where(inside, -distance, distance)


def halfspace(x, y, z, normal, offset: float) -> np.ndarray:
    """Exact SDF of the half-space ``normal · p ≤ offset`` (``normal`` a unit 3-vector)."""
    nx, ny, nz = (float(v) for v in normal)  # Python floats keep float32 inputs float32
    return x * nx + y * ny + z * nz - float(offset)


def union(*distances: np.ndarray) -> np.ndarray:
    """Union of solids: the minimum of their SDFs (exact outside, a bound inside)."""
    result = distances[0]
    for distance in distances[1:]:
        result = np.minimum(result, distance)
    return result


def intersection(*distances: np.ndarray) -> np.ndarray:
    """Intersection of solids: the maximum of their SDFs (a bound)."""
    result = distances[0]
    for distance in distances[1:]:
        result = np.maximum(result, distance)
    return result


def subtraction(solid: np.ndarray, *cutters: np.ndarray) -> np.ndarray:
    """``solid`` minus the ``cutters``: max(solid, −cutter) (a bound)."""
    result = solid
    for cutter in cutters:
        result = np.maximum(result, -cutter)
    return result


def smooth_union(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Quadratic smooth minimum with blend radius ``k`` (µm): a fillet where solids meet.

    Its gradient is a convex combination of the two gradients, so a union of 1-Lipschitz
    SDFs stays 1-Lipschitz.
    """
    if k <= 0:
        return np.minimum(a, b)
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)
