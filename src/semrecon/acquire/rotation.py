"""Automated 360° rotation acquisition with in-situ control (NanoNeRF Sec. III-B, IV-A).

1. **Calibrate** against the SEM (once; kept in the journal): J from linear moves, f and X₀
   from a rotation sweep (:mod:`semrecon.robot.calibration`), then bring the anchor to its
   target pixel.
2. For every angle: rotate, keep the anchor in place (Kalman observer + PID of eq. 3, or
   the calibrated feed-forward) with reduced-area control scans, fine-position with eq. 4
   until within ``tolerance_px``, then take the full frame (N fast-scan frames averaged)
   and track the anchor in it.
3. Record per frame: commanded and measured readings, the pose from the robot's feedback
   (eq. 5 with the *measured* angle about the *calibrated* axis,
   :func:`semrecon.geometry.rotation_series_pose`), the tracked ``anchor_px``, the control
   figures, and — on the virtual bench — the truth, so control and tracking errors reach
   the reconstruction as they would on a real instrument.

Interrupted runs resume from the last saved frame (:mod:`semrecon.acquire.journal`); a
safety stop keeps every frame acquired.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from semrecon.acquire.bench import VirtualBench, make_bench
from semrecon.acquire.common import (
    finish_dataset,
    frame_entry,
    frame_from_entry,
    reading_dict,
    restore_state,
    save_scan_files,
    sem_record,
    stopped,
)
from semrecon.acquire.config import AcquireConfig
from semrecon.acquire.insitu import (
    build_controller,
    calibrate_bench,
    step_to_angle,
    substep_limits,
)
from semrecon.acquire.journal import LOG_FOLDER, AcquisitionJournal
from semrecon.acquire.replay import EventLog, RecordingNanorobot, RecordingSensor
from semrecon.acquire.sensing import ImageAnchorSensor
from semrecon.core.errors import ConfigError
from semrecon.core.progress import progress
from semrecon.core.records import AffineCamera, Dataset
from semrecon.geometry import default_anchor_px, default_t0_nm, rotation_series_pose
from semrecon.robot.kinematics import perpendicular
from semrecon.robot.positioners import GuardedNanorobot
from semrecon.robot.safety import SafetyError

__all__ = ["acquire_rotation_series", "calibration_report"]

#: Search radius when tracking the anchor in a saved full frame (pixels).
CAPTURE_SEARCH_PX = 8.0


def calibration_report(calibrated: dict[str, Any], truth: dict[str, Any]) -> dict[str, Any]:
    """Calibrated against true J, f and X₀, with the differences that matter.

    ``jacobian_rel_error`` is ‖J_cal[:2] − J[:2]‖_F / ‖J[:2]‖_F (the measurable rows);
    ``axis_error_deg`` the angle between the axes; ``anchor0_error_nm`` the distance between
    the components of X₀ perpendicular to each axis (the along-axis part is unobservable).
    """
    jacobian = np.array(calibrated["jacobian_px_per_nm"])
    true_jacobian = np.array(truth["jacobian_px_per_nm"])
    axis, true_axis = np.array(calibrated["axis"]), np.array(truth["axis"])
    anchor0 = np.array(calibrated["anchor0_nm"])
    true_anchor0 = perpendicular(truth["anchor0_nm"], true_axis)
    return {
        "jacobian_rel_error": float(np.linalg.norm(jacobian[:2] - true_jacobian[:2])
                                    / np.linalg.norm(true_jacobian[:2])),
        "axis_error_deg": float(np.degrees(np.arccos(np.clip(axis @ true_axis, -1, 1)))),
        "anchor0_error_nm": float(np.linalg.norm(anchor0 - true_anchor0)),
        "misalignment_nm": float(np.linalg.norm(anchor0)),
        "true_misalignment_nm": float(np.linalg.norm(true_anchor0)),
    }


class _RotationSession:
    """The live objects of one rotation acquisition, rebuilt from the journal on resume."""

    def __init__(self, config: AcquireConfig, bench: VirtualBench,
                 journal: AcquisitionJournal, robot, log: EventLog) -> None:
        header = journal.header
        calibration = header["calibration"]
        self.config, self.bench, self.journal, self.log = config, bench, journal, log
        self.robot = robot
        width, height = config.size
        self.camera = AffineCamera(np.array(calibration["jacobian_px_per_nm"]), width, height)
        self.axis = np.array(calibration["axis"])
        self.anchor0_nm = np.array(calibration["anchor0_nm"])
        self.t0_nm = default_t0_nm(self.camera)
        self.start_deg = float(header["start_deg"])
        state = header["state"]
        self.image_sensor = ImageAnchorSensor(
            bench.microscope, self._template(state["sensor"]), frames=config.control_frames,
            min_confidence=config.min_confidence, refine=config.tracking_refine,
            angle_source=lambda: robot.read().rotation_deg)
        self.sensor = RecordingSensor(self.image_sensor, log)
        self.controller = build_controller(header, robot, self.sensor, method=config.control,
                                           tolerance_px=config.tolerance_px,
                                           repeatability_nm=config.repeatability_nm)

    def _template(self, sensor_state: dict[str, Any]):
        from semrecon.tracking import AnchorTemplate

        return AnchorTemplate(self.journal.load_array(sensor_state["template"]),
                              tuple(sensor_state["template_anchor_offset_px"]))

    def restore(self, state: dict[str, Any]) -> None:
        restore_state(self.bench.robot, state.get("robot"))
        restore_state(self.bench.microscope, state.get("microscope"))
        sensor = dict(state["sensor"])
        sensor["template_patch"] = self.journal.load_array(sensor.pop("template"))
        self.image_sensor.load_state_dict(sensor)
        if self.image_sensor.axis is not None and self.image_sensor.end_reference is not None:
            # calibrated: the column from the outline's end, which cannot drift
            self.image_sensor.attach_orbit(self.camera.jacobian_px_per_nm, self.axis)
        if state.get("controller") is not None:
            self.controller.load_state_dict(state["controller"])

    def state(self) -> dict[str, Any]:
        return _bench_state(self.bench, self.image_sensor, self.journal,
                            controller=self.controller.state_dict())

    def acquire_frame(self, index: int, template_frame) -> Any:
        """Rotate to angle ``index``, keep the anchor in place, take and track the frame."""
        controller = self.controller
        step = step_to_angle(controller, self.start_deg + index * self.config.step_deg)
        coarse_px, fine_steps, final = step.coarse_error_px, step.fine_steps, step.final
        scan = self.bench.microscope.scan(frames=self.config.frames)
        found = self.image_sensor.locate(scan.image, final.uv, search_radius_px=CAPTURE_SEARCH_PX)
        self.log.append(op="capture", frame=index, uv=found.uv.tolist(),
                        confidence=found.confidence)
        reading, commanded = self.robot.read(), self.robot.commanded()
        truth = self.bench.robot.true_reading()
        extra = {
            "coarse_error_px": coarse_px,
            "final_error_px": float(np.linalg.norm(final.uv - controller.target_px)),
            "fine_steps": int(fine_steps),
            "control_steps": int(step.substeps),
            "tracking_confidence": float(found.confidence),
            "observer_anchor_nm": controller.observer.estimate_nm.tolist(),
            "truth": {"reading": reading_dict(truth), "pose": scan.true_pose.matrix.tolist(),
                      "anchor_px": list(scan.true_anchor_px)},
        }
        frame = dataclasses.replace(
            template_frame, pose=rotation_series_pose(reading.rotation_deg, self.axis,
                                                      self.t0_nm),
            anchor_px=(float(found.uv[0]), float(found.uv[1])),
            angle_deg=float(reading.rotation_deg), pixel_size_nm=self.camera.pixel_size_nm,
            commanded=commanded, measured=reading, extra=extra)
        save_scan_files(self.journal.staging, frame, scan)
        return frame


def _bench_state(bench: VirtualBench, sensor: ImageAnchorSensor, journal: AcquisitionJournal,
                 controller=None) -> dict[str, Any]:
    """Everything needed to continue exactly from here (templates saved as files)."""
    sensor_state = sensor.state_dict()
    patch = sensor_state.pop("template_patch")
    relative = f"templates/template_{sensor.template_version:04d}.npy"
    sensor_state["template"] = (f"{LOG_FOLDER}/{relative}"
                                if (journal.log_dir / relative).is_file()
                                else journal.save_array(relative, patch))
    return {
        "robot": bench.robot.state_dict() if hasattr(bench.robot, "state_dict") else None,
        "microscope": (bench.microscope.state_dict()
                       if hasattr(bench.microscope, "state_dict") else None),
        "sensor": sensor_state,
        "controller": controller,
    }


def _calibration_reach_px(config: AcquireConfig, sensor: ImageAnchorSensor) -> float:
    """How far the calibration may move the anchor in the image (px).

    A third of the smaller image side; an anchor on a body's axis (``anchor_on_axis``)
    also keeps both edges of the outline in view, 10 px inside the frame.
    """
    reach = 0.3 * min(config.size)
    if sensor.axis_clearance_px is None:
        return reach
    reach = min(reach, sensor.axis_clearance_px - 10.0)
    if reach < 10.0:
        raise ConfigError(f"the body's outline leaves only {sensor.axis_clearance_px:.0f} px "
                          "of vacuum above or below it, too little to calibrate with the "
                          "anchor on its axis; use a lower magnification or a taller frame.")
    return reach


def _calibrate(config: AcquireConfig, bench: VirtualBench, journal: AcquisitionJournal,
               robot, log: EventLog) -> None:
    """Calibrate J, f and X₀, bring the anchor to its target, and journal the result."""
    microscope = bench.microscope
    first = microscope.scan(frames=config.frames)
    anchor = (np.asarray(config.anchor_px, dtype=float) if config.anchor_px is not None
              else np.asarray(default_anchor_px(bench.camera)))
    image_sensor = ImageAnchorSensor.from_scan(microscope, first.image, anchor,
                                               half_size_px=config.template_half_px,
                                               on_axis=config.anchor_on_axis,
                                               frames=config.control_frames,
                                               min_confidence=config.min_confidence,
                                               refine=config.tracking_refine,
                                               angle_source=lambda: robot.read().rotation_deg)
    first_template = image_sensor.template
    sensor = RecordingSensor(image_sensor, log)
    start_reading, start_commanded = robot.read(), robot.commanded()
    result = calibrate_bench(
        robot, sensor, anchor, calibrate=config.calibrate,
        nominal_jacobian=bench.camera.jacobian_px_per_nm, nominal_axis=config.axis,
        nominal_anchor0_nm=config.anchor0_nm, max_displacement_px=_calibration_reach_px(
            config, image_sensor),
        tolerance_px=config.tolerance_px)
    # The sweep ends at the starting angle, so the first image's template (cut where the
    # user put the anchor) holds again; the sweep's key frames would carry their drift on.
    image_sensor.use_template(first_template)
    calibration = result["calibration"]
    truth = {"jacobian_px_per_nm": bench.camera.jacobian_px_per_nm,
             "axis": bench.geometry.axis, "anchor0_nm": bench.geometry.anchor0_nm}
    calibration["report"] = calibration_report(calibration, truth)
    limits = substep_limits(bench.spec, config.control, config.size,
                            calibration["jacobian_px_per_nm"])
    journal.update_header(
        **result, truth=truth, substep_limits=limits, start_reading=reading_dict(start_reading),
        start_commanded=reading_dict(start_commanded),
        state=_bench_state(bench, image_sensor, journal), calibration_events=log.take())


def _journal_entry(frame, state, events) -> dict[str, Any]:
    return {"frame": frame_entry(frame), "state": state, "events": events}


def acquire_rotation_series(config: AcquireConfig, *, bench: VirtualBench | None = None,
                            on_frame: Callable[[int], None] | None = None) -> Dataset:
    """Acquire a rotation series on the virtual bench and write it to ``config.out``.

    Parameters
    ----------
    config : AcquireConfig
        ``series`` must be ``"rotation"``.
    bench : VirtualBench, optional
        A prepared bench (default: :func:`semrecon.acquire.bench.make_bench` of the config).
    on_frame : callable, optional
        Called with each frame index once that frame is safely journalled.

    Returns
    -------
    Dataset
        As read back from ``config.out``.

    Raises
    ------
    AcquisitionStopped
        On a safety stop (motion limit, anchor lost, fine positioning failed); the frames
        acquired so far stay in the staging folder for resuming or ``finish_partial``.
    """
    if config.series != "rotation" or config.out is None:
        raise ConfigError("acquire_rotation_series needs series='rotation' and an out folder, "
                          f"got series={config.series!r}, out={config.out!r}.")
    bench = bench or make_bench(config)
    record = sem_record(config, bench.specimen)
    journal = AcquisitionJournal(config.out, config.fingerprint(), overwrite=config.overwrite)
    done = journal.open()
    count = config.frame_count
    frames = [frame_from_entry(entry["frame"]) for entry in done]
    if not config.finish_partial:
        log = EventLog()
        robot = RecordingNanorobot(GuardedNanorobot(bench.robot, bench.spec), log)
        if "calibration" not in journal.header:
            try:
                _calibrate(config, bench, journal, robot, log)
            except SafetyError as error:
                raise stopped(journal, 0, count, error) from error
        session = _RotationSession(config, bench, journal, robot, log)
        session.restore(done[-1]["state"] if done else journal.header["state"])
        with progress(total=count, initial=len(done), desc="acquire rotation",
                      unit="frame") as bar:
            for index in range(len(done), count):
                try:
                    frame = session.acquire_frame(index, record.frames[index])
                except SafetyError as error:
                    raise stopped(journal, index, count, error) from error
                journal.commit_frame(index, _journal_entry(frame, session.state(), log.take()))
                frames.append(frame)
                bar.update()
                if on_frame is not None:
                    on_frame(index)
    return _finish(config, journal, record, bench, frames)


def _finish(config, journal, record, bench, frames) -> Dataset:
    header = journal.header
    calibration = header.get("calibration")
    if calibration is None:
        return finish_dataset(journal, record, bench.specimen, frames, metadata={})
    width, height = config.size
    camera = AffineCamera(np.array(calibration["jacobian_px_per_nm"]), width, height)
    coarse = np.array([f.extra["coarse_error_px"] for f in frames[1:]] or [np.nan])
    summary = {
        "control": config.control, "tolerance_px": config.tolerance_px,
        "frames": len(frames), "complete": len(frames) == config.frame_count,
        "mean_coarse_error_px": float(np.nanmean(coarse)),
        "max_coarse_error_px": float(np.nanmax(coarse)),
        "mean_fine_steps": float(np.mean([f.extra["fine_steps"] for f in frames])),
        "calibration": {k: v for k, v in calibration.items() if k != "report"},
        "calibration_vs_truth": calibration.get("report"),
        "truth": header.get("truth"),
        "settings": header["fingerprint"],
    }
    return finish_dataset(
        journal, record, bench.specimen, frames, metadata={"acquisition": summary},
        camera=camera, rotation_axis=np.array(calibration["axis"]),
        t0_nm=default_t0_nm(camera), anchor_nm=np.array(calibration["anchor0_nm"]))
