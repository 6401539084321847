"""Segment tracing (Galin et al. 2020): directional bounds along rays, and the surfaces found
with them against plain sphere tracing and analytic answers."""

import numpy as np
import pytest

from semrecon.core import CentralCamera
from semrecon.geometry import generate_rays, linear_series_pose, project_points
from semrecon.sem import SemSettings, render_view
from semrecon.sem.render import trace_primary_rays
from semrecon.sem.scene import float32_sdf, float32_segment_sdf
from semrecon.sem.specimens import get_specimen
from semrecon.sem.specimens.texture import PeriodicNoise
from tests.sem.test_render import _brute_force_depth

QUIET = SemSettings(frames=1, amplifier_sigma=0.0, blur_sigma_px=0.0)


def test_axis_gradient_bounds_hold_for_the_trilinear_noise():
    """|∂n/∂x_k| of the interpolated field never exceeds G_k (finite differences along each
    axis at random points), and the G_k are no looser than the isotropic bound allows."""
    noise = PeriodicNoise(3, (1.0, 6.0, 1.0))
    rng = np.random.default_rng(0)
    points = rng.uniform(-20, 20, size=(20000, 3))
    h = 1e-4
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = h
        ahead, behind = points + step, points - step
        slope = np.abs(noise(*ahead.T) - noise(*behind.T)) / (2 * h)
        assert slope.max() <= noise.axis_gradient_bounds[axis] * (1 + 1e-6)
        assert slope.max() > 0.5 * noise.axis_gradient_bounds[axis]  # the bound is tight
    assert np.linalg.norm(noise.axis_gradient_bounds) >= noise.gradient_bound * (1 - 1e-9)
    assert noise.axis_gradient_bounds[1] < 0.3 * noise.axis_gradient_bounds[0]  # along y: long
    # local bounds over the cells a short segment may cross: hold all along it, tighter
    reach = noise.LOCAL_REACH_CELLS * noise.cell_um
    direction = rng.normal(size=(len(points), 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    length = np.min(reach / np.maximum(np.abs(direction), 1e-9), axis=1) * rng.uniform(
        0, 1, len(points))
    local = noise.local_axis_gradient_bounds(*points.T, list((length[:, None]
                                                              * np.abs(direction)).T))
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = h
        worst = np.zeros(len(points))
        for fraction in np.linspace(0, 1, 9):
            at = points + (fraction * length)[:, None] * direction
            slope = np.abs(noise(*(at + step).T) - noise(*(at - step).T)) / (2 * h)
            worst = np.maximum(worst, slope)
        assert np.all(worst <= local[axis] * (1 + 1e-5) + 1e-6)
        assert np.median(local[axis]) < 0.7 * noise.axis_gradient_bounds[axis]


def _segments_beside_walls(name: str, rng, count: int):
    """Rays that graze the specimen's walls: near-vertical beside the pillars, across the
    nanotube near its silhouette (perpendicular to its axis y)."""
    if name == "pillars":
        angle = rng.uniform(0, 2 * np.pi, count)
        rho = rng.uniform(5.9, 6.6, count)
        centre = np.array([0.0, -16.0])  # a pillar of the default 5 × 4 array
        start = np.stack([centre[0] + rho * np.cos(angle), centre[1] + rho * np.sin(angle),
                          rng.uniform(0.5, 20.5, count)], axis=1)
        direction = np.stack([rng.normal(0, 0.01, count), rng.normal(0, 0.01, count),
                              -np.ones(count)], axis=1)
    else:
        angle = rng.uniform(0, 2 * np.pi, count)
        rho = rng.uniform(29.9, 30.6, count)
        start = np.stack([rho * np.cos(angle), rng.uniform(-12, 60, count),
                          rho * np.sin(angle)], axis=1)
        tangent = np.stack([-np.sin(angle), rng.normal(0, 0.05, count), np.cos(angle)], axis=1)
        direction = tangent + rng.normal(0, 0.05, (count, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return start, direction


def _certified_free_distances(specimen, start, direction, span, samples: int):
    """Segment tracing's ``(values, free, outside)`` on the given segments, checked: the
    values are the SDF's, the free distance never exceeds the span, and the textured SDF
    stays positive on ``samples`` points along [0, free) of every segment that starts outside."""
    values, free = specimen.segment_sdf(start.astype(np.float32), direction.astype(np.float32),
                                        span.astype(np.float32))
    assert np.array_equal(values, specimen.sdf(start.astype(np.float32)))
    outside = values > 0
    assert np.all(free[outside] <= span[outside] * (1 + 1e-6))
    fractions = np.linspace(0, 1, samples, endpoint=False)
    points = start[:, None] + (free[:, None] * fractions)[..., None] * direction[:, None]
    inner = specimen.sdf(points.reshape(-1, 3).astype(np.float32)).reshape(points.shape[:2])
    assert np.all(inner[outside] > -1e-6)
    return values, free, outside


@pytest.mark.parametrize("name", ["pillars", "nanotube"])
def test_free_distance_along_a_ray_holds_no_surface(name):
    """The certified free distance of segment tracing: the textured SDF stays positive on a
    dense sampling of [0, free) along rays grazing the walls (where the directional bound is
    far below the isotropic one), and the SDF values are those of ``sdf``."""
    specimen = get_specimen(name)
    rng = np.random.default_rng(1)
    start, direction = _segments_beside_walls(name, rng, 3000)
    span = rng.uniform(0.05, 6.0, len(start))
    values, free, outside = _certified_free_distances(specimen, start, direction, span, 400)
    # faster than plain sphere tracing where the rays graze the walls
    plain = values[outside] / specimen.lipschitz
    assert np.median(free[outside] / np.minimum(plain, span[outside])) > 2.0


def _vertical_traces(specimen, origins_nm, tolerance_um: float):
    """Rays straight down (−z) from ``origins_nm`` (N, 3), traced by plain sphere tracing and
    by segment tracing: the two ``trace_primary_rays`` results."""
    count = len(origins_nm)
    grid = origins_nm.reshape(count, 1, 3), np.tile([0.0, 0.0, -1.0], (count, 1, 1))
    bounds_nm = specimen.bounds_um * 1e3
    sdf = float32_sdf(specimen.sdf)
    plain = trace_primary_rays(sdf, *grid, bounds_nm, tolerance_um=tolerance_um, tile=1)
    segment = trace_primary_rays(sdf, *grid, bounds_nm, tolerance_um=tolerance_um, tile=1,
                                 segment_sdf=float32_segment_sdf(specimen.segment_sdf))
    return plain, segment


def test_segment_tracing_meets_the_analytic_wall_of_an_untextured_pillar():
    """Vertical rays beside an untextured pillar's tapered wall (1°, seen edge-on from
    above): the depth of segment tracing is that of plain sphere tracing to far below a
    pixel, and the hits lie on the analytic frustum (radius at height z), with fewer SDF
    evaluations."""
    pillars = get_specimen("pillars", texture=0.0)
    rho = np.linspace(6.01, 6.32, 64)  # beside the wall (foot radius 6.33 µm at z = 0)
    origins_nm = np.stack([rho, np.full(64, -16.0), np.full(64, 30.0)], axis=1) * 1e3
    plain, segment = _vertical_traces(pillars, origins_nm, tolerance_um=0.01)
    assert plain.hit.all() and segment.hit.all()
    assert np.max(np.abs(plain.t_nm - segment.t_nm)) < 1.0  # nm (a pixel is ~200 nm)
    z_hit = 30.0 - segment.t_nm / 1e3
    # the core frustum (radius 5.35 µm at z = −1 µm to 5 µm at 19 µm) grown by the 1-µm
    # rounding: at height z the wall is 1/cos(taper) outside the core's radius
    widening = 20.0 * np.tan(np.radians(1.0))  # foot − top (20 µm tall, 1° taper)
    taper = np.arctan(widening / 20.0)
    core = 5.0 + widening - (z_hit + 1.0) * np.tan(taper)
    radius = core + 1.0 / np.cos(taper)
    side = z_hit < 19.0  # below the rounding of the top edge
    assert side.sum() > 40
    assert np.max(np.abs(radius[side] - rho[side])) < 2e-4  # µm
    assert segment.sdf_evaluations < 0.5 * plain.sdf_evaluations


def test_segment_traced_pillar_edge_meets_what_a_fine_plain_tracer_meets():
    """The rim of a textured pillar under bench_epi's central camera: walls seen edge-on,
    rays grazing texture bumps for up to 20 µm. Every pixel meets the surface a plain 2-nm
    sphere tracer meets, within a hit tolerance of depth (0.05 px)."""
    pillars = get_specimen("pillars")
    assert pillars.segment_tracing
    camera = CentralCamera.from_pivot_distance(17.8e6, 198.4, 640, 480)
    pose = linear_series_pose(0.0, [1, 0, 0], camera.pivot_distance_nm)
    uv, _ = project_points(camera, pose, np.array([[6.2e3, -16e3, 20e3]]))
    u0, v0 = (int(np.rint(c)) - 6 for c in uv[0])
    roi = (u0, v0, 12, 12)
    view = render_view(pillars, camera, pose, settings=QUIET, rng=0, roi=roi)
    rows, cols = np.mgrid[v0:v0 + 12, u0:u0 + 12]
    origins, directions = generate_rays(camera, pose, np.stack([cols.ravel(), rows.ravel()],
                                                               axis=1).astype(float))
    reference = _brute_force_depth(pillars, origins, directions)
    traced = view.depth_nm.ravel()
    assert np.all(~np.isnan(reference)) and np.all(~np.isnan(traced))
    top = reference < np.nanmin(reference) + 2e3  # pillar top vs wall/substrate below
    assert 10 < top.sum() < 134
    assert np.max(np.abs(traced - reference)) < 0.05 * camera.pixel_size_nm


def _cube_segments(rng, count: int):
    """Near-vertical rays (Ding's camera: within 0.3° of −z) beside the multihole cube's
    outer walls, inside its blind holes, its shaft and across its tunnels' mouths, from
    just below the substrate's top to above the cube."""
    kind = rng.integers(0, 4, count)
    inset = rng.uniform(-0.1, 0.6, count)  # < 0: in the material (the shell, for the holes)
    sign_x, sign_y = rng.choice([-1, 1], count), rng.choice([-1, 1], count)
    x = sign_x * (23.5 + inset)  # outer wall x = ±23.5
    y = rng.uniform(-23.0, 23.0, count)
    holes = kind == 1  # blind hole walls at |x| = 11.75 ± 4.5
    x[holes] = sign_x[holes] * (11.75 - 4.5 + inset[holes])
    y[holes] = sign_y[holes] * rng.uniform(7.5, 16.0, holes.sum())
    shaft = kind == 2  # shaft radius 4 µm
    angle = rng.uniform(0, 2 * np.pi, count)
    x[shaft] = (4.0 - inset[shaft]) * np.cos(angle[shaft])
    y[shaft] = (4.0 - inset[shaft]) * np.sin(angle[shaft])
    mouths = kind == 3  # the x tunnel's side walls at y = ±6 through the outer faces
    x[mouths] = rng.uniform(-26.0, 26.0, mouths.sum())
    y[mouths] = sign_y[mouths] * (6.0 + rng.uniform(-0.6, 0.6, mouths.sum()))
    start = np.stack([x, y, rng.uniform(-0.5, 49.0, count)], axis=1)
    direction = np.stack([rng.normal(0, 0.003, count), rng.normal(0, 0.003, count),
                          -np.ones(count)], axis=1)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return start, direction, kind


def test_multihole_cube_free_distance_holds_no_surface():
    """The cube's directional bound (|u_x| + |u_y| where no z face of the box or a cavity can
    act): the textured SDF stays positive along the certified free distance of rays beside
    every kind of wall, and beside the outer walls the steps are far beyond plain sphere
    tracing's."""
    cube = get_specimen("multihole_cube")
    assert cube.segment_tracing and not cube.segment_tracing_subpixel
    rng = np.random.default_rng(2)
    start, direction, kind = _cube_segments(rng, 4000)
    span = rng.uniform(0.05, 30.0, len(start))
    values, free, outside = _certified_free_distances(cube, start, direction, span, 500)
    for k in range(4):  # every kind of wall is tested
        assert (outside & (kind == k)).sum() > 200
    plain = np.minimum(values / cube.lipschitz, span)
    beside = outside & (kind == 0)
    assert np.median(free[beside] / plain[beside]) > 2.0


@pytest.mark.parametrize("where", ["outer edge", "hole wall", "shaft"])
def test_segment_tracing_meets_the_analytic_untextured_cube(where):
    """Vertical rays across an untextured cube's rounded top edge (r = 0.3 µm) onto the
    substrate, into a blind hole beside its wall, and down the shaft beside its wall into the
    tunnels' crossing: segment tracing meets the analytic surface (top face, rounded edge,
    substrate at z = 0, hole floor at z = 27 µm, tunnel floor at z = 17.5 µm) and the depth
    of plain sphere tracing where that reached the surface, with fewer SDF evaluations."""
    cube = get_specimen("multihole_cube", texture=0.0)
    count = 64
    if where == "outer edge":
        x = np.linspace(23.0, 23.8, count)  # top face to 23.2, rounding to 23.5, then beside
        y = np.full(count, 10.0)
        floor, wall = 0.0, 23.5
    elif where == "hole wall":
        x = np.linspace(7.1, 7.6, count)  # the hole's wall at x = 7.25 (its floor z = 27)
        y = np.full(count, 11.75)
        floor, wall = 27.0, 7.25
    else:
        x = np.linspace(3.503, 4.2, count)  # the shaft's wall at ρ = 4, the tunnels below
        y = np.zeros(count)
        floor, wall = 17.5, 4.0
    origins_nm = np.stack([x, y, np.full(count, 60.0)], axis=1) * 1e3
    plain, segment = _vertical_traces(cube, origins_nm, tolerance_um=0.02)
    assert plain.hit.all() and segment.hit.all()
    # plain sphere tracing agrees wherever it reached the surface: a ray crawling within
    # 1 nm of a wall may spend its 256 steps of one tolerance each before the floor
    reached = np.abs(cube.sdf(plain.points_um)) < 1e-4
    assert np.all(np.abs(x[~reached] - wall) < 0.05)  # those it missed crawled beside it
    assert np.max(np.abs(plain.t_nm - segment.t_nm)[reached]) < 1.0  # nm (a pixel: 397 nm)
    z_hit = 60.0 - segment.t_nm / 1e3
    if where == "outer edge":
        rounding = np.sqrt(np.maximum(0.09 - (x - 23.2) ** 2, 0.0))
        expected = np.where(x <= 23.2, 47.0, np.where(x < 23.5, 46.7 + rounding, floor))
    elif where == "hole wall":
        expected = np.where(x < 7.25, 47.0, floor)
    else:
        expected = np.where(x < 4.0, floor, 47.0)
    assert np.max(np.abs(z_hit - expected)) < 2e-4  # µm
    assert ((z_hit - floor) < 1).sum() > 10
    assert segment.sdf_evaluations < 0.5 * plain.sdf_evaluations


def test_cube_sub_pixel_rays_march_by_plain_sphere_tracing(monkeypatch):
    """The multihole cube's sub-pixel rays (``segment_tracing_subpixel = False``) are shaded
    as with segment tracing switched off, bit for bit; its pixel rays are not."""
    from semrecon.sem.scene import ViewScene

    cube = get_specimen("multihole_cube")
    camera = CentralCamera.from_pivot_distance(26.2e6, 397.0, 640, 480)
    pose = linear_series_pose(0.0, [1, 0, 0], camera.pivot_distance_nm)
    uv, _ = project_points(camera, pose, np.array([[23.5e3, 0.0, 47e3]]))
    u = uv[0, 0] + np.linspace(-1.5, 1.5, 24)  # across the cube's top edge
    origins, directions = generate_rays(camera, pose, np.stack([u, np.full(24, uv[0, 1])],
                                                               axis=1))
    segment_scene = ViewScene(cube, camera, pose, QUIET)
    monkeypatch.setenv("SEMRECON_SEGMENT_TRACING", "0")
    plain_scene = ViewScene(cube, camera, pose, QUIET)
    assert segment_scene.segment_sdf is not None and plain_scene.segment_sdf is None
    sub, reference = (scene.shade(origins, directions, (24, 1), tile=1, banded=False,
                                  subpixel=True) for scene in (segment_scene, plain_scene))
    assert np.array_equal(sub.signal, reference.signal)
    assert np.array_equal(sub.surface_t_nm, reference.surface_t_nm, equal_nan=True)
    assert sub.sdf_evaluations == reference.sdf_evaluations
    pixel = segment_scene.shade(origins, directions, (24, 1), tile=1, banded=False)
    assert pixel.sdf_evaluations != reference.sdf_evaluations
