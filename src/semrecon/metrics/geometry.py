"""Geometry metrics (physics.md §8): Chamfer accuracy and completeness in µm, F-score at τ.

Both surfaces are sampled uniformly by area; for every sample the distance to the nearest
sample of the other surface is found with a k-d tree (SciPy). *Accuracy* is the mean
distance from the reconstruction to the truth, *completeness* from the truth to the
reconstruction, the *Chamfer distance* their mean; *precision* and *recall* are the shares of
those distances below τ and the *F-score* their harmonic mean. Always state τ.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from semrecon.core.errors import ShapeError

__all__ = ["chamfer_fscore", "crop_mesh_to_box", "mesh_metrics", "sample_surface",
           "surface_point_metrics"]


def sample_surface(mesh: trimesh.Trimesh, count: int, *, seed: int = 0) -> np.ndarray:
    """``count`` points (N, 3) uniformly distributed over the mesh's area."""
    if len(mesh.faces) == 0:
        raise ShapeError("cannot sample an empty mesh (it has no triangle).")
    points, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(points, dtype=np.float64)


def chamfer_fscore(reconstruction: np.ndarray, truth: np.ndarray, *, tau: float
                   ) -> dict[str, float]:
    """Chamfer and F-score between two point sets (same unit as ``tau``).

    Returns
    -------
    dict
        ``accuracy``, ``completeness``, ``chamfer`` (mean distances), ``precision``,
        ``recall``, ``fscore`` and ``tau``.
    """
    reconstruction = np.asarray(reconstruction, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    for name, points in (("reconstruction", reconstruction), ("truth", truth)):
        if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
            raise ShapeError(f"{name} points must have shape (N, 3) with N > 0, got "
                             f"{points.shape}.")
    if not tau > 0:
        raise ShapeError(f"the F-score threshold tau must be positive, got {tau!r}.")
    to_truth = _nearest_distances(reconstruction, truth)
    to_reconstruction = _nearest_distances(truth, reconstruction)
    precision = float(np.mean(to_truth < tau))
    recall = float(np.mean(to_reconstruction < tau))
    fscore = 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)
    accuracy = float(to_truth.mean())
    completeness = float(to_reconstruction.mean())
    return {"accuracy": accuracy, "completeness": completeness,
            "chamfer": 0.5 * (accuracy + completeness), "precision": precision,
            "recall": recall, "fscore": float(fscore), "tau": float(tau)}


def _nearest_distances(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Distance from each of ``points`` (N, 3) to the nearest of ``reference`` (M, 3)."""
    # Unbalanced trees build fast even on surfaces sampled into near-duplicate points.
    distance, _ = cKDTree(reference, balanced_tree=False, compact_nodes=False).query(points)
    return distance


def crop_mesh_to_box(mesh: trimesh.Trimesh, lower, upper) -> trimesh.Trimesh:
    """The triangles whose centroid lies in the box [lower, upper] (same unit as the mesh)."""
    centroids = mesh.triangles_center
    inside = np.all((centroids >= np.asarray(lower)) & (centroids <= np.asarray(upper)), axis=1)
    cropped = mesh.submesh([np.flatnonzero(inside)], append=True) if inside.any() else \
        trimesh.Trimesh()
    return cropped


def mesh_metrics(reconstruction: trimesh.Trimesh, truth: trimesh.Trimesh, *, tau_um: float,
                 unit_nm: float = 1.0, box_nm: tuple | None = None, samples: int = 200_000,
                 seed: int = 0) -> dict[str, float]:
    """Chamfer (µm) and F-score at ``tau_um`` between two meshes.

    Parameters
    ----------
    reconstruction, truth : trimesh.Trimesh
        Vertices in units of ``unit_nm`` nanometres (1: nm, as the datasets store them).
    tau_um : float
        F-score threshold (µm).
    box_nm : (lower, upper), optional
        Compare only the parts of both surfaces inside this box (nm), e.g. the region the
        training views saw.
    samples : int
        Points sampled on each surface.
    """
    meshes = []
    for mesh in (reconstruction, truth):
        mesh = mesh.copy()
        mesh.apply_scale(unit_nm / 1000.0)  # → µm
        if box_nm is not None:
            lower, upper = (np.asarray(b, dtype=np.float64) / 1000.0 for b in box_nm)
            mesh = crop_mesh_to_box(mesh, lower, upper)
        meshes.append(mesh)
    if len(meshes[0].faces) == 0:
        raise ShapeError("the reconstructed mesh has no triangle inside the compared region.")
    if len(meshes[1].faces) == 0:
        raise ShapeError("the true mesh has no triangle inside the compared region.")
    points = [sample_surface(m, samples, seed=seed + i) for i, m in enumerate(meshes)]
    result = chamfer_fscore(points[0], points[1], tau=tau_um)
    return {f"{k}_um" if k in ("accuracy", "completeness", "chamfer", "tau") else k: v
            for k, v in result.items()}


def surface_point_metrics(points_nm: np.ndarray, truth: trimesh.Trimesh, *, tau_um: float,
                          unit_nm: float = 1.0, samples: int = 1_000_000, seed: int = 0
                          ) -> dict[str, float]:
    """How far points said to lie on a surface (e.g. a rendered depth map's) are from it.

    One-sided: the distance (µm) from each point to the nearest of ``samples`` points spread
    uniformly over ``truth`` — the Chamfer's *accuracy* for points that need not come from
    a mesh, with no completeness term (a depth map shows only what its view sees). The
    sampling adds at most about half the samples' spacing, √(area / samples) / 2.

    Parameters
    ----------
    points_nm : ndarray, shape (N, 3)
        Points in nm (non-finite rows are dropped).
    truth : trimesh.Trimesh
        Vertices in units of ``unit_nm`` nanometres.
    tau_um : float
        Threshold (µm) for the share of points within it.

    Returns
    -------
    dict
        ``median_um``, ``mean_um``, ``p90_um``, ``within_tau`` (share of points closer than
        τ), ``tau_um``, ``points`` and ``sample_spacing_um``.
    """
    points = np.asarray(points_nm, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ShapeError(f"surface points must have shape (N, 3), got {points.shape}.")
    points = points[np.all(np.isfinite(points), axis=1)] / 1000.0
    if len(points) == 0:
        raise ShapeError("no finite surface point to compare with the true surface.")
    if not tau_um > 0:
        raise ShapeError(f"the threshold tau must be positive, got {tau_um!r}.")
    mesh = truth.copy()
    mesh.apply_scale(unit_nm / 1000.0)  # → µm
    surface = sample_surface(mesh, samples, seed=seed)
    distance = _nearest_distances(points, surface)
    return {"median_um": float(np.median(distance)), "mean_um": float(distance.mean()),
            "p90_um": float(np.percentile(distance, 90)),
            "within_tau": float(np.mean(distance < tau_um)), "tau_um": float(tau_um),
            "points": len(points),
            "sample_spacing_um": float(np.sqrt(mesh.area / samples))}
