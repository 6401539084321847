"""One view of the virtual SEM: trace, shade, scan — image, noise-free twin and truth.

:func:`render_view` casts exactly the rays of :func:`semrecon.geometry.generate_rays`, so
its truth depth is the ``ray_t_nm`` of :func:`semrecon.geometry.project_points` and the
reconstructions, which use the same rays, agree with the simulator about geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semrecon.core.errors import ConfigError
from semrecon.core.records import AffineCamera, Camera, CentralCamera, Pose
from semrecon.geometry import generate_rays
from semrecon.sem.antialias import integrate_pixels
from semrecon.sem.scan import acquire_image, beam_blur, clean_image, scan_margin_px
from semrecon.sem.scene import ViewScene
from semrecon.sem.settings import SemSettings
from semrecon.sem.specimens.base import Specimen
from semrecon.sem.threads import map_in_bands, render_threads

__all__ = ["RenderedView", "render_view", "validate_roi"]

@dataclass(frozen=True)
class RenderedView:
    """A simulated SEM image and its ground truth.

    Attributes
    ----------
    image : ndarray, shape (H, W), float32
        The recorded image: N noisy fast-scan frames averaged, in [0, 1].
    clean : ndarray, shape (H, W), float32
        Its noise-free twin (same blur and gain, no shot or amplifier noise, no jitter or
        drift).
    depth_nm : ndarray, shape (H, W), float64
        Truth depth ``ray_t_nm`` (distance along the pixel's unit ray from its origin, nm);
        NaN off the specimen. float64 because float32 resolves only ~2 nm at the central
        camera's 26 mm; dataset files store it as float32 (the convention).
    mask : ndarray of bool, shape (H, W)
        Pixels whose ray meets the specimen (not the substrate).
    normals : ndarray, shape (H, W, 3), float32
        Unit outward surface normals in {W}; NaN off the specimen.
    roi : tuple of int
        (u0, v0, width, height) of the window within the camera's image.
    sdf_evaluations : int
        Points the specimen SDF was evaluated at while tracing primary rays (profiling).
    """

    image: np.ndarray
    clean: np.ndarray
    depth_nm: np.ndarray
    mask: np.ndarray
    normals: np.ndarray
    roi: tuple[int, int, int, int]
    sdf_evaluations: int = 0


def validate_roi(camera: Camera, roi) -> tuple[int, int, int, int]:
    """Check a ``(u0, v0, width, height)`` window (pixels) against the image size."""
    if roi is None:
        return (0, 0, camera.width, camera.height)
    try:
        u0, v0, width, height = (int(x) for x in roi)
    except (TypeError, ValueError):
        raise ConfigError(f"roi must be four integers (u0, v0, width, height), got {roi!r}.")\
            from None
    if (width <= 0 or height <= 0 or u0 < 0 or v0 < 0 or u0 + width > camera.width
            or v0 + height > camera.height):
        raise ConfigError(
            f"roi {roi!r} must be a non-empty window inside the {camera.width}×{camera.height} "
            "px image."
        )
    return (u0, v0, width, height)


def render_view(
    specimen: Specimen,
    camera: Camera,
    pose: Pose,
    *,
    anchor_px: tuple[float, float] | None = None,
    settings: SemSettings | None = None,
    rng: np.random.Generator | int | None = None,
    roi: tuple[int, int, int, int] | None = None,
) -> RenderedView:
    """Render one SEM image of ``specimen`` seen by ``camera`` at ``pose``.

    Truth (depth, mask, normals) comes from the ray through each pixel centre. The image is
    the SE yield averaged over each pixel's area where it changes within the pixel
    (:mod:`semrecon.sem.antialias`), so edges move continuously with sub-pixel motion, then
    blurred by the Gaussian beam profile and made noisy.

    Parameters
    ----------
    specimen : Specimen
        SDF in µm, in {W}.
    camera : AffineCamera or CentralCamera
    pose : Pose
        Camera-to-world transform of the view.
    anchor_px : (float, float), optional
        Affine only: where the anchor (origin of {W}) appears (eq. 9's (u₀, v₀)); the image
        centre if omitted.
    settings : SemSettings, optional
        Beam, contrast, detector, noise; the defaults if omitted.
    rng : numpy.random.Generator or int, optional
        Noise source (a seed is accepted); ``None`` draws fresh entropy.
    roi : (u0, v0, width, height), optional
        Render only this window of the image (a reduced-area scan); pixel (r, c) of the
        result is pixel (v0 + r, u0 + c) of the full image.

    Returns
    -------
    RenderedView
    """
    settings = SemSettings() if settings is None else settings
    if not isinstance(camera, AffineCamera | CentralCamera):
        raise ConfigError(f"camera must be an AffineCamera or a CentralCamera, got "
                          f"{type(camera).__name__}.")
    generator = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    u0, v0, width, height = validate_roi(camera, roi)
    margin = scan_margin_px(settings)
    pad_w, pad_h = width + 2 * margin, height + 2 * margin
    rows, cols = np.mgrid[0:pad_h, 0:pad_w]
    uv = np.stack([cols.ravel() + u0 - margin, rows.ravel() + v0 - margin],
                  axis=1).astype(np.float64)
    origins, directions = generate_rays(camera, pose, uv, anchor_px=anchor_px)
    scene = ViewScene(specimen, camera, pose, settings, anchor_px=anchor_px)
    centre = scene.shade(origins, directions, (pad_h, pad_w))
    evaluations = centre.sdf_evaluations

    signal = centre.signal.reshape(pad_h, pad_w)
    if settings.pixel_integration:
        safe_start = centre.safe_start_nm

        def shade_points(u: np.ndarray, v: np.ndarray):
            uv_image = np.stack([u + (u0 - margin), v + (v0 - margin)], axis=1)
            point_o, point_d = generate_rays(camera, pose, uv_image, anchor_px=anchor_px)
            start = None
            if safe_start is not None:  # the empty cone of the pixel each point lies in
                row = np.clip(np.rint(v).astype(int), 0, pad_h - 1)
                col = np.clip(np.rint(u).astype(int), 0, pad_w - 1)
                start = safe_start[:, row * pad_w + col]
            shaded = scene.shade(point_o, point_d, (len(u), 1), tile=1, start_nm=start,
                                 banded=False, subpixel=True)
            return shaded.signal, shaded.kind, shaded.surface_t_nm / camera.pixel_size_nm

        depth_px = centre.surface_t_nm.reshape(pad_h, pad_w) / camera.pixel_size_nm
        signal, _ = integrate_pixels(signal, centre.kind.reshape(pad_h, pad_w), depth_px,
                                     shade_points,
                                     samples=settings.pixel_samples,
                                     refinements=settings.pixel_refinements,
                                     threshold=settings.pixel_threshold,
                                     bands=render_threads(), map_bands=map_in_bands)
    yield_map = beam_blur(signal, settings.blur_sigma_px)
    image = acquire_image(yield_map, settings, generator, margin=margin)
    inner = (slice(margin, margin + height), slice(margin, margin + width))
    return RenderedView(
        image=image,
        clean=clean_image(yield_map[inner], settings),
        depth_nm=centre.t_nm.reshape(pad_h, pad_w)[inner].copy(),
        mask=centre.on_specimen.reshape(pad_h, pad_w)[inner].copy(),
        normals=centre.normals.reshape(pad_h, pad_w, 3)[inner].astype(np.float32),
        roi=(u0, v0, width, height),
        sdf_evaluations=evaluations,
    )
