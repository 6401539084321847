"""The nanorobot: kinematics (eq. 1–2), positioners, Kalman observer, PID (eq. 3), fine
positioning (eq. 4), calibration of J, f and X₀, and the hardware protocols."""

from semrecon.robot.calibration import (
    AxisCalibration,
    JacobianCalibration,
    calibrate_jacobian,
    calibrate_rotation_axis,
    complete_jacobian,
    fit_jacobian,
    fit_rotation_axis,
)
from semrecon.robot.control import (
    CONTROL_METHODS,
    FinePositioningResult,
    InSituRotationController,
    PidController,
    PidGains,
    RotationStepRecord,
    fine_position,
    fine_positioning_move,
    rotation_feedforward,
    rotation_substeps,
)
from semrecon.robot.feedback import AnchorImaging, GeometricAnchorSensor
from semrecon.robot.kinematics import (
    RobotGeometry,
    anchor_position,
    kinematics_step,
    rotate_about_line,
)
from semrecon.robot.observer import AnchorObserver
from semrecon.robot.positioners import (
    GuardedNanorobot,
    LinearAxisSpec,
    PositionerSpec,
    RotaryAxisSpec,
    SimulatedNanorobot,
)
from semrecon.robot.protocols import AnchorObservation, AnchorSensor, Nanorobot
from semrecon.robot.safety import (
    MotionLimitError,
    PositioningError,
    SafetyError,
    TrackingLostError,
    check_in_view,
)

__all__ = [
    "CONTROL_METHODS",
    "AnchorImaging",
    "AnchorObservation",
    "AnchorObserver",
    "AnchorSensor",
    "AxisCalibration",
    "FinePositioningResult",
    "GeometricAnchorSensor",
    "GuardedNanorobot",
    "InSituRotationController",
    "JacobianCalibration",
    "LinearAxisSpec",
    "MotionLimitError",
    "Nanorobot",
    "PidController",
    "PidGains",
    "PositionerSpec",
    "PositioningError",
    "RobotGeometry",
    "RotaryAxisSpec",
    "RotationStepRecord",
    "SafetyError",
    "SimulatedNanorobot",
    "TrackingLostError",
    "anchor_position",
    "calibrate_jacobian",
    "calibrate_rotation_axis",
    "check_in_view",
    "complete_jacobian",
    "fine_position",
    "fine_positioning_move",
    "fit_jacobian",
    "fit_rotation_axis",
    "kinematics_step",
    "rotate_about_line",
    "rotation_feedforward",
    "rotation_substeps",
]
