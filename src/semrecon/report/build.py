"""``build_report``: discover a folder's parts, build their sections, write one HTML file."""

from __future__ import annotations

import datetime as _dt
import itertools
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from semrecon import __version__
from semrecon.core.atomic import atomic_write_text
from semrecon.core.errors import ConfigError
from semrecon.core.progress import progress
from semrecon.report import sections as section_builders
from semrecon.report.config import ReportConfig
from semrecon.report.discover import RunPart, discover_parts
from semrecon.report.html import Section, page_html

__all__ = ["Report", "ReportConfig", "assemble_report", "build_report", "write_report"]

#: Readable names of the part kinds, for headings.
KIND_NAMES = {"demo": "semrecon demo", "nerf": "radiance-field run", "epi": "EPI run",
              "acquisition": "acquisition", "dataset": "dataset", "run": "run"}


@dataclass
class Report:
    """A built page before it is written.

    Attributes
    ----------
    html : str
    parts : list of RunPart
    sections : list of (RunPart, Section)
        Every section, present or noted as left out.
    """

    html: str
    parts: list[RunPart]
    sections: list[tuple[RunPart, Section]] = field(default_factory=list)

    @property
    def left_out(self) -> list[str]:
        """``"part: section — why"`` for each section left out with a note."""
        return [f"{part.label}: {s.title} — {s.note}" for part, s in self.sections
                if not s.present and s.note]


def _anchor(label: str, index: int) -> str:
    slug = re.sub(r"[^a-z0-9]+", "-", label.lower()).strip("-") or "root"
    return f"part{index}-{slug}"


def _heading(part: RunPart, root: Path) -> str:
    kinds = ", ".join(KIND_NAMES[k] for k in part.kinds)
    where = root.name if part.label == "." else part.label
    specimen = part.specimen
    return f"{where} — {kinds}" + (f" ({specimen})" if specimen else "")


def _safe_sections(part: RunPart, config: ReportConfig, counter, anchor: str,
                   shown_models: dict[str, str]) -> list[Section]:
    try:
        return section_builders.part_sections(part, config, counter, anchor, shown_models)
    except Exception as error:  # a report shows what it can; one bad part must not sink it
        return [Section("Part", note=f"could not be built ({type(error).__name__}: {error}).",
                        anchor=f"{anchor}-error")]


def assemble_report(path: str | os.PathLike, *, config: ReportConfig | None = None) -> Report:
    """Build the page for ``path`` without writing it.

    Raises
    ------
    ReportError
        When ``path`` is not a folder or holds nothing reportable.
    """
    config = config or ReportConfig()
    root = Path(path)
    parts = discover_parts(root)
    numbers = itertools.count()
    report = Report(html="", parts=parts)
    blocks = []
    shown_models: dict[str, str] = {}  # a mesh copied into several folders is drawn once
    for index, part in enumerate(progress(parts, desc="report", unit="part")):
        anchor = _anchor(part.label, index)
        sections = _safe_sections(part, config, lambda: next(numbers), anchor, shown_models)
        report.sections.extend((part, s) for s in sections)
        blocks.append((anchor, _heading(part, root), sections))
    title = config.title or f"semrecon report: {root.resolve().name}"
    stamp = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    subtitle = (f"{root.resolve()} · {len(parts)} part{'s' if len(parts) != 1 else ''} · "
                f"semrecon {__version__} · {stamp}")
    report.html = page_html(title=title, subtitle=subtitle,
                            overview=section_builders.papers_table(parts), parts=blocks)
    return report


def write_report(report: Report, path: str | os.PathLike,
                 out: str | os.PathLike | None = None) -> Path:
    """Write a built page to ``out`` (default ``path/report.html``) atomically."""
    target = Path(out) if out is not None else Path(path) / "report.html"
    if target.is_dir():
        raise ConfigError(f"--out '{target}' is a folder; give the HTML file's name.")
    atomic_write_text(target, report.html)
    return target


def build_report(path: str | os.PathLike, *, out: str | os.PathLike | None = None,
                 config: ReportConfig | None = None) -> Path:
    """Write the self-contained HTML report of a run, dataset or demo folder.

    Parameters
    ----------
    path : path-like
        The folder to report on.
    out : path-like, optional
        The HTML file; default ``path/report.html``.
    config : ReportConfig, optional

    Returns
    -------
    Path
        The file written (atomically: a reader never sees half a page).

    Raises
    ------
    ReportError
        When ``path`` is not a folder or holds nothing reportable.
    """
    return write_report(assemble_report(path, config=config), path, out)
