"""In-situ rotation control: PID (eq. 3), fine positioning (eq. 4) and a feed-forward option.

Per rotation step the paper (NanoNeRF Sec. III-B) runs

1. *coarse*: rotate by Δθ; the Kalman observer (:mod:`semrecon.robot.observer`) estimates
   the anchor X̂ from its image position; a PID on e = X̂ − x_d commands the three linear
   axes, ``u = −(K_P e + K_I Σe + K_D (e − e_prev))`` with (K_P, K_I, K_D) = (0.6, 0, 0.1)
   (the sign makes the error shrink; physics.md §3);
2. *fine*: repeat ``u_f = J⁻¹ [Δu, Δv, 0]ᵀ`` until the anchor is within 2 px of its target.

``method="feedforward"`` (ours, beside the paper's) replaces step 1 by the displacement the
calibrated model predicts for the rotation, ``u = −(R(f, Δθ) − I)(X̂ − p) − (X̂ − x_d)``,
commanded with the rotation, so the anchor hardly moves in the first place; fine
positioning follows as before. ``benchmarks/bench_insitu.py`` compares the two.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from semrecon.core.errors import ConfigError
from semrecon.core.records import StageReading
from semrecon.geometry.rotations import rotation_about_axis
from semrecon.robot.kinematics import perpendicular
from semrecon.robot.observer import AnchorObserver
from semrecon.robot.protocols import AnchorObservation, AnchorSensor, Nanorobot
from semrecon.robot.safety import PositioningError

__all__ = [
    "CONTROL_METHODS",
    "FinePositioningResult",
    "InSituRotationController",
    "PidController",
    "PidGains",
    "RotationStepRecord",
    "fine_position",
    "fine_positioning_move",
    "rotation_feedforward",
    "rotation_substeps",
]

CONTROL_METHODS = ("pid", "feedforward")


@dataclass(frozen=True)
class PidGains:
    """(K_P, K_I, K_D) of eq. 3; defaults are the paper's (0.6, 0, 0.1), Sec. IV-A."""

    kp: float = 0.6
    ki: float = 0.0
    kd: float = 0.1


class PidController:
    """Discrete PID of NanoNeRF eq. 3, signed so that the error shrinks.

    ``u_t = −(K_P e_t + K_I Σ_{n≤t} e_n + K_D (e_t − e_{t−1}))`` with e_t = X̂_t − x_d; the
    first call has no previous error and so no derivative term.
    """

    def __init__(self, gains: PidGains | None = None) -> None:
        self.gains = gains or PidGains()
        self.integral = np.zeros(3)
        self.previous: np.ndarray | None = None

    def step(self, error_nm) -> np.ndarray:
        """The compensation u_t (nm, shape (3,)) for the error e_t (nm)."""
        error = np.asarray(error_nm, dtype=np.float64).reshape(3)
        self.integral = self.integral + error
        derivative = np.zeros(3) if self.previous is None else error - self.previous
        self.previous = error
        g = self.gains
        return -(g.kp * error + g.ki * self.integral + g.kd * derivative)

    def state_dict(self) -> dict[str, Any]:
        return {"integral": self.integral.tolist(),
                "previous": None if self.previous is None else self.previous.tolist()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.integral = np.array(state["integral"], dtype=np.float64)
        self.previous = None if state["previous"] is None else np.array(state["previous"])


def fine_positioning_move(jacobian_px_per_nm, delta_px) -> np.ndarray:
    """Eq. 4: ``u_f = J⁻¹ [Δu, Δv, 0]ᵀ``, the move that shifts the image by (Δu, Δv).

    Parameters
    ----------
    jacobian_px_per_nm : array_like, shape (3, 3)
    delta_px : array_like, shape (2,)
        Image displacement still to remove, target − current (pixels).

    Returns
    -------
    ndarray, shape (3,)
        Linear move (nm); it has no component along w, so it leaves the depth alone.
    """
    delta = np.zeros(3)
    delta[:2] = np.asarray(delta_px, dtype=np.float64).reshape(2)
    return np.linalg.solve(np.asarray(jacobian_px_per_nm, dtype=np.float64), delta)


def rotation_feedforward(axis, delta_deg: float, anchor_nm, linear_reading_nm) -> np.ndarray:
    """The linear move that cancels the displacement a rotation step causes (eq. 1).

    Rotating by Δθ about the axis through p moves the anchor by (R(f, Δθ) − I)(X − p); this
    returns its negative (nm, shape (3,)).
    """
    rotation = rotation_about_axis(axis, np.deg2rad(delta_deg))
    arm = np.asarray(anchor_nm, dtype=np.float64) - np.asarray(linear_reading_nm, dtype=float)
    return -(rotation - np.eye(3)) @ arm


def rotation_substeps(delta_deg: float, axis, arm_nm, *, max_rotation_deg: float,
                      max_displacement_nm: float) -> int:
    """How many equal control steps a rotation by ``delta_deg`` must be split into.

    NanoNeRF Sec. III-B: "even small rotation angles can result in significant unexpected
    displacement of the sample … the nanorobot employs several control steps to maintain
    sample's in-situ". Rotating by δ about f moves a point at distance r from the axis by
    the chord 2 r sin(|δ|/2) (eq. 1); each step must stay within the rotary positioner's
    step limit and move the anchor by at most ``max_displacement_nm`` (what the linear
    compensation can follow in one move and the image still holds).

    Parameters
    ----------
    delta_deg : float
        The whole rotation (degrees).
    axis : array_like, shape (3,)
        Unit rotation axis f.
    arm_nm : array_like, shape (3,)
        The anchor relative to a point on the axis (nm); only its part perpendicular to f,
        the misalignment r, matters.
    max_rotation_deg, max_displacement_nm : float
        Limits per step (``inf`` for none).

    Returns
    -------
    int
        The number of steps, ≥ 1.
    """
    angle = abs(float(delta_deg))
    if angle == 0.0:
        return 1
    radius = float(np.linalg.norm(perpendicular(arm_nm, axis)))
    largest = float(max_rotation_deg)
    if 2.0 * radius > max_displacement_nm:
        largest = min(largest, float(np.degrees(2.0 * np.arcsin(max_displacement_nm
                                                                 / (2.0 * radius)))))
    # The tolerance keeps a rotation of exactly the limit in one step despite rounding.
    return max(1, int(np.ceil(angle / largest - 1e-9)))


@dataclass(frozen=True)
class FinePositioningResult:
    """Outcome of :func:`fine_position`: moves made and where the anchor ended up."""

    steps: int
    observation: AnchorObservation
    error_px: float


def fine_position(robot: Nanorobot, sensor: AnchorSensor, jacobian_px_per_nm, target_px,
                  start: AnchorObservation, *, tolerance_px: float = 2.0,
                  max_steps: int = 20, observer: AnchorObserver | None = None
                  ) -> FinePositioningResult:
    """Repeat eq. 4 until the tracked anchor is within ``tolerance_px`` of ``target_px``.

    Parameters
    ----------
    robot, sensor
        The nanorobot and the SEM feedback.
    jacobian_px_per_nm : array_like, shape (3, 3)
        The (calibrated) J used to invert image displacements.
    target_px : array_like, shape (2,)
        Where the anchor should be (u, v).
    start : AnchorObservation
        The latest observation of the anchor.
    observer : AnchorObserver, optional
        Kept informed of every move and observation.

    Raises
    ------
    PositioningError
        If ``max_steps`` moves do not bring the anchor within the tolerance.
    """
    target = np.asarray(target_px, dtype=np.float64).reshape(2)
    jacobian = np.asarray(jacobian_px_per_nm, dtype=np.float64)
    observation = start
    steps = 0
    while (error := float(np.linalg.norm(target - observation.uv))) >= tolerance_px:
        if steps >= max_steps:
            raise PositioningError(
                f"fine positioning left the anchor {error:.2f} px from its target after "
                f"{max_steps} steps (tolerance {tolerance_px:g} px); check the Jacobian."
            )
        before = robot.read().position_nm
        after = robot.move_linear(fine_positioning_move(jacobian, target - observation.uv))
        moved = after.position_nm - before
        expected = observation.uv + jacobian[:2] @ moved
        if observer is not None:
            observer.predict_translation(moved)
        observation = sensor.observe(expected)
        if observer is not None:
            observer.update(observation.uv)
        steps += 1
    return FinePositioningResult(steps, observation, error)


@dataclass(frozen=True)
class RotationStepRecord:
    """What one in-situ rotation step did.

    Parameters
    ----------
    commanded, measured : StageReading
        Targets and readings once the anchor is back in place.
    coarse : AnchorObservation
        The anchor after the coarse step (rotation + PID or feed-forward), before fine
        positioning: the error of the paper's Fig. 7a.
    final : AnchorObservation
        The anchor after fine positioning.
    fine_steps : int
        Eq. 4 moves needed.
    estimate_nm : ndarray, shape (3,)
        The observer's X̂ at the end.
    """

    commanded: StageReading
    measured: StageReading
    coarse: AnchorObservation
    final: AnchorObservation
    fine_steps: int
    estimate_nm: np.ndarray
    coarse_error_px: float = field(default=0.0)
    final_error_px: float = field(default=0.0)


class InSituRotationController:
    """Keep the anchor in place while the rotary positioner turns (NanoNeRF Sec. III-B).

    Parameters
    ----------
    robot : Nanorobot
    sensor : AnchorSensor
    observer : AnchorObserver
        Initialised at the calibrated anchor position; its J and axis are the calibrated
        ones the controller uses.
    target_px : array_like, shape (2,)
        Where the anchor must stay in the image (u, v).
    target_nm : array_like, shape (3,)
        x_d of eq. 3: where the anchor must stay in {M} (nm).
    method : {"pid", "feedforward"}
        The paper's PID (eq. 3) or the calibrated-model feed-forward (module notes).
    gains : PidGains
    tolerance_px : float
        Fine positioning stops below this image error (2 px in the paper).
    max_fine_steps : int
    after_coarse : callable, optional
        Called with no argument right after the coarse step (a benchmark reads the true
        error there).
    max_rotation_step_deg, max_step_displacement_nm : float
        Limits of one control step for :meth:`substeps` (default: none).
    """

    def __init__(self, robot: Nanorobot, sensor: AnchorSensor, observer: AnchorObserver,
                 target_px, target_nm, *, method: Literal["pid", "feedforward"] = "pid",
                 gains: PidGains | None = None, tolerance_px: float = 2.0,
                 max_fine_steps: int = 20,
                 after_coarse: Callable[[], None] | None = None,
                 max_rotation_step_deg: float = np.inf,
                 max_step_displacement_nm: float = np.inf) -> None:
        if method not in CONTROL_METHODS:
            raise ConfigError(f"method must be one of {CONTROL_METHODS}, got {method!r}.")
        self.robot = robot
        self.sensor = sensor
        self.observer = observer
        self.target_px = np.asarray(target_px, dtype=np.float64).reshape(2)
        self.target_nm = np.asarray(target_nm, dtype=np.float64).reshape(3)
        self.method = method
        self.pid = PidController(gains)
        self.tolerance_px = float(tolerance_px)
        self.max_fine_steps = int(max_fine_steps)
        self.after_coarse = after_coarse
        self.max_rotation_step_deg = float(max_rotation_step_deg)
        self.max_step_displacement_nm = float(max_step_displacement_nm)

    @property
    def jacobian(self) -> np.ndarray:
        return self.observer.imaging.jacobian_px_per_nm

    def _move(self, delta_nm) -> None:
        before = self.robot.read().position_nm
        after = self.robot.move_linear(delta_nm)
        self.observer.predict_translation(after.position_nm - before)

    def _rotate(self, delta_deg: float) -> None:
        before = self.robot.read()
        after = self.robot.rotate(delta_deg)
        self.observer.predict_rotation(after.rotation_deg - before.rotation_deg,
                                       before.position_nm)

    def substeps(self, delta_deg: float) -> int:
        """Control steps a rotation by ``delta_deg`` needs (:func:`rotation_substeps`).

        The misalignment is the observer's: its anchor estimate relative to the axis
        through the current linear reading.
        """
        arm = self.observer.estimate_nm - self.robot.read().position_nm
        return rotation_substeps(delta_deg, self.observer.axis, arm,
                                 max_rotation_deg=self.max_rotation_step_deg,
                                 max_displacement_nm=self.max_step_displacement_nm)

    def observe(self) -> AnchorObservation:
        """Scan where the observer expects the anchor, track it and fuse the result."""
        observation = self.sensor.observe(self.observer.expected_px())
        self.observer.update(observation.uv)
        return observation

    def coarse_step(self, delta_deg: float) -> AnchorObservation:
        """Rotate by ``delta_deg`` and compensate coarsely; return the anchor afterwards."""
        if self.method == "feedforward":
            estimate = self.observer.estimate_nm
            reading = self.robot.read().position_nm
            compensation = (rotation_feedforward(self.observer.axis, delta_deg, estimate,
                                                 reading)
                            - (estimate - self.target_nm))
            self._rotate(delta_deg)
            self._move(compensation)
            return self.observe()
        self._rotate(delta_deg)
        self.observe()
        self._move(self.pid.step(self.observer.estimate_nm - self.target_nm))
        return self.observe()

    def step(self, delta_deg: float) -> RotationStepRecord:
        """One rotation step: coarse (eq. 3 or feed-forward), then fine positioning (eq. 4)."""
        coarse = self.coarse_step(delta_deg)
        if self.after_coarse is not None:
            self.after_coarse()
        fine = fine_position(self.robot, self.sensor, self.jacobian, self.target_px, coarse,
                             tolerance_px=self.tolerance_px, max_steps=self.max_fine_steps,
                             observer=self.observer)
        return RotationStepRecord(
            commanded=self.robot.commanded(), measured=self.robot.read(), coarse=coarse,
            final=fine.observation, fine_steps=fine.steps,
            estimate_nm=self.observer.estimate_nm,
            coarse_error_px=float(np.linalg.norm(coarse.uv - self.target_px)),
            final_error_px=float(np.linalg.norm(fine.observation.uv - self.target_px)),
        )

    def state_dict(self) -> dict[str, Any]:
        """Observer and PID state (JSON-ready), for resuming."""
        return {"observer": self.observer.state_dict(), "pid": self.pid.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.observer.load_state_dict(state["observer"])
        self.pid.load_state_dict(state["pid"])
