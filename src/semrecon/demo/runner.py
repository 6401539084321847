"""``run_demo``: every stage in turn into one folder, resumable, then the report and a summary.

The demo folder holds one subfolder per stage (:data:`semrecon.demo.stages.STAGES`),
``demo_summary.json`` (the resolved settings, each stage's wall time and the headline
figures; it also marks the folder as a demo folder) and ``report.html``. Running the demo
again into the same folder with the same settings skips the finished stages and continues
an interrupted one; other settings are refused unless ``overwrite``, which replaces the
folder — but only a folder that is a demo folder.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from semrecon import __version__
from semrecon.core.atomic import atomic_write_json
from semrecon.core.errors import ConfigError
from semrecon.demo.config import DemoConfig
from semrecon.demo.stages import STAGES
from semrecon.demo.summary import collect_results, format_duration

__all__ = ["SUMMARY_FILE", "DemoResult", "run_demo"]

SUMMARY_FILE = "demo_summary.json"
#: Most triangles / points of each 3-D model on the demo's page (``semrecon report``'s
#: defaults are 200 000, for a single run looked at closely).
REPORT_MAX_FACES = 40_000
REPORT_MAX_POINTS = 30_000
FORMAT = "semrecon-demo"


@dataclass
class DemoResult:
    """What :func:`run_demo` did and where it put it.

    Attributes
    ----------
    root : Path
        The demo folder.
    report : Path
        Its ``report.html``.
    config : DemoConfig
        The resolved settings.
    summary : dict
        The content of ``demo_summary.json``.
    ran, kept : list of str
        Stage folders run by this call, and those found finished and kept.
    seconds : float
        Wall time of this call.
    """

    root: Path
    report: Path
    config: DemoConfig
    summary: dict[str, Any]
    ran: list[str] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)
    seconds: float = 0.0


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _read_summary(root: Path) -> dict[str, Any] | None:
    path = root / SUMMARY_FILE
    if not path.is_file():
        return None
    try:
        payload = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return payload if isinstance(payload, dict) and payload.get("format") == FORMAT else None


def _differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    return [f"{name} {old.get(name)!r} → {new.get(name)!r}"
            for name in sorted(set(old) | set(new)) if old.get(name) != new.get(name)]


def _open_folder(config: DemoConfig) -> dict[str, Any]:
    """Check the demo folder and return the summary to continue (fresh or resumed)."""
    root = Path(config.out)
    settings = config.settings()
    fresh = {"format": FORMAT, "semrecon_version": __version__, "settings": settings,
             "stage_seconds": {}}
    if root.exists() and not root.is_dir():
        raise ConfigError(f"--out '{root}' is a file; the demo needs a folder.")
    if not root.exists() or not any(root.iterdir()):
        return fresh
    previous = _read_summary(root)
    if previous is None:
        raise ConfigError(f"'{root}' already exists and is not a semrecon demo folder (it has "
                          f"no {SUMMARY_FILE}); choose another --out (--overwrite replaces "
                          "only demo folders).")
    if config.overwrite:
        shutil.rmtree(root)
        return fresh
    changed = _differences(previous.get("settings") or {}, settings)
    if changed:
        raise ConfigError(f"'{root}' holds a demo made with other settings "
                          f"({'; '.join(changed)}); run with --overwrite to replace it, or "
                          "choose another --out.")
    return {**fresh, "stage_seconds": dict(previous.get("stage_seconds") or {})}


def _write_summary(root: Path, summary: dict[str, Any]) -> None:
    atomic_write_json(root / SUMMARY_FILE, summary)


def run_demo(config: DemoConfig | None = None, *,
             log: Callable[[str], None] = _stderr) -> DemoResult:
    """Run (or resume) the demo: both pipelines on the virtual bench, then the report.

    Parameters
    ----------
    config : DemoConfig, optional
        Default: the ``full`` preset into ``./semrecon-demo``.
    log : callable
        Receives one line per stage as it starts and ends (default: stderr).

    Returns
    -------
    DemoResult

    Raises
    ------
    ConfigError
        When the folder exists and is not a demo folder, or holds a demo of other settings
        (without ``overwrite``).
    SemreconError
        When a stage fails (its message names what went wrong); finished stages are kept.
    """
    config = (config or DemoConfig()).resolved()
    started = time.perf_counter()
    root = Path(config.out)
    summary = _open_folder(config)
    root.mkdir(parents=True, exist_ok=True)
    _write_summary(root, summary)
    result = DemoResult(root=root, report=root / "report.html", config=config, summary=summary)
    count = len(STAGES) + 1
    for number, stage in enumerate(STAGES, start=1):
        if stage.is_done(root):
            log(f"[{number}/{count}] {stage.folder}: finished earlier, kept")
            result.kept.append(stage.folder)
            continue
        log(f"[{number}/{count}] {stage.folder}: {stage.describe(config)}")
        moment = time.perf_counter()
        stage.run(config, root)
        seconds = time.perf_counter() - moment
        summary["stage_seconds"][stage.folder] = round(seconds, 1)
        _write_summary(root, summary)
        result.ran.append(stage.folder)
        log(f"      done in {format_duration(seconds)}")
    summary["results"] = collect_results(root)
    summary["stage_seconds_total"] = round(sum(summary["stage_seconds"].values()), 1)
    _write_summary(root, summary)
    log(f"[{count}/{count}] report.html: one self-contained page of every stage")
    moment = time.perf_counter()
    from semrecon.report import ReportConfig, build_report

    build_report(root, config=ReportConfig(
        title=f"semrecon demo ({config.preset}): the cantilever by 360° radiance field, "
              "the micro-cube by EPI depth",
        # Lean page (a few MB): each 3-D model thinned to what a screen shows.
        max_faces=REPORT_MAX_FACES, max_points=REPORT_MAX_POINTS))
    log(f"      done in {format_duration(time.perf_counter() - moment)}")
    result.seconds = time.perf_counter() - started
    # After the page is built, so the page and this file differ only by this line.
    summary["this_call_wall_seconds"] = round(result.seconds, 1)
    _write_summary(root, summary)
    return result
