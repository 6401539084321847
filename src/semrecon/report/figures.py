"""Figures for the report: images as PNG bytes, colour bars, scale bars in µm, curves.

Everything draws on :class:`matplotlib.figure.Figure` with the Agg canvas directly, never
through ``pyplot``, so building a report neither opens windows nor touches global state.
"""

from __future__ import annotations

import base64
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar
from PIL import Image

from semrecon.core.images import read_image

__all__ = [
    "add_scale_bar",
    "data_uri",
    "depth_figure",
    "difference_image",
    "figure_png",
    "frames_figure",
    "history_figure",
    "image_png",
    "nice_length",
    "photo_uri",
    "tracking_figure",
]

#: Figure resolution (dots per inch) and the width of a full-width figure (inches).
DPI = 110
WIDE_IN = 9.0


def data_uri(data: bytes, mime: str) -> str:
    """A ``data:`` URI that inlines ``data`` (base64)."""
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


def figure_png(figure: Figure) -> bytes:
    """Render a matplotlib figure to PNG bytes."""
    FigureCanvasAgg(figure)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI, bbox_inches="tight", pad_inches=0.08)
    return buffer.getvalue()


def _page_picture(image: np.ndarray | str | Path, max_side_px: int, min_side_px: int
                  ) -> tuple[Image.Image, bool]:
    """The picture sized for the page, and whether it was enlarged (see :func:`image_png`)."""
    if isinstance(image, str | Path):
        with Image.open(image) as opened:
            if opened.mode in ("RGB", "RGBA", "L", "P", "LA"):
                picture = opened.convert("RGBA" if "A" in opened.mode else "RGB")
            else:  # 16-bit or float files: through the dataset reader's scaling
                picture = _grey(read_image(image))
    else:
        picture = _grey(np.asarray(image, dtype=np.float32))
    scale = max_side_px / max(picture.size)
    if scale < 1:
        size = (max(1, round(picture.width * scale)), max(1, round(picture.height * scale)))
        return picture.resize(size, Image.Resampling.LANCZOS), False
    if max(picture.size) < min_side_px:
        factor = min_side_px // max(picture.size) + 1
        return picture.resize((picture.width * factor, picture.height * factor),
                              Image.Resampling.NEAREST), True
    return picture, False


def image_png(image: np.ndarray | str | Path, *, max_side_px: int = 720,
              min_side_px: int = 240) -> bytes:
    """An 8-bit PNG of a grey image (float in [0, 1]) or an image file, sized for the page.

    Colour files keep their colours; 16-bit files are scaled to 8 bits. Images longer than
    ``max_side_px`` are downscaled (Lanczos); tiny ones are enlarged by a whole factor
    (nearest neighbour, so pixels stay visible as pixels) up to ``min_side_px``.
    """
    picture, _ = _page_picture(image, max_side_px, min_side_px)
    buffer = io.BytesIO()
    picture.save(buffer, format="PNG", optimize=True)
    return buffer.getvalue()


#: JPEG quality of photographs on the page: SEM noise makes PNGs of them 3-5× bigger, and
#: at this quality the compression error stays well below that noise.
PHOTO_JPEG_QUALITY = 88


def photo_uri(image: np.ndarray | str | Path, *, max_side_px: int = 720,
              min_side_px: int = 240) -> str:
    """A photograph (an SEM image, a render, a contact sheet) as a ``data:`` URI, sized as
    :func:`image_png`: JPEG, except PNG where transparency or enlarged pixels must stay
    exact."""
    picture, enlarged = _page_picture(image, max_side_px, min_side_px)
    buffer = io.BytesIO()
    if enlarged or picture.mode not in ("L", "RGB"):
        picture.save(buffer, format="PNG", optimize=True)
        return data_uri(buffer.getvalue(), "image/png")
    picture.save(buffer, format="JPEG", quality=PHOTO_JPEG_QUALITY, optimize=True)
    return data_uri(buffer.getvalue(), "image/jpeg")


def _grey(image: np.ndarray) -> Image.Image:
    image = np.nan_to_num(np.asarray(image, dtype=np.float32), nan=0.0)
    return Image.fromarray(np.round(np.clip(image, 0.0, 1.0) * 255).astype(np.uint8), "L")


def nice_length(limit: float) -> float:
    """The largest 1-2-5 × 10ⁿ number not above ``limit`` (for scale bars)."""
    if not limit > 0 or not math.isfinite(limit):
        raise ValueError(f"scale-bar limit must be a positive number, got {limit!r}")
    exponent = math.floor(math.log10(limit))
    for mantissa in (5.0, 2.0, 1.0):
        value = mantissa * 10.0 ** exponent
        if value <= limit * (1 + 1e-9):
            return value
    return 10.0 ** exponent  # pragma: no cover - the loop always returns


def _length_label(length_um: float) -> str:
    if length_um >= 1000:
        return f"{length_um / 1000:g} mm"
    if length_um < 1:
        return f"{length_um * 1000:g} nm"
    return f"{length_um:g} µm"


def add_scale_bar(axes, pixel_size_nm: float, width_px: int, *, fraction: float = 0.25,
                  color: str = "white") -> float:
    """Draw a scale bar of a round length (≈ ``fraction`` of the width) in image pixels.

    Parameters
    ----------
    axes : matplotlib Axes
        Showing an image in pixel coordinates (``imshow`` without ``extent``).
    pixel_size_nm : float
        Size of one pixel on the specimen (nm).
    width_px : int
        Image width (pixels).

    Returns
    -------
    float
        The bar's length (µm).
    """
    length_um = nice_length(fraction * width_px * pixel_size_nm / 1000.0)
    bar = AnchoredSizeBar(axes.transData, length_um * 1000.0 / pixel_size_nm,
                          _length_label(length_um), loc="lower right", color=color,
                          frameon=True, size_vertical=max(1.0, 0.012 * width_px), pad=0.3,
                          sep=3, borderpad=0.4)
    bar.patch.set_facecolor("black")
    bar.patch.set_alpha(0.45)
    bar.patch.set_edgecolor("none")
    axes.add_artist(bar)
    return length_um


def depth_figure(depth: np.ndarray, *, pixel_size_nm: float | None, title: str,
                 quantity: str = "depth along the ray", unit: str = "µm",
                 scale: float = 1e-3) -> bytes:
    """A depth (or disparity) map with its colour bar and, when known, a scale bar.

    Parameters
    ----------
    depth : ndarray, shape (H, W)
        Values in the file's unit (nm for depth); NaN where unknown (drawn grey).
    pixel_size_nm : float or None
        Lateral pixel size for the scale bar (none drawn when unknown).
    title : str
    quantity, unit : str
        Colour-bar label, e.g. ``"depth along the ray"``, ``"µm"``.
    scale : float
        Factor from the file's unit to ``unit`` (1e-3 for nm → µm).
    """
    values = np.asarray(depth, dtype=np.float64) * scale
    finite = values[np.isfinite(values)]
    height, width = values.shape
    figure = Figure(figsize=(min(WIDE_IN, 4.2 * width / height + 1.2), 4.2))
    axes = figure.add_subplot()
    cmap = _colormap("viridis", bad="#808080")
    if finite.size:
        low, high = np.percentile(finite, [0.5, 99.5])
        if high <= low:
            low, high = low - 0.5, high + 0.5
    else:
        low, high = 0.0, 1.0
    shown = axes.imshow(values, cmap=cmap, vmin=low, vmax=high, interpolation="nearest")
    axes.set_title(title, fontsize=9)
    axes.set_axis_off()
    bar = figure.colorbar(shown, ax=axes, fraction=0.046, pad=0.03)
    bar.set_label(f"{quantity} ({unit})" if unit else quantity, fontsize=8)
    bar.ax.tick_params(labelsize=7)
    if pixel_size_nm:
        add_scale_bar(axes, pixel_size_nm, width)
    return figure_png(figure)


def _colormap(name: str, *, bad: str):
    from matplotlib import colormaps

    return colormaps[name].with_extremes(bad=bad)


def difference_image(truth: np.ndarray, render: np.ndarray) -> bytes:
    """|render − truth| as a PNG coloured with magma over [0, 0.25]."""
    from matplotlib import colormaps

    difference = np.clip(np.abs(render - truth) / 0.25, 0.0, 1.0)
    rgba = colormaps["magma"](difference)
    picture = Image.fromarray(np.round(rgba[..., :3] * 255).astype(np.uint8), "RGB")
    buffer = io.BytesIO()
    picture.save(buffer, format="PNG", optimize=True)
    return buffer.getvalue()


def frames_figure(images: Sequence[np.ndarray], titles: Sequence[str], *,
                  pixel_size_nm: float | None) -> bytes:
    """A row of grey frames with titles and a scale bar on the first one."""
    count = len(images)
    height, width = images[0].shape
    panel_in = min(2.6, WIDE_IN / count)
    figure = Figure(figsize=(panel_in * count, panel_in * height / width + 0.35))
    for index, (image, title) in enumerate(zip(images, titles, strict=True)):
        axes = figure.add_subplot(1, count, index + 1)
        axes.imshow(image, cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest")
        axes.set_title(title, fontsize=8)
        axes.set_axis_off()
        if index == 0 and pixel_size_nm:
            add_scale_bar(axes, pixel_size_nm, width)
    return figure_png(figure)


def history_figure(curves: Sequence[tuple[str, np.ndarray, np.ndarray]], *,
                   xlabel: str = "iteration") -> bytes:
    """Training curves: losses on a log axis (left), PSNR/SSIM curves (right).

    Parameters
    ----------
    curves : sequence of (label, x, y)
        One curve each; labels containing ``loss`` go to the loss panel.
    xlabel : str
    """
    losses = [c for c in curves if "loss" in c[0].lower()]
    others = [c for c in curves if "loss" not in c[0].lower()]
    panels = [group for group in (losses, others) if group]
    figure = Figure(figsize=(WIDE_IN, 3.2))
    for index, group in enumerate(panels):
        axes = figure.add_subplot(1, len(panels), index + 1)
        for label, x, y in group:
            keep = np.isfinite(y) & np.isfinite(x)
            axes.plot(x[keep], y[keep], label=label, linewidth=1.2,
                      marker="o" if keep.sum() < 30 else None, markersize=3)
        positive = all(np.all(y[np.isfinite(y)] > 0) for _, _, y in group)
        if group is losses and positive:
            axes.set_yscale("log")
        axes.set_xlabel(xlabel)
        axes.set_ylabel("loss" if group is losses else "held-out / batch quality")
        axes.grid(alpha=0.3)
        axes.legend(fontsize=7)
    figure.tight_layout()
    return figure_png(figure)


def tracking_figure(table: Mapping[str, np.ndarray], x_column: str,
                    error_columns: Sequence[str], *,
                    paper_mean_um: float | None = None) -> bytes:
    """Tracking error per angle (or step) with each series' mean, beside the paper's mean.

    Parameters
    ----------
    table : mapping of str to ndarray
    x_column : str
        Angle (degrees) or frame index.
    error_columns : sequence of str
        Error columns (names carry the unit, e.g. ``error_um``).
    paper_mean_um : float, optional
        Drawn as a dashed line for columns in µm (NanoNeRF Fig. 7: 1.73 µm).
    """
    figure = Figure(figsize=(WIDE_IN, 3.2))
    axes = figure.add_subplot()
    x = table[x_column]
    for name in error_columns:
        y = table[name]
        keep = np.isfinite(y)
        line, = axes.plot(x[keep], y[keep], linewidth=1.0, label=name)
        if keep.any():
            mean = float(np.mean(y[keep]))
            axes.axhline(mean, color=line.get_color(), linewidth=0.8, linestyle=":",
                         label=f"mean {name} = {mean:.3g}")
    if paper_mean_um is not None and any(c.lower().endswith("_um") for c in error_columns):
        axes.axhline(paper_mean_um, color="black", linewidth=1.0, linestyle="--",
                     label=f"NanoNeRF mean = {paper_mean_um} µm")
    axes.set_xlabel(x_column)
    axes.set_ylabel("tracking error")
    axes.grid(alpha=0.3)
    axes.legend(fontsize=7)
    return figure_png(figure)
