"""The decisions of a rotation acquisition, on the hardware protocols alone.

Calibration, the controller and the per-angle step live here, apart from images and files,
so that the live acquisition (:mod:`semrecon.acquire.rotation`) and its replay
(:mod:`semrecon.acquire.replay`) run exactly the same code.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from semrecon.geometry import normalize_axis, rotation_about_axis
from semrecon.robot.calibration import calibrate_jacobian, calibrate_rotation_axis
from semrecon.robot.control import InSituRotationController, fine_position
from semrecon.robot.feedback import AnchorImaging
from semrecon.robot.kinematics import perpendicular
from semrecon.robot.observer import AnchorObserver
from semrecon.robot.protocols import AnchorObservation, AnchorSensor, Nanorobot

__all__ = [
    "NOMINAL_AXIS",
    "AngleStep",
    "build_controller",
    "calibrate_bench",
    "step_to_angle",
    "substep_limits",
]

#: The rotary positioner's mounting direction, where the axis calibration starts from.
NOMINAL_AXIS = (0.0, 1.0, 0.0)


def calibrate_bench(robot: Nanorobot, sensor: AnchorSensor, target_px, *, calibrate: bool,
                    nominal_jacobian, nominal_axis, nominal_anchor0_nm,
                    max_displacement_px: float, tolerance_px: float) -> dict[str, Any]:
    """Calibrate J, f and X₀ (or take the nominal values), then put the anchor on target.

    ``max_displacement_px`` bounds the image motion of the calibration moves (J) and,
    halved, the anchor's excursion during the rotation sweep, so the anchor stays in view.

    Returns
    -------
    dict
        ``calibration`` (J, f, X₀ and fit figures), ``target_px``, ``target_nm`` (x_d of
        eq. 3), ``reference_px``/``reference_nm`` (one pixel ↔ position pair fixing the
        observer's image offset) and ``start_deg``.
    """
    target = np.asarray(target_px, dtype=np.float64)
    if calibrate:
        jacobian = calibrate_jacobian(robot, sensor,
                                      max_displacement_px=max_displacement_px
                                      ).jacobian_px_per_nm
        axis_fit = calibrate_rotation_axis(robot, sensor, jacobian, target,
                                           recentre_px=max_displacement_px / 2.0,
                                           initial_axis=NOMINAL_AXIS)
        axis, anchor0 = axis_fit.axis, axis_fit.anchor0_nm
        calibration = {"method": "measured", "jacobian_px_per_nm": jacobian, "axis": axis,
                       "anchor0_nm": anchor0, "axis_residual_rms_px": axis_fit.residual_rms_px,
                       "axis_observations": len(axis_fit.angles_deg)}
        observation = sensor.observe(target)
    else:
        jacobian = np.asarray(nominal_jacobian, dtype=np.float64)
        axis = normalize_axis(nominal_axis, name="axis")
        anchor0 = perpendicular(nominal_anchor0_nm, axis)
        calibration = {"method": "nominal", "jacobian_px_per_nm": jacobian, "axis": axis,
                       "anchor0_nm": anchor0}
        observation = sensor.observe(None)
    result = fine_position(robot, sensor, jacobian, target, observation,
                           tolerance_px=tolerance_px)
    reading = robot.read()
    estimate = reading.position_nm + rotation_about_axis(
        axis, np.deg2rad(reading.rotation_deg)) @ anchor0
    return {"calibration": calibration, "target_px": target, "target_nm": estimate,
            "reference_px": result.observation.uv, "reference_nm": estimate,
            "start_deg": reading.rotation_deg}


#: Share of the linear positioners' maximum step one rotation step may displace the anchor
#: by: the compensation adds the correction of the estimate's error (≲ 1 µm) to the
#: displacement. With the paper's 451 µm lever one move follows up to 5.72°.
COMPENSATION_SHARE = 0.9
#: Share of the image's smaller side the anchor may leave its target by before the PID's
#: compensation (eq. 3 observes the anchor after rotating, so it must still be in view).
IN_VIEW_SHARE = 0.4


def substep_limits(spec, method: str, size_px, jacobian_px_per_nm) -> dict[str, float]:
    """Limits of one control step, for :func:`step_to_angle`'s sub-steps.

    Parameters
    ----------
    spec : semrecon.robot.PositionerSpec
        The positioners' step limits.
    method : {"pid", "feedforward"}
    size_px : (int, int)
        The full frame (width, height).
    jacobian_px_per_nm : array_like, shape (3, 3)
        The calibrated J.

    Returns
    -------
    dict
        ``max_rotation_deg`` and ``max_displacement_nm`` (JSON-ready, for the journal, so
        that a resume or a replay splits the rotations exactly as the acquisition did).
    """
    displacement = COMPENSATION_SHARE * spec.linear.max_step_nm
    if method == "pid":
        gain = np.linalg.norm(np.asarray(jacobian_px_per_nm, dtype=np.float64)[:2], 2)
        displacement = min(displacement, IN_VIEW_SHARE * min(size_px) / gain)
    return {"max_rotation_deg": float(spec.rotary.max_step_deg),
            "max_displacement_nm": float(displacement)}


def build_controller(header: dict[str, Any], robot: Nanorobot, sensor: AnchorSensor, *,
                     method: str, tolerance_px: float,
                     repeatability_nm: float) -> InSituRotationController:
    """The observer and controller of :func:`calibrate_bench`'s result.

    The header's ``substep_limits`` (:func:`substep_limits`) bound each control step; a
    journal written before they existed has none, and its rotations stay in one step.
    """
    calibration = header["calibration"]
    jacobian = np.asarray(calibration["jacobian_px_per_nm"], dtype=np.float64)
    imaging = AnchorImaging(jacobian, header["reference_px"], header["reference_nm"])
    observer = AnchorObserver(imaging, calibration["axis"], header["reference_nm"],
                              linear_repeatability_nm=repeatability_nm)
    limits = header.get("substep_limits") or {}
    return InSituRotationController(robot, sensor, observer, header["target_px"],
                                    header["target_nm"], method=method,  # type: ignore[arg-type]
                                    tolerance_px=tolerance_px,
                                    max_rotation_step_deg=limits.get("max_rotation_deg", np.inf),
                                    max_step_displacement_nm=limits.get("max_displacement_nm",
                                                                        np.inf))


@dataclass(frozen=True)
class AngleStep:
    """What it took to put the anchor back in place at one angle."""

    coarse_error_px: float
    fine_steps: int
    final: AnchorObservation
    substeps: int = 1


def step_to_angle(controller: InSituRotationController, target_deg: float) -> AngleStep:
    """Rotate to ``target_deg`` (from the current reading) and put the anchor on target.

    A rotation whose displacement of the anchor the controller's limits do not allow in one
    move is split into equal control steps (:meth:`InSituRotationController.substeps`),
    each with its coarse step and fine positioning; the returned coarse error is the last
    step's, the fine steps are summed. At the starting angle there is nothing to rotate:
    the anchor is observed and fine positioned only.
    """
    start = controller.robot.read().rotation_deg
    delta = target_deg - start
    if abs(delta) > 1e-9:
        count = controller.substeps(delta)
        fine_steps = 0
        for index in range(1, count + 1):
            # Aim at the sub-target, not by the nominal increment: rounding cannot add up.
            step = controller.step(start + delta * index / count
                                   - controller.robot.read().rotation_deg)
            fine_steps += step.fine_steps
        return AngleStep(step.coarse_error_px, fine_steps, step.final, substeps=count)
    observation = controller.observe()
    result = fine_position(controller.robot, controller.sensor, controller.jacobian,
                           controller.target_px, observation,
                           tolerance_px=controller.tolerance_px, observer=controller.observer)
    return AngleStep(float(np.linalg.norm(observation.uv - controller.target_px)),
                     result.steps, result.observation)
