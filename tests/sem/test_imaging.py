"""Secondary-electron signal and noise against analytic answers (physics.md §6)."""

import numpy as np
import pytest
from scipy import ndimage

from semrecon.core import AffineCamera
from semrecon.geometry import PAPER_ROTATION_AXIS, default_t0_nm, rotation_series_pose
from semrecon.sem import SemSettings, render_view
from semrecon.sem.imaging import edge_fraction, flat_reference_yield
from semrecon.sem.render import soft_shadow
from tests.sem.analytic_shapes import BoxSpecimen, SlabSpecimen, SphereSpecimen

#: Only the secant law and material yield: no edge term, no detector, no blur or noise.
SECANT_ONLY = SemSettings(edge_gain=0.0, detector_weight=0.0, blur_sigma_px=0.0,
                          amplifier_sigma=0.0, frames=1, gain=0.2, offset=0.05)


def _top_view(width=24, height=20, pixel_nm=200.0):
    camera = AffineCamera.from_pixel_size(pixel_nm, width, height)
    return camera, rotation_series_pose(0.0, PAPER_ROTATION_AXIS, default_t0_nm(camera))


def _face_level(specimen, settings, **kwargs):
    camera, pose = _top_view(**kwargs)
    view = render_view(specimen, camera, pose, settings=settings, rng=0)
    assert view.mask.all()
    return view.clean - settings.offset


@pytest.mark.parametrize("exponent", [0.8, 1.3])
@pytest.mark.parametrize("theta_deg", [20.0, 45.0, 60.0])
def test_a_face_tilted_by_theta_is_brighter_by_sec_theta_to_the_n(theta_deg, exponent):
    settings = SECANT_ONLY.with_changes(secant_exponent=exponent)
    flat = _face_level(SlabSpecimen(0.0), settings)
    tilted = _face_level(SlabSpecimen(theta_deg), settings)
    expected = np.cos(np.deg2rad(theta_deg)) ** -exponent
    assert np.allclose(flat, settings.gain, rtol=1e-5)
    assert np.allclose(tilted / flat, expected, rtol=1e-4)


def test_secant_law_is_clamped_at_max_tilt():
    settings = SECANT_ONLY.with_changes(max_tilt_deg=60.0, gain=0.05)
    level = _face_level(SlabSpecimen(75.0, half_width_um=200.0), settings)
    assert np.allclose(level / settings.gain, 2.0, rtol=1e-4)  # sec 60° = 2


def test_material_yield_scales_the_signal():
    base = _face_level(SlabSpecimen(0.0, yield_value=1.0), SECANT_ONLY)
    heavy = _face_level(SlabSpecimen(0.0, yield_value=1.7), SECANT_ONLY)
    off = _face_level(SlabSpecimen(0.0, yield_value=1.7),
                      SECANT_ONLY.with_changes(material_contrast=False))
    assert np.allclose(heavy / base, 1.7, rtol=1e-5)
    assert np.allclose(off, base, rtol=1e-6)


def test_edge_fraction_is_one_half_on_any_plane_and_more_at_a_convex_edge():
    rng = np.random.default_rng(3)
    for _ in range(5):
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)

        def plane(points, normal=normal):
            return points @ normal

        points = rng.normal(size=(10, 3))
        points -= (points @ normal)[:, None] * normal  # onto the plane
        assert np.allclose(edge_fraction(plane, points, radius_um=0.7, samples=16), 0.5)
    box = BoxSpecimen((5.0, 5.0, 5.0))
    edge = edge_fraction(box.sdf, np.array([[5.0, 0.0, 5.0]]), radius_um=0.7, samples=64)
    corner = edge_fraction(box.sdf, np.array([[5.0, 5.0, 5.0]]), radius_um=0.7, samples=64)

    def inside_corner(points):  # the complement of the box: a concave corner
        return -box.sdf(points)

    crevice = edge_fraction(inside_corner, np.array([[5.0, 0.0, 5.0]]), radius_um=0.7,
                            samples=64)
    # exact volume fractions: 3/4 at a 90° edge, 7/8 at a corner, 1/4 in a 90° crevice
    assert edge[0] == pytest.approx(0.75, abs=0.04)
    assert corner[0] == pytest.approx(0.875, abs=0.04)
    assert crevice[0] == pytest.approx(0.25, abs=0.04)


def test_edges_are_brighter_than_the_face_they_bound():
    settings = SECANT_ONLY.with_changes(edge_gain=2.0, interaction_radius_um=0.8)
    camera, pose = _top_view(60, 60, 200.0)
    view = render_view(BoxSpecimen((4.0, 4.0, 2.0)), camera, pose, settings=settings, rng=0)
    face = view.clean[30, 30]
    # flat faces stay at the gain: the edge term is normalised to ½ on planes
    assert face - settings.offset == pytest.approx(settings.gain, rel=1e-4)
    border_column = np.nonzero(view.mask[30])[0].max()
    assert view.clean[30, border_column] > face + 0.02


def test_faces_turned_towards_the_detector_are_brighter_and_shadows_fall_away_from_it():
    settings = SECANT_ONLY.with_changes(detector_weight=1.0, detector_azimuth_deg=0.0,
                                        detector_elevation_deg=45.0,
                                        shadow_softness_deg=5.0)
    towards = _face_level(SlabSpecimen(30.0), settings)  # normal tilted towards +x
    away = _face_level(SlabSpecimen(-30.0), settings)
    # facing (1 + n·l)/2: cos 15° towards, cos 75° away; the detector stands 15° above the
    # far face, out of its 5° penumbra
    ratio = (1 + np.cos(np.deg2rad(15.0))) / (1 + np.cos(np.deg2rad(75.0)))
    assert np.allclose(towards / away, ratio, rtol=1e-3)

    def scene(points):  # a wall of height 5 µm at x = 0 on the plane z = 0
        wall = BoxSpecimen((0.5, 50.0, 5.0)).sdf(points - [0.0, 0.0, 0.0])
        return np.minimum(wall, points[:, 2])

    bounds = np.array([[-60.0, -60.0, -1.0], [60.0, 60.0, 6.0]])
    detector = np.array([np.cos(np.deg2rad(30.0)), 0.0, np.sin(np.deg2rad(30.0))])
    points = np.array([[-3.0, 0.0, 0.0], [-40.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    up = np.tile([0.0, 0.0, 1.0], (3, 1))
    visibility = soft_shadow(scene, points, up, detector, bounds, penumbra_deg=10.0,
                             bias_um=0.05)
    # behind the wall (seen from the detector) in shadow; far behind and in front, lit
    assert visibility[0] < 0.05
    assert visibility[1] > 0.95 and visibility[2] > 0.95


@pytest.mark.parametrize("clearance_deg", [2.0, 5.0, 10.0, 15.0, 19.0, 24.0])
def test_penumbra_above_a_top_edge_follows_the_closest_approach_angle(clearance_deg):
    """A thin wall 10 µm tall on a plane; the detector 30° up. A plane point whose detector
    ray clears the wall's top edge by the angle β has, by Quilez's estimator taken over the
    whole ray, min(k·h/t) = k·sin β (k = 1/tan α), then smoothstep. The occluder box ends
    1 µm above the wall: stopping the march there cut the penumbra off (visibility 1 for
    β ≳ 5°), a sharp far end of every shadow."""
    wall = BoxSpecimen((0.05, 60.0, 5.0), centre_um=(0.0, 0.0, 5.0))

    def scene(points):
        return np.minimum(wall.sdf(points), points[:, 2])

    penumbra = 20.0
    elevation = np.deg2rad(30.0)
    detector = np.array([np.cos(elevation), 0.0, np.sin(elevation)])
    bounds = np.array([[-120.0, -60.0, -1.0], [1.0, 60.0, 11.0]])
    distance = 10.0 / np.tan(elevation - np.deg2rad(clearance_deg))
    visibility = soft_shadow(scene, np.array([[-distance, 0.0, 0.0]]),
                             np.array([[0.0, 0.0, 1.0]]), detector, bounds,
                             penumbra_deg=penumbra, bias_um=0.05)
    share = min(np.sin(np.deg2rad(clearance_deg)) / np.tan(np.deg2rad(penumbra)), 1.0)
    assert visibility[0] == pytest.approx(share * share * (3 - 2 * share), abs=0.03)


def test_flat_reference_makes_gain_the_grey_level_of_a_flat_face():
    settings = SemSettings(blur_sigma_px=0.0, amplifier_sigma=0.0, frames=1)
    assert flat_reference_yield(settings) > 1.0
    level = _face_level(SlabSpecimen(0.0, half_width_um=200.0), settings)
    assert np.allclose(level, settings.gain, rtol=1e-4)


@pytest.mark.parametrize("jitter", [0.0, 0.3])
def test_averaging_n_frames_lowers_the_noise_by_sqrt_n(jitter):
    """Both the one-draw path and the frame-by-frame path (jitter) follow the √N law."""
    camera, pose = _top_view(64, 64, 200.0)
    slab = SlabSpecimen(0.0, half_width_um=200.0)
    spread = {}
    for frames in (1, 16):
        settings = SemSettings(frames=frames, dose=10.0, amplifier_sigma=0.02, gain=0.35,
                               offset=0.1, jitter_px=jitter)
        view = render_view(slab, camera, pose, settings=settings, rng=11)
        residual = (view.image - view.clean).astype(np.float64)
        assert abs(residual.mean()) < 4 * residual.std() / 64  # unbiased
        spread[frames] = residual.std()
        # the model's own prediction: Poisson at the dose plus amplifier noise, over N frames
        predicted = np.sqrt((settings.gain**2 / settings.dose + settings.amplifier_sigma**2)
                            / frames)
        assert spread[frames] == pytest.approx(predicted, rel=0.06)
    assert spread[1] / spread[16] == pytest.approx(4.0, rel=0.08)


def test_same_seed_same_image_and_other_seed_other_noise():
    camera, pose = _top_view(32, 32)
    sphere = SphereSpecimen(2.5)
    first = render_view(sphere, camera, pose, rng=5)
    again = render_view(sphere, camera, pose, rng=np.random.default_rng(5))
    other = render_view(sphere, camera, pose, rng=6)
    assert np.array_equal(first.image, again.image)
    assert not np.array_equal(first.image, other.image)
    assert np.array_equal(first.clean, other.clean)


def test_vacuum_is_dark_and_a_substrate_is_lit_with_the_specimen_shadow_on_it():
    camera, pose = _top_view(80, 80, 250.0)
    box = BoxSpecimen((3.0, 3.0, 3.0))
    quiet = dict(amplifier_sigma=0.0, frames=1, blur_sigma_px=0.0)
    vacuum = render_view(box, camera, pose, settings=SemSettings(**quiet), rng=0)
    # vacuum is at the black level, except where a pixel's area reaches the specimen
    away = ~ndimage.binary_dilation(vacuum.mask, iterations=2)
    assert np.allclose(vacuum.clean[away], SemSettings().offset)
    settings = SemSettings(background="substrate", detector_azimuth_deg=0.0, **quiet)
    view = render_view(box, camera, pose, settings=settings, rng=0)
    assert np.array_equal(view.mask, vacuum.mask)  # the substrate is not the specimen
    assert np.all(np.isnan(view.depth_nm[~view.mask]))
    far = view.clean[5, 5] - settings.offset
    assert far == pytest.approx(settings.gain, rel=0.02)  # a flat face-on surface
    # u runs along +x: the detector at azimuth 0 lies to the right, the shadow to the left
    left_of_box = view.clean[40, np.nonzero(view.mask[40])[0].min() - 3]
    right_of_box = view.clean[40, np.nonzero(view.mask[40])[0].max() + 3]
    assert left_of_box < right_of_box - 0.03


def test_drift_blurs_along_its_direction_but_keeps_the_image_centred():
    camera, pose = _top_view(48, 48, 200.0)
    box = BoxSpecimen((2.1, 1.7, 1.0))
    base = dict(dose=1e6, amplifier_sigma=0.0, frames=9, gain=0.2)  # nothing clips
    still = render_view(box, camera, pose, settings=SemSettings(**base), rng=0).image
    moved = render_view(box, camera, pose, rng=0, settings=SemSettings(
        drift_px_per_frame=0.5, drift_direction_deg=0.0, **base)).image

    def centroid_u(image):
        weight = image - image.min()
        return (weight * np.arange(48)[None, :]).sum() / weight.sum()

    assert centroid_u(moved) == pytest.approx(centroid_u(still), abs=0.05)
    row = 24
    assert np.abs(np.diff(moved[row])).max() < 0.8 * np.abs(np.diff(still[row])).max()


def test_settings_read_back_from_their_dict():
    # What a dataset records (metadata["sem_settings"]) gives the same settings again; the
    # derived interaction radius and keys of another version are left out.
    settings = SemSettings(edge_gain=1.0, secant_exponent=1.3, blur_sigma_px=0.4)
    recorded = settings.to_dict()
    assert "interaction_radius_um_effective" in recorded
    assert SemSettings.from_dict(recorded) == settings
    assert SemSettings.from_dict({**recorded, "retired_option": 3}) == settings
    assert SemSettings.from_dict({}) == SemSettings()
