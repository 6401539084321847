"""SEM feedback from images: scan a window around the anchor and find it by template matching.

The matching itself is the preprocessing stage's tracker
(:func:`semrecon.tracking.track_template`: zero-mean NCC, sub-pixel alignment,
a confidence per frame), shared as the issue asks. This module only decides *where* to scan
(a reduced-area window around the anchor's predicted position, as a real SEM can scan) and
when to re-cut the template as the specimen turns (a key frame whenever the match has
degraded but is still confident, the preprocessing tracker's key-frame rule). A key-frame
template is cut from a low-noise rescan of the window (``refresh_frames``), not from the
fast control scan, so that scan noise does not become template error. An anchor on the axis
of a body turning about itself (``axis``) is found from the outline instead once the
calibration is known: its row from the silhouette's midline, its column from the outline's
free end (:mod:`semrecon.tracking.silhouette_axis`), with no template to drift.

Measured on 360 ideal 20-frame views of the cantilever (tracked against the simulator's true
anchor, drift-corrected updates): a 25×25 px template (half-size 12) follows the tip apex
with 0.76 px RMS error (1.9 px max), a 41×41 px one with 5.6 px RMS — the larger template
is dominated by the beam, whose foreshortening drags the match off the apex.
"""

from __future__ import annotations

import contextlib
import dataclasses
from typing import Any

import numpy as np

from semrecon.core.errors import ConfigError
from semrecon.robot.protocols import AnchorObservation
from semrecon.robot.safety import TrackingLostError, check_in_view

__all__ = ["ImageAnchorSensor"]


class ImageAnchorSensor:
    """An :class:`~semrecon.robot.AnchorSensor` built on a microscope and the tracker.

    Parameters
    ----------
    microscope : Microscope
        Scans full frames and reduced-area windows.
    template : semrecon.tracking.AnchorTemplate
        The anchor's appearance (cut from the first image around the anchor).
    frames : int
        Fast-scan frames averaged per control scan.
    search_radius_px : float
        How far from the predicted position the anchor is searched (pixels).
    min_confidence : float
        Tracking confidence (ZNCC) below which the acquisition stops.
    refresh_below : float
        Re-cut the template when the coarse NCC peak falls below this (and the aligned
        match is still at least this good).
    smooth_sigma_px : float
        Gaussian pre-smoothing of the tracker (pixels).
    refresh_frames : int
        Fast-scan frames of the rescan a key-frame template is cut from.
    refine : {"corner", "affine", "translation", "quadratic"}
        The tracker's sub-pixel step. ``"corner"`` re-locates an anchor that is a corner of
        the silhouette (a tip apex) in each image itself, so template updates cannot drift;
        the others align the template (see :func:`semrecon.preprocess.track_template`).
    keyframe_min_confidence : float
        Aligning refinements: a key frame is cut only from a match at least this good
        (ZNCC after alignment), so a poor match never becomes the template.
    axis : (int, float), optional
        The anchor lies on the axis of a body that turns about itself (a tube along u):
        ``(side, offset_px)``, the body's side of the anchor (+1: towards +u) and the
        anchor's row minus the silhouette's midline in the first image. The anchor's row
        then comes from the midline (:mod:`semrecon.tracking.silhouette_axis`), its column
        from the template until :meth:`attach_orbit` (after calibration) and from the
        outline's free end afterwards, and control scans span the frame's full height.
    angle_source : callable, optional
        Returns the rotary stage's reading (degrees) when called: with ``axis``, every
        observation also records the outline end's row offset at that angle (the
        :class:`~semrecon.tracking.silhouette_axis.EndOrbit` is fitted to them).
    """

    def __init__(self, microscope, template, *, frames: int = 2,
                 search_radius_px: float = 12.0, min_confidence: float = 0.5,
                 refresh_below: float = 0.9, smooth_sigma_px: float = 1.0,
                 refresh_frames: int = 16, refine: str = "corner",
                 keyframe_min_confidence: float = 0.8,
                 axis: tuple[int, float] | None = None, angle_source=None) -> None:
        if frames < 1:
            raise ConfigError(f"frames must be a positive integer, got {frames!r}.")
        self.microscope = microscope
        self.template = template
        self.template_version = 0
        self.deformation: tuple[float, float, float, float] | None = None
        self.frames = int(frames)
        self.search_radius_px = float(search_radius_px)
        self.min_confidence = float(min_confidence)
        self.refresh_below = float(refresh_below)
        self.smooth_sigma_px = float(smooth_sigma_px)
        self.refresh_frames = int(refresh_frames)
        self.refine = refine
        self.keyframe_min_confidence = float(keyframe_min_confidence)
        self.axis = None if axis is None else (int(axis[0]), float(axis[1]))
        self.axis_clearance_px: float | None = None
        self.last_scan = None
        self.angle_source = angle_source
        #: (θ₀ deg, Δu₀, Δv₀ px): the outline end's offset from the anchor in the first image.
        self.end_reference: tuple[float, float, float] | None = None
        #: Row offsets Δv (px) of the outline's end from the anchor, by angle (deg).
        self.end_observations: dict[float, float] = {}
        self.orbit = None

    @classmethod
    def from_scan(cls, microscope, image, anchor_px, *, half_size_px: int = 12,
                  on_axis: bool = False, **options) -> ImageAnchorSensor:
        """Cut the template around ``anchor_px`` in ``image`` (a full frame).

        ``on_axis``: the anchor lies on the axis of a body turning about itself; its
        side and offset from the silhouette's midline are measured here (see ``axis``).
        """
        from semrecon.tracking import AnchorTemplate, TrackingError
        from semrecon.tracking.silhouette_axis import body_side, outline_end, silhouette_midline

        try:
            template = AnchorTemplate.from_image(image, anchor_px, half_size_px=half_size_px,
                                                 frame="first image")
            if on_axis:
                side = body_side(image, anchor_px)
                midline = silhouette_midline(image, float(anchor_px[0]), side=side)
                options["axis"] = (side, float(anchor_px[1]) - midline.v_mid_px)
                # the end is needed only for the orbit, which needs the angles too
                end = (outline_end(image, side=side)
                       if options.get("angle_source") is not None else None)
        except TrackingError as error:
            raise TrackingLostError(f"cannot start tracking: {error}") from None
        sensor = cls(microscope, template, **options)
        if on_axis:  # vacuum rows beyond the outline: how far the body may move across
            sensor.axis_clearance_px = min(midline.v_top_px,
                                           image.shape[0] - 1 - midline.v_bottom_px)
            if end is not None:
                sensor.end_reference = (float(sensor.angle_source()),
                                        end.u_px - float(anchor_px[0]),
                                        end.v_px - float(anchor_px[1]))
        return sensor

    def attach_orbit(self, jacobian_px_per_nm, axis) -> None:
        """Take the anchor's column from the outline's free end from now on.

        Needs the calibrated J and f (so after the calibration) and an anchor on the axis
        whose first image recorded the end (``from_scan(..., on_axis=True)`` with an
        ``angle_source``). Unlike the template, whose key frames carry their errors on
        (measured on the nanotube: 1.1 px RMS, −2.6 px after 80°), the end is the same
        material point in every view, so the column cannot drift.
        """
        from semrecon.tracking.silhouette_axis import EndOrbit

        if self.axis is None or self.end_reference is None or self.angle_source is None:
            raise ConfigError("attach_orbit needs an anchor on the body's axis whose first "
                              "image recorded the outline's end (on_axis with an "
                              "angle_source).")
        self.orbit = EndOrbit(jacobian_px_per_nm, axis, self.end_reference,
                              observations=self.end_observations)

    def _reach_px(self) -> int:
        """Half-size of the control scan window (pixels)."""
        height, width = self.template.shape
        margin = int(np.ceil(3 * self.smooth_sigma_px)) + 3 + int(0.15 * max(height, width)) + 1
        return int(np.ceil(max(height, width) / 2 + self.search_radius_px)) + margin

    def window(self, expected_px) -> tuple[int, int, int, int]:
        """The (u0, v0, width, height) scan window around ``expected_px``."""
        reach = self._reach_px()
        width, height = self.microscope.width, self.microscope.height
        check_in_view(expected_px, width, height,
                      margin_px=max(self.template.shape) / 2 + 1, what="anchor (predicted)")
        size_u, size_v = min(2 * reach + 1, width), min(2 * reach + 1, height)
        u0 = int(np.clip(round(float(expected_px[0])) - reach, 0, width - size_u))
        if self.axis is not None:  # the midline needs both edges, beside the anchor
            from semrecon.tracking.silhouette_axis import AXIS_COLUMNS_PX

            u = round(float(expected_px[0]))
            beside = self.axis[0] * (AXIS_COLUMNS_PX[1] + 2)
            low = max(min(u - reach, u + beside), 0)
            high = min(max(u + reach, u + beside), width - 1)
            u0, size_u, size_v = low, high - low + 1, height
        v0 = int(np.clip(round(float(expected_px[1])) - reach, 0, height - size_v))
        return (u0, v0, size_u, size_v)

    def _match(self, image, expected_px, offset, radius):
        from semrecon.tracking import TrackingError, track_template

        centre = None if expected_px is None else tuple(np.asarray(expected_px) - offset)
        try:
            if self.orbit is not None and centre is not None:
                return self._on_outline(image, centre, radius)
            found = track_template(
                image, self.template, search_center_px=centre,
                search_radius_px=None if centre is None else radius,
                smooth_sigma_px=self.smooth_sigma_px, deformation=self.deformation,
                refine=self.refine, min_confidence=self.min_confidence, frame="control scan")
            if self.axis is not None:
                found = self._onto_axis(image, found)
        except TrackingError as error:
            raise TrackingLostError(f"anchor tracking failed ({error}); stopping with what "
                                    "has been acquired.") from None
        return found

    def _onto_axis(self, image, found):
        """The template's column, the silhouette midline's row (plus the first offset)."""
        from semrecon.tracking import TrackingError
        from semrecon.tracking.silhouette_axis import outline_end, silhouette_midline

        side, offset = self.axis
        midline = silhouette_midline(image, found.u, side=side)
        found = dataclasses.replace(found, v=midline.v_mid_px + offset)
        if self.angle_source is not None:  # the end's row offset, for the orbit's fit
            # not in this window (TrackingError): the template alone is the sensor here
            with contextlib.suppress(TrackingError):
                self._record_end(outline_end(image, side=side).v_px - found.v)
        return found

    def _record_end(self, dv_px: float) -> None:
        from semrecon.tracking.silhouette_axis import EndOrbit

        self.end_observations[EndOrbit.angle_key(self.angle_source())] = float(dv_px)
        if self.orbit is not None:  # it shares end_observations: refit on the next use
            self.orbit.refresh()

    def _on_outline(self, image, centre, radius):
        """The anchor from the outline alone: row from the midline, column from the end.

        The confidence is the fraction of the midline's columns in which both edges were
        found (it falls as the body leaves the window or something crosses its edges).
        """
        from semrecon.tracking import TrackingError, TrackResult
        from semrecon.tracking.silhouette_axis import (
            AXIS_COLUMNS_PX,
            outline_end,
            silhouette_midline,
        )

        side, offset = self.axis
        end = outline_end(image, side=side)
        u = float(centre[0])
        for _ in range(2):  # the midline's row at the end-derived column, then the column
            midline = silhouette_midline(image, u, side=side)
            v = midline.v_mid_px + offset
            self._record_end(end.v_px - v)
            u = end.u_px - self.orbit.du_px(float(self.angle_source()))
        moved = float(np.hypot(u - centre[0], v - centre[1]))
        if moved > radius:
            raise TrackingError(f"the outline puts the anchor {moved:.1f} px from where it "
                                f"was predicted, beyond the ±{radius:.0f} px search radius.")
        confidence = min(1.0, midline.columns / float(AXIS_COLUMNS_PX[1] - AXIS_COLUMNS_PX[0]))
        return TrackResult(u, v, confidence, peak_ncc=confidence)

    def _refresh_due(self, found) -> bool:
        if self.orbit is not None:  # the outline needs no template
            return False
        if self.refine == "corner":  # the apex is re-located in the image: no drift to fear
            return found.peak_ncc < self.refresh_below
        # A key frame while the aligned match is still trustworthy: the appearance has
        # changed (coarse peak below refresh_below) but the alignment holds.
        return (found.peak_ncc < self.refresh_below
                and found.confidence >= self.keyframe_min_confidence)

    def _recut(self, image, uv_in_image) -> None:
        from semrecon.tracking import AnchorTemplate

        self.use_template(AnchorTemplate.from_image(image, uv_in_image,
                                                    half_size_px=self.template.shape[0] // 2))

    def use_template(self, template) -> None:
        """Track with ``template`` from now on (a new key frame, or the first image's once
        the specimen is back at the angle it was cut at, dropping the key frames' drift)."""
        self.template = template
        self.template_version += 1
        self.deformation = None

    def locate(self, image, expected_px=None, *, offset_px=(0, 0),
               search_radius_px: float | None = None) -> AnchorObservation:
        """Find the anchor in ``image`` (a low-noise window at ``offset_px`` of the frame).

        A key-frame template is re-cut from ``image`` itself when due.

        Raises
        ------
        TrackingLostError
            When the tracker loses the anchor or its confidence is below the threshold.
        """
        offset = np.asarray(offset_px, dtype=np.float64)
        radius = self.search_radius_px if search_radius_px is None else search_radius_px
        found = self._match(image, expected_px, offset, radius)
        self.deformation = found.deformation
        if self._refresh_due(found):
            self._recut(image, found.uv)
        uv = np.array(found.uv) + offset
        check_in_view(uv, self.microscope.width, self.microscope.height)
        return AnchorObservation(uv, float(found.confidence))

    def observe(self, expected_px=None) -> AnchorObservation:
        """Scan around ``expected_px`` (the full frame if ``None``) and find the anchor."""
        roi = None if expected_px is None else self.window(expected_px)
        scan = self.microscope.scan(frames=self.frames, roi=roi)
        self.last_scan = scan
        offset = np.asarray(scan.roi[:2], dtype=np.float64)
        found = self._match(scan.image, expected_px, offset, self.search_radius_px)
        self.deformation = found.deformation
        if self._refresh_due(found):  # cut the key frame from a low-noise rescan
            rescan = self.microscope.scan(frames=self.refresh_frames, roi=scan.roi)
            self._recut(rescan.image, found.uv)
        uv = np.array(found.uv) + offset
        check_in_view(uv, self.microscope.width, self.microscope.height)
        return AnchorObservation(uv, float(found.confidence))

    def state_dict(self) -> dict[str, Any]:
        """Template (as arrays) and deformation, for resuming."""
        return {"template_patch": self.template.patch,
                "template_anchor_offset_px": list(self.template.anchor_offset_px),
                "template_version": self.template_version,
                "deformation": None if self.deformation is None else list(self.deformation),
                "axis": None if self.axis is None else list(self.axis),
                "end_reference": (None if self.end_reference is None
                                  else list(self.end_reference)),
                "end_observations": [[a, dv] for a, dv in self.end_observations.items()]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        from semrecon.tracking import AnchorTemplate

        self.template = AnchorTemplate(np.asarray(state["template_patch"], dtype=np.float32),
                                       tuple(state["template_anchor_offset_px"]))
        self.template_version = int(state["template_version"])
        self.deformation = (None if state["deformation"] is None
                            else tuple(state["deformation"]))
        axis = state.get("axis")
        self.axis = None if axis is None else (int(axis[0]), float(axis[1]))
        reference = state.get("end_reference")
        self.end_reference = None if reference is None else tuple(map(float, reference))
        self.end_observations.clear()  # in place: an attached orbit shares the dict
        self.end_observations.update({float(a): float(dv)
                                      for a, dv in state.get("end_observations", [])})
        if self.orbit is not None:
            self.orbit.reference = self.end_reference
            self.orbit.refresh()
