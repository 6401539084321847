"""Settings of the virtual SEM: beam, secondary-electron contrast, detector, scan and noise.

One frozen dataclass, :class:`SemSettings`, holds every knob of the image formation of
physics.md §6. The defaults describe the NanoNeRF set-up (JEOL, 10 kV, SE detector, 20
fast-scan frames averaged at 7 frames/s) with a noise level matched to the real Zeiss SE2
images in ``../shared/data/pollen-tilt`` (see :data:`NOISE_CALIBRATION`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

from semrecon.core.config import option
from semrecon.core.errors import ConfigError

__all__ = [
    "NOISE_CALIBRATION",
    "SemSettings",
    "kanaya_okayama_range_um",
]

#: How the noise defaults were chosen (checked by ``benchmarks/bench_simulate.py``).
NOISE_CALIBRATION = (
    "The real Zeiss SE2 pollen images (../shared/data/pollen-tilt; 26.3 ms per 2048-px line, "
    "12.85 µs per pixel) show a wavelet noise estimate σ ≈ 0.016 on flat substrate at a grey "
    "level of ≈ 0.38 (σ/signal ≈ 0.042). 20 fast-scan frames at 640×480 and 7 frames/s "
    "integrate ≈ 9.3 µs per pixel, √(12.85/9.3) ≈ 1.18 times noisier: σ/signal ≈ 0.05, i.e. "
    "≈ 400 detected electrons per pixel, 20 per frame at unit yield."
)


def kanaya_okayama_range_um(
    beam_kv: float,
    *,
    atomic_weight: float = 28.09,
    atomic_number: float = 14.0,
    density_g_cm3: float = 2.33,
) -> float:
    """Kanaya–Okayama electron range R = 0.0276 A E^1.67 / (Z^0.889 ρ) in µm (E in keV).

    The defaults are silicon, the material of AFM cantilevers; R ≈ 1.5 µm at 10 kV.
    """
    return 0.0276 * atomic_weight * beam_kv**1.67 / (atomic_number**0.889 * density_g_cm3)


@dataclass(frozen=True)
class SemSettings:
    """Everything the virtual SEM needs besides the specimen and the camera.

    Signal model (physics.md §6), per pixel, before blur and noise::

        Y = δ₀ · sec(θ)^n · (1 + k_e · edge) · collection / Y_flat

    with Y_flat the value for a flat, face-on, unshadowed surface of unit yield, so that
    ``gain`` is that surface's grey level and ``dose`` its detected electrons per frame.
    The grey image is ``offset + gain · counts / (frames · dose)`` plus amplifier noise.
    """

    beam_kv: float = option(10.0, "accelerating voltage (kV); sets the interaction radius "
                            "when none is given (NanoNeRF: 10 kV)")
    dose: float = option(20.0, "detected secondary electrons per pixel per fast-scan frame on "
                         "a flat, face-on surface of unit yield (electrons)")
    frames: int = option(20, "fast-scan frames averaged into one image (NanoNeRF: 20)")
    secant_exponent: float = option(1.0, "n of the secant law sec(θ)^n (≈0.8 heavy to 1.3 "
                                    "light elements; 1.0 for silicon)")
    max_tilt_deg: float = option(85.0, "clamp of the local tilt θ in the secant law (degrees)")
    edge_gain: float = option(2.0, "k_e: brightening per unit of 'edge', the fraction of the "
                              "interaction ball outside the material (dimensionless)")
    interaction_radius_um: float | None = option(
        None, "radius of the interaction ball for the edge term (µm); default half the "
        "Kanaya–Okayama range in silicon at beam_kv (0.75 µm at 10 kV)")
    edge_samples: int = option(16, "SDF samples (antipodal pairs) that estimate the edge term")
    detector_azimuth_deg: float = option(
        45.0, "azimuth of the Everhart–Thornley detector in {M}, from +x towards +y (degrees)")
    detector_elevation_deg: float = option(
        35.0, "elevation of the Everhart–Thornley detector above the x-y plane of {M} (degrees)")
    detector_weight: float = option(
        0.35, "share of the signal that depends on the detector direction and its shadows "
        "(0 = an in-lens detector that collects from everywhere, 1 = purely directional)")
    shadow_softness_deg: float = option(
        25.0, "penumbra half-angle of the soft shadows towards the detector (degrees)")
    shadow_steps: int = option(32, "maximum sphere-tracing steps of one shadow ray")
    material_contrast: bool = option(True, "use the specimen's material yield δ₀ (else δ₀ = 1)")
    blur_sigma_px: float = option(0.6, "standard deviation of the Gaussian beam profile (px)")
    amplifier_sigma: float = option(0.01, "Gaussian amplifier noise per fast-scan frame "
                                    "(grey levels of the [0, 1] image)")
    gain: float = option(0.35, "grey level of a flat, face-on, unshadowed surface of unit "
                         "yield (the detector contrast)")
    offset: float = option(0.02, "black level: grey level of no signal (the detector brightness)")
    jitter_px: float = option(0.0, "standard deviation of the scan-line jitter: a random "
                              "horizontal shift of every line of every fast-scan frame (px)")
    drift_px_per_frame: float = option(0.0, "slow drift of the image between fast-scan frames "
                                       "(px per frame), centred on the middle frame")
    drift_direction_deg: float = option(0.0, "direction of the drift in the image, from +u "
                                        "towards +v (degrees)")
    background: Literal["vacuum", "substrate"] = option(
        "vacuum", "what rays that miss the specimen see: 'vacuum' (dark) or 'substrate' (a flat "
        "plane under the specimen, rendered with the same physics)")
    substrate_z_um: float | None = option(
        None, "height of the substrate plane in {W} (µm); default the bottom of the "
        "specimen's bounding box")
    substrate_yield: float = option(1.0, "relative SE yield δ₀ of the substrate")
    pixel_integration: bool = option(
        True, "average the yield over each pixel's area where it changes within the pixel "
        "(integrated across edges, so they move continuously); off = one ray per pixel")
    pixel_samples: int = option(4, "initial sub-intervals (even) of an integrated pixel")
    pixel_refinements: int = option(5, "halvings of sub-intervals whose ends still differ "
                                    "(edges located to 1/(samples·2^refinements) px)")
    pixel_threshold: float = option(
        0.15, "yield difference (a flat face-on surface has yield 1) that calls for "
        "integration or refinement")
    hit_tolerance_px: float = option(0.05, "smallest sphere-tracing step (pixels): rays crawl "
                                     "no slower near surfaces; hits are refined afterwards")
    max_steps: int = option(256, "maximum sphere-tracing steps of one primary ray")

    def __post_init__(self) -> None:
        positive = ("beam_kv", "dose", "max_tilt_deg", "hit_tolerance_px",
                    "shadow_softness_deg")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f"SemSettings.{name} must be a positive number, got {value!r}.")
        non_negative = ("secant_exponent", "edge_gain", "blur_sigma_px", "amplifier_sigma",
                        "jitter_px", "drift_px_per_frame", "substrate_yield", "gain",
                        "pixel_threshold")
        for name in non_negative:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"SemSettings.{name} must be a number ≥ 0, got {value!r}.")
        for name in ("frames", "edge_samples", "shadow_steps", "max_steps", "pixel_samples"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"SemSettings.{name} must be a positive integer, got "
                                  f"{value!r}.")
        if self.pixel_samples % 2:
            raise ConfigError(f"SemSettings.pixel_samples must be even (the pixel centre is "
                              f"reused), got {self.pixel_samples}.")
        if isinstance(self.pixel_refinements, bool) or not isinstance(
                self.pixel_refinements, int) or self.pixel_refinements < 0:
            raise ConfigError(f"SemSettings.pixel_refinements must be an integer ≥ 0, got "
                              f"{self.pixel_refinements!r}.")
        if self.edge_samples % 2:
            raise ConfigError(f"SemSettings.edge_samples must be even (antipodal pairs), got "
                              f"{self.edge_samples}.")
        if not self.max_tilt_deg < 90.0:
            raise ConfigError(f"SemSettings.max_tilt_deg must be below 90°, got "
                              f"{self.max_tilt_deg}.")
        if not 0.0 <= self.detector_weight <= 1.0:
            raise ConfigError(f"SemSettings.detector_weight must lie in [0, 1], got "
                              f"{self.detector_weight!r}.")
        if not -90.0 <= self.detector_elevation_deg <= 90.0:
            raise ConfigError(f"SemSettings.detector_elevation_deg must lie in [-90, 90], got "
                              f"{self.detector_elevation_deg!r}.")
        if not math.isfinite(self.offset):
            raise ConfigError(f"SemSettings.offset must be finite, got {self.offset!r}.")
        if self.background not in ("vacuum", "substrate"):
            raise ConfigError(f"SemSettings.background must be 'vacuum' or 'substrate', got "
                              f"{self.background!r}.")
        radius = self.interaction_radius_um
        if radius is not None and not (math.isfinite(radius) and radius > 0):
            raise ConfigError(f"SemSettings.interaction_radius_um must be positive, got "
                              f"{radius!r}.")

    @property
    def interaction_radius(self) -> float:
        """Radius of the edge term's interaction ball (µm)."""
        if self.interaction_radius_um is not None:
            return float(self.interaction_radius_um)
        return 0.5 * kanaya_okayama_range_um(self.beam_kv)

    @property
    def needs_frame_loop(self) -> bool:
        """Whether fast-scan frames differ geometrically (jitter or drift)."""
        return self.jitter_px > 0 or (self.drift_px_per_frame > 0 and self.frames > 1)

    def with_changes(self, **changes: Any) -> SemSettings:
        """A copy with some fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form, with the derived interaction radius spelled out."""
        values = dataclasses.asdict(self)
        values["interaction_radius_um_effective"] = self.interaction_radius
        return values

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> SemSettings:
        """The settings :meth:`to_dict` wrote (e.g. a dataset's ``metadata["sem_settings"]``).

        Keys that are not fields — the derived interaction radius, or an option another
        version had — are left out; missing ones take their defaults.
        """
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{key: value for key, value in values.items() if key in names})
