"""Kinematics of the 3-linear + 1-rotary nanorobot (NanoNeRF Sec. II-B, eq. 1–2).

The rotary positioner sits on the three linear ones, so translating the linear stages moves
the rotation axis with them. {M}'s origin is put on the rotation axis at zero linear reading;
the axis then passes through the accumulated translation p = Σ uₙ, and a specimen point that
sits at X₀ in {M} with all readings at zero is at

    X(p, θ) = p + R(f, θ) X₀                                          (closed form)

With a rotation step Δθ and a translation uₜ per control step, this is eq. 1:

    Xₜ = R(f, Δθ) Xₜ₋₁ + uₜ + (I − R(f, Δθ)) Σ_{n<t} uₙ

"rotate about the axis through the accumulated translation, then translate by uₜ".
R is Rodrigues' rotation (eq. 2, :func:`semrecon.geometry.rotation_about_axis`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semrecon.core.errors import ShapeError
from semrecon.core.records import StageReading
from semrecon.geometry.rotations import normalize_axis, rotation_about_axis

__all__ = [
    "RobotGeometry",
    "anchor_position",
    "kinematics_step",
    "perpendicular",
    "rotate_about_line",
]


def perpendicular(vector, axis) -> np.ndarray:
    """The part of ``vector`` perpendicular to the unit ``axis`` (the same shape, (3,))."""
    vector, axis = np.asarray(vector, float), np.asarray(axis, float)
    return vector - (vector @ axis) * axis


def _vector3(value, name: str) -> np.ndarray:
    vector = np.asarray(value, dtype=np.float64)
    if vector.shape != (3,) or not np.all(np.isfinite(vector)):
        raise ShapeError(f"{name} must be a finite 3-vector, got {np.asarray(value).tolist()}.")
    return vector


def kinematics_step(anchor_nm, delta_deg: float, axis, translation_nm,
                    accumulated_translation_nm) -> np.ndarray:
    """One control step of NanoNeRF eq. 1.

    Parameters
    ----------
    anchor_nm : array_like, shape (3,)
        Xₜ₋₁, the anchor's position in {M} before the step (nm).
    delta_deg : float
        Δθ, the rotary step (degrees).
    axis : array_like, shape (3,)
        Rotation axis f (normalised here).
    translation_nm : array_like, shape (3,)
        uₜ, this step's linear move (nm).
    accumulated_translation_nm : array_like, shape (3,)
        Σ_{n<t} uₙ, the linear readings before the step (nm): where the axis passes.

    Returns
    -------
    ndarray, shape (3,)
        Xₜ (nm).
    """
    rotation = rotation_about_axis(axis, np.deg2rad(delta_deg))
    previous = _vector3(anchor_nm, "anchor_nm")
    accumulated = _vector3(accumulated_translation_nm, "accumulated_translation_nm")
    step = _vector3(translation_nm, "translation_nm")
    return rotation @ previous + step + (np.eye(3) - rotation) @ accumulated


def anchor_position(anchor0_nm, axis, angle_deg: float, translation_nm) -> np.ndarray:
    """Closed form of eq. 1 iterated: X = p + R(f, θ) X₀.

    Parameters
    ----------
    anchor0_nm : array_like, shape (3,)
        X₀: the anchor in {M} with every reading at zero (nm).
    axis : array_like, shape (3,)
        Rotation axis f through {M}'s origin at zero linear reading.
    angle_deg : float
        Rotary reading θ (degrees).
    translation_nm : array_like, shape (3,)
        Linear readings p (nm).
    """
    rotation = rotation_about_axis(axis, np.deg2rad(angle_deg))
    return _vector3(translation_nm, "translation_nm") + rotation @ _vector3(anchor0_nm,
                                                                            "anchor0_nm")


def rotate_about_line(points_nm, axis, angle_deg: float, point_on_axis_nm) -> np.ndarray:
    """Rotate points (N, 3) by θ about the line through ``point_on_axis_nm`` along ``axis``.

    The textbook closed form ``a + R(f, θ)(x − a)``, used to check eq. 1 independently.
    """
    rotation = rotation_about_axis(axis, np.deg2rad(angle_deg))
    centre = _vector3(point_on_axis_nm, "point_on_axis_nm")
    points = np.atleast_2d(np.asarray(points_nm, dtype=np.float64))
    return centre + (points - centre) @ rotation.T


@dataclass(frozen=True)
class RobotGeometry:
    """Where the specimen sits on the robot: rotation axis f and anchor offset X₀.

    Parameters
    ----------
    axis : array_like, shape (3,)
        Unit rotation axis f in {M} (normalised on construction).
    anchor0_nm : array_like, shape (3,)
        X₀: the anchor's position in {M} at zero readings, i.e. relative to the axis (nm).
        Its distance from the axis is the misalignment.
    """

    axis: np.ndarray
    anchor0_nm: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", normalize_axis(self.axis, name="axis"))
        object.__setattr__(self, "anchor0_nm", _vector3(self.anchor0_nm, "anchor0_nm"))

    @property
    def misalignment_nm(self) -> float:
        """Distance of the anchor from the rotation axis (nm)."""
        return float(np.linalg.norm(perpendicular(self.anchor0_nm, self.axis)))

    def anchor_nm(self, reading: StageReading) -> np.ndarray:
        """The anchor's position in {M} at ``reading`` (closed form of eq. 1), shape (3,)."""
        return anchor_position(self.anchor0_nm, self.axis, reading.rotation_deg,
                               reading.position_nm)

    def specimen_rotation(self, reading: StageReading) -> np.ndarray:
        """R(f, θ): the specimen's ({W}'s) orientation in {M}, shape (3, 3)."""
        return rotation_about_axis(self.axis, np.deg2rad(reading.rotation_deg))

    def world_to_motion(self, points_nm, reading: StageReading) -> np.ndarray:
        """Map specimen points (N, 3) from {W} (origin at the anchor) into {M} (nm)."""
        points = np.atleast_2d(np.asarray(points_nm, dtype=np.float64))
        return self.anchor_nm(reading) + points @ self.specimen_rotation(reading).T

    @staticmethod
    def with_misalignment(misalignment_nm: float, axis, direction_nm=(396123.0, 0.0, 214680.0)
                          ) -> RobotGeometry:
        """An anchor ``misalignment_nm`` from the axis, in the direction of ``direction_nm``.

        The default direction is the paper's calibrated cantilever anchor
        [396123, 0, 214680] nm (NanoNeRF Sec. IV-A), made perpendicular to f.
        """
        f = normalize_axis(axis, name="axis")
        direction = _vector3(direction_nm, "direction_nm")
        across = perpendicular(direction, f)
        norm = np.linalg.norm(across)
        if norm < 1e-9:
            raise ShapeError("direction_nm must not be parallel to the rotation axis.")
        return RobotGeometry(f, misalignment_nm * across / norm)
