"""The report's sections, one function each: a part in, a :class:`Section` out.

A section whose inputs are absent comes back with ``body == ""`` and a one-line ``note``
saying what file it looks for; a file that is there but does not read is skipped with a
note too. Nothing here raises for a partial run. This module holds the tables (the papers'
numbers, metrics, the dataset, settings) and the order of the page; the picture sections
are in :mod:`semrecon.report.pictures`.
"""

from __future__ import annotations

import json
from collections.abc import Callable

from semrecon.core.errors import SemreconError
from semrecon.report import figures
from semrecon.report.discover import RunPart
from semrecon.report.html import Markup, Section, esc, figure_html, note_html, table_html
from semrecon.report.papers import PAPER_FIGURES, find_metric, specimen_matches
from semrecon.report.pictures import (
    animation_section,
    curves_section,
    depth_section,
    gallery_section,
    renders_section,
    tracking_section,
    truth_depth_section,
    viewer_section,
)
from semrecon.report.text import format_number, png_uri, relative, where

__all__ = ["SECTIONS_BY_KIND", "papers_table", "part_sections"]


def papers_table(parts: list[RunPart]) -> str:
    """The papers' headline numbers beside ours, wherever a part measured the same thing."""
    rows = []
    for figure in PAPER_FIGURES:
        ours = []
        for part in parts:
            if not specimen_matches(figure, part.specimen):
                continue
            found = find_metric(part.flat_metrics, figure.keys)
            if found is None:
                continue
            key, value = found
            verdict = ""
            if figure.higher_is_better is not None and value != figure.value:
                better = (value > figure.value) == figure.higher_is_better
                verdict = (' <span class="better">better</span>' if better
                           else ' <span class="worse">worse</span>')
            ours.append(f"{esc(format_number(value))}{verdict} "
                        f'<span class="note">({esc(part.label)}: {esc(key)})</span>')
        rows.append([figure.paper, figure.experiment, figure.quantity, figure.text,
                     Markup("<br>".join(ours) if ours else "—")])
    note = note_html(
        "“This report” is filled where a run measured the same quantity on the same kind of "
        "specimen (from its dataset or its folder name); our data are simulated, the papers' "
        "are real. Ding et al.'s text says 6.67 % mean error, its Table 2 says 6.77 %.")
    return table_html(["paper", "experiment", "quantity", "paper's value", "this report"],
                      rows, css_class="papers") + note


# ----------------------------------------------------------------------- sections


def metrics_section(part: RunPart, config) -> Section:
    section = Section("Metrics")
    if not part.metrics:
        section.note = f"no metrics JSON (e.g. metrics.json) in {where(part)}."
        return section
    blocks = []
    for path, values in part.metrics:
        rows = [[key, format_number(value)] for key, value in list(values.items())[:80]]
        more = len(values) - len(rows)
        caption = f"{relative(part, path)}" + (f" ({more} more values not shown)" if more else "")
        blocks.append(f'<p class="note">{esc(caption)}</p>'
                      + table_html(["quantity", "value"], rows, css_class="metrics"))
    comparisons = []
    for figure in PAPER_FIGURES:
        found = (find_metric(part.flat_metrics, figure.keys)
                 if specimen_matches(figure, part.specimen) else None)
        if found:
            comparisons.append([f"{figure.experiment}: {figure.quantity}", format_number(found[1]),
                                figure.text, figure.paper])
    if comparisons:
        blocks.insert(0, table_html(["quantity", "this run", "paper", "source"], comparisons,
                                    css_class="papers"))
    section.body = "".join(blocks)
    return section


def dataset_section(part: RunPart, config) -> Section:
    section = Section("Dataset")
    if part.dataset_problem:
        section.note = f"dataset.json does not read: {part.dataset_problem}"
        return section
    dataset = part.dataset
    if dataset is None:
        section.note = f"no dataset.json in {where(part)}."
        return section
    camera = dataset.camera
    splits = {s: len(dataset.split_indices(s)) for s in ("train", "test")}
    rows = [
        ["series", f"{dataset.kind}, {len(dataset.frames)} frames"],
        ["camera", f"{camera.model}, {camera.width} × {camera.height} px, "
                   f"{camera.pixel_size_nm:.4g} nm/px"],
        ["field of view", f"{camera.width * camera.pixel_size_nm / 1000:.4g} × "
                          f"{camera.height * camera.pixel_size_nm / 1000:.4g} µm"],
        ["splits", f"{splits['train']} train, {splits['test']} test"],
    ]
    for name, attribute, unit, scale in (("rotation", "angle_deg", "°", 1.0),
                                         ("tilt", "tilt_deg", "°", 1.0),
                                         ("positions", "position_nm", " µm", 1e-3)):
        values = [getattr(f, attribute) for f in dataset.frames
                  if getattr(f, attribute) is not None]
        if values:
            rows.append([name, f"{min(values) * scale:.4g}{unit} … "
                               f"{max(values) * scale:.4g}{unit}"])
    if dataset.step_nm:
        rows.append(["step", f"{dataset.step_nm / 1000:.4g} µm"])
    if dataset.specimen:
        name = dataset.specimen.get("name", "?")
        dims = dataset.specimen.get("dimensions_um") or {}
        detail = ", ".join(f"{k} {v:g} µm" for k, v in dims.items()
                           if isinstance(v, int | float))
        rows.append(["specimen", f"{name}" + (f" ({detail})" if detail else "")])
    body = [table_html(None, rows)]
    sheets = part.figures.get("contact_sheet", [])
    for path in sheets[:2]:
        body.append(figure_html(figures.photo_uri(path, max_side_px=1400),
                                f"contact sheet ({relative(part, path)})"))
    if not sheets:
        body.append(_frames_strip(part))
    section.body = "".join(body)
    return section


def _frames_strip(part: RunPart) -> str:
    dataset = part.dataset
    count = len(dataset.frames)
    picks = sorted({round(i * (count - 1) / 3) for i in range(4)}) if count > 1 else [0]
    images, titles = [], []
    for index in picks:
        try:
            images.append(dataset.load_image(index))
        except SemreconError as error:
            return note_html(f"Frames: left out — {error}")
        frame = dataset.frames[index]
        coordinate = (f"{frame.angle_deg:g}°" if frame.angle_deg is not None
                      else f"{frame.tilt_deg:g}° tilt" if frame.tilt_deg is not None
                      else f"{frame.position_nm / 1000:.4g} µm" if frame.position_nm is not None
                      else "")
        titles.append(f"frame {index} {coordinate}".strip())
    png = figures.frames_figure(images, titles, pixel_size_nm=dataset.camera.pixel_size_nm)
    return figure_html(png_uri(png), "frames of the series (no contact sheet in the folder)")


def _demo_value(value) -> str:
    if isinstance(value, bool) or value is None:
        return str(value)
    if isinstance(value, int | float):
        return format_number(value)
    if isinstance(value, list | tuple):
        return " × ".join(_demo_value(v) for v in value)
    return str(value)


def demo_section(part: RunPart, config) -> Section:
    """A ``semrecon demo`` folder: its stages with their wall times, settings and figures.

    The stages' own pictures and tables are the parts below; this section is the overview.
    """
    section = Section("The demo")
    if part.demo is None:
        return section
    path, summary = part.demo
    stage_seconds = summary.get("stage_seconds") or {}
    rows = [[stage, f"{seconds:.1f} s"] for stage, seconds in stage_seconds.items()
            if isinstance(seconds, int | float)]
    if isinstance(summary.get("stage_seconds_total"), int | float):
        rows.append(["all stages", f"{summary['stage_seconds_total']:.1f} s"])
    if isinstance(summary.get("this_call_wall_seconds"), int | float):
        rows.append(["the last `semrecon demo` call, report included",
                     f"{summary['this_call_wall_seconds']:.1f} s"])
    blocks = [f'<p class="note">{esc(relative(part, path))}: each stage is a part below '
              "(wall times of the call that ran it).</p>",
              table_html(["stage", "wall time"], rows, css_class="metrics")]
    settings = summary.get("settings") or {}
    if settings:
        blocks.append(table_html(["setting", "value"],
                                 [[k, _demo_value(v)] for k, v in settings.items()],
                                 css_class="metrics"))
    for name, values in (summary.get("results") or {}).items():
        if not isinstance(values, dict) or not values:
            continue
        rows = [[key, _demo_value(value)] for key, value in values.items()]
        blocks.append(f'<p class="note">{esc(name)}: headline figures (the parts below show '
                      "where they come from)</p>"
                      + table_html(["quantity", "value"], rows, css_class="metrics"))
    section.body = "".join(blocks)
    return section


def settings_section(part: RunPart, config) -> Section:
    section = Section("Run settings")
    if not part.settings:
        section.note = None  # settings are optional: no note
        return section
    blocks = []
    for path, payload in part.settings[:4]:
        text = json.dumps(payload, indent=2, default=str)
        if len(text) > 20_000:
            text = text[:20_000] + "\n…"
        blocks.append(f"<details><summary>{esc(relative(part, path))}</summary>"
                      f"<pre>{esc(text)}</pre></details>")
    section.body = "".join(blocks)
    return section


SECTIONS_BY_KIND: dict[str, tuple[str, ...]] = {
    "demo": ("demo",),
    "nerf": ("metrics", "renders", "curves", "animation", "depth", "viewer"),
    "epi": ("metrics", "depth", "viewer"),
    "acquisition": ("tracking",),
    "dataset": ("dataset", "truth_depth", "viewer"),
    "run": ("metrics",),
}
_BUILDERS = {
    "demo": demo_section,
    "metrics": metrics_section,
    "dataset": dataset_section,
    "truth_depth": truth_depth_section,
    "renders": renders_section,
    "depth": depth_section,
    "tracking": tracking_section,
    "curves": curves_section,
    "animation": animation_section,
    "settings": settings_section,
    "gallery": gallery_section,
}
_ORDER = ("demo", "metrics", "dataset", "tracking", "renders", "curves", "animation", "depth",
          "truth_depth", "viewer", "gallery", "settings")


def _is_linear(part: RunPart) -> bool:
    dataset = part.any_dataset
    return dataset is not None and dataset.kind == "linear"


def part_sections(part: RunPart, config, counter: Callable[[], int], anchor: str,
                  shown_models: dict[str, str] | None = None) -> list[Section]:
    """Every section of one part, in page order: present ones and noted absences.

    Sections the part's kinds expect are always listed (with a note when absent); others
    appear only when they have content.
    """
    expected = {name for kind in part.kinds for name in SECTIONS_BY_KIND[kind]}
    sections = []
    for name in _ORDER:
        if name == "viewer":
            section = viewer_section(part, config, counter, shown_models)
        else:
            section = _BUILDERS[name](part, config)
        section.anchor = f"{anchor}-{name}"
        if name == "tracking" and not section.present and _is_linear(part):
            continue  # a linear series is stepped, not tracked: nothing is missing
        if section.present or (name in expected and section.note):
            sections.append(section)
    return sections
