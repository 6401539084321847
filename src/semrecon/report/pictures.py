"""The picture sections: true and reconstructed depth, renders beside ground truth,
tracking errors, training curves, the turntable, the 3-D view and other figures.

Like every section builder, each returns a :class:`Section` with a body, or with a note
saying what it looks for when the part lacks it.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from semrecon.core.errors import SemreconError
from semrecon.core.images import read_image
from semrecon.report import figures
from semrecon.report.discover import ReportError, RunPart
from semrecon.report.html import Section, esc, figure_html, note_html
from semrecon.report.readers import STEP_COLUMNS, columns_containing, find_string, pick_column
from semrecon.report.text import format_number, png_uri, relative, where
from semrecon.report.viewer import load_page_model, model_json

__all__ = [
    "animation_section",
    "curves_section",
    "depth_section",
    "gallery_section",
    "renders_section",
    "tracking_section",
    "truth_depth_section",
    "viewer_section",
]

#: Files bigger than this (bytes) are re-encoded smaller before they are inlined.
MAX_INLINE_BYTES = 12_000_000


def truth_depth_section(part: RunPart, config) -> Section:
    section = Section("Ground-truth depth")
    dataset = part.dataset
    frames = [] if dataset is None else [
        (i, f) for i, f in enumerate(dataset.frames) if f.truth_depth]
    if not frames:
        section.note = "the dataset has no per-frame truth_depth (a real or unsimulated series)."
        return section
    picks = [frames[0]] + ([frames[len(frames) // 2]] if len(frames) > 2 else [])
    body = []
    for index, frame in picks:
        try:
            depth = np.load(dataset.path_of(frame.truth_depth), allow_pickle=False)
        except (OSError, ValueError) as error:
            body.append(note_html(f"{frame.truth_depth}: does not read ({error})."))
            continue
        if depth.ndim != 2:
            continue
        png = figures.depth_figure(depth, pixel_size_nm=frame.pixel_size_nm,
                                   title=f"frame {index}: true depth along the ray")
        body.append(figure_html(png_uri(png), f"{frame.truth_depth} (grey: off the specimen)"))
    section.body = f'<div class="grid">{"".join(body)}</div>' if body else ""
    if not body:
        section.note = "the truth depth files do not read."
    return section


def renders_section(part: RunPart, config) -> Section:
    section = Section("Held-out renders beside ground truth")
    pairs = part.render_pairs[: config.max_views]
    singles = (part.figures.get("comparison", []) + part.figures.get("render", []))
    if not pairs and not singles:
        section.note = (f"no renders in {where(part)} (files named *render*/*pred* beside "
                        "*gt*/*truth*/*target* of the same view).")
        return section
    body = []
    for truth_path, render_path in pairs:
        try:
            truth, render = read_image(truth_path), read_image(render_path)
        except SemreconError as error:
            body.append(note_html(str(error)))
            continue
        side = config.max_image_side_px
        cells = [figure_html(figures.photo_uri(truth, max_side_px=side),
                             f"ground truth: {relative(part, truth_path)}"),
                 figure_html(figures.photo_uri(render, max_side_px=side),
                             f"render: {relative(part, render_path)}")]
        if truth.shape == render.shape:
            mse = float(np.mean((truth - render) ** 2))
            psnr = 10 * math.log10(1 / mse) if mse > 0 else float("inf")
            cells.append(figure_html(png_uri(figures.difference_image(truth, render)),
                                     f"|render − truth| (0 … 0.25); these two files: PSNR "
                                     f"{psnr:.2f} dB"))
        body.append(f'<div class="pair">{"".join(cells)}</div>')
    if len(part.render_pairs) > len(pairs):
        body.append(note_html(f"showing {len(pairs)} of {len(part.render_pairs)} held-out "
                              "views."))
    shown = singles[: config.max_views]
    if shown:
        body.append('<div class="grid">' + "".join(
            figure_html(figures.photo_uri(p, max_side_px=config.max_image_side_px),
                        relative(part, p)) for p in shown) + "</div>")
        if len(singles) > len(shown):
            body.append(note_html(f"showing {len(shown)} of {len(singles)} render images."))
    section.body = "".join(body)
    return section


def depth_section(part: RunPart, config) -> Section:
    section = Section("Depth maps")
    arrays = part.depth_arrays[: config.max_views]
    # Pictures of depth only where there is no array: maps drawn from the arrays carry a
    # colour bar and a µm scale bar; 16-bit depth PNGs are data, not pictures.
    pictures = [] if part.depth_arrays else [
        p for p in part.figures.get("depth", []) if not _is_raw_16bit(p)]
    if not arrays and not pictures:
        section.note = f"no depth or disparity map (.npy or picture) in {where(part)}."
        return section
    body = []
    pixel_size = part.pixel_size_nm
    for path in arrays:
        try:
            values = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as error:
            body.append(note_html(f"{relative(part, path)}: does not read ({error})."))
            continue
        if values.ndim != 2 or values.dtype.kind not in "fiu":
            body.append(note_html(f"{relative(part, path)}: not a 2-D map "
                                  f"(shape {values.shape}), skipped."))
            continue
        disparity = "disparity" in path.name.lower()
        png = figures.depth_figure(
            values, pixel_size_nm=pixel_size, title=relative(part, path),
            quantity="disparity" if disparity else "depth",
            unit="px per step" if disparity else "µm", scale=1.0 if disparity else 1e-3)
        meaning = next((find_string(payload, ("depth",)) for _, payload in part.settings
                        if find_string(payload, ("depth",))), None)
        caption = ("disparity (pixels per stage step)" if disparity else
                   f"depth: {meaning}, shown in µm" if meaning else
                   "depth in nm in the file, shown in µm")
        if pixel_size is None:
            caption += "; no scale bar: the pixel size is unknown (no dataset linked)"
        body.append(figure_html(png_uri(png), caption))
    for path in pictures[: config.max_views]:
        body.append(figure_html(png_uri(figures.image_png(path, max_side_px=1000)),
                                relative(part, path)))
    section.body = f'<div class="grid">{"".join(body)}</div>'
    return section


def _is_raw_16bit(path: Path) -> bool:
    from PIL import Image

    try:
        with Image.open(path) as image:
            return image.mode in ("I", "I;16", "I;16B", "I;16L", "F")
    except OSError:
        return True


def tracking_section(part: RunPart, config) -> Section:
    section = Section("Tracking error")
    pictures = part.figures.get("tracking", [])
    if not part.tracking and not pictures:
        section.note = (f"no tracking log (a table with an angle column and *error* columns) "
                        f"or tracking plot in {where(part)}.")
        return section
    body = []
    for source, table in part.tracking:
        x = pick_column(table, ("angle_deg", "theta_deg", "rotation_deg", "angle", "theta",
                                *STEP_COLUMNS, "frame", "index"))
        errors = [c for c in columns_containing(table, "error") if c != x]
        if x is None or not errors:
            continue
        png = figures.tracking_figure(table, x, errors, paper_mean_um=1.73)
        stats = ", ".join(f"{c}: mean {format_number(float(np.nanmean(table[c])))}, max "
                          f"{format_number(float(np.nanmax(table[c])))}" for c in errors)
        body.append(figure_html(png_uri(png), f"{source} — {stats}"))
    for path in pictures:
        body.append(figure_html(png_uri(figures.image_png(path, max_side_px=1200)),
                                relative(part, path)))
    section.body = "".join(body)
    if not body:
        section.note = "the tracking logs found have no angle and error columns."
    return section


def curves_section(part: RunPart, config) -> Section:
    section = Section("Training curves")
    pictures = part.figures.get("curve", [])
    if not part.histories and not pictures:
        section.note = (f"no training history (a JSON/CSV table with a step column and "
                        f"loss or PSNR columns) in {where(part)}.")
        return section
    body = []
    for path, series in part.histories:
        curves = []
        for title, table in series.items():
            step = pick_column(table, STEP_COLUMNS)
            for column in table:
                if column != step and any(w in column.lower() for w in ("loss", "psnr", "ssim")):
                    label = f"{title} {column}".strip()
                    curves.append((label, table[step], table[column]))
        png = figures.history_figure(curves, xlabel="iteration")
        last = ", ".join(f"{label} {format_number(float(y[np.isfinite(y)][-1]))} at "
                         f"{format_number(float(x[np.isfinite(y)][-1]))}"
                         for label, x, y in curves if np.isfinite(y).any())
        body.append(figure_html(png_uri(png), f"{relative(part, path)} — last: {last}"))
    for path in pictures:
        body.append(figure_html(png_uri(figures.image_png(path, max_side_px=1200)),
                                relative(part, path)))
    section.body = "".join(body)
    return section


def animation_section(part: RunPart, config) -> Section:
    section = Section("Turntable")
    files = part.figures.get("animation", [])
    if not files:
        section.note = f"no turntable animation (GIF or MP4) in {where(part)}."
        return section
    body = []
    for path in files[:3]:
        suffix = path.suffix.lower()
        if suffix == ".gif":
            data = path.read_bytes()
            if len(data) > MAX_INLINE_BYTES:
                data = _shrink_gif(path)
            body.append(figure_html(figures.data_uri(data, "image/gif"),
                                    f"{relative(part, path)}", width=720))
        else:
            size = path.stat().st_size
            if size > MAX_INLINE_BYTES:
                body.append(note_html(f"{relative(part, path)}: {size / 1e6:.0f} MB is too "
                                      "big to inline; open it beside the report."))
                continue
            mime = "video/mp4" if suffix == ".mp4" else "video/webm"
            body.append(figure_html(figures.data_uri(path.read_bytes(), mime),
                                    relative(part, path), video=True, width=720))
    section.body = "".join(body)
    return section


def _shrink_gif(path: Path) -> bytes:
    """Half the size and every other frame: big turntables still fit in the page."""
    import io

    from PIL import Image, ImageSequence

    with Image.open(path) as image:
        duration = image.info.get("duration", 80)
        frames = [f.convert("RGB").resize((max(1, f.width // 2), max(1, f.height // 2)))
                  for i, f in enumerate(ImageSequence.Iterator(image)) if i % 2 == 0]
    buffer = io.BytesIO()
    frames[0].save(buffer, format="GIF", save_all=True, append_images=frames[1:], loop=0,
                   duration=2 * duration)
    return buffer.getvalue()


def _model_order(path: Path) -> tuple[int, str]:
    name = path.name.lower()
    rank = 0 if "mesh" in name else 1 if any(w in name for w in ("cloud", "points")) else 2
    return rank, name


def _content_key(path: Path) -> str | None:
    """A file's content hash (the same mesh copied into several folders is shown once)."""
    try:
        return hashlib.sha1(path.read_bytes()).hexdigest()
    except OSError:
        return None


def viewer_section(part: RunPart, config, counter: Callable[[], int],
                   drawn: dict[str, str] | None = None) -> Section:
    """The 3-D views of a part's meshes and point clouds (and its dataset's true mesh).

    ``drawn`` maps the content hash of every file already drawn on the page to where it
    was drawn; a file with the same content is then named, not drawn again.
    """
    section = Section("3-D view")
    models = sorted(part.models, key=_model_order)[:3]
    dataset = part.dataset
    truth = (dataset.path_of(dataset.truth_mesh)
             if dataset is not None and dataset.truth_mesh else None)
    if truth is not None and truth.is_file():
        models.append(truth)
        section.title = "3-D view" if len(models) > 1 else "3-D view: the true mesh"
    if not models:
        section.note = f"no mesh or point cloud (PLY/OBJ/STL) in {where(part)}."
        return section
    body = []
    for path in models:
        key = _content_key(path) if drawn is not None else None
        if key is not None and key in drawn:
            body.append(note_html(f"{relative(part, path)}: the same file as {drawn[key]}, "
                                  "drawn there."))
            continue
        try:
            # The dataset's truth mesh is in nm (docs/conventions.md: dataset lengths).
            model = load_page_model(path, max_points=config.max_points,
                                    max_faces=config.max_faces,
                                    units="nm" if path == truth else None)
        except ReportError as error:
            body.append(note_html(str(error)))
            continue
        identifier = f"model-{counter()}"
        shown = len(model.positions)
        what = (f"{model.source_faces:,} triangles, {model.source_vertices:,} vertices"
                if model.source_faces else f"{model.source_vertices:,} points")
        if model.kind == "mesh":
            thinned = (f"; shown: {len(model.indices):,} triangles (vertex clustering)"
                       if len(model.indices) < model.source_faces else "")
        else:
            thinned = (f"; shown: {shown:,} points" if shown < model.source_vertices else "")
            if model.source_faces:
                thinned += " (too many coloured triangles: drawn as points)"
        extent, units = model.extent, model.units or "file units"
        if units.lower() == "nm":
            extent, units = extent / 1000.0, "µm"
        elif units.lower() in ("um", "µm", "micron", "microns"):
            units = "µm"
        extent = " × ".join(format_number(float(e)) for e in extent)
        caption = (f"{relative(part, path)}: {what}{thinned}; box {extent} {units}; "
                   f"coloured by {model.colored_by}. Drag to turn, shift-drag to pan, wheel "
                   "to zoom, double-click to reset.")
        if key is not None:
            drawn[key] = f"{part.label}/{relative(part, path)}"
        body.append(f'<canvas class="sr-viewer" data-model="{identifier}" '
                    f'aria-label="3-D view of {esc(path.name)}"></canvas>'
                    f'<script type="application/json" id="{identifier}">{model_json(model)}'
                    f"</script><p class=\"note\">{esc(caption)}</p>")
    section.body = "".join(body)
    if not body:
        section.note = "the 3-D files found do not read."
    return section


def gallery_section(part: RunPart, config) -> Section:
    section = Section("Other figures")
    files = part.figures.get("other", [])
    if not files:
        return section  # nothing unclassified: no note needed
    shown = files[:12]
    body = ['<div class="grid">'] + [
        figure_html(png_uri(figures.image_png(p, max_side_px=config.max_image_side_px)),
                    relative(part, p), width=config.max_image_side_px) for p in shown]
    body.append("</div>")
    if len(files) > len(shown):
        body.append(note_html(f"showing {len(shown)} of {len(files)} pictures."))
    section.body = "".join(body)
    return section


#: Which sections each kind of part expects (absent ones get a note), in page order.
