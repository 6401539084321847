"""Where to evaluate the field along each ray.

* :func:`stratified_samples` and :func:`hierarchical_samples` are NeRF's (Mildenhall et al.
  2020, Sec. 5.2), used by the faithful NanoNeRF model: 64 stratified coarse samples, then
  128 more drawn from the coarse weights by inverse transform sampling.
* :func:`march_occupied` is the grid model's: samples at a fixed step (half a voxel),
  jittered once per ray, laid only along the stretch of each ray that meets the occupied
  region and kept only in occupied cells of an
  :class:`~semrecon.nerf.occupancy.OccupancyGrid`. The kept samples are packed (one row per
  sample, sorted by ray), so neither the field nor the rendering sums touch empty space.
* :func:`march_until_opaque` lays the same samples window by window along the rays and
  evaluates the density as it goes, so that no sample behind the point where a ray's
  transmittance falls below the termination threshold is laid or evaluated (early ray
  termination without a first pass over the whole ray).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from semrecon.nerf.occupancy import OccupancyGrid
from semrecon.nerf.render import packed_render_weights

__all__ = [
    "PackedSamples",
    "hierarchical_samples",
    "march_occupied",
    "march_until_opaque",
    "occupied_spans",
    "stratified_samples",
]


def stratified_samples(near: torch.Tensor, far: torch.Tensor, count: int, *,
                       perturb: bool, generator: torch.Generator | None = None) -> torch.Tensor:
    """NeRF's stratified sampling: one sample in each of ``count`` equal bins of [near, far].

    Parameters
    ----------
    near, far : tensor (B,)
    count : int
    perturb : bool
        Jitter uniformly within each bin (training); bin starts otherwise.

    Returns
    -------
    tensor (B, count)
    """
    steps = torch.linspace(0.0, 1.0, count, device=near.device, dtype=near.dtype)
    t = near[:, None] + (far - near)[:, None] * steps
    if perturb:
        mids = 0.5 * (t[:, 1:] + t[:, :-1])
        upper = torch.cat([mids, t[:, -1:]], dim=-1)
        lower = torch.cat([t[:, :1], mids], dim=-1)
        u = torch.rand(t.shape, generator=generator, device=t.device, dtype=t.dtype)
        t = lower + (upper - lower) * u
    return t


def hierarchical_samples(bins: torch.Tensor, weights: torch.Tensor, count: int, *,
                         perturb: bool, generator: torch.Generator | None = None) -> torch.Tensor:
    """Inverse-transform samples from the piecewise-constant PDF of the coarse weights.

    NeRF's ``sample_pdf``: ``bins`` (B, M+1) are the edges (the coarse samples' mid-points),
    ``weights`` (B, M) their coarse weights (without the first and last sample). Returns
    (B, count) samples, detached (no gradient flows through the sample positions).
    """
    weights = weights.detach() + 1e-5  # no zero-probability bins
    pdf = weights / weights.sum(-1, keepdim=True)
    cdf = torch.cat([torch.zeros_like(pdf[:, :1]), torch.cumsum(pdf, -1)], dim=-1)
    if perturb:
        u = torch.rand((cdf.shape[0], count), generator=generator, device=cdf.device,
                       dtype=cdf.dtype)
    else:
        u = torch.linspace(0.0, 1.0, count, device=cdf.device, dtype=cdf.dtype).expand(
            cdf.shape[0], count)
    u = u.contiguous()
    above = torch.searchsorted(cdf, u, right=True)
    below = (above - 1).clamp_min(0)
    above = above.clamp_max(cdf.shape[-1] - 1)
    cdf_below, cdf_above = cdf.gather(-1, below), cdf.gather(-1, above)
    bins_below, bins_above = bins.gather(-1, below), bins.gather(-1, above)
    span = cdf_above - cdf_below
    span = torch.where(span < 1e-5, torch.ones_like(span), span)
    fraction = (u - cdf_below) / span
    return (bins_below + fraction * (bins_above - bins_below)).detach()


@dataclass
class PackedSamples:
    """Occupied samples of a batch of rays, one row per sample.

    Attributes
    ----------
    ray : long tensor (S,)
        Which ray each sample belongs to; sorted, and within a ray the samples are sorted
        by ``t``.
    t : tensor (S,)
        Position along the ray (scene units from the ray's entry into the box).
    points : tensor (S, 3)
        The sample points (scene units).
    step : float
        The interval length δ of every sample.
    rays : int
        Rays in the batch (some may have no sample).
    """

    ray: torch.Tensor
    t: torch.Tensor
    points: torch.Tensor
    step: float
    rays: int

    @property
    def count(self) -> int:
        return int(self.ray.shape[0])

    def select(self, keep: torch.Tensor) -> PackedSamples:
        return PackedSamples(self.ray[keep], self.t[keep], self.points[keep], self.step,
                             self.rays)


def _packed_candidates(origins, directions, start, end, step, offset):
    """Samples at start + (k + offset)·step < end of every ray, packed by ray."""
    counts = torch.ceil(((end - start) / step).clamp_min(0.0)).long()
    ray = torch.repeat_interleave(torch.arange(len(start), device=start.device), counts)
    first = torch.cumsum(counts, 0) - counts
    k = torch.arange(len(ray), device=start.device) - first.index_select(0, ray)
    t = start.index_select(0, ray) + (k.to(start.dtype) + offset.index_select(0, ray)) * step
    inside = _where(t < end.index_select(0, ray))
    ray, t = ray.index_select(0, inside), t.index_select(0, inside)
    points = origins.index_select(0, ray) + t[:, None] * directions.index_select(0, ray)
    return ray, t, points


def _where(mask: torch.Tensor) -> torch.Tensor:
    """Indices (N,) of a boolean vector's true entries.

    Gathering several tensors with ``index_select`` on these indices is several times
    faster on the CPU than indexing each with the mask (which finds them again every time).
    """
    return mask.nonzero().squeeze(1)


def occupied_spans(origins: torch.Tensor, directions: torch.Tensor, lengths: torch.Tensor,
                   occupancy: OccupancyGrid, *, levels: int = 2
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """Where each ray first enters and last leaves the occupied region (scene units).

    A quick look with cells 2^levels times larger (dilated by one, so no thin occupied part
    is stepped over); rays that see nothing get an empty span (start = end = 0).
    """
    coarse = occupancy.lookout(levels)
    step = 0.5 * coarse.lattice.voxel
    zero = torch.zeros_like(lengths)
    ray, t, points = _packed_candidates(origins, directions, zero, lengths, step,
                                        torch.full_like(lengths, 0.5))
    hit = _where(coarse.query(points))
    ray, t = ray.index_select(0, hit), t.index_select(0, hit)
    start = torch.full_like(lengths, float("inf")).scatter_reduce(0, ray, t, reduce="amin")
    end = torch.full_like(lengths, -float("inf")).scatter_reduce(0, ray, t, reduce="amax")
    seen = torch.isfinite(start)
    start = torch.where(seen, (start - step).clamp_min(0.0), zero)
    end = torch.where(seen, torch.minimum(end + step, lengths), zero)
    return start, end


def _spans_and_offsets(origins, directions, lengths, occupancy, jitter, generator):
    """Each ray's occupied stretch (:func:`occupied_spans`) and its samples' offset within a
    step: uniform random with ``jitter`` (training), the step's middle otherwise."""
    start, end = occupied_spans(origins, directions, lengths, occupancy)
    if jitter:
        offset = torch.rand(lengths.shape, generator=generator, device=origins.device,
                            dtype=origins.dtype)
    else:
        offset = torch.full_like(lengths, 0.5)
    return start, end, offset


def march_occupied(origins: torch.Tensor, directions: torch.Tensor, lengths: torch.Tensor,
                   occupancy: OccupancyGrid, step: float, *, jitter: bool,
                   generator: torch.Generator | None = None) -> PackedSamples:
    """Fixed-step samples along rays, kept where the occupancy grid says there is matter.

    First :func:`occupied_spans` finds the stretch of each ray that meets the occupied
    region; then samples ``step`` apart are laid along that stretch only and those in
    occupied cells are kept.

    Parameters
    ----------
    origins, directions : tensor (B, 3)
        Ray entry points and unit directions (scene units).
    lengths : tensor (B,)
        How far each ray runs through the box.
    occupancy : OccupancyGrid
    step : float
        Sample spacing and interval length δ (scene units).
    jitter : bool
        Shift each ray's samples by a uniform random fraction of a step (training), so the
        quadrature sees the whole interval over many iterations.
    """
    start, end, offset = _spans_and_offsets(origins, directions, lengths, occupancy,
                                            jitter, generator)
    ray, t, points = _packed_candidates(origins, directions, start, end, step, offset)
    keep = _where(occupancy.query(points))
    return PackedSamples(ray.index_select(0, keep), t.index_select(0, keep),
                         points.index_select(0, keep), step, len(lengths))


def march_until_opaque(origins: torch.Tensor, directions: torch.Tensor,
                       lengths: torch.Tensor, occupancy: OccupancyGrid, step: float,
                       density: Callable[[torch.Tensor], tuple[torch.Tensor, tuple]],
                       termination: float, *, jitter: bool,
                       generator: torch.Generator | None = None, window_steps: int = 32
                       ) -> tuple[PackedSamples, torch.Tensor, tuple, torch.Tensor]:
    """:func:`march_occupied`'s samples in front of each ray's termination point only.

    The samples are laid ``window_steps`` steps at a time along every ray still open; the
    density is evaluated on each window's occupied samples, each sample's transmittance
    T = exp(−Σ σδ over the samples before it) is carried from window to window, and a ray
    closes once T ≤ ``termination`` or its occupied stretch ends. The kept samples
    (T > ``termination``) are exactly those :func:`march_occupied` followed by a
    transmittance cut would keep, but a ray that meets an opaque surface early costs one
    window instead of its whole stretch through the occupied region.

    Parameters
    ----------
    origins, directions, lengths, occupancy, step, jitter, generator
        As for :func:`march_occupied`.
    density : callable
        ``density(points (P, 3)) -> (sigma (P,), payload)``: σ (1 / scene unit) at the
        points and a tuple of per-point tensors (first dimension P) to keep with them.
    termination : float
        Transmittance below which a ray stops.
    window_steps : int
        Steps laid per ray and window.

    Returns
    -------
    samples : PackedSamples
        The kept samples, sorted by ray and then t.
    sigma : tensor (S,)
    payload : tuple
        ``density``'s payload for the kept samples.
    transmittance : tensor (S,)
        T in front of each kept sample.
    """
    start, end, offset = _spans_and_offsets(origins, directions, lengths, occupancy,
                                            jitter, generator)
    optical = torch.zeros_like(lengths)  # Σ σδ along each ray so far
    window = window_steps * step
    kept: list[tuple] = []
    opened = 0
    open_rays = _where(end > start)
    while len(open_rays):
        first = start.index_select(0, open_rays) + opened * window
        last = torch.minimum(first + window, end.index_select(0, open_rays))
        local, t, points = _packed_candidates(
            origins.index_select(0, open_rays), directions.index_select(0, open_rays),
            first, last, step, offset.index_select(0, open_rays))
        inside = _where(occupancy.query(points))
        ray = open_rays.index_select(0, local.index_select(0, inside))
        t, points = t.index_select(0, inside), points.index_select(0, inside)
        sigma, payload = density(points)
        _, within = packed_render_weights(sigma, step, ray, len(lengths))
        # times what earlier windows let through
        transmittance = within * torch.exp(-optical.index_select(0, ray))
        alive = _where(transmittance > termination)
        kept.append((*(v.index_select(0, alive) for v in (ray, t, points, sigma,
                                                           transmittance)),
                     tuple(p.index_select(0, alive) for p in payload)))
        optical.index_add_(0, ray, sigma * step)
        opened += 1
        more = (last < end.index_select(0, open_rays)) & (
            torch.exp(-optical.index_select(0, open_rays)) > termination)
        open_rays = open_rays.index_select(0, _where(more))
    if not kept:
        empty = torch.zeros(0, device=origins.device, dtype=origins.dtype)
        no_points = torch.zeros((0, 3), device=origins.device, dtype=origins.dtype)
        sigma, payload = density(no_points)
        return (PackedSamples(torch.zeros(0, dtype=torch.long, device=origins.device),
                              empty, no_points, step, len(lengths)), sigma, payload, empty)
    rays, ts, points, sigmas, transmittances, payloads = zip(*kept, strict=True)
    ray = torch.cat(rays)
    order = torch.argsort(ray, stable=True)  # windows come in t order: stable keeps it

    def in_order(parts):
        return torch.cat(parts).index_select(0, order)

    payload = tuple(in_order(parts) for parts in zip(*payloads, strict=True))
    return (PackedSamples(ray.index_select(0, order), in_order(ts), in_order(points), step,
                          len(lengths)),
            in_order(sigmas), payload, in_order(transmittances))
