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
    "at_least",
    "at_most",
    "box",
    "capped_cone",
    "choose",
    "constant",
    "copysign_scalar",
    "halfspace",
    "intersection",
    "negate_where",
    "select",
    "smooth_union",
    "sphere",
    "subtraction",
    "union",
    "vertical_cylinder",
]


#: Read-only arrays of one value per (value, dtype), sliced to each call's length.
_CONSTANTS: dict = {}
_CONSTANT_LENGTH = 1 << 16
#: Below this many elements the helpers below call NumPy as written (the per-call cost
#: decides there, not the loop).
_SMALL = 2048


def constant(value: float, like: np.ndarray) -> np.ndarray:
    """A read-only array of ``value`` with the dtype and (1-D) shape of ``like``.

    ``np.maximum(a, c)`` against such an array gives the same numbers as against the Python
    scalar, about 3× faster on this NumPy (2.4): the scalar operand's loop is not vectorised
    (17 µs against 5.7 µs on 32 k float32 points).
    """
    key = (float(value), like.dtype.char)
    values = _CONSTANTS.get(key)
    if values is None or values.size < like.size:
        values = np.full(max(_CONSTANT_LENGTH, like.size), value, dtype=like.dtype)
        values.setflags(write=False)
        _CONSTANTS[key] = values
    return values[:like.size]


def at_least(a: np.ndarray, value: float, out=None) -> np.ndarray:
    """``np.maximum(a, value)`` (the same numbers; faster for 1-D ``a``, :func:`constant`)."""
    if a.ndim != 1 or a.size < _SMALL:
        return np.maximum(a, value, out=out)
    return np.maximum(a, constant(value, a), out=out)


def at_most(a: np.ndarray, value: float, out=None) -> np.ndarray:
    """``np.minimum(a, value)`` (the same numbers; faster for 1-D ``a``, :func:`constant`)."""
    if a.ndim != 1 or a.size < _SMALL:
        return np.minimum(a, value, out=out)
    return np.minimum(a, constant(value, a), out=out)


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
    qx, qy, qz = (np.abs(c - o if o else c) for c, o in ((x, cx), (y, cy), (z, cz)))
    qx -= hx
    qy -= hy
    qz -= hz
    inner = np.maximum(qx, qy)
    np.maximum(inner, qz, out=inner)
    at_most(inner, 0.0, out=inner)
    at_least(qx, 0.0, out=qx)
    at_least(qy, 0.0, out=qy)
    at_least(qz, 0.0, out=qz)
    qx *= qx
    qy *= qy
    qz *= qz
    qx += qy
    qx += qz
    outer = np.sqrt(qx, out=qx)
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
    if (radial.ndim == 1 and radial.size >= _SMALL and np.shape(z) == radial.shape
            and z.dtype == radial.dtype
            and all(isinstance(v, float | int) for v in (z0, z1, r0, r1))):
        return _capped_cone_columns(radial, z, float(z0), float(z1), float(r0), float(r1))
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


def _capped_cone_columns(radial, z, z0: float, z1: float, r0: float, r1: float) -> np.ndarray:
    """:func:`capped_cone` for one frustum (scalar parameters) at 1-D columns: the same
    numbers in fewer, vectorised NumPy passes (selects by bits, :func:`choose` and
    :func:`negate_where`, instead of ``np.where``; clamps against :func:`constant` arrays)."""
    half = 0.5 * (z1 - z0)
    q_z = z - 0.5 * (z0 + z1)
    below = q_z < 0
    # Distance to the caps' discs: radius r0 below the middle, r1 above.
    ca_x = radial - (choose(below, r0, r1, radial) if r0 != r1 else r1)
    at_least(ca_x, 0.0, out=ca_x)
    ca_y = np.abs(q_z)
    ca_y -= half
    k2_x = r1 - r0
    k2_y = 2.0 * half
    k2_dot = k2_x * k2_x + k2_y * k2_y
    t = (r1 - radial) * k2_x + (half - q_z) * k2_y
    t /= k2_dot
    at_least(t, 0.0, out=t)
    at_most(t, 1.0, out=t)
    cb_x = (radial - r1) + k2_x * t
    cb_y = (q_z - half) + k2_y * t
    inside = cb_x < 0
    inside &= ca_y < 0
    cb_x *= cb_x
    cb_y *= cb_y
    cb_x += cb_y
    ca_x *= ca_x
    ca_y *= ca_y
    ca_x += ca_y
    distance = np.minimum(ca_x, cb_x, out=cb_x)
    np.sqrt(distance, out=distance)
    return negate_where(distance, inside)


def choose(mask: np.ndarray, if_true: float, if_false: float, like: np.ndarray) -> np.ndarray:
    """``np.where(mask, if_true, if_false)`` for two scalars, in ``like``'s float dtype, by
    selecting bits (branch-free: ``np.where`` and masked copies slow down ~5× on masks
    without long runs)."""
    if like.dtype not in (np.float32, np.float64) or mask.ndim != 1 or mask.size < _SMALL:
        return np.where(mask, if_true, if_false).astype(like.dtype, copy=False)
    return select(mask, constant(if_true, like), constant(if_false, like))


def select(mask: np.ndarray, if_true: np.ndarray, if_false: np.ndarray) -> np.ndarray:
    """``np.where(mask, if_true, if_false)`` for 1-D float arrays of one dtype and shape, by
    selecting bits (branch-free, see :func:`choose`); a new array."""
    dtype = if_true.dtype
    if (mask.ndim != 1 or mask.dtype != np.bool_ or dtype not in (np.float32, np.float64)
            or if_false.dtype != dtype or if_true.shape != mask.shape
            or if_false.shape != mask.shape or mask.size < _SMALL):
        return np.where(mask, if_true, if_false)
    kind = np.uint32 if dtype == np.float32 else np.uint64
    a = np.ascontiguousarray(if_true).view(kind)
    b = np.ascontiguousarray(if_false).view(kind)
    bits = mask.view(np.uint8).astype(kind)
    np.negative(bits, out=bits)
    bits &= np.bitwise_xor(a, b)
    bits ^= b
    return bits.view(dtype)


def copysign_scalar(value: float, signs: np.ndarray) -> np.ndarray:
    """``np.copysign(value, signs)`` for a scalar ``value`` ≥ 0 in the dtype of the 1-D
    float array ``signs`` (by its sign bits; ``np.copysign`` is ~4× slower here)."""
    dtype = signs.dtype
    if (signs.ndim != 1 or dtype not in (np.float32, np.float64) or not value >= 0
            or not signs.flags.c_contiguous or signs.size < _SMALL):
        return np.copysign(dtype.type(value), signs)
    kind = np.uint32 if dtype == np.float32 else np.uint64
    sign_bit = kind(1) << kind(31 if dtype == np.float32 else 63)
    bits = np.bitwise_and(signs.view(kind), sign_bit)
    bits |= np.array([value], dtype=dtype).view(kind)[0]
    return bits.view(dtype)


def negate_where(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``np.where(mask, -values, values)`` in place for a contiguous float32/64 array
    (a flip of the sign bit: the same numbers, ~3× faster than ``np.where``)."""
    if (not values.flags.c_contiguous or values.ndim != 1 or mask.dtype != np.bool_
            or mask.shape != values.shape or values.dtype not in (np.float32, np.float64)
            or values.size < _SMALL):
        return np.where(mask, -values, values)
    bits, shift = ((values.view(np.uint32), 31) if values.dtype == np.float32
                   else (values.view(np.uint64), 63))
    sign = mask.view(np.uint8).astype(bits.dtype)
    sign <<= shift
    bits ^= sign
    return values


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
