"""The renderer's faster NumPy forms give the very numbers of the forms they replace
(bit for bit): clamps against constant arrays, branch-free selects, the one-frustum capped
cone, paired noise gathers, the float periodic index, and shadow rays marched in blocks."""

import numpy as np
import pytest

from semrecon.sem import shadow
from semrecon.sem.specimens import get_specimen, sdf
from semrecon.sem.specimens.texture import PeriodicNoise, _periodic_index


def _same(a, b) -> bool:
    """Equal dtype, shape and bits (NaN payloads aside: NaN where NaN)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    nan = np.isnan(a)
    return bool(np.array_equal(nan, np.isnan(b))
                and np.array_equal(a[~nan].view(np.uint8), b[~nan].view(np.uint8)))


def _columns(rng, n, dtype):
    values = rng.normal(0, 3, n).astype(dtype)
    values[:: 97] = np.nan
    values[1:: 89] = np.inf
    values[2:: 83] = -np.inf
    values[3:: 79] = 0.0
    values[4:: 73] = -0.0
    return values


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("n", [100, 5000])  # below and above the helpers' small-array cut
def test_helpers_give_numpys_numbers(dtype, n):
    rng = np.random.default_rng(1)
    a, b = _columns(rng, n, dtype), _columns(rng, n, dtype)[::-1].copy()
    mask = rng.uniform(size=n) < 0.5
    for value in (0.0, 1.0, -2.5, 1e-3):
        assert _same(sdf.at_least(a, value), np.maximum(a, value))
        assert _same(sdf.at_most(a, value), np.minimum(a, value))
        out = a.copy()
        sdf.at_least(out, value, out=out)
        assert _same(out, np.maximum(a, value))
    assert _same(sdf.select(mask, a, b), np.where(mask, a, b))
    assert _same(sdf.choose(mask, 5.35, -4.0, a), np.where(mask, 5.35, -4.0).astype(dtype))
    assert _same(sdf.copysign_scalar(0.17, a), np.copysign(dtype(0.17), a))
    assert _same(sdf.negate_where(np.abs(a), mask), np.where(mask, -np.abs(a), np.abs(a)))
    assert _same(sdf.constant(2.0, a), np.full(n, 2.0, dtype=dtype))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_one_frustum_capped_cone_equals_the_general_form(dtype):
    rng = np.random.default_rng(2)
    radial = rng.uniform(0, 20, 40000).astype(dtype)
    z = rng.uniform(-3, 24, 40000).astype(dtype)
    for frustum in [(-1.0, 19.0, 5.35, 4.0), (-1.0, 19.0, 5.0, 5.0), (0.0, 3.0, 1.0, 2.0)]:
        fast = sdf.capped_cone(radial, z, *frustum)  # scalar parameters, 1-D columns
        general = sdf.capped_cone(radial[:, None], z[:, None], *frustum)[:, 0]
        assert _same(fast, general)
    box = sdf.box(radial, z, radial[::-1].copy(), (0.5, 0.0, -5.0), (3.0, 4.0, 5.0), 0.3)
    reference = sdf.box(radial[:, None], z[:, None], radial[::-1, None], (0.5, 0.0, -5.0),
                        (3.0, 4.0, 5.0), 0.3)[:, 0]
    assert _same(box, reference)


def _eight_gathers(noise, x, y, z):
    """The trilinear sample as written before the paired gathers (one per corner)."""
    dtype, mask, stride = x.dtype, noise.size - 1, noise.size + 1
    weights, index = [], None
    for column, cell, step in zip((x, y, z), noise.cell_um, (stride * stride, stride, 1),
                                  strict=True):
        scaled = column * dtype.type(1.0 / cell)
        floor = np.floor(scaled)
        weights.append((scaled - floor).astype(dtype, copy=False))
        cell_index = floor.astype(np.int32) & mask
        cell_index *= step
        index = cell_index if index is None else index + cell_index
    wx, wy, wz = weights
    flat, s1, s2 = noise._flat, stride, stride * stride
    c00 = np.take(flat, index)
    c00 += (np.take(flat, index + 1) - c00) * wz
    c01 = np.take(flat, index + s1)
    c01 += (np.take(flat, index + s1 + 1) - c01) * wz
    c10 = np.take(flat, index + s2)
    c10 += (np.take(flat, index + s2 + 1) - c10) * wz
    c11 = np.take(flat, index + s2 + s1)
    c11 += (np.take(flat, index + s2 + s1 + 1) - c11) * wz
    c00 += (c01 - c00) * wy
    c10 += (c11 - c10) * wy
    c00 += (c10 - c00) * wx
    return c00.astype(dtype, copy=False)


def test_paired_noise_gathers_equal_eight_gathers():
    noise = PeriodicNoise(5, (1.0, 6.0, 1.0))
    rng = np.random.default_rng(3)
    x, y, z = (rng.uniform(-300, 300, 50000).astype(np.float32) for _ in range(3))
    assert _same(noise(x, y, z), _eight_gathers(noise, x, y, z))


def test_periodic_index_equals_integer_modulo():
    rng = np.random.default_rng(4)
    for count in (1, 7, 777, 4096):
        floor = np.floor(rng.uniform(-1e6, 1e6, 100000)).astype(np.float32)
        floor[:5] = [-count, count, 0, -1, count - 1]
        assert np.array_equal(_periodic_index(floor, count),
                              np.mod(floor.astype(np.int64), count))


def test_shadow_blocks_equal_one_pass(monkeypatch):
    specimen = get_specimen("pillars")
    rng = np.random.default_rng(5)
    points = np.column_stack([rng.uniform(-60, 60, 3000), rng.uniform(-50, 50, 3000),
                              np.zeros(3000)])
    normals = np.tile([0.0, 0.0, 1.0], (3000, 1))
    light = np.array([0.579, 0.579, 0.574])
    light /= np.linalg.norm(light)
    arguments = dict(penumbra_deg=5.0, bias_um=0.1, max_steps=32)
    whole = shadow.soft_shadow(specimen.shape_sdf, points, normals, light,
                               specimen.bounds_um, **arguments)
    monkeypatch.setattr(shadow, "SHADOW_BLOCK_RAYS", 256)
    blocks = shadow.soft_shadow(specimen.shape_sdf, points, normals, light,
                                specimen.bounds_um, **arguments)
    assert _same(whole, blocks)
    assert 0.05 < np.mean(whole < 0.999) < 0.95  # some shadowed, some not


def test_local_slope_bounds_reuse_the_sampled_cells():
    """After a sample at the same arrays the bounds reuse its cells: the same numbers as
    computed afresh (and with one gather of the three tables)."""
    noise = PeriodicNoise(7, (1.0, 6.0, 1.0))
    rng = np.random.default_rng(6)
    x, y, z = (rng.uniform(-100, 100, 20000).astype(np.float32) for _ in range(3))
    extent = [rng.uniform(0, 1.5, 20000).astype(np.float32) for _ in range(3)]
    fresh = noise.local_axis_gradient_bounds(x.copy(), y.copy(), z.copy(), extent)
    noise(x, y, z)
    reused = noise.local_axis_gradient_bounds(x, y, z, extent)
    tables = noise._local
    for axis in range(3):
        assert _same(fresh[axis], reused[axis])
        short = extent[axis] <= np.float32(
            (noise.LOCAL_REACH_CELLS - 0.01) * noise.cell_um[axis])
        cells = [np.floor(c * np.float32(1.0 / h)).astype(np.int32) & (noise.size - 1)
                 for c, h in zip((x, y, z), noise.cell_um, strict=True)]
        half = noise.size // 2
        index = ((cells[0] >> 1) * half + (cells[1] >> 1)) * half + (cells[2] >> 1)
        expected = np.where(short, tables[axis][index],
                            np.float32(noise.axis_gradient_bounds[axis]))
        assert _same(reused[axis], expected)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_pillars_shape_sdf_equals_the_union_of_its_parts(dtype):
    """The shortcut (the frustum only where it may be nearer than the substrate) gives the
    union's numbers: at random points, near the substrate, beside and above the pillars."""
    specimen = get_specimen("pillars")
    rng = np.random.default_rng(7)
    n = 200000
    points = np.column_stack([rng.uniform(-160, 160, n), rng.uniform(-140, 140, n),
                              rng.uniform(-12, 30, n)])
    points[: n // 3, 2] = rng.normal(0, 0.8, n // 3)  # around the substrate's top
    pitch = specimen.pitch_um
    column = rng.integers(0, specimen.columns, n // 3) - 0.5 * (specimen.columns - 1)
    angle = rng.uniform(0, 2 * np.pi, n // 3)
    radius = specimen._cone[0] + rng.normal(0, 1.0, n // 3)  # around the pillars' walls
    points[n // 3: 2 * (n // 3), 0] = column * pitch + radius * np.cos(angle)
    points[n // 3: 2 * (n // 3), 1] = 0.5 * pitch + radius * np.sin(angle)
    points = points.astype(dtype)
    union = np.minimum(*specimen.part_sdfs(points[:, 0], points[:, 1], points[:, 2]))
    assert _same(specimen.shape_sdf(points), union)
