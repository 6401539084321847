"""Specimens: analytic SDF values, documented dimensions measured from the SDF, Lipschitz
bounds, meshes, determinism and clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from semrecon.core.errors import ConfigError, ShapeError
from semrecon.sem.specimens import (
    SPECIMEN_NAMES,
    Specimen,
    get_specimen,
    list_specimens,
    parse_overrides,
    specimen_mesh,
    specimen_record,
    write_specimen_ply,
)


def _surface_along(specimen: Specimen, start, direction, length: float, step: float = 0.01):
    """Positions (distance from ``start``) where the SDF changes sign along a line."""
    t = np.arange(0.0, length, step)
    points = np.asarray(start, float) + t[:, None] * np.asarray(direction, float)
    values = specimen.sdf(points)
    crossings = np.flatnonzero(np.sign(values[:-1]) != np.sign(values[1:]))
    # Linear interpolation of the zero between the two samples.
    a, b = values[crossings], values[crossings + 1]
    return t[crossings] + step * a / (a - b)


# -- analytic shapes -------------------------------------------------------------------------

def test_sphere_sdf_is_exact():
    sphere = get_specimen("sphere", radius_um=7.5)
    rng = np.random.default_rng(1)
    points = rng.uniform(-20, 20, (1000, 3))
    expected = np.linalg.norm(points, axis=1) - 7.5
    np.testing.assert_allclose(sphere.sdf(points), expected, atol=1e-12)
    # float32 in, float32 out, same values to float32 precision.
    values32 = sphere.sdf(points.astype(np.float32))
    assert values32.dtype == np.float32
    np.testing.assert_allclose(values32, expected, atol=1e-4)


def test_box_sdf_is_exact():
    box = get_specimen("box", size_um=(4.0, 6.0, 10.0))
    points = np.array([[0, 0, 0], [3, 0, 0], [3, 4, 0], [3, 4, 6], [1, 1, 4.5], [0, -3.5, 0]],
                      dtype=float)
    # Inside: minus the distance to the nearest face; outside: Euclidean to the box.
    expected = [-2.0, 1.0, np.hypot(1, 1), np.sqrt(1 + 1 + 1), -0.5, 0.5]
    np.testing.assert_allclose(box.sdf(points), expected, atol=1e-12)


def test_tilted_plane_has_the_requested_slope():
    plane = get_specimen("plane", tilt_deg=20.0)
    y = np.array([-30.0, 30.0])
    heights = [_surface_along(plane, (0, yi, 50), (0, 0, -1), 100)[0] for yi in y]
    top = 50 - np.array(heights)
    slope = (top[1] - top[0]) / (y[1] - y[0])
    assert slope == pytest.approx(np.tan(np.radians(20.0)), abs=1e-3)


# -- documented dimensions measured from the SDF ------------------------------------------------

def test_cube_edge_measured_from_sdf():
    cube = get_specimen("cube")
    edge = cube.info.dimensions_um["edge"]
    assert edge == 47.0
    tolerance = 3 * cube.texture_margin_um + 0.02
    # Along x and y through a solid part of the cube (away from holes and tunnels).
    for axis in (0, 1):
        start = np.array([0.0, 0.0, 5.0])
        start[1 - axis] = 17.0
        start[axis] = -40.0
        direction = np.zeros(3)
        direction[axis] = 1.0
        crossings = _surface_along(cube, start, direction, 80.0)
        assert crossings[-1] - crossings[0] == pytest.approx(edge, abs=tolerance)
    # Height: from the substrate's top (z = 0) to the top face, seen from above.
    crossings = _surface_along(cube, (17.0, 3.0, 60.0), (0, 0, -1), 20.0)
    assert 60.0 - crossings[0] == pytest.approx(edge, abs=tolerance)


def test_cube_corners_lie_on_its_surface():
    cube = get_specimen("cube", texture=0.0, edge_rounding_um=0.0)
    corners = cube.corners_um()
    assert corners.shape == (8, 3)
    # Top corners are on the surface (the base corners touch the substrate: inside the union).
    np.testing.assert_allclose(cube.sdf(corners[:4]), 0.0, atol=1e-9)
    edges = np.linalg.norm(corners[[1, 2, 3, 0, 4]] - corners[[0, 1, 2, 3, 0]], axis=1)
    np.testing.assert_allclose(edges, 47.0)


def test_cube_mesh_bounds_match_the_edge():
    cube = get_specimen("cube", substrate=False, texture=0.0)
    mesh = specimen_mesh(cube, voxel_um=0.5)
    extent = mesh.bounds[1] - mesh.bounds[0]
    np.testing.assert_allclose(extent, 47.0, atol=0.5)
    assert mesh.is_watertight
    # The cavities remove volume: less than the full cube, more than half of it.
    assert 0.5 * 47.0 ** 3 < mesh.volume < 47.0 ** 3


def test_cantilever_dimensions_measured_from_sdf():
    cantilever = get_specimen("cantilever")
    dims = cantilever.info.dimensions_um
    tolerance = 3 * cantilever.texture_margin_um + 0.02
    mid_z = dims["tip_height"] + 0.5 * dims["thickness"]
    # Width across the beam, away from the tapered end.
    crossings = _surface_along(cantilever, (-30, 120, mid_z), (1, 0, 0), 60)
    assert crossings[-1] - crossings[0] == pytest.approx(dims["width"], abs=tolerance)
    # Thickness through the beam.
    crossings = _surface_along(cantilever, (0, 120, mid_z + 10), (0, 0, -1), 20)
    assert crossings[-1] - crossings[0] == pytest.approx(dims["thickness"], abs=tolerance)
    # Length along the centre line: from the pointed end to the root.
    crossings = _surface_along(cantilever, (0, -10, mid_z), (0, 1, 0), 270, step=0.02)
    assert crossings[-1] - crossings[0] == pytest.approx(dims["length"], abs=tolerance)
    assert crossings[0] - 10 == pytest.approx(dims["tip_protrusion"], abs=tolerance)
    # The apex sits at the origin: going up the z axis the first surface is at z = 0.
    apex = _surface_along(cantilever, (0, 0, -5), (0, 0, 1), 10)[0] - 5
    assert abs(apex) < tolerance
    # Tip height: from the apex (z = 0) to the beam's underside (probed beside the tip).
    underside = _surface_along(cantilever, (0, 30.0, -5), (0, 0, 1), 25)[0] - 5
    assert underside == pytest.approx(dims["tip_height"], abs=tolerance)


def test_nanotube_diameter_wall_and_rough_fracture():
    tube = get_specimen("nanotube")
    dims = tube.info.dimensions_um
    tolerance = 3 * tube.texture_margin_um + 0.02
    crossings = _surface_along(tube, (-40, 100, 0), (1, 0, 0), 80)
    assert len(crossings) == 4  # out, into the bore, out of it, out of the wall
    assert crossings[-1] - crossings[0] == pytest.approx(60.0, abs=tolerance)
    assert crossings[1] - crossings[0] == pytest.approx(dims["wall"], abs=tolerance)
    # The fracture: where the wall ends along y, around the rim (mid-wall radius).
    angles = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    radius = 25.0
    ends = np.array([_surface_along(tube, (radius * np.cos(a), -30, radius * np.sin(a)),
                                    (0, 1, 0), 60, step=0.05)[0] - 30 for a in angles])
    z = radius * np.sin(angles)
    # A tilted cut (about x) plus roughness: fit y = a + b z and look at the residual.
    b, a = np.polyfit(z, ends, 1)
    residual = ends - (a + b * z)
    assert b == pytest.approx(np.tan(np.radians(dims["cut_tilt_deg"])), abs=0.15)
    assert residual.std() > 0.3  # an irregular fracture, not a clean plane
    assert abs(np.median(ends)) < 3.0  # the origin sits in the fracture


def test_pillars_dimensions_and_wide_variant():
    pillars = get_specimen("pillars", texture=0.0)
    dims = pillars.info.dimensions_um
    # A pillar on the row at y = +16 µm, column x = 0: its top at z = height.
    top = 50 - _surface_along(pillars, (0, 16, 50), (0, 0, -1), 60)[0]
    assert top == pytest.approx(dims["height"], abs=1e-3)
    # The substrate between pillars at z = 0.
    floor = 50 - _surface_along(pillars, (16, 0, 50), (0, 0, -1), 60)[0]
    assert floor == pytest.approx(0.0, abs=1e-3)
    wide = get_specimen("pillars", columns=9, texture=0.0)
    crossings = _surface_along(wide, (-200, 16, 10), (1, 0, 0), 400)
    assert len(crossings) == 18
    assert wide.info.dimensions_um["array_width"] > 640 * 0.397  # wider than Ding's field


def test_irregular_pillars_particles_and_fracture_stand_on_z0():
    for name in ("pillars_irregular", "particles"):
        specimen = get_specimen(name, texture=0.0)
        # Far from the pattern the substrate's top is the plane z = 0.
        z = 30 - _surface_along(specimen, (140, 120, 30), (0, 0, -1), 60)[0]
        assert z == pytest.approx(0.0, abs=1e-3), name
    particles = get_specimen("particles", texture=0.0)
    centres = particles._spheres[:, :3]
    assert np.all(particles.sdf(centres) < 0)  # every particle is solid at its centre
    fracture = get_specimen("fracture", texture=0.0)
    xy = np.random.default_rng(7).uniform(-100, 100, (400, 2))
    heights = np.array([30 - _surface_along(fracture, (x, y, 30), (0, 0, -1), 60,
                                            step=0.02)[0] for x, y in xy])
    dims = fracture.info.dimensions_um
    assert abs(heights.mean()) < 1.0
    assert dims["relief_min"] - 0.05 <= heights.min() and heights.max() <= dims["relief_max"]
    assert heights.std() > dims["rms_height"] * 0.5


def test_texture_displacement_has_the_documented_rms():
    cantilever = get_specimen("cantilever")
    rng = np.random.default_rng(8)
    # Points on the beam's top face (z = tip height + thickness), far from its edges.
    top = cantilever.info.dimensions_um["tip_height"] + cantilever.info.dimensions_um[
        "thickness"]
    points = np.column_stack([rng.uniform(-15, 15, 20000), rng.uniform(40, 230, 20000),
                              np.full(20000, top)])
    displacement = cantilever.sdf(points) - cantilever.shape_sdf(points)
    rms = cantilever.finishes[0].roughness_um
    assert displacement.std() == pytest.approx(rms, rel=0.25)
    assert np.abs(displacement).max() <= cantilever.texture_margin_um + 1e-6
    twice = get_specimen("cantilever", texture=2.0)
    assert (twice.sdf(points) - twice.shape_sdf(points)).std() == pytest.approx(
        2 * displacement.std(), rel=0.01)


@pytest.mark.parametrize("name", ["cantilever", "multihole_cube", "particles"])
def test_coarse_sdf_is_a_conservative_bound(name):
    specimen = get_specimen(name)
    rng = np.random.default_rng(10)
    points = rng.uniform(*specimen.bounds_um, (20000, 3))
    values = specimen.sdf(points)
    points = np.concatenate([points, points[np.argsort(np.abs(values))[:5000]]
                             + rng.normal(scale=0.05, size=(5000, 3))])
    fine, coarse = specimen.sdf(points), specimen.coarse_sdf(points)
    # Same sign where not zero, never farther from zero than the textured SDF.
    assert np.all(np.abs(coarse) <= np.abs(fine) + 1e-6)
    assert np.all((coarse == 0) | (np.sign(coarse) == np.sign(fine)))


def test_cantilever_tip_can_point_up():
    up = get_specimen("cantilever", tip="up", texture=0.0)
    down = get_specimen("cantilever", texture=0.0)
    points = np.random.default_rng(2).uniform([-20, -5, -25], [20, 60, 25], (500, 3))
    mirrored = points * [1, 1, -1]
    np.testing.assert_allclose(up.sdf(points), down.sdf(mirrored), atol=1e-12)


# -- contract properties ------------------------------------------------------------------------

BUILT_IN = [name for name in SPECIMEN_NAMES if name != "mesh"]


@pytest.mark.parametrize("name", BUILT_IN)
def test_sdf_is_lipschitz_within_its_bound(name):
    specimen = get_specimen(name, texture=1.0) if name in ("sphere", "box", "plane") \
        else get_specimen(name)
    rng = np.random.default_rng(3)
    low, high = specimen.bounds_um
    # Pairs near the surface matter most: start from points close to it.
    points = rng.uniform(low, high, (20000, 3))
    values = specimen.sdf(points)
    near = points[np.argsort(np.abs(values))[:2000]]
    offsets = rng.normal(size=near.shape) * rng.choice([0.01, 0.1, 1.0, 5.0], (len(near), 1))
    a, b = np.concatenate([near, points[:2000]]), np.concatenate([near + offsets,
                                                                  points[2000:4000]])
    ratio = np.abs(specimen.sdf(a) - specimen.sdf(b)) / np.linalg.norm(a - b, axis=1)
    assert ratio.max() <= specimen.lipschitz * (1 + 1e-6) + 1e-6
    assert specimen.lipschitz < 2.0


@pytest.mark.parametrize("name", BUILT_IN)
def test_solid_lies_inside_its_bounds(name):
    specimen = get_specimen(name)
    low, high = specimen.bounds_um
    rng = np.random.default_rng(4)
    # Points just outside every face of the box are outside the solid.
    for axis in range(3):
        for side, value in ((0, low[axis] - 1e-3), (1, high[axis] + 1e-3)):
            points = rng.uniform(low, high, (2000, 3))
            points[:, axis] = value
            assert np.all(specimen.sdf(points) > 0), (axis, side)


def test_same_seed_same_specimen_other_seed_other_texture():
    points = np.random.default_rng(5).uniform([-20, 0, 0], [20, 60, 21], (5000, 3))
    a, b = get_specimen("cantilever", seed=3), get_specimen("cantilever", seed=3)
    np.testing.assert_array_equal(a.sdf(points), b.sdf(points))
    np.testing.assert_array_equal(a.material_yield(points), b.material_yield(points))
    c = get_specimen("cantilever", seed=4)
    assert not np.array_equal(a.material_yield(points), c.material_yield(points))


def test_texture_zero_is_smooth_and_uniform():
    smooth = get_specimen("cube", texture=0.0, substrate=False)
    points = np.random.default_rng(6).uniform(-30, 50, (2000, 3))
    assert smooth.lipschitz == 1.0
    np.testing.assert_array_equal(smooth.material_yield(points), np.float32(1.2))


def test_material_yield_texture_statistics():
    cantilever = get_specimen("cantilever")
    rng = np.random.default_rng(11)
    top = np.column_stack([rng.uniform(-15, 15, 40000), rng.uniform(40, 230, 40000),
                           np.full(40000, 20.0)])
    yields = cantilever.material_yield(top)
    assert yields.dtype == np.float32
    # Silicon (1) with slow patches of a few % and contamination specks on ~1-5 % of it.
    assert yields.mean() == pytest.approx(1.0, abs=0.05)
    assert 0.005 < np.mean(np.abs(yields - 1) > 0.1) < 0.08
    assert yields.min() > 0.3 and yields.max() < 2.0
    # Copper grains: piecewise-constant variation over tens of µm on the fracture surface.
    fracture = get_specimen("fracture")
    xy = rng.uniform(-100, 100, (20000, 2))
    surface = np.column_stack([xy, fracture.height_um(xy[:, 0], xy[:, 1])])
    copper = fracture.material_yield(surface)
    assert copper.mean() == pytest.approx(1.15, abs=0.05) and copper.std() > 0.02


def test_material_yield_differs_between_cube_and_substrate():
    cube = get_specimen("cube", texture=0.0)
    yields = cube.material_yield(np.array([[0.0, 0.0, 47.0], [150.0, 100.0, 0.0]]))
    assert yields[0] > yields[1]


@pytest.mark.parametrize("name", BUILT_IN)
def test_empty_and_non_finite_points(name):
    specimen = get_specimen(name)
    assert specimen.sdf(np.zeros((0, 3))).shape == (0,)
    points = np.array([[np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], [1e4, 1e4, 1e4]])
    values = specimen.sdf(points)
    assert np.isnan(values[:2]).all() and values[2] > 1e3
    assert np.isnan(specimen.material_yield(points)[:2]).all()


def test_points_must_be_n_by_3():
    with pytest.raises(ShapeError, match="shape"):
        get_specimen("sphere").sdf(np.zeros((4, 2)))


# -- registry and errors ------------------------------------------------------------------------

def test_list_specimens_has_documented_dimensions():
    infos = list_specimens()
    assert [i.name for i in infos] == list(SPECIMEN_NAMES)
    assert all(info.dimensions_um and info.summary for info in infos)


def test_bad_name_and_override_name_them():
    with pytest.raises(ConfigError, match="unknown specimen 'cantilevr'"):
        get_specimen("cantilevr")
    with pytest.raises(ConfigError, match="no parameter 'colour'"):
        get_specimen("cube", colour=3)
    with pytest.raises(ConfigError, match="edge_um"):
        get_specimen("cube", edge_um=-1.0)
    with pytest.raises(ConfigError, match="texture"):
        get_specimen("cube", texture=-1.0)


def test_parse_overrides_converts_types():
    overrides = parse_overrides("cube", ["edge_um=50", "substrate=false",
                                         "substrate_um=600,400", "seed=2"])
    assert overrides == {"edge_um": 50.0, "substrate": False, "substrate_um": (600.0, 400.0),
                         "seed": 2}
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parse_overrides("cube", ["edge_um"])
    with pytest.raises(ConfigError, match="expects a value like"):
        parse_overrides("cube", ["edge_um=big"])


def test_specimen_record_is_json_ready():
    import json

    record = specimen_record(get_specimen("cube", edge_um=40.0))
    assert record["name"] == "multihole_cube"
    assert record["parameters"]["edge_um"] == 40.0
    json.dumps(record)


# -- meshes -------------------------------------------------------------------------------------

def test_sphere_mesh_volume_and_watertight(tmp_path):
    sphere = get_specimen("sphere", radius_um=5.0)
    mesh = specimen_mesh(sphere, voxel_um=0.25)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * 5.0 ** 3, rel=0.01)
    written = write_specimen_ply(sphere, tmp_path / "truth" / "mesh.ply", voxel_um=0.5)
    import trimesh

    loaded = trimesh.load(tmp_path / "truth" / "mesh.ply")
    assert loaded.is_watertight
    # Written in nanometres by default, and the header says so.
    np.testing.assert_allclose(loaded.bounds, written.bounds, rtol=1e-6)
    assert loaded.bounds[1, 0] == pytest.approx(5000.0, abs=300)
    header = (tmp_path / "truth" / "mesh.ply").read_bytes().split(b"end_header")[0]
    assert b"\ncomment units nm\n" in header and b"sphere" in header


# -- mesh files ---------------------------------------------------------------------------------

def test_mesh_specimen_of_a_box_reproduces_the_box_sdf(tmp_path):
    import trimesh

    from semrecon.sem.specimens import MeshSpecimen

    path = tmp_path / "box.stl"
    trimesh.creation.box(extents=(2.0, 3.0, 4.0)).export(path)
    specimen = MeshSpecimen.from_file(path, size_um=40.0, resolution=32, anchor="center",
                                      texture=0.0)
    assert specimen.info.dimensions_um["size_z"] == pytest.approx(40.0)
    box = get_specimen("box", size_um=(20.0, 30.0, 40.0))
    low, high = specimen._origin, specimen._grid_high
    points = np.random.default_rng(9).uniform(low, high, (5000, 3))
    error = np.abs(specimen.sdf(points) - box.sdf(points))
    assert error.max() <= specimen.voxel_um
    # Off the grid the SDF stays a lower bound of the distance.
    far = np.array([[60.0, 0, 0], [0, 0, -70.0], [50, 50, 50]])
    assert np.all(specimen.sdf(far) <= box.sdf(far) + 1e-9) and np.all(specimen.sdf(far) > 0)
    # The registry builds it too, with base anchoring by default.
    registered = get_specimen("mesh", path=str(path), size_um=20.0, resolution=16)
    assert registered.bounds_um[0, 2] == pytest.approx(-registered.texture_margin_um, abs=0.01)


def test_mesh_errors_name_the_file(tmp_path):
    with pytest.raises(ConfigError, match="needs path"):
        get_specimen("mesh")
    with pytest.raises(ConfigError, match=r"missing\.ply"):
        get_specimen("mesh", path=str(tmp_path / "missing.ply"))
    junk = tmp_path / "junk.ply"
    junk.write_text("not a mesh")
    with pytest.raises(ConfigError, match=r"junk\.ply"):
        get_specimen("mesh", path=str(junk))


# -- command line -------------------------------------------------------------------------------

def test_cli_lists_specimens_as_table_and_json(capsys):
    import json

    from semrecon.cli import main

    assert main(["specimens"]) == 0
    table = capsys.readouterr().out
    assert "multihole_cube" in table and "edge 47" in table
    assert main(["specimens", "cube", "--json"]) == 0
    (entry,) = json.loads(capsys.readouterr().out)
    assert entry["name"] == "multihole_cube" and entry["dimensions_um"]["edge"] == 47.0
    assert entry["parameters"]["edge_um"] == 47.0 and "cube" in entry["aliases"]
    assert main(["specimens", "nope"]) == 1
    assert "unknown specimen 'nope'" in capsys.readouterr().err


def test_preview_views_show_the_solid(tmp_path, capsys):
    from semrecon.cli import main
    from semrecon.sem.specimens.preview import render_view

    sphere = get_specimen("sphere", radius_um=10.0)
    top = render_view(sphere, 90.0, -90.0, width_px=31, field_um=30.0)
    # The ball covers the centre (brightest at its rim, secant law), not the corners.
    assert top[15, 15] > 0 and top[0, 0] == 0 and top[15, 9] > top[15, 15]
    lit = np.count_nonzero(top) * (30.0 / 31) ** 2
    assert lit == pytest.approx(np.pi * 10.0 ** 2, rel=0.1)
    out = tmp_path / "cube.png"
    assert main(["specimens", "cube", "--preview", str(out),
                 "--specimen-options", "substrate=false"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "wrote" in capsys.readouterr().out


def _radii_along(specimen, centres, radii, directions):
    """Distance from each centre to the first surface crossing along each direction (µm),
    by bisection between the centre (inside) and 1.6 radii out; shape (P, D)."""
    low = np.zeros((len(centres), len(directions)))
    high = np.broadcast_to(1.6 * radii[:, None], low.shape).copy()
    for _ in range(40):
        middle = 0.5 * (low + high)
        points = centres[:, None, :] + middle[..., None] * directions[None]
        inside = specimen.sdf(points.reshape(-1, 3)).reshape(low.shape) < 0
        low, high = np.where(inside, middle, low), np.where(inside, high, middle)
    return 0.5 * (low + high)


def test_particles_are_lumpy_and_fine_debris_lies_between_them():
    rng = np.random.default_rng(12)
    directions = rng.normal(size=(24, 3))
    directions[:, 2] = np.abs(directions[:, 2]) + 0.5  # upwards, away from the substrate
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    spreads = {}
    for lumpiness in (0.0, 0.2):
        specimen = get_specimen("particles", texture=0.0, lumpiness=lumpiness,
                                debris_count=0, clustering=0.0, count=30)
        centres, radii = specimen._spheres[:, :3], specimen._spheres[:, 3]
        found = _radii_along(specimen, centres, radii, directions) / radii[:, None]
        spreads[lumpiness] = np.median(found.max(axis=1) - found.min(axis=1))
        assert found.min() >= 1 - lumpiness - 1e-3 and found.max() <= 1 + lumpiness + 1e-3
    assert spreads[0.0] < 1e-3  # perfect spheres without lumps
    assert spreads[0.2] > 0.08  # visibly out of round with the default lumpiness
    default = get_specimen("particles", texture=0.0)
    assert default.parameters["debris_count"] == 400
    debris = default._spheres[-400:]
    assert np.all((debris[:, 3] >= 0.1) & (debris[:, 3] <= 0.4))
    assert np.all(default.sdf(debris[:, :3]) < 0)  # each grain is solid
    with pytest.raises(ConfigError, match="lumpiness"):
        get_specimen("particles", lumpiness=0.5)
    with pytest.raises(ConfigError, match="debris_count"):
        get_specimen("particles", debris_count=-1)
