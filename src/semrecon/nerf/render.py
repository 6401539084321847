"""Emission–absorption volume rendering (NanoNeRF eq. 6–7) by the usual quadrature.

Along a ray r(t) = o + t·d with samples t_i and interval lengths δ_i, eq. 7 becomes

    Ê = Σ_i T_i (1 − exp(−σ_i δ_i)) c_i,      T_i = exp(−Σ_{j<i} σ_j δ_j),

which is exact when σ and c are constant on each interval. The weights w_i = T_i α_i
(α_i = 1 − exp(−σ_i δ_i)) also give the expected depth Σ w_i t_i (physics.md §5) and the
opacity Σ w_i. The background has zero density and zero emission ("volume density zero",
NanoNeRF Sec. IV-B): nothing is added where the weights do not sum to one.

All functions work on the last axis of (..., K) tensors and are differentiable.
"""

from __future__ import annotations

import torch

__all__ = [
    "RenderResult",
    "composite",
    "distortion_loss",
    "packed_composite",
    "packed_distortion_loss",
    "packed_render_weights",
    "render_weights",
    "sample_deltas",
]


def sample_deltas(t: torch.Tensor, far: torch.Tensor | float | None = None) -> torch.Tensor:
    """Interval lengths δ_i = t_{i+1} − t_i of sorted samples (..., K).

    Parameters
    ----------
    t : tensor (..., K)
        Sorted sample positions along each ray.
    far : tensor (...,) or float, optional
        Where the last interval ends. NeRF's own code lets it run to infinity (1e10), which
        makes the last sample opaque wherever it has density; that is the default here for
        the faithful model.
    """
    last = torch.full_like(t[..., :1], 1e10) if far is None else (
        torch.as_tensor(far, dtype=t.dtype, device=t.device).expand(t.shape[:-1])[..., None]
        - t[..., -1:]
    ).clamp_min(0.0)
    return torch.cat([t[..., 1:] - t[..., :-1], last], dim=-1)


def render_weights(sigma: torch.Tensor, deltas: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Quadrature weights w_i = T_i (1 − exp(−σ_i δ_i)) of eq. 7 and the transmittance T_i.

    Parameters
    ----------
    sigma : tensor (..., K)
        Non-negative densities (1 / the unit of ``deltas``).
    deltas : tensor (..., K)
        Interval lengths.

    Returns
    -------
    weights, transmittance : tensor (..., K)
        ``transmittance[..., i]`` is T_i, the light that reaches sample i unabsorbed.
    """
    optical = sigma * deltas
    alpha = -torch.expm1(-optical)  # 1 − exp(−σδ), accurate for small σδ
    # Exclusive cumulative sum: T_i depends on the intervals before i only.
    before = torch.cumsum(optical, dim=-1) - optical
    transmittance = torch.exp(-before)
    return transmittance * alpha, transmittance


class RenderResult(dict):
    """What :func:`composite` returns: ``intensity``, ``depth``, ``opacity`` (each (...,))."""

    @property
    def intensity(self) -> torch.Tensor:
        return self["intensity"]

    @property
    def depth(self) -> torch.Tensor:
        return self["depth"]

    @property
    def opacity(self) -> torch.Tensor:
        return self["opacity"]


def composite(weights: torch.Tensor, values: torch.Tensor, t: torch.Tensor) -> RenderResult:
    """Intensity Σ w_i c_i, depth Σ w_i t_i and opacity Σ w_i of rays (eq. 7, physics.md §5).

    Parameters
    ----------
    weights : tensor (..., K)
    values : tensor (..., K)
        Emitted intensity c_i at each sample.
    t : tensor (..., K)
        Sample positions (the depth's unit).

    Notes
    -----
    The depth is the unnormalised expectation Σ w_i t_i, as in physics.md §5; where a ray
    is partly transparent divide by the opacity for the depth of the visible surface.
    """
    return RenderResult(
        intensity=(weights * values).sum(-1),
        depth=(weights * t).sum(-1),
        opacity=weights.sum(-1),
    )


def distortion_loss(weights: torch.Tensor, t: torch.Tensor, delta: float) -> torch.Tensor:
    """Mip-NeRF 360's distortion loss for samples of equal length ``delta``, per ray (...,).

    Σ_{i,j} wᵢ wⱼ |tᵢ − tⱼ| + ⅓ Σ wᵢ² δ: small when each ray's weight sits in one thin
    interval (a surface). The double sum is evaluated in O(K) with cumulative sums over the
    sorted samples.
    """
    weighted = weights * t
    before_w = torch.cumsum(weights, dim=-1) - weights
    before_wt = torch.cumsum(weighted, dim=-1) - weighted
    pairs = 2.0 * (weights * (t * before_w - before_wt)).sum(-1)
    return pairs + (weights.square().sum(-1) * delta) / 3.0


# --------------------------------------------------------------------------- packed rays
# The grid model keeps only occupied samples: one row per sample, sorted by ray and then by
# t. Sums "along the ray" become segment sums; the exclusive cumulative sum within a ray is
# the global one minus its value at the ray's first sample (in float64, so that long
# batches lose no precision).


def _segment_exclusive_cumsum(values: torch.Tensor, ray: torch.Tensor, rays: int
                              ) -> torch.Tensor:
    if len(values) == 0:
        return values
    exclusive = torch.cumsum(values.double(), dim=0) - values.double()
    first = torch.searchsorted(ray, torch.arange(rays, device=ray.device))
    base = exclusive.index_select(0, first.clamp_max(len(values) - 1))
    return (exclusive - base.index_select(0, ray)).to(values.dtype)


def packed_render_weights(sigma: torch.Tensor, delta: float | torch.Tensor,
                          ray: torch.Tensor, rays: int
                          ) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`render_weights` for packed samples (S,) of ``rays`` rays (``ray`` sorted)."""
    optical = sigma * delta
    before = _segment_exclusive_cumsum(optical, ray, rays)
    transmittance = torch.exp(-before)
    return transmittance * -torch.expm1(-optical), transmittance


def _segment_sum(values: torch.Tensor, ray: torch.Tensor, rays: int) -> torch.Tensor:
    return torch.zeros(rays, dtype=values.dtype, device=values.device).index_add(0, ray, values)


def packed_composite(weights: torch.Tensor, values: torch.Tensor, t: torch.Tensor,
                     ray: torch.Tensor, rays: int) -> RenderResult:
    """:func:`composite` for packed samples: per-ray sums (rays,)."""
    return RenderResult(
        intensity=_segment_sum(weights * values, ray, rays),
        depth=_segment_sum(weights * t, ray, rays),
        opacity=_segment_sum(weights, ray, rays),
    )


def packed_distortion_loss(weights: torch.Tensor, t: torch.Tensor, delta: float,
                           ray: torch.Tensor, rays: int) -> torch.Tensor:
    """:func:`distortion_loss` for packed samples of equal length ``delta``, per ray."""
    weighted = weights * t
    before_w = _segment_exclusive_cumsum(weights, ray, rays)
    before_wt = _segment_exclusive_cumsum(weighted, ray, rays)
    pairs = 2.0 * _segment_sum(weights * (t * before_w - before_wt), ray, rays)
    return pairs + _segment_sum(weights.square(), ray, rays) * delta / 3.0
