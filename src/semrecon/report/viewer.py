"""Meshes and point clouds for the page's 3-D viewer (``assets/viewer.js``, plain WebGL).

A model travels as base64 buffers inside a ``<script type="application/json">`` block:
float32 positions, uint32 triangle indices, uint8 colours. Big models are thinned for the
page — point clouds by a seeded random subset, meshes by vertex clustering (Rossignac &
Borrel 1993: vertices snapped to a grid, triangles that collapse dropped) — and the caption
says what was shown out of what.
"""

from __future__ import annotations

import base64
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from semrecon.report.discover import ReportError

__all__ = ["PageModel", "cluster_vertices", "load_page_model", "model_json"]

#: Vertex properties that carry a grey value (the EPI's point intensity, say).
INTENSITY_PROPERTIES = ("intensity", "quality", "value", "gray", "grey", "scalar_intensity")


@dataclass(frozen=True)
class PageModel:
    """A model ready for the page.

    Attributes
    ----------
    kind : {"mesh", "points"}
    positions : ndarray, shape (N, 3), float32
        Centred on the model's bounding-box centre, in the file's units.
    indices : ndarray, shape (M, 3), uint32, or None
    colors : ndarray, shape (N, 3), uint8
    source_vertices, source_faces : int
        Counts in the file (before thinning).
    extent : ndarray, shape (3,)
        Bounding-box size in the file's units.
    units : str or None
        ``"nm"``/``"um"``/... when the PLY header states them (``comment units nm``).
    colored_by : str
        ``"vertex colours"``, ``"intensity"`` or ``"height (z)"``.
    frame_centre, frame_radius : ndarray (3,), float
        What the first view shows: the box of the 1st-99th percentile of the vertices in
        use (outliers of a reconstruction would otherwise shrink the model to a dot).
    """

    kind: str
    positions: np.ndarray
    indices: np.ndarray | None
    colors: np.ndarray
    source_vertices: int
    source_faces: int
    extent: np.ndarray
    units: str | None
    colored_by: str
    frame_centre: np.ndarray
    frame_radius: float


def cluster_vertices(vertices: np.ndarray, faces: np.ndarray, cell: float,
                     colors: np.ndarray | None = None):
    """Vertex-clustering decimation: merge the vertices of each grid cell.

    Parameters
    ----------
    vertices : ndarray, shape (N, 3)
    faces : ndarray, shape (M, 3), int
    cell : float
        Grid cell edge, in the vertices' units.
    colors : ndarray, shape (N, C), optional
        Per-vertex colours, averaged like the positions.

    Returns
    -------
    vertices : ndarray, shape (N', 3)
        One vertex per occupied cell, at the mean of the vertices merged into it.
    faces : ndarray, shape (M', 3)
        Triangles whose three corners fell into different cells, each kept once, with
        their original winding.
    colors : ndarray, shape (N', C)
        Only when ``colors`` is given: the mean colour of each cell's vertices.
    """
    keys = np.floor((vertices - vertices.min(axis=0)) / cell).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    merged = np.zeros((len(counts), 3))
    np.add.at(merged, inverse, vertices)
    merged /= counts[:, None]
    remapped = inverse[faces]
    keep = ((remapped[:, 0] != remapped[:, 1]) & (remapped[:, 1] != remapped[:, 2])
            & (remapped[:, 0] != remapped[:, 2]))
    remapped = remapped[keep]
    _, first = np.unique(np.sort(remapped, axis=1), axis=0, return_index=True)
    if colors is None:
        return merged, remapped[np.sort(first)]
    colors = np.asarray(colors, dtype=np.float64)
    mean_colors = np.zeros((len(counts), colors.shape[1]))
    np.add.at(mean_colors, inverse, colors)
    return merged, remapped[np.sort(first)], mean_colors / counts[:, None]


def _decimate_mesh(vertices: np.ndarray, faces: np.ndarray, max_faces: int,
                   colors: np.ndarray | None = None):
    """Cluster with the finest grid (steps of 1.25×) that leaves at most ``max_faces``;
    returns (vertices, faces, colours or None)."""
    if len(faces) <= max_faces:
        return vertices, faces, colors
    extent = float(np.max(np.ptp(vertices, axis=0)))
    # A surface spanning the box covers about (extent / cell)² cells and keeps about twice
    # as many triangles: start there, then walk the cell size to the finest that fits.
    cell = extent / np.sqrt(max_faces / 2.0)
    best = None
    for _ in range(24):
        merged, reduced, *merged_colors = cluster_vertices(vertices, faces, cell, colors)
        result = (merged, reduced, merged_colors[0] if merged_colors else None)
        if len(reduced) <= max_faces:
            best = result
            if len(reduced) >= 0.6 * max_faces:
                break
            cell /= 1.25
        elif best is not None:
            break
        else:
            cell *= 1.25
    return best if best is not None else result


def _ply_units(path: Path) -> str | None:
    """Units from a PLY header comment (``comment units nm`` / ``comment unit: um``)."""
    if path.suffix.lower() != ".ply":
        return None
    try:
        with open(path, "rb") as handle:
            header = handle.read(4096).split(b"end_header", 1)[0].decode("ascii", "replace")
    except OSError:
        return None
    match = re.search(r"^comment\s+units?\s*[:=]?\s*(\S+)", header, re.MULTILINE | re.IGNORECASE)
    return match.group(1) if match else None


def _intensity(geometry) -> np.ndarray | None:
    raw = geometry.metadata.get("_ply_raw", {}).get("vertex", {}).get("data", {})
    if not isinstance(raw, dict):
        return None
    for name in INTENSITY_PROPERTIES:
        if name in raw:
            values = np.asarray(raw[name], dtype=np.float64).reshape(-1)
            low, high = np.nanmin(values), np.nanmax(values)
            # Grey from 0.25 up: the darkest points stay visible on the dark background.
            grey = (values - low) / (high - low) if high > low else np.full_like(values, 0.7)
            return 0.25 + 0.75 * grey
    return None


def _vertex_colors(geometry, count: int) -> np.ndarray | None:
    """Per-vertex RGB in [0, 1] when the file has colours (trimesh's default grey is not)."""
    if isinstance(geometry, trimesh.PointCloud):
        colors = np.asarray(geometry.colors)
    else:
        visual = getattr(geometry, "visual", None)
        if visual is None or getattr(visual, "kind", None) != "vertex":
            return None
        colors = np.asarray(visual.vertex_colors)
    if colors.ndim != 2 or colors.shape[0] != count or colors.shape[1] < 3:
        return None
    return colors[:, :3] / 255.0


def _height_colors(positions: np.ndarray) -> np.ndarray:
    from matplotlib import colormaps

    z = positions[:, 2]
    span = float(np.ptp(z)) or 1.0
    return colormaps["viridis"]((z - z.min()) / span)[:, :3]


def load_page_model(path: str | Path, *, max_points: int = 200_000,
                    max_faces: int = 200_000, seed: int = 0,
                    units: str | None = None) -> PageModel:
    """Read a mesh or point cloud and thin it for the page.

    Parameters
    ----------
    path : path-like
        PLY, OBJ, STL or OFF (anything trimesh reads).
    max_points : int
        Most points of a point cloud shown.
    max_faces : int
        Most triangles of a mesh shown.
    seed : int
        Seed of the point subset (the same page every time).
    units : str, optional
        The file's length unit when the caller knows it (a dataset's truth mesh is nm);
        otherwise read from a PLY header comment, if any.

    Raises
    ------
    ReportError
        When the file does not read or holds no vertices.
    """
    path = Path(path)
    try:
        geometry = trimesh.load(path, process=False)
    except Exception as error:  # trimesh raises many types for a broken file
        raise ReportError(f"3-D file '{path}' does not read as a mesh or point cloud "
                          f"({error}).") from None
    if isinstance(geometry, trimesh.Scene):
        geometry = geometry.to_geometry() if geometry.geometry else None
    vertices = np.asarray(getattr(geometry, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if vertices.ndim != 2 or len(vertices) == 0:
        raise ReportError(f"3-D file '{path}' holds no vertices.")
    finite = np.all(np.isfinite(vertices), axis=1)
    faces = np.asarray(getattr(geometry, "faces", np.zeros((0, 3))), dtype=np.int64)
    source_vertices, source_faces = len(vertices), len(faces)
    colors, colored_by = _vertex_colors(geometry, len(vertices)), "vertex colours"
    if colors is None:
        grey, colored_by = _intensity(geometry), "intensity"
        if grey is not None and len(grey) == len(vertices):
            colors = np.repeat(grey[:, None], 3, axis=1)
        else:
            colored_by = "height (z)"
    if len(faces):
        faces = faces[np.all(finite[faces], axis=1)]
    if len(faces):
        kind = "mesh"
        # Vertices that no kept triangle uses (NaN corners) stay out of the clustering.
        used = np.unique(faces)
        if len(used) < len(vertices):
            remap = np.full(len(vertices), -1, dtype=np.int64)
            remap[used] = np.arange(len(used))
            vertices, faces = vertices[used], remap[faces]
            colors = None if colors is None else colors[used]
        vertices, faces, colors = _decimate_mesh(vertices, faces, max_faces, colors)
    else:
        kind = "points"
    if kind == "points":
        keep = np.flatnonzero(finite)
        if len(keep) > max_points:
            keep = np.sort(np.random.default_rng(seed).choice(keep, max_points, replace=False))
        vertices = vertices[keep]
        colors = None if colors is None else colors[keep]
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    positions = (vertices - (low + high) / 2).astype(np.float32)
    # The first view frames the bulk: the 1st-99th percentile box of the vertices in use.
    used = positions[np.unique(faces)] if kind == "mesh" else positions
    bulk_low, bulk_high = np.percentile(used, [1.0, 99.0], axis=0)
    if colors is None:
        colors = _height_colors(vertices)
    return PageModel(
        kind=kind,
        positions=positions,
        indices=faces.astype(np.uint32) if kind == "mesh" else None,
        colors=np.round(np.clip(colors, 0, 1) * 255).astype(np.uint8),
        source_vertices=source_vertices,
        source_faces=source_faces,
        extent=high - low,
        units=units or _ply_units(path),
        colored_by=colored_by,
        frame_centre=(bulk_low + bulk_high) / 2,
        frame_radius=float(np.linalg.norm(bulk_high - bulk_low) / 2),
    )


def _b64(array: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(array).tobytes()).decode("ascii")


def model_json(model: PageModel, *, up: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> str:
    """The model as the JSON the viewer reads, safe inside a ``<script>`` element."""
    payload = {
        "kind": model.kind,
        "positions": _b64(model.positions.astype("<f4")),
        "colors": _b64(model.colors),
        "up": list(up),
        "frame": {"centre": [float(c) for c in model.frame_centre],
                  "radius": model.frame_radius},
        "point_size": 2 if len(model.positions) > 20_000 else 3,
    }
    if model.indices is not None:
        payload["indices"] = _b64(model.indices.astype("<u4"))
    return json.dumps(payload).replace("</", "<\\/")
