"""What a folder holds: datasets, acquisitions, radiance-field and EPI runs, or several.

The stages choose their own file names, so discovery goes by what files *are* (a
``dataset.json``, a JSON of metrics, a table with a step column, a PLY, a GIF, a depth
``.npy``) and by words in their names (``contact``, ``track``, ``depth``, ``render``,
``turntable``), never by one fixed layout. A folder with a ``dataset.json``, a metrics or
settings JSON becomes a *part* of the report; other subfolders (``renders/``, ``plots/``,
``truth/``) belong to the part above them. A demo folder is simply a folder of parts.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from semrecon.core.dataset import DATASET_FILE, read_dataset
from semrecon.core.errors import SemreconError
from semrecon.core.records import Dataset
from semrecon.report.readers import (
    STEP_COLUMNS,
    columns_containing,
    find_number,
    find_string,
    flatten_metrics,
    load_json,
    load_tables,
    pick_column,
    table_from_json,
    table_from_records,
    tables_from_json,
)

__all__ = ["ReportError", "RunPart", "discover_parts"]

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".gif", ".webp"}
VIDEO_SUFFIXES = {".mp4", ".webm"}
MODEL_SUFFIXES = {".ply", ".obj", ".stl", ".off"}
CHECKPOINT_SUFFIXES = {".pt", ".pth", ".ckpt"}
#: Folders that hold data, not results (a dataset's frames), or nothing to show.
SKIPPED_FOLDERS = {"images", "masks", "raw", "templates", "__pycache__", "node_modules"}
#: A dataset's own subfolders: never report parts of their own (``acquisition/`` is the
#: acquisition's journal, see :mod:`semrecon.acquire.journal`).
DATASET_OWN_FOLDERS = {"images", "masks", "truth", "acquisition", "raw"}
#: Folders that hold a run's evaluation: part of the run above them, not parts of their own.
EVALUATION_FOLDERS = {"eval", "evaluation"}
#: The ``format`` of ``semrecon demo``'s summary file (``demo_summary.json``).
DEMO_FORMAT = "semrecon-demo"
#: Deepest folder level searched below the report's root.
MAX_DEPTH = 4
#: Metric names that mark a JSON object as results rather than settings.
METRIC_WORDS = ("psnr", "ssim", "mse", "rmse", "mae", "chamfer", "fscore", "f_score",
                "error", "accuracy", "precision", "recall")
RENDER_WORDS = {"render", "rendered", "pred", "prediction", "predicted", "nerf", "ours",
                "output", "recon", "reconstruction"}
TRUTH_WORDS = {"gt", "truth", "target", "reference", "image", "real", "groundtruth", "actual",
               "held", "heldout", "original"}


class ReportError(SemreconError, ValueError):
    """The folder given to the report cannot be reported (missing, or nothing in it)."""


@dataclass
class RunPart:
    """One reportable folder and what was found in it.

    Attributes
    ----------
    root : Path
        The folder.
    label : str
        Its path relative to the report's root (``"."`` for the root itself).
    dataset : Dataset or None
        The dataset in this folder, when its ``dataset.json`` reads.
    dataset_problem : str or None
        Why a ``dataset.json`` here did not read (the report shows it instead).
    linked_dataset : Dataset or None
        A dataset elsewhere that this run names (its pixel size and specimen).
    metrics, settings : list of (Path, dict)
        JSON objects of results (flattened to dotted paths) and of run settings.
    histories : list of (Path, dict of str to table)
        Training curves (a step column and loss/PSNR), each file's tables by name
        (``history.json``'s ``train`` and ``probe``); a table maps columns to arrays.
    tracking : list of (str, table)
        Tracking logs, by where they came from (a file, ``acquisition/frames (journal)``,
        ``dataset.json (frames' extra)``): error columns against an angle or frame index.
    figures : dict of str to list of Path
        Pictures by role: ``contact_sheet``, ``animation``, ``tracking``, ``curve``,
        ``depth``, ``render``, ``comparison``, ``other``.
    render_pairs : list of (Path, Path)
        (ground truth, render) image pairs of held-out views.
    depth_arrays : list of Path
        2-D ``.npy`` depth or disparity maps (not the dataset's per-frame truth).
    models : list of Path
        Meshes and point clouds (not the dataset's truth mesh).
    checkpoints : list of Path
        Training checkpoints (shown only as a fact).
    demo : (Path, dict) or None
        ``semrecon demo``'s summary when this folder is a demo folder (its settings, stage
        wall times and headline figures; the figures are the stage parts' own, so they are
        not metrics of this part).
    """

    root: Path
    label: str
    dataset: Dataset | None = None
    dataset_problem: str | None = None
    linked_dataset: Dataset | None = None
    metrics: list[tuple[Path, dict[str, float]]] = field(default_factory=list)
    settings: list[tuple[Path, Any]] = field(default_factory=list)
    histories: list[tuple[Path, dict[str, dict[str, np.ndarray]]]] = field(default_factory=list)
    tracking: list[tuple[str, dict[str, np.ndarray]]] = field(default_factory=list)
    figures: dict[str, list[Path]] = field(default_factory=dict)
    render_pairs: list[tuple[Path, Path]] = field(default_factory=list)
    depth_arrays: list[Path] = field(default_factory=list)
    models: list[Path] = field(default_factory=list)
    checkpoints: list[Path] = field(default_factory=list)
    demo: tuple[Path, dict[str, Any]] | None = None

    # ----------------------------------------------------------------- derived facts

    @property
    def any_dataset(self) -> Dataset | None:
        """This folder's dataset, else the one the run names."""
        return self.dataset or self.linked_dataset

    @property
    def flat_metrics(self) -> dict[str, float]:
        """All metrics of the part in one mapping (earlier files win), with the mean and
        maximum of each tracking log's error columns as ``SOURCE.mean_COLUMN`` and
        ``SOURCE.max_COLUMN`` (so ``tracking.csv``'s ``error_um`` gives
        ``tracking.mean_error_um``; a nested ``tracking.error_um`` column gives
        ``SOURCE.mean_error_um``). Errors in pixels (``*_px``) are also given in µm on the
        specimen (``*_um``) where the pixel size is known."""
        merged: dict[str, float] = {}
        for _, values in self.metrics:
            for key, value in values.items():
                merged.setdefault(key, value)
        um_per_px = None
        for source, table in self.tracking:
            prefix = Path(source.split(" ")[0]).stem
            for column in columns_containing(table, "error"):
                values = table[column][np.isfinite(table[column])]
                name = column.rsplit(".", 1)[-1]  # "tracking.error_um" → "error_um"
                if not values.size:
                    continue
                scales = [(name, 1.0)]
                if name.endswith("_px"):  # the same error on the specimen, where known
                    if um_per_px is None:
                        um_per_px = (self.pixel_size_nm or 0.0) / 1000.0
                    if um_per_px:
                        scales.append((name[:-3] + "_um", um_per_px))
                for label, scale in scales:
                    merged.setdefault(f"{prefix}.mean_{label}", float(values.mean()) * scale)
                    merged.setdefault(f"{prefix}.max_{label}", float(values.max()) * scale)
        return merged

    @property
    def kinds(self) -> tuple[str, ...]:
        """What the part is, most specific first: ``demo``, ``nerf``, ``epi``,
        ``acquisition``, ``dataset``, ``run``."""
        if self.demo is not None and not (self.metrics or self.dataset or self.models
                                          or self.depth_arrays or self.render_pairs):
            return ("demo",)
        kinds = []
        keys = {k.rsplit(".", 1)[-1].lower() for k in self.flat_metrics}
        words = self._words()
        if (keys & {"psnr", "ssim"} or self.render_pairs or self.checkpoints
                or self.figures.get("animation")
                or any(pick_column(t, ("psnr", "train_psnr"))
                       for _, series in self.histories for t in series.values())
                or words & {"nerf", "nanonerf", "radiance"}):
            kinds.append("nerf")
        elif words & {"epi", "ding", "disparity", "structure_tensor", "structure"}:
            kinds.append("epi")
        elif self.depth_arrays or self.models:
            kinds.append("run")
        dataset = self.dataset
        acquisition_words = ("acqui", "robot", "control", "tracking")
        if self.tracking or self.figures.get("tracking") or (
                dataset is not None and any(w in k.lower() for k in dataset.metadata
                                            for w in acquisition_words)):
            kinds.append("acquisition")
        if dataset is not None:
            kinds.append("dataset")
        if not kinds:
            kinds.append("run")
        return tuple(kinds)

    def _words(self) -> set[str]:
        """Lower-case words of the folder's name and of the strings in its JSON files."""
        texts = [self.root.name, *(p.name for p in self.depth_arrays)]
        payloads = [payload for _, payload in self.settings]
        payloads += [load_json(path) for path, _ in self.metrics]
        for payload in payloads:
            if isinstance(payload, dict):
                texts.extend(f"{k} {v}" for k, v in payload.items()
                             if isinstance(v, str) or k in ("method", "model"))
        words = {w for text in texts for w in re.split(r"[^a-z0-9_]+", str(text).lower()) if w}
        return words | {piece for w in words for piece in w.split("_") if piece}

    @property
    def specimen(self) -> str | None:
        """The specimen's name, from a dataset, a JSON field or the folder's name."""
        for dataset in (self.dataset, self.linked_dataset):
            if dataset is not None and dataset.specimen and dataset.specimen.get("name"):
                return str(dataset.specimen["name"])
        for _, payload in self.settings:
            name = find_string(payload, ("specimen", "specimen_name", "scene"))
            if name:
                return name
        for path, _ in self.metrics:
            name = find_string(load_json(path), ("specimen", "specimen_name", "scene"))
            if name:
                return name
        for word in ("cantilever", "nanotube", "cube", "pillar", "pollen"):
            if word in str(self.root).lower():
                return word
        return None

    @property
    def pixel_size_nm(self) -> float | None:
        """Lateral pixel size (nm) for scale bars: the dataset's camera, else a JSON field."""
        dataset = self.any_dataset
        if dataset is not None:
            return float(dataset.camera.pixel_size_nm)
        for _, payload in [*self.settings, *((p, load_json(p)) for p, _ in self.metrics)]:
            value = find_number(payload, ("pixel_size_nm",))
            if value:
                return value
        return None


# ----------------------------------------------------------------------- discovery


def discover_parts(root: str | Path) -> list[RunPart]:
    """Find every reportable part under ``root``.

    Parameters
    ----------
    root : path-like
        A dataset, a run, an acquisition or a folder holding several of them.

    Returns
    -------
    list of RunPart
        The root first (when it holds anything), then sub-parts in path order.

    Raises
    ------
    ReportError
        If ``root`` is not a folder or nothing under it can be reported.
    """
    root = Path(root)
    if not root.exists():
        raise ReportError(f"run folder '{root}' does not exist.")
    if not root.is_dir():
        raise ReportError(f"'{root}' is a file; semrecon report expects a run or dataset folder.")
    parts: list[RunPart] = []
    _visit(root, root, None, 0, parts)
    parts = [p for p in parts if _has_content(p)]
    if not parts:
        raise ReportError(
            f"'{root}' holds nothing semrecon can report: no dataset.json, metrics JSON, "
            "figures, depth maps or meshes were found in it or its subfolders."
        )
    for part in parts:
        _pair_renders(part)
        part.linked_dataset = _linked_dataset(part)
    return parts


def _has_content(part: RunPart) -> bool:
    return bool(part.demo or part.dataset or part.dataset_problem or part.metrics
                or part.settings
                or part.histories or part.tracking or any(part.figures.values())
                or part.depth_arrays or part.models)


def _is_part_folder(folder: Path) -> bool:
    """A folder that is a report part of its own: a dataset or a run with its own JSON."""
    if (folder / DATASET_FILE).is_file():
        return True
    if _is_record_folder(folder):
        return False  # per-frame records belong to the run above
    for path in folder.glob("*.json"):
        payload = load_json(path)
        if isinstance(payload, dict) and _classify_json(path, payload) in ("metrics",
                                                                          "settings"):
            return True
    return False


def _visit(root: Path, folder: Path, part: RunPart | None, depth: int,
           parts: list[RunPart]) -> None:
    inside_dataset = part is not None and part.dataset is not None and (
        folder.relative_to(part.root).parts[0] in DATASET_OWN_FOLDERS)
    joins_run = part is not None and folder.name.lower() in EVALUATION_FOLDERS
    if part is None or (not inside_dataset and not joins_run and _is_part_folder(folder)):
        part = RunPart(root=folder, label=_label(root, folder))
        parts.append(part)
        _read_dataset_into(part)
        if part.dataset is not None:
            _add_frame_extras(part)
    if _is_record_folder(folder):
        _add_record_folder(part, folder)
        return
    for path in sorted(folder.iterdir()):
        if path.name.startswith(".") or path.name.endswith(".html"):
            continue
        if path.is_dir():
            if path.name in SKIPPED_FOLDERS or depth >= MAX_DEPTH:
                continue
            if path.name.lower() in ("checkpoints", "checkpoint", "ckpt"):
                part.checkpoints.extend(_files(path, CHECKPOINT_SUFFIXES))
                continue
            _visit(root, path, part, depth + 1, parts)
        elif path.is_file():
            _add_file(part, path)


def _is_record_folder(folder: Path) -> bool:
    """A folder of numbered JSON records, one per frame (``0000.json``, ``0001.json``…)."""
    names = [p.stem for p in folder.glob("*.json")]
    return len(names) >= 2 and all(n.isdigit() for n in names)


def _add_record_folder(part: RunPart, folder: Path) -> None:
    """One table from a folder of per-frame records (an acquisition journal)."""
    paths = sorted(folder.glob("*.json"), key=lambda p: int(p.stem))
    table = table_from_records([load_json(p) for p in paths])
    if table is not None:
        table.setdefault("frame", np.array([int(p.stem) for p in paths], dtype=float))
        _add_tables(part, folder, {"journal": table})


def _add_frame_extras(part: RunPart) -> None:
    """The dataset's per-frame ``extra`` numbers (an acquisition's errors) as one table."""
    frames = part.dataset.frames
    table = table_from_records([f.extra for f in frames])
    if table is None:
        return
    angles = [f.angle_deg for f in frames]
    if all(a is not None for a in angles):
        table.setdefault("angle_deg", np.array(angles, dtype=float))
    else:
        table.setdefault("frame", np.arange(len(frames), dtype=float))
    _add_tables(part, part.root / DATASET_FILE, {"frames' extra": table}, only_tracking=True)


def _files(folder: Path, suffixes: set[str]) -> Iterator[Path]:
    return (p for p in sorted(folder.rglob("*")) if p.suffix.lower() in suffixes)


def _label(root: Path, folder: Path) -> str:
    relative = folder.relative_to(root)
    return "." if relative == Path(".") else relative.as_posix()


def _read_dataset_into(part: RunPart) -> None:
    if not (part.root / DATASET_FILE).is_file():
        return
    try:
        # Frames are decoded only where a section shows them; the check here is the schema.
        part.dataset = read_dataset(part.root, check_files=False)
    except SemreconError as error:
        part.dataset_problem = str(error)


def _in_dataset_folder(part: RunPart, path: Path) -> bool:
    """Whether ``path`` lies in one of the part's dataset's own folders."""
    parts = path.relative_to(part.root).parts[:-1]
    return part.dataset is not None and bool(parts) and parts[0] in DATASET_OWN_FOLDERS


def _in_truth_folder(part: RunPart, path: Path) -> bool:
    return part.dataset is not None and "truth" in path.relative_to(part.root).parts[:-1]


def _words(path: Path) -> set[str]:
    return {w for w in re.split(r"[^a-z0-9]+", path.stem.lower()) if w}


def _add_file(part: RunPart, path: Path) -> None:
    suffix = path.suffix.lower()
    relative = path.relative_to(part.root).as_posix().lower()
    if path.name == DATASET_FILE and path.parent == part.root:
        return
    if suffix in CHECKPOINT_SUFFIXES:
        part.checkpoints.append(path)
    elif suffix in MODEL_SUFFIXES:
        if not _in_truth_folder(part, path):
            part.models.append(path)
    elif suffix == ".npy":
        if ("depth" in relative or "disparity" in relative) and not _in_truth_folder(part, path):
            part.depth_arrays.append(path)
    elif suffix in (".csv", ".jsonl"):
        _add_tables(part, path, load_tables(path))
    elif suffix == ".json":
        payload = load_json(path)
        if (isinstance(payload, dict) and payload.get("format") == DEMO_FORMAT
                and path.parent == part.root):
            part.demo = (path, payload)
            return
        kind = _classify_json(path, payload)
        if kind == "metrics" and _in_dataset_folder(part, path):
            kind = "settings"  # e.g. the acquisition journal's header: how, not how well
        if kind == "metrics":
            part.metrics.append((path, flatten_metrics(payload)))
            # A metrics file may also carry per-angle or per-step columns (a benchmark).
            _add_tables(part, path, tables_from_json(payload), only_tracking=True)
        elif kind == "settings":
            part.settings.append((path, payload))
        elif kind == "table":
            _add_tables(part, path, tables_from_json(payload))
    elif (suffix in IMAGE_SUFFIXES or suffix in VIDEO_SUFFIXES) and not _in_truth_folder(
            part, path):
        part.figures.setdefault(_figure_role(path, relative), []).append(path)


def _classify_json(path: Path, payload: Any) -> str | None:
    """``metrics``, ``settings``, ``table`` or ``None`` for a JSON value."""
    if isinstance(payload, list):
        return "table" if table_from_json(payload) else None
    if not isinstance(payload, dict):
        return None
    name = path.stem.lower()
    flat = flatten_metrics(payload)
    has_metric = any(w in k.lower() for k in flat for w in METRIC_WORDS)
    if any(w in name for w in ("metric", "eval", "result", "summary", "bench", "score")):
        return "metrics" if flat else None
    if any(w in name for w in ("history", "log", "curve", "trace")):
        return "table" if table_from_json(payload) else None
    if any(w in name for w in ("config", "settings", "run", "args", "params", "options")):
        return "settings"
    if has_metric:
        return "metrics"
    return "table" if table_from_json(payload) else None


def _add_tables(part: RunPart, path: Path, tables: dict[str, dict[str, np.ndarray]], *,
                only_tracking: bool = False) -> None:
    """Sort a file's tables: tracking logs (error columns against an angle or frame) and
    training histories (a step column with loss or PSNR); others are not shown."""
    name = path.stem.lower()
    curves = {}
    for title, table in tables.items():
        errors = columns_containing(table, "error")
        if errors and ("track" in name or "insitu" in name or "acqui" in name
                       or title in ("journal", "frames' extra")
                       or any("track" in c.lower() for c in table)
                       or pick_column(table, ("angle_deg", "theta_deg", "rotation_deg"))):
            source = _relative_name(part, path) + (f" ({title})" if title else "")
            part.tracking.append((source, table))
        elif not only_tracking and pick_column(table, STEP_COLUMNS) and (
                columns_containing(table, "loss") or columns_containing(table, "psnr")):
            curves[title] = table
    if curves:
        part.histories.append((path, curves))


def _relative_name(part: RunPart, path: Path) -> str:
    return path.relative_to(part.root).as_posix()


def _figure_role(path: Path, relative: str) -> str:
    words = _words(path)
    suffix = path.suffix.lower()
    if "contact" in relative:
        return "contact_sheet"
    if suffix in VIDEO_SUFFIXES or suffix == ".gif" or "turntable" in words:
        return "animation"
    if any(w in relative for w in ("track", "insitu", "positioner")):
        return "tracking"
    if words & {"curve", "curves", "loss", "history", "training", "learning"}:
        return "curve"
    if "depth" in relative or "disparity" in relative:
        return "depth"
    if words & {"compare", "comparison", "vs", "side", "sidebyside"}:
        return "comparison"
    if words & RENDER_WORDS or any(w in relative for w in ("render", "heldout", "held_out")):
        return "render"
    return "other"


def _pair_key(path: Path, role_words: set[str]) -> str:
    words = [w for w in re.split(r"[^a-z0-9]+", path.stem.lower()) if w]
    return "-".join(w for w in words if w not in role_words)


def _pair_renders(part: RunPart) -> None:
    """Match each held-out render with its ground-truth image in the same folder."""
    renders = part.figures.get("render", [])
    candidates = [p for p in renders + part.figures.get("other", [])
                  if _words(p) & TRUTH_WORDS and not _words(p) & RENDER_WORDS]
    truth_by_key = {(p.parent, _pair_key(p, TRUTH_WORDS)): p for p in candidates}
    paired: set[Path] = set()
    for render in renders:
        if render in candidates:
            continue
        truth = truth_by_key.get((render.parent, _pair_key(render, RENDER_WORDS)))
        if truth is not None:
            part.render_pairs.append((truth, render))
            paired.update((truth, render))
    for role in ("render", "other"):
        if role in part.figures:
            part.figures[role] = [p for p in part.figures[role] if p not in paired]


def _linked_dataset(part: RunPart) -> Dataset | None:
    """The dataset a run names in its settings or metrics (``"dataset": "path"``)."""
    if part.dataset is not None:
        return None
    payloads = [payload for _, payload in part.settings]
    payloads += [load_json(path) for path, _ in part.metrics]
    for payload in payloads:
        text = find_string(payload, ("dataset", "dataset_dir", "dataset_path", "data",
                                      "input", "source"))
        if not text:
            continue
        for candidate in (Path(text), part.root / text):
            if (candidate / DATASET_FILE).is_file():
                try:
                    return read_dataset(candidate, check_files=False)
                except SemreconError:
                    return None
    return None
