"""PID (eq. 3), fine positioning (eq. 4), feed-forward and the in-situ rotation loop."""

from __future__ import annotations

import numpy as np
import pytest

from semrecon.acquire.insitu import step_to_angle, substep_limits
from semrecon.core.records import PAPER_JACOBIAN_PX_PER_NM
from semrecon.robot import (
    AnchorImaging,
    AnchorObserver,
    InSituRotationController,
    MotionLimitError,
    PidController,
    PidGains,
    PositionerSpec,
    PositioningError,
    TrackingLostError,
    fine_position,
    fine_positioning_move,
    rotation_feedforward,
    rotation_substeps,
)

from .conftest import TARGET_PX, make_bench

J = PAPER_JACOBIAN_PX_PER_NM


def test_pid_is_eq3_with_the_sign_that_shrinks_the_error():
    pid = PidController(PidGains(0.6, 0.05, 0.1))
    e1, e2 = np.array([100.0, 0, 0]), np.array([60.0, 0, 0])
    np.testing.assert_allclose(pid.step(e1), -(0.6 * e1 + 0.05 * e1))
    np.testing.assert_allclose(pid.step(e2), -(0.6 * e2 + 0.05 * (e1 + e2) + 0.1 * (e2 - e1)))


def test_fine_positioning_move_is_eq4():
    move = fine_positioning_move(J, [12.0, -7.0])
    np.testing.assert_allclose(J @ move, [12.0, -7.0, 0.0], atol=1e-12)


def test_feedforward_cancels_a_rotation_exactly_without_noise():
    robot, _, geometry = make_bench(noise_free=True)
    robot.move_linear([3_000.0, -2_000.0, 1_000.0])
    before = robot.true_anchor_nm()
    move = rotation_feedforward(geometry.axis, 1.0, before, robot.read().position_nm)
    robot.rotate(1.0)
    robot.move_linear(move)
    assert np.linalg.norm(robot.true_anchor_nm() - before) < 1.0  # 1 nm resolution


def _offset_start(robot, pixels):
    robot.move_linear(np.linalg.solve(J, [pixels, 0.0, 0.0]))


def test_fine_positioning_with_a_20_percent_wrong_jacobian_converges_in_more_steps():
    steps = {}
    for name, jacobian in (("exact", J), ("scaled", 1.2 * J), ("short", 0.8 * J),
                           ("skewed", J @ np.array([[1.0, 0.2, 0], [-0.2, 1.0, 0], [0, 0, 1]]))):
        robot, sensor, _ = make_bench(noise_free=True)
        _offset_start(robot, 40.0)
        result = fine_position(robot, sensor, jacobian, TARGET_PX, sensor.observe(),
                               tolerance_px=0.5)
        assert np.linalg.norm(sensor.true_px() - TARGET_PX) < 0.5
        steps[name] = result.steps
    assert steps["exact"] == 1
    assert all(steps[name] > steps["exact"] for name in ("scaled", "short", "skewed"))


def test_fine_positioning_that_cannot_converge_raises():
    robot, sensor, _ = make_bench(noise_free=True)
    _offset_start(robot, 40.0)
    with pytest.raises(PositioningError, match="after 5 steps"):
        fine_position(robot, sensor, 0.6 * J, TARGET_PX, sensor.observe(), max_steps=5)


def _controller(method, bench, **kwargs):
    robot, sensor, geometry = bench
    imaging = AnchorImaging(J, TARGET_PX, geometry.anchor0_nm)
    observer = AnchorObserver(imaging, geometry.axis, geometry.anchor0_nm)
    return InSituRotationController(robot, sensor, observer, TARGET_PX, geometry.anchor0_nm,
                                    method=method, **kwargs)


@pytest.mark.parametrize("method", ["pid", "feedforward"])
def test_in_situ_rotation_keeps_the_anchor_within_2_px(method):
    bench = make_bench()
    controller = _controller(method, bench)
    records = [controller.step(1.0) for _ in range(30)]
    assert all(r.final_error_px < 2.0 for r in records)
    assert abs(bench[0].read().rotation_deg - 30.0) < 1e-9
    coarse = np.mean([r.coarse_error_px for r in records])
    # The paper's PID leaves ~40 % of a 1° step's image motion (up to ≈ 17 px at these
    # angles); the feed-forward predicts the motion and leaves well under a pixel.
    assert (coarse > 2.0) if method == "pid" else (coarse < 1.0)


def test_the_anchor_leaving_the_view_stops_with_a_clear_error():
    robot, sensor, _ = make_bench(image_size=(200, 160))
    with pytest.raises(TrackingLostError, match="left the 200×160 px field of view"):
        for _ in range(20):
            robot.rotate(1.0)
            sensor.observe()


def test_rotation_substeps_keep_each_chord_within_the_limit():
    axis = np.array([0.0, 1.0, 0.0])
    arm = np.array([400_000.0, 123_456.0, 0.0])  # 400 µm from the axis, and along it
    # A chord of 2 r sin(δ/2) ≤ 25 µm allows δ ≤ 2 arcsin(25/800) = 3.581° per step.
    assert rotation_substeps(10.0, axis, arm, max_rotation_deg=10.0,
                             max_displacement_nm=25_000.0) == 3
    assert rotation_substeps(-3.5, axis, arm, max_rotation_deg=10.0,
                             max_displacement_nm=25_000.0) == 1
    assert rotation_substeps(3.6, axis, arm, max_rotation_deg=10.0,
                             max_displacement_nm=25_000.0) == 2
    # On the axis only the rotary limit counts; a rotation of exactly the limit is one step.
    on_axis = np.array([0.0, 5_000.0, 0.0])
    assert rotation_substeps(10.0, axis, on_axis, max_rotation_deg=10.0,
                             max_displacement_nm=25_000.0) == 1
    assert rotation_substeps(20.0, axis, on_axis, max_rotation_deg=10.0,
                             max_displacement_nm=25_000.0) == 2
    assert rotation_substeps(0.0, axis, arm, max_rotation_deg=1.0,
                             max_displacement_nm=1.0) == 1


@pytest.mark.parametrize("method", ["pid", "feedforward"])
def test_a_large_rotation_in_control_steps_keeps_the_anchor_in_place(method):
    bench = make_bench()
    limits = substep_limits(PositionerSpec(), method, (640, 480), J)
    controller = _controller(method, bench, max_rotation_step_deg=limits["max_rotation_deg"],
                             max_step_displacement_nm=limits["max_displacement_nm"])
    step = step_to_angle(controller, 20.0)
    # 20° about an axis 400 µm away moves the anchor by 139 µm: in one move the linear
    # positioners (≤ 50 µm a step) cannot follow, nor could the PID see the anchor again.
    # Feed-forward: chords ≤ 45 µm (0.9 of the linear step), 6.45°; PID: ≤ 38 µm so that the
    # anchor stays within 0.4 × 480 px of its target, 5.45°. Four steps either way.
    assert step.substeps == 4
    assert abs(bench[0].read().rotation_deg - 20.0) < 1e-9
    assert np.linalg.norm(bench[1].true_px() - TARGET_PX) < 2.0
    # In one step: the rotary positioner refuses 20°, and the feed-forward's 70 µm
    # compensation of a 10° step is refused by the linear ones (the PID's eq. 3 moves
    # only 0.6 of it, ≤ 38 µm per axis here, and follows in more fine steps).
    with pytest.raises(MotionLimitError, match="maximum step is 10°"):
        _controller(method, make_bench()).step(20.0)
    if method == "feedforward":
        with pytest.raises(MotionLimitError, match="maximum step is 50000 nm"):
            _controller(method, make_bench()).step(10.0)
