"""One ray per pixel for the affine (NanoNeRF eq. 8–9) and the central SEM camera.

Rays are in {W}, origins in nm, directions unit vectors. They invert
:func:`semrecon.geometry.projection.project_points` exactly: a point at ray parameter t of
the ray through pixel (u, v) projects back to (u, v) at depth t.
"""

from __future__ import annotations

import numpy as np

from semrecon.core.errors import ShapeError
from semrecon.core.records import AffineCamera, Camera, CentralCamera, Pose
from semrecon.geometry.projection import default_anchor_px

__all__ = ["generate_rays", "pixel_grid", "ray_box_bounds"]


def pixel_grid(width: int, height: int) -> np.ndarray:
    """(u, v) of every pixel centre in row-major order, shape (height·width, 2)."""
    v, u = np.mgrid[0:height, 0:width]
    return np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)


def _rotate_rows(vectors: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``vectors @ matrix.T`` for (N, 3) rows, as column sums: a BLAS product of an
    (N, 3) array starts threads that spin against the render's bands (11–136 ms per
    314 k rays on a busy 2-core machine, ~4× the column sums)."""
    result = np.empty((len(vectors), 3))
    x, y, z = vectors[:, 0], vectors[:, 1], vectors[:, 2]
    for axis in range(3):
        row = matrix[axis]
        result[:, axis] = x * row[0] + y * row[1] + z * row[2]
    return result


def _affine_rays(camera: AffineCamera, pose: Pose, uv: np.ndarray, anchor_px):
    """Eq. 8–9 with H the camera-to-world pose.

    ``d = H* b`` (eq. 8; b = [0, 0, −1] for an ideal J) and
    ``o = H* J⁻¹ [i, j, 0]ᵀ + T`` (eq. 9), where (i, j) = (u − u₀, v − v₀). Eq. 9 writes
    ``(J H*)⁻¹``, the inverse of the world-to-image Jacobian; with H camera-to-world that
    Jacobian is J H*ᵀ, whose inverse is H* J⁻¹.
    """
    anchor = np.asarray(default_anchor_px(camera) if anchor_px is None else anchor_px)
    offsets = np.zeros((len(uv), 3))
    offsets[:, :2] = uv - anchor
    inverse_jacobian = np.linalg.inv(camera.jacobian_px_per_nm)
    origins = _rotate_rows(offsets, pose.rotation @ inverse_jacobian) + pose.translation_nm
    direction = pose.rotation @ camera.beam_direction
    return origins, np.broadcast_to(direction, origins.shape).copy()


def _central_rays(camera: CentralCamera, pose: Pose, uv: np.ndarray):
    """Rays from the scan pivot through each pixel (OpenCV camera frame, z forward)."""
    local = np.empty((len(uv), 3))
    local[:, :2] = (uv - np.asarray(camera.principal_point_px)) / camera.focal_px
    local[:, 2] = 1.0
    local /= np.sqrt(local[:, 0] * local[:, 0] + local[:, 1] * local[:, 1] + 1.0)[:, None]
    directions = _rotate_rows(local, pose.rotation)
    origins = np.broadcast_to(pose.translation_nm, directions.shape).copy()
    return origins, directions


def generate_rays(
    camera: Camera,
    pose: Pose,
    uv=None,
    *,
    anchor_px: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Ray origins and unit directions in {W} for pixels ``uv``.

    Parameters
    ----------
    camera : AffineCamera or CentralCamera
    pose : Pose
        Camera-to-world transform of the view.
    uv : array_like, shape (N, 2), optional
        Pixel coordinates (u = column, v = row); all pixels in row-major order if omitted.
    anchor_px : (float, float), optional
        Affine only: the tracked anchor (u₀, v₀) of this view; the image centre if omitted.

    Returns
    -------
    origins_nm, directions : ndarray, shape (N, 3)
    """
    uv = pixel_grid(camera.width, camera.height) if uv is None else np.asarray(uv, float)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ShapeError(f"uv must have shape (N, 2), got {uv.shape}.")
    if isinstance(camera, AffineCamera):
        return _affine_rays(camera, pose, uv, anchor_px)
    if isinstance(camera, CentralCamera):
        return _central_rays(camera, pose, uv)
    raise ShapeError(f"unknown camera type {type(camera).__name__}.")


def ray_box_bounds(origins_nm, directions, bounds_nm) -> tuple[np.ndarray, np.ndarray]:
    """Near and far ray parameters where rays enter and leave an axis-aligned box.

    Parameters
    ----------
    origins_nm, directions : array_like, shape (N, 3)
    bounds_nm : array_like, shape (2, 3)
        Box minimum and maximum corners in {W}.

    Returns
    -------
    near_nm, far_nm : ndarray, shape (N,)
        ``near > far`` for rays that miss the box; ``near`` is clipped at 0.
    """
    origins = np.asarray(origins_nm, dtype=np.float64)
    directions = np.asarray(directions, dtype=np.float64)
    box = np.asarray(bounds_nm, dtype=np.float64)
    near = np.zeros(len(origins))
    far = np.full(len(origins), np.inf)
    # axis by axis (column arithmetic; a reduction over the (N, 3) rows costs more)
    for axis in range(3):
        origin, direction = origins[:, axis], directions[:, axis]
        with np.errstate(divide="ignore", invalid="ignore"):
            inverse = 1.0 / direction
            t0 = (box[0, axis] - origin) * inverse
            t1 = (box[1, axis] - origin) * inverse
        undefined = np.isnan(t0) | np.isnan(t1)
        np.maximum(near, np.where(undefined, -np.inf, np.minimum(t0, t1)), out=near)
        np.minimum(far, np.where(undefined, np.inf, np.maximum(t0, t1)), out=far)
    return near, far
