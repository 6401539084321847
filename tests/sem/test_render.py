"""Sphere tracing and projection: analytic silhouettes, depth slopes, exact rays (physics.md §4)."""

import os

import numpy as np
import pytest

from semrecon.core import PAPER_JACOBIAN_PX_PER_NM, AffineCamera, CentralCamera
from semrecon.core.errors import ConfigError
from semrecon.geometry import (
    PAPER_ROTATION_AXIS,
    default_t0_nm,
    generate_rays,
    linear_series_pose,
    project_points,
    rotation_series_pose,
)
from semrecon.sem import SemSettings, render_view
from semrecon.sem.render import trace_primary_rays
from tests.sem.analytic_shapes import BoxSpecimen, SlabSpecimen, SphereSpecimen

#: Geometry-only settings: no noise-relevant work beyond what render_view always does.
QUIET = SemSettings(frames=1, amplifier_sigma=0.0, blur_sigma_px=0.0)


def _top_view(pixel_nm: float, width: int, height: int):
    camera = AffineCamera.from_pixel_size(pixel_nm, width, height)
    return camera, rotation_series_pose(0.0, PAPER_ROTATION_AXIS, default_t0_nm(camera))


def test_affine_sphere_silhouette_has_radius_r_over_pixel_size():
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, 64, 64)
    pose = rotation_series_pose(37.0, PAPER_ROTATION_AXIS, default_t0_nm(camera))
    radius_um = 4.0
    view = render_view(SphereSpecimen(radius_um), camera, pose, settings=QUIET, rng=0)
    radius_px = np.sqrt(view.mask.sum() / np.pi)
    assert radius_px == pytest.approx(radius_um * 1e3 / camera.pixel_size_nm, abs=1.0)


def test_affine_sphere_mask_is_exactly_the_rays_closer_than_r_to_the_centre():
    camera, pose = _top_view(250.0, 48, 40)
    sphere = SphereSpecimen(3.0, centre_um=(0.4, -0.3, 0.0))
    view = render_view(sphere, camera, pose, settings=QUIET, rng=0)
    origins, directions = generate_rays(camera, pose)
    to_centre = sphere.centre_um * 1e3 - origins
    along = np.einsum("ij,ij->i", to_centre, directions)
    miss_nm = np.linalg.norm(to_centre - along[:, None] * directions, axis=1)
    expected = (miss_nm < 3000.0).reshape(view.mask.shape)
    clear = np.abs(miss_nm - 3000.0).reshape(view.mask.shape) > 1.0  # not within 1 nm
    assert np.array_equal(view.mask[clear], expected[clear])


@pytest.mark.parametrize("alpha_deg", [0.0, 20.0, 50.0])
def test_depth_map_of_a_tilted_plane_has_slope_tan_alpha(alpha_deg):
    pixel_nm = 200.0
    camera, pose = _top_view(pixel_nm, 40, 30)
    view = render_view(SlabSpecimen(alpha_deg, half_width_um=50.0), camera, pose,
                       settings=QUIET, rng=0)
    assert view.mask.all()
    rows, cols = np.mgrid[0:30, 0:40]
    # u runs along +x, v along −y (AffineCamera.from_pixel_size)
    design = np.stack([cols.ravel() * pixel_nm, -rows.ravel() * pixel_nm,
                       np.ones(rows.size)], axis=1)
    coefficients, *_ = np.linalg.lstsq(design, view.depth_nm.ravel(), rcond=None)
    # the plane z = −tan α · x lies deeper (larger ray t) as x grows
    assert coefficients[0] == pytest.approx(np.tan(np.deg2rad(alpha_deg)), abs=1e-6)
    assert coefficients[1] == pytest.approx(0.0, abs=1e-6)


def _check_depth_against_projection(specimen, camera, pose, anchor_px=None):
    view = render_view(specimen, camera, pose, anchor_px=anchor_px, settings=QUIET, rng=0)
    rows, cols = np.nonzero(view.mask)
    uv = np.stack([cols, rows], axis=1).astype(float)
    origins, directions = generate_rays(camera, pose, uv, anchor_px=anchor_px)
    points = origins + view.depth_nm[rows, cols, None].astype(np.float64) * directions
    projected, ray_t = project_points(camera, pose, points, anchor_px=anchor_px)
    assert np.max(np.abs(projected - uv)) < 1e-6
    assert np.allclose(ray_t, view.depth_nm[rows, cols], rtol=0, atol=1e-6 * ray_t.max())
    # and the point lies on the surface to far below a pixel
    residual_px = np.abs(specimen.sdf(points / 1e3)) * 1e3 / camera.pixel_size_nm
    assert residual_px.max() < 1e-3
    return view


def test_truth_depth_agrees_with_project_points_affine():
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, 50, 40)
    pose = rotation_series_pose(123.0, PAPER_ROTATION_AXIS, default_t0_nm(camera))
    _check_depth_against_projection(BoxSpecimen((3.0, 2.0, 1.5)), camera, pose,
                                    anchor_px=(20.3, 21.7))


def test_truth_depth_agrees_with_project_points_central_at_26_mm():
    camera = CentralCamera.from_pivot_distance(26.2e6, 397.0, 60, 40)
    pose = linear_series_pose(3000.0, [1, 0, 0], camera.pivot_distance_nm)
    view = _check_depth_against_projection(SphereSpecimen(6.0), camera, pose)
    assert view.mask.sum() > 300


def test_central_depth_of_the_reference_plane_is_exact():
    """A plane at z = 0 lies at distance L/cos(angle) along each ray (precision at 26 mm)."""
    camera = CentralCamera.from_pivot_distance(26.2e6, 397.0, 40, 30)
    pose = linear_series_pose(0.0, [1, 0, 0], camera.pivot_distance_nm)
    view = render_view(SlabSpecimen(0.0, half_width_um=100.0), camera, pose, settings=QUIET,
                       rng=0)
    origins, directions = generate_rays(camera, pose)
    exact = (origins[:, 2] / -directions[:, 2]).reshape(30, 40)
    assert view.mask.all()
    # float64 depth: far below a nanometre at 26 mm
    assert np.max(np.abs(view.depth_nm - exact)) < 1e-3


@pytest.mark.parametrize("height_um", [0.0, 3000.0])
@pytest.mark.parametrize("step_fraction", [0.37, 2.81])
def test_central_step_moves_a_point_at_distance_z_by_f_s_over_z(height_um, step_fraction):
    """Measured in rendered images: the intensity centroid of a box's top face.

    The specimen moves by s along x; its top at distance Z from the pivot must move by
    f_px·s/Z pixels along u, including sub-pixel steps (pixel-area integration). 3 mm of height
    changes f/Z by 11 %, so the affine shift s/p would fail this test.
    """
    camera = CentralCamera.from_pivot_distance(26.2e6, 397.0, 64, 48)
    box = BoxSpecimen((5.0, 4.0, 1.0), centre_um=(0.0, 0.0, height_um - 1.0))
    settings = SemSettings(frames=1, amplifier_sigma=0.0, blur_sigma_px=0.6)
    distance_nm = camera.pivot_distance_nm - height_um * 1e3
    step_nm = step_fraction * distance_nm / camera.focal_px
    centroids = []
    for position in (0.0, step_nm):
        pose = linear_series_pose(position, [1, 0, 0], camera.pivot_distance_nm)
        image = render_view(box, camera, pose, settings=settings, rng=0).clean
        weight = image - settings.offset
        centroids.append((weight.sum(axis=0) @ np.arange(64)) / weight.sum())
    # image axis u follows +x: the specimen moves along +x, so its image moves along +u
    expected = camera.focal_px * step_nm / distance_nm
    assert centroids[1] - centroids[0] == pytest.approx(expected, abs=0.05)


def test_cone_tiles_change_nothing():
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, 64, 64)
    pose = rotation_series_pose(40.0, PAPER_ROTATION_AXIS, default_t0_nm(camera))
    origins, directions = generate_rays(camera, pose)
    box = BoxSpecimen((2.0, 4.0, 1.0))
    grids = origins.reshape(64, 64, 3), directions.reshape(64, 64, 3)
    plain = trace_primary_rays(box.sdf, *grids, box.bounds_um * 1e3, tolerance_um=0.01, tile=1)
    tiled = trace_primary_rays(box.sdf, *grids, box.bounds_um * 1e3, tolerance_um=0.01, tile=8)
    assert plain.hit.sum() > 500
    assert np.array_equal(plain.hit, tiled.hit)
    assert np.nanmax(np.abs(plain.t_nm - tiled.t_nm)) < 1e-3


def _brute_force_depth(specimen, origins_nm, directions, step_um=2e-3):
    """First crossing along each ray by plain sphere tracing with a 2-nm smallest step (no
    over-relaxation, no growing steps, no cones): the reference for the tracer's shortcuts."""
    from semrecon.geometry import ray_box_bounds

    near, far = ray_box_bounds(origins_nm, directions, specimen.bounds_um * 1e3)
    depth = np.full(len(near), np.nan)
    t = near / 1e3
    active = np.flatnonzero(near < far)
    while active.size:
        points = origins_nm[active] / 1e3 + t[active, None] * directions[active]
        value = np.asarray(specimen.sdf(points.astype(np.float32)), dtype=np.float64)
        inside = value <= 0
        depth[active[inside]] = t[active[inside]] * 1e3
        t[active] += np.maximum(value / specimen.lipschitz, step_um)
        active = active[~inside & (t[active] < far[active] / 1e3)]
    return depth


def test_tracer_finds_the_first_crossing_along_a_textured_edge():
    """Rays along the top edge of Ding's textured cube (central camera): walls seen edge-on,
    rays grazing texture bumps — the case where over-relaxed, secant and growing steps
    could skip a crossing. Every pixel must meet the surface a plain 2-nm sphere tracer
    meets (within half a pixel of depth; refinement makes it far closer)."""
    from semrecon.sem.specimens import get_specimen

    cube = get_specimen("multihole_cube", substrate=False)
    camera = CentralCamera.from_pivot_distance(26.2e6, 397.0, 640, 480)
    pose = linear_series_pose(0.0, [1, 0, 0], camera.pivot_distance_nm)
    roi = (300, 176, 40, 8)  # the top edge at v ≈ 180 (u 300–340)
    view = render_view(cube, camera, pose, settings=QUIET, rng=0, roi=roi)
    rows, cols = np.mgrid[roi[1]:roi[1] + roi[3], roi[0]:roi[0] + roi[2]]
    uv = np.stack([cols.ravel(), rows.ravel()], axis=1).astype(float)
    origins, directions = generate_rays(camera, pose, uv)
    reference = _brute_force_depth(cube, origins, directions)
    traced = view.depth_nm.ravel()
    assert np.array_equal(np.isnan(reference), np.isnan(traced))
    hits = ~np.isnan(reference)
    assert hits.sum() > 100 and (~hits).sum() > 40  # top face and wall below, vacuum above
    assert np.max(np.abs(traced[hits] - reference[hits])) < 0.5 * camera.pixel_size_nm


def test_lookahead_marching_meets_what_plain_marching_meets(monkeypatch):
    """Rays that still march after _LOOKAHEAD_AFTER steps (beside the textured cube's walls
    and top edge, seen nearly edge-on under the central camera) finish with several samples
    per SDF call: the same pixels hit, at the same depth (far below a pixel), as when they
    march one step per call to the end."""
    from semrecon.sem import marching
    from semrecon.sem.specimens import get_specimen

    cube = get_specimen("multihole_cube")
    camera = CentralCamera.from_pivot_distance(26.2e6, 397.0, 640, 480)
    pose = linear_series_pose(0.0, [1, 0, 0], camera.pivot_distance_nm)
    roi = (250, 170, 24, 24)  # the cube's top-left corner: top face, walls, substrate
    calls = []
    ahead = marching._march_ahead
    monkeypatch.setattr(marching, "_march_ahead",
                        lambda *args, **kw: calls.append(args[4].size) or ahead(*args, **kw))
    fast = render_view(cube, camera, pose, settings=QUIET, rng=0, roi=roi)
    assert sum(calls) > 50  # crawling rays were handed to the lookahead
    monkeypatch.setattr(marching, "_LOOKAHEAD_AFTER", 10**9)
    plain = render_view(cube, camera, pose, settings=QUIET, rng=0, roi=roi)
    assert np.array_equal(fast.mask, plain.mask)
    assert np.nanmax(np.abs(fast.depth_nm - plain.depth_nm)) < 0.05 * camera.pixel_size_nm
    assert np.abs(fast.clean - plain.clean).max() < 0.05


def test_tight_part_boxes_end_shadow_rays_sooner_and_change_nothing():
    """The cube's and the substrate's own boxes instead of the box around both: the same
    visibility (every sample beyond the end would have k·h/t >= 1), from fewer SDF calls."""
    from semrecon.sem.shadow import soft_shadow
    from semrecon.sem.specimens import get_specimen

    cube = get_specimen("multihole_cube")
    rng = np.random.default_rng(3)
    points = np.stack([rng.uniform(-80, 80, 3000), rng.uniform(-60, 60, 3000),
                       np.zeros(3000)], axis=1)
    normals = np.tile([0.0, 0.0, 1.0], (3000, 1))
    light = np.array([np.cos(np.deg2rad(35)) * np.cos(np.deg2rad(45)),
                      np.cos(np.deg2rad(35)) * np.sin(np.deg2rad(45)), np.sin(np.deg2rad(35))])
    counted = []

    def shape(p):
        counted.append(len(p))
        return cube.shape_sdf(p)

    kwargs = dict(penumbra_deg=25.0, bias_um=0.2)
    union = soft_shadow(shape, points, normals, light, cube.bounds_um, **kwargs)
    union_calls = sum(counted)
    counted.clear()
    parts = soft_shadow(shape, points, normals, light, cube.part_bounds(), **kwargs)
    assert np.array_equal(union, parts)
    assert (union < 0.5).sum() > 30  # some points lie in the cube's shadow
    assert sum(counted) < 0.5 * union_calls


@pytest.mark.parametrize("fork", ["1", "0"])
def test_bands_change_nothing(fork, monkeypatch):
    """Interleaved bands, in forked children or in threads, give the one-pass image."""
    from semrecon.sem.specimens import get_specimen
    from semrecon.sem.threads import set_render_threads

    monkeypatch.setenv("SEMRECON_RENDER_FORK", fork)
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, 96, 84)  # 84 rows: a partial tile row
    pose = rotation_series_pose(30.0, PAPER_ROTATION_AXIS, default_t0_nm(camera))
    cantilever = get_specimen("cantilever")
    views = []
    try:
        for threads in (1, 3):
            set_render_threads(threads)
            views.append(render_view(cantilever, camera, pose, rng=4))
    finally:
        set_render_threads(None)
    one, three = views
    assert one.mask.any()
    for name in ("image", "clean", "depth_nm", "mask", "normals"):
        assert np.array_equal(getattr(one, name), getattr(three, name), equal_nan=True)


def test_forked_bands_return_results_in_order_and_raise_errors():
    from semrecon.sem.threads import map_in_forks

    parent = os.getpid()
    results = map_in_forks(lambda item: (item * item, os.getpid() != parent), [1, 2, 3])
    assert [value for value, _ in results] == [1, 4, 9]
    assert [forked for _, forked in results] == [False, True, True]

    def fail_in_child(item):
        if os.getpid() != parent:
            raise ConfigError(f"band {item} failed")
        return item

    with pytest.raises(ConfigError, match="band 1 failed"):
        map_in_forks(fail_in_child, [0, 1])

    class TwoPartError(Exception):  # local: it does not pickle
        def __init__(self, first, second):
            super().__init__(f"{first}-{second}")

    def fail_oddly(item):
        if os.getpid() != parent:
            raise TwoPartError(item, "x")
        return item

    with pytest.raises(RuntimeError, match="TwoPartError: 1-x"):
        map_in_forks(fail_oddly, [0, 1])


def test_sub_pixel_rays_may_start_where_their_pixel_found_space_empty():
    """``safe_start_nm`` of a grid (tile cones, then each ray's own spheres shrunk by the
    sub-pixel reach): rays up to half a pixel off their pixel's centre started there meet
    exactly what they meet when traced from the box."""
    from semrecon.sem.scene import ViewScene

    camera = CentralCamera.from_pivot_distance(26.2e6, 397.0, 64, 48)
    pose = linear_series_pose(1500.0, [1, 0, 0], camera.pivot_distance_nm)
    ball = SphereSpecimen(8.0, centre_um=(0.0, 0.0, -8.0))
    scene = ViewScene(ball, camera, pose, QUIET)
    origins, directions = generate_rays(camera, pose)
    grid = scene.shade(origins, directions, (48, 64))
    rng = np.random.default_rng(2)
    uv = np.stack([rng.uniform(0, 63, 4000), rng.uniform(0, 47, 4000)], axis=1)
    axis = rng.integers(0, 2, 4000)
    uv[np.arange(4000), axis] = np.round(uv[np.arange(4000), axis])  # on a pixel's u or v line
    pixel = np.round(uv[:, 1]).astype(int) * 64 + np.round(uv[:, 0]).astype(int)
    sub_o, sub_d = generate_rays(camera, pose, uv)
    started = scene.shade(sub_o, sub_d, (4000, 1), tile=1,
                          start_nm=grid.safe_start_nm[:, pixel])
    plain = scene.shade(sub_o, sub_d, (4000, 1), tile=1)
    assert np.array_equal(started.kind, plain.kind)
    assert np.nanmax(np.abs(started.t_nm - plain.t_nm)) < 1e-3 * camera.pixel_size_nm
    # and a real saving: most rays may start microns past their entry into the box
    from semrecon.geometry import ray_box_bounds

    near, _ = ray_box_bounds(sub_o, sub_d, ball.bounds_um * 1e3)
    valid_from, safe = grid.safe_start_nm[:, pixel]
    usable = np.isfinite(valid_from) & (near >= valid_from)
    assert np.mean(usable & (safe > near + 2000.0)) > 0.3


def test_roi_render_is_the_crop_of_the_full_render():
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, 60, 50)
    pose = rotation_series_pose(10.0, PAPER_ROTATION_AXIS, default_t0_nm(camera))
    box = BoxSpecimen((3.0, 2.0, 1.5))
    full = render_view(box, camera, pose, rng=0)
    part = render_view(box, camera, pose, rng=0, roi=(12, 9, 20, 16))
    window = (slice(9, 25), slice(12, 32))
    assert part.image.shape == (16, 20)
    assert np.allclose(part.clean, full.clean[window], atol=1e-6)
    assert np.array_equal(part.mask, full.mask[window])
    assert np.allclose(part.depth_nm, full.depth_nm[window], equal_nan=True)


@pytest.mark.parametrize("roi", [(0, 0, 0, 5), (50, 0, 20, 10), (1, 2, 3)])
def test_bad_roi_is_refused_with_one_sentence(roi):
    camera = AffineCamera(PAPER_JACOBIAN_PX_PER_NM, 60, 50)
    pose = rotation_series_pose(0.0, PAPER_ROTATION_AXIS, default_t0_nm(camera))
    with pytest.raises(ConfigError, match="roi"):
        render_view(SphereSpecimen(2.0), camera, pose, roi=roi)


def test_truth_normals_are_unit_and_outward():
    camera, pose = _top_view(200.0, 40, 40)
    view = render_view(SphereSpecimen(3.0), camera, pose, settings=QUIET, rng=0)
    normals = view.normals[view.mask]
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
    assert np.all(normals[:, 2] > -1e-3)  # seen from above, all face up
    assert np.all(np.isnan(view.normals[~view.mask]))


def _step_shade(edge_u):
    """A synthetic scene along u: yield 1 left of ``edge_u``, vacuum right of it."""

    def shade(u, v):
        inside = u < edge_u
        return (np.where(inside, 1.0, 0.0), np.where(inside, 1, 0),
                np.where(inside, 100.0, np.nan))

    return shade


@pytest.mark.parametrize("edge_u", [3.0, 3.37, 3.5, 3.91])
def test_pixel_integration_gives_the_exact_covered_fraction(edge_u):
    from semrecon.sem.antialias import integrate_pixels

    shade = _step_shade(edge_u)
    u = np.tile(np.arange(8.0), (3, 1))
    value, kind, depth = shade(u, np.zeros_like(u))
    result, rays = integrate_pixels(value, kind, depth, shade)
    coverage = np.clip(edge_u - (np.arange(8.0) - 0.5), 0.0, 1.0)
    assert rays > 0
    assert np.allclose(result[1], coverage, atol=1 / 128)


@pytest.mark.parametrize("fork", ["1", "0"])
def test_pixel_integration_in_bands_changes_nothing(fork, monkeypatch):
    """The pixels to integrate split over bands (forked or threaded), each integrated
    through all its refinements in one band: the same means as one pass, and with no
    midpoints shaded ahead (whose number depends on how many intervals a band splits)
    the same ray count."""
    import semrecon.sem.antialias as antialias
    from semrecon.sem.antialias import integrate_pixels
    from semrecon.sem.threads import map_in_bands

    monkeypatch.setenv("SEMRECON_RENDER_FORK", fork)

    def shade(u, v):  # stripes 2.3 px wide, tilted, of alternating kind and yield
        stripe = np.floor((u + 0.37 * v) / 2.3).astype(int) % 2
        return 1.0 + 0.5 * stripe, 1 + stripe, np.where(stripe == 1, 100.0, 140.0)

    v, u = np.mgrid[0:40, 0:64].astype(float)
    value, kind, depth = shade(u, v)
    one, rays_one = integrate_pixels(value, kind, depth, shade)
    three, _ = integrate_pixels(value, kind, depth, shade, bands=3,
                                map_bands=map_in_bands)
    assert rays_one > 3 * 256 * 4  # enough pixels for three bands
    assert np.array_equal(one, three)
    assert not np.array_equal(one, value)
    monkeypatch.setattr(antialias, "_AHEAD_RAYS", 1)  # one level per call
    plain_one, plain_rays_one = integrate_pixels(value, kind, depth, shade)
    plain_three, plain_rays_three = integrate_pixels(value, kind, depth, shade, bands=3,
                                                     map_bands=map_in_bands)
    assert plain_rays_three == plain_rays_one
    assert np.array_equal(plain_one, one) and np.array_equal(plain_three, one)


def test_midpoints_shaded_ahead_change_no_mean(monkeypatch):
    """The last refinements bisect towards a silhouette; their midpoints, shaded several
    levels ahead in one call, give the same means as one level per call, in fewer calls."""
    import semrecon.sem.antialias as antialias

    edge = _step_shade(3.37)

    def run(budget):
        calls = []

        def shade(u, v):
            calls.append(u.size)
            return edge(u, v)

        monkeypatch.setattr(antialias, "_AHEAD_RAYS", budget)
        u = np.tile(np.arange(8.0), (3, 1))
        value, kind, depth = edge(u, np.zeros_like(u))
        return antialias.integrate_pixels(value, kind, depth, shade), calls

    (ahead, rays_ahead), calls_ahead = run(16384)
    (level_by_level, rays_plain), calls_plain = run(1)  # no room ahead: one level per call
    assert np.array_equal(ahead, level_by_level)
    assert len(calls_ahead) < len(calls_plain) == 6  # first samples + 5 refinements
    assert rays_ahead > rays_plain  # the halves no level asked for


def test_pixel_integration_shades_each_point_once():
    """Neighbouring pixels integrated along the same axis share their end samples: every
    point is shaded once, and the ray count says how many were."""
    from semrecon.sem.antialias import integrate_pixels

    edge = _step_shade(3.37)
    points = []

    def shade(u, v):
        points.extend(zip(u.tolist(), v.tolist(), strict=True))
        return edge(u, v)

    u = np.tile(np.arange(8.0), (3, 1))
    value, kind, depth = edge(u, np.zeros_like(u))
    result, rays = integrate_pixels(value, kind, depth, shade)
    assert rays == len(points) == len(set(points))
    # pixels 3 and 4 (both beside the edge) share the sample at u = 3.5 of each row
    assert (3.5, 1.0) in points
    assert np.allclose(result[1], np.clip(3.37 - (np.arange(8.0) - 0.5), 0, 1), atol=1 / 128)


def test_textured_top_edge_has_no_isolated_bright_spots():
    """The top edge of Ding's textured cube under the central camera (no blur, no noise).

    Its walls are seen edge-on; the roughness exposes a sliver of wall 0.1–0.4 px wide at the
    85° secant clamp (yield ≈ 12). Centre rays that land on the sliver differ from their
    neighbours most *along* the edge; integrating those pixels along the edge kept them at
    the sliver's yield: isolated spikes of ~6× their neighbourhood ("edge glitter"). Across
    the edge, each pixel gets the sliver's share and the brightest row of the edge varies
    smoothly (≤ 1.8× the local median with this seed).
    """
    from scipy.ndimage import median_filter

    from semrecon.sem.specimens import get_specimen

    cube = get_specimen("multihole_cube", substrate=False)
    camera = CentralCamera.from_pivot_distance(26.2e6, 397.0, 640, 480)
    pose = linear_series_pose(0.0, [1, 0, 0], camera.pivot_distance_nm)
    settings = SemSettings(frames=1, amplifier_sigma=0.0, blur_sigma_px=0.0, gain=0.02,
                           offset=0.0)
    # a window on the cube's top edge (v ≈ 180), away from its corners
    view = render_view(cube, camera, pose, settings=settings, rng=0, roi=(266, 172, 108, 16))
    yield_map = view.clean / settings.gain
    assert view.mask[-1].all() and not view.mask[0].any()  # vacuum above, top face below
    edge = yield_map.max(axis=0)  # the edge's brightest pixel in each column
    assert edge.min() > 1.2  # a bright edge line all along
    neighbourhood = median_filter(edge, size=9, mode="nearest")
    assert np.max(edge / neighbourhood) < 2.5


def test_pixel_integration_finds_a_wall_seen_edge_on_at_an_occlusion_edge():
    """Top face (depth 100 px sizes) | wall 0.1 px wide, bright | floor (depth 160): the
    wall lies between two pixel centres that see the same yield; the depth jump finds it."""
    from semrecon.sem.antialias import integrate_pixels

    def shade(u, v):
        wall = (u >= 3.07) & (u < 3.17)
        floor = u >= 3.17
        value = np.where(wall, 5.0, 1.0)
        depth = np.where(wall, 100.0 + 60.0 * (u - 3.07) / 0.1, np.where(floor, 160.0, 100.0))
        return value, np.ones_like(u, dtype=int), depth

    u = np.tile(np.arange(8.0), (3, 1))
    value, kind, depth = shade(u, np.zeros_like(u))
    result, _ = integrate_pixels(value, kind, depth, shade)
    # pixel 3 spans [2.5, 3.5): 0.1 px of yield 5 and 0.9 px of yield 1
    assert result[1, 3] == pytest.approx(0.1 * 5 + 0.9 * 1, abs=4 / 128)
    assert np.allclose(result[1, [0, 1, 6, 7]], 1.0)
