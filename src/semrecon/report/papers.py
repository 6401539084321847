"""The two papers' headline numbers, and which of our metric keys each one is compared with.

Sources (``../shared/seeds/``): NanoNeRF Sec. IV (Fig. 7 for the in-situ rotation, the text
of the Fig. 8 results for the two scenes); Ding et al. 2019, Table 2 (the micro-cube; the
paper's text says 6.67 % mean error where its Table 2 says 6.77 %, we quote the table).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

__all__ = ["PAPER_FIGURES", "PaperFigure", "find_metric", "specimen_matches"]


@dataclass(frozen=True)
class PaperFigure:
    """One number a paper reports.

    Parameters
    ----------
    paper : str
        Short citation.
    experiment : str
        What was measured, as the paper names it.
    quantity : str
        The quantity with its unit, as shown in the table.
    value : float
        The paper's value.
    text : str
        The value as the paper prints it (``"6.733e-4"``).
    keys : tuple of str or (str, float)
        Metric keys that hold our value of the same quantity, in order of preference: a
        name matches a flattened path equal to it or ending in ``.name`` (``"psnr"``,
        ``"groups.all.mean_pct"``); a pair ``(name, factor)`` scales the value (nm → µm).
    specimens : tuple of str
        Specimen names (lower case substrings) the figure belongs to; empty = any.
    higher_is_better : bool or None
        How to read the comparison (``None``: neither, e.g. a measured length).
    """

    paper: str
    experiment: str
    quantity: str
    value: float
    text: str
    keys: tuple[str | tuple[str, float], ...]
    specimens: tuple[str, ...] = ()
    higher_is_better: bool | None = None


_NANONERF = "NanoNeRF (Sec. IV)"
_DING = "Ding et al. 2019 (Table 2)"

PAPER_FIGURES: tuple[PaperFigure, ...] = (
    PaperFigure(_NANONERF, "AFM cantilever, held-out views", "PSNR (dB)", 32.82, "32.82",
                ("psnr",), ("cantilever",), True),
    PaperFigure(_NANONERF, "AFM cantilever, held-out views", "SSIM", 0.9788, "0.9788",
                ("ssim",), ("cantilever",), True),
    PaperFigure(_NANONERF, "AFM cantilever, held-out views", "MSE", 6.733e-4, "6.733e-4",
                ("mse",), ("cantilever",), False),
    PaperFigure(_NANONERF, "carbon nanotube, held-out views", "PSNR (dB)", 28.13, "28.13",
                ("psnr",), ("nanotube",), True),
    PaperFigure(_NANONERF, "carbon nanotube, held-out views", "SSIM", 0.9167, "0.9167",
                ("ssim",), ("nanotube",), True),
    PaperFigure(_NANONERF, "carbon nanotube, held-out views", "MSE", 0.0017, "0.0017",
                ("mse",), ("nanotube",), False),
    PaperFigure(_NANONERF, "in-situ rotation, 400 µm misalignment",
                "mean tracking error (µm)", 1.73, "1.73",
                # The anchor's error after each turn, before fine positioning (Fig. 7a): an
                # acquisition's coarse error, else any mean tracking error in µm.
                ("mean_coarse_error_um", "mean_error_um", "mean_tracking_error_um",
                 "tracking_error_mean_um"),
                (), False),
    PaperFigure(_DING, "SU-8 micro-cube, 47.0 µm edge", "mean side length (µm)", 43.82, "43.82",
                ("mean_side_um", "mean_edge_um", "mean_length_um", "edge_mean_um",
                 ("groups.all.mean_length_nm", 1e-3)),
                ("cube",), None),
    PaperFigure(_DING, "SU-8 micro-cube, 47.0 µm edge", "mean error (%)", 6.77, "6.77",
                ("mean_error_pct", "mean_error_percent", "groups.all.mean_pct"),
                ("cube",), False),
    PaperFigure(_DING, "SU-8 micro-cube, 47.0 µm edge", "min error (%)", 0.45, "0.45",
                ("min_error_pct", "min_error_percent", "groups.all.min_pct"), ("cube",), False),
    PaperFigure(_DING, "SU-8 micro-cube, 47.0 µm edge", "max error (%)", 23.66, "23.66",
                ("max_error_pct", "max_error_percent", "groups.all.max_pct"), ("cube",), False),
)


def specimen_matches(figure: PaperFigure, specimen: str | None) -> bool:
    """Whether our run of ``specimen`` measures the same thing as ``figure``.

    A figure tied to specimens needs a known, matching specimen name; one tied to none
    (the in-situ tracking error) matches any run.
    """
    if not figure.specimens:
        return True
    if not specimen:
        return False
    name = specimen.lower()
    return any(s in name for s in figure.specimens)


def find_metric(metrics: Mapping[str, float], keys: tuple[str | tuple[str, float], ...]
                ) -> tuple[str, float] | None:
    """The first of ``keys`` present in flattened ``metrics``.

    Parameters
    ----------
    metrics : mapping of str to float
        Dotted paths (``"heldout.psnr"``) to numbers, as
        :func:`semrecon.report.readers.flatten_metrics` gives.
    keys : tuple of str or (str, float)
        Wanted names in order of preference, optionally with a scale factor.

    Returns
    -------
    (path, value) or None
        The path found and its (scaled) value. A shallower path wins over a deeper one of
        the same name, so ``psnr`` beats ``truth.psnr``.
    """
    for key in keys:
        name, factor = (key, 1.0) if isinstance(key, str) else key
        found = sorted((p for p in metrics if p == name or p.endswith("." + name)),
                       key=lambda p: (p.count("."), p))
        if found:
            return found[0], metrics[found[0]] * factor
    return None
