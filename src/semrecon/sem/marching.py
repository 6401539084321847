"""The marching loops of the ray tracer: approach by a bound, sphere tracing, regula falsi.

All three work on compacted *active* rays in structure-of-arrays form: bases and
directions as (3, n) float64 rows, distances ``s`` (µm) from the base in float64. The point
handed to an SDF is rounded to float32 once and passed as an (n, 3) view of a (3, n) array,
so that a specimen's column arithmetic (``points[:, 0]``…) runs on contiguous memory.

Two accelerations keep every guarantee of plain sphere tracing:

* **over-relaxation** (Keinert et al. 2014, "Enhanced sphere tracing"): where the distance
  shrinks slowly (a ray beside a wall, grazing a face), the next step is ω·r instead of r;
  the step is kept only if the unbounding spheres at both ends still overlap along the ray,
  so no stretch of the ray is left unchecked; otherwise the ray goes back to the plain step
  and stays plain;
* **capped secant steps** near a surface: once the distance falls towards a crossing, the
  step goes to the secant's predicted root plus half the hit tolerance, but never more than
  one hit tolerance beyond the certified sphere — the same sliver the smallest step
  already may pass over. The crossing is then bracketed and refined as before.

Rays still marching after _LOOKAHEAD_AFTER steps — those that crawl beside a wall seen
nearly edge-on, or along a groove — take _LOOKAHEAD samples per SDF call from then on
(:func:`_march_ahead`), each stretch between samples certified like an over-relaxed
step; with few rays left a call costs its overhead, not its points (the multihole cube's
frame: ~10× fewer marching iterations, the same hits to far below a pixel).

Rays that crawl beside a surface for long (parallel to a wall, along a groove) would need
thousands of tolerance-sized steps: after _CRAWL_STEPS their smallest step grows
geometrically up to _CRAWL_MAX_FACTOR tolerances — except while a ray is within the
tolerance of a surface and closing in, where it keeps secant-capped steps, so that the
shallow crossings of grazed texture bumps are found (plain growth skipped ~0.5 % of the
rays along the textured cube's edges; checked against a 2-nm brute-force march).

A hit is still declared only inside the material, and its depth is refined within the
bracket, so the result is that of plain sphere tracing to far below a pixel; only a sliver
thinner than the (grown) smallest step along the ray could be stepped over.

Where the specimen bounds its SDF's slope *along a ray* (:func:`segment_trace`; segment
tracing, Galin et al. 2020), rays march by those directional bounds instead: beside a
wall seen edge-on the slope along the ray is about the sine of the grazing angle, and a
step covers the distance to the wall divided by it instead of by 1.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from semrecon.sem.specimens.sdf import at_least, select

__all__ = ["MarchReach", "SegmentFunction", "approach", "refine", "sample_points",
           "segment_trace", "trace"]

#: Over-relaxation factor ω, and the distance ratio r_k / r_(k−1) above which a ray counts
#: as converging slowly (beside or along a surface) and uses it.
_OMEGA = 1.75
_SLOW = 0.6

#: Crawling rays: after this many steps the smallest step grows by _CRAWL_GROWTH per step,
#: up to _CRAWL_MAX_FACTOR hit tolerances (20 × 0.05 px = 1 px by default).
_CRAWL_STEPS = 24
_CRAWL_GROWTH = 1.15
_CRAWL_MAX_FACTOR = 20.0

#: Rays still marching after this many steps (those crawling beside a surface) go on
#: with _LOOKAHEAD samples per ray and SDF call (:func:`_march_ahead`). A ray's own step
#: count decides, never how many rays share a call, so any batching gives the same result.
_LOOKAHEAD_AFTER = 16
_LOOKAHEAD = 8

SdfFunction = Callable[[np.ndarray], np.ndarray]

#: ``(points (n, 3), directions (n, 3), lengths (n,)) -> (sdf (n,), free (n,))``: the SDF
#: at the points and how far along each direction (µm, ≤ length) no surface lies, from a
#: bound of the SDF's slope over that segment (``CompositeSpecimen.segment_sdf``).
SegmentFunction = Callable[[np.ndarray, np.ndarray, np.ndarray],
                           tuple[np.ndarray, np.ndarray]]

#: Segment tracing: the next segment is this many times the last step (κ of Galin et al.
#: 2020, Algorithm 1); the first spans the rest of the ray.
_SEGMENT_GROWTH = 2.0

#: Per-ray reach of neighbouring rays: δ(s) = offset + slope · s (µm) is how far a ray that
#: starts no earlier strays from this one at distance s along it.
MarchReach = tuple[np.ndarray, float]


def sample_points(base: np.ndarray, dirs: np.ndarray, s: np.ndarray) -> np.ndarray:
    """float32 points ``base + s · dirs`` as an (n, 3) view of a (3, n) array."""
    points = dirs * s
    points += base
    return points.astype(np.float32).T


def _evaluate(sdf: SdfFunction, base, dirs, s) -> np.ndarray:
    return np.asarray(sdf(sample_points(base, dirs, s)), dtype=np.float64)


def segment_trace(segment: SegmentFunction, base: np.ndarray, dirs: np.ndarray,
                  length: np.ndarray, *, tolerance: float, max_steps: int):
    """Trace rays by segment tracing (Galin et al. 2020, Algorithm 1) until they enter the
    material.

    Each step asks ``segment`` for the SDF and the free distance along the ray over a
    segment of length Δ (the next Δ is κ times the last step; the first spans the rest of
    the ray). The step is that free distance, but at least ``tolerance`` — the sliver a
    plain sphere tracer's smallest step may pass over too — and, where the SDF falls, up to
    the secant's predicted root plus half a tolerance, capped one tolerance beyond the
    certified distance (as :func:`trace`'s secant steps). A ray stops at its first sample
    inside the material; the last outside and the first inside sample bracket the surface.

    Parameters
    ----------
    segment : callable
        See :data:`SegmentFunction` (float32 points and directions, as the SDFs get).
    base, dirs : ndarray, shape (3, N)
    length : ndarray, shape (N,)
        Segment length (µm); rays with length ≤ 0 are not marched.

    Returns
    -------
    s, hit, bracket, bracket_sdf, evaluations
        As :func:`trace`.
    pending : ndarray of bool, shape (N,)
        Rays still marching after ``max_steps`` (``s``: their last sample, certified).
    """
    count = length.size
    s_out = np.zeros(count)
    hit = np.zeros(count, dtype=bool)
    bracket = np.zeros((count, 2))
    bracket_sdf = np.zeros((count, 2))
    pending = np.zeros(count, dtype=bool)
    index = np.flatnonzero(length > 0)
    # One float32 array holds every ray's state, so that dropping finished rays is one
    # call: rows base (3), direction (3), limit, s, s_prev, v_prev (the SDF at s_prev) and
    # span Δ. float32 resolves 4 pm at the 40 µm a ray crosses a box, and the SDF sees
    # float32 points anyway (module docstring).
    state = np.empty((11, index.size), dtype=np.float32)
    state[0:3], state[3:6], state[6] = base[:, index], dirs[:, index], length[index]
    state[7:9] = 0.0
    state[10] = length[index]
    evaluations = 0
    for step_index in range(max_steps):
        if index.size == 0:
            break
        b, d, limit, s, s_prev, v_prev, span = (state[0:3], state[3:6], state[6], state[7],
                                                state[8], state[9], state[10])
        points = d * s
        points += b
        v, free = segment(points.T, d.T, span)
        evaluations += index.size
        v, free = np.asarray(v, dtype=np.float32), np.asarray(free, dtype=np.float32)
        inside = v <= 0
        if inside.any():
            entered = index[inside]
            s_in, v_in = s[inside].astype(np.float64), v[inside].astype(np.float64)
            # inside at the very start: the box face is the surface
            s_low = s_in if step_index == 0 else s_prev[inside].astype(np.float64)
            v_low = v_in if step_index == 0 else v_prev[inside].astype(np.float64)
            weight = 0.0 if step_index == 0 else v_low / (v_low - v_in)
            hit[entered] = True
            s_out[entered] = s_low + weight * (s_in - s_low)
            bracket[entered, 0], bracket[entered, 1] = s_low, s_in
            bracket_sdf[entered, 0], bracket_sdf[entered, 1] = v_low, v_in
        step = at_least(free, float(np.float32(tolerance)))
        if step_index > 0:
            falling = v < v_prev
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                root = (s - s_prev) * v / (v_prev - v)
            secant = np.minimum(root + np.float32(0.5 * tolerance),
                                free + np.float32(tolerance))
            step = select(falling, np.maximum(step, secant), step)
        ahead = s + step
        leave = ahead >= limit
        leave &= ~inside
        s_out[index[leave]] = ahead[leave]
        state[8], state[9], state[7], state[10] = s, v, ahead, np.float32(_SEGMENT_GROWTH) * step
        keep = ~(inside | leave)
        if not keep.all():
            kept = np.flatnonzero(keep)
            index, state = index[kept], state.take(kept, axis=1)
    s_out[index] = state[7]
    pending[index] = True
    return s_out, hit, bracket, bracket_sdf, evaluations, pending


def approach(bound: SdfFunction, base: np.ndarray, dirs: np.ndarray, length: np.ndarray, *,
             tolerance: float, lipschitz: float, max_steps: int,
             reach: MarchReach | None = None) -> tuple[np.ndarray, int, np.ndarray | None]:
    """March rays by a lower bound of the distance until it falls below ``tolerance``.

    Parameters
    ----------
    bound : callable
        Never larger than the distance to the surface (µm), |∇| ≤ ``lipschitz``.
    base, dirs : ndarray, shape (3, N)
    length : ndarray, shape (N,)
        Segment length (µm); rays with length ≤ 0 are not marched.
    reach : (ndarray (N,), float), optional
        δ(s) of neighbouring rays (see :data:`MarchReach`): also return how far such a ray
        is certified empty by this ray's spheres.

    Returns
    -------
    s : ndarray, shape (N,)
        Safe distance from the base: no surface before it; ≥ ``length`` for rays that leave.
    evaluations : int
    neighbour_safe : ndarray, shape (N,) or None
        Distance from the base up to which every ray within δ(s) is empty.
    """
    count = length.size
    s_out = np.zeros(count)
    safe_out = np.zeros(count) if reach is not None else None
    index = np.flatnonzero(length > 0)
    b, d, limit = base[:, index], dirs[:, index], length[index]
    s = np.zeros(index.size)
    s_prev = np.zeros(index.size)
    r_prev = np.zeros(index.size)  # certified radius at s_prev (0: no previous sample)
    relaxed = np.zeros(index.size, dtype=bool)  # the step to s went beyond r_prev
    plain = np.zeros(index.size, dtype=bool)  # over-relaxation failed once: plain steps
    if reach is not None:
        offset, slope = reach[0][index], reach[1]
        chain = np.ones(index.size, dtype=bool)
        safe = np.zeros(index.size)
    evaluations = 0
    for step_index in range(max_steps):
        if index.size == 0:
            break
        if step_index == _LOOKAHEAD_AFTER:  # crawlers: from their last certified sample
            start = s if step_index == 0 else s_prev
            value = np.full(index.size, np.nan) if step_index == 0 else r_prev * lipschitz
            s_out[index], _, _, _, spent = _march_ahead(
                bound, b, d, limit, start, value, np.full(index.size, step_index),
                lipschitz=lipschitz, tolerance=tolerance, max_steps=max_steps, exact=False)
            evaluations += spent
            if reach is not None:
                safe_out[index] = safe
            return s_out, evaluations, safe_out
        r = _evaluate(bound, b, d, s) / lipschitz
        evaluations += index.size
        # an over-relaxed step must leave no stretch of the ray outside both spheres
        fail = relaxed & (np.abs(r) + r_prev < s - s_prev)
        ok = ~fail
        near = ok & (r < tolerance)
        # handed over where the bound is small, or at the edge of the last sphere after an
        # overlapping relaxed step that went in
        handed = np.where(r >= 0, s, s_prev + r_prev)
        if reach is not None:
            delta = offset + slope * s
            covered = (r > delta) if step_index == 0 else (
                (r > 0) & (r_prev + r - 2.0 * delta >= s - s_prev))
            safe = np.where(ok & chain & covered, s + np.maximum(r - delta, 0.0), safe)
            chain &= ~(ok & ~covered)
        # the next sample: back to the plain step where relaxation failed, else ω·r where
        # the distance shrinks slowly, else r
        slow = ~plain & (r_prev > 0) & (r > _SLOW * r_prev)
        ahead = np.where(fail, s_prev + r_prev, s + np.where(slow, _OMEGA * r, r))
        s_prev = np.where(fail, s_prev, s)
        r_prev = np.where(fail, r_prev, r)
        relaxed = ok & slow
        plain |= fail
        # a relaxed step past the segment's end is checked at the end; a plain one leaves
        leave = ~near & (ahead >= limit) & ~relaxed
        ahead = np.where(relaxed, np.minimum(ahead, limit), ahead)
        leave |= ok & ~near & (s >= limit)  # a checked sample at the end
        s_out[index[near]] = handed[near]
        done = near | leave
        s_out[index[leave & ~near]] = np.maximum(ahead, s)[leave & ~near]
        if reach is not None:
            safe_out[index[done]] = safe[done]
        keep = ~done
        s = ahead
        index, b, d, limit = index[keep], b[:, keep], d[:, keep], limit[keep]
        s, s_prev, r_prev = s[keep], s_prev[keep], r_prev[keep]
        relaxed, plain = relaxed[keep], plain[keep]
        if reach is not None:
            offset, chain, safe = offset[keep], chain[keep], safe[keep]
    s_out[index] = np.where(relaxed, s_prev + r_prev, s)  # out of steps: the certified point
    if reach is not None:
        safe_out[index] = safe
    return s_out, evaluations, safe_out


def trace(sdf: SdfFunction, base: np.ndarray, dirs: np.ndarray, length: np.ndarray, *,
          tolerance: float, lipschitz: float, max_steps: int,
          reach: MarchReach | None = None):
    """March rays by the exact SDF until they are inside the material.

    Steps are ``max(sdf / lipschitz, smallest step)``, over-relaxed and secant-capped as the
    module docstring says; the smallest step grows for rays that crawl beside a surface for
    long. A ray stops only once its SDF is ≤ 0: a ray that merely passes within the
    tolerance of an edge is not a hit (no false silhouette pixels).

    Returns
    -------
    s : ndarray, shape (N,)
        Secant estimate of the crossing (µm from the base); for misses, how far the ray got.
    hit : ndarray of bool, shape (N,)
    bracket : ndarray, shape (N, 2)
        (last outside, first inside) distances of each hit.
    bracket_sdf : ndarray, shape (N, 2)
        The SDF there (µm); both the inside value for rays that start inside.
    evaluations : int
    neighbour_safe : ndarray, shape (N,) or None
        As for :func:`approach`.
    """
    count = length.size
    s_out = np.zeros(count)
    hit = np.zeros(count, dtype=bool)
    bracket = np.zeros((count, 2))
    bracket_sdf = np.zeros((count, 2))
    safe_out = np.zeros(count) if reach is not None else None
    index = np.flatnonzero(length > 0)
    b, d, limit = base[:, index], dirs[:, index], length[index]
    s = np.zeros(index.size)
    s_prev = np.zeros(index.size)
    v_prev = np.full(index.size, np.nan)  # SDF at s_prev (NaN: none yet)
    moved = np.zeros(index.size)  # s − s_prev
    gap = np.zeros(index.size)  # stretch of that step the rules let go unchecked
    relaxed = np.zeros(index.size, dtype=bool)  # the step was set by over-relaxation
    plain = np.zeros(index.size, dtype=bool)
    if reach is not None:
        offset, slope = reach[0][index], reach[1]
        chain = np.ones(index.size, dtype=bool)
        safe = np.zeros(index.size)
    evaluations = 0
    for step_index in range(max_steps):
        if index.size == 0:
            break
        if step_index == _LOOKAHEAD_AFTER:  # crawlers: from their last certified sample
            known = ~np.isnan(v_prev)
            result, inside, edges, values, spent = _march_ahead(
                sdf, b, d, limit, np.where(known, s_prev, s), v_prev,
                np.full(index.size, step_index), lipschitz=lipschitz, tolerance=tolerance,
                max_steps=max_steps, exact=True)
            evaluations += spent
            s_out[index], hit[index] = result, inside
            bracket[index[inside]], bracket_sdf[index[inside]] = edges[inside], values[inside]
            if reach is not None:
                safe_out[index] = safe
            return s_out, hit, bracket, bracket_sdf, evaluations, safe_out
        growth = _CRAWL_GROWTH ** max(0, step_index - _CRAWL_STEPS)
        min_step = tolerance * min(growth, _CRAWL_MAX_FACTOR)
        v = _evaluate(sdf, b, d, s)
        evaluations += index.size
        r = v / lipschitz
        have_prev = ~np.isnan(v_prev)
        r_prev = np.where(have_prev, v_prev, 0.0) / lipschitz
        fail = relaxed & (r_prev + np.abs(r) + gap < moved)
        ok = ~fail
        inside = ok & (v <= 0)
        if inside.any():
            entered = index[inside]
            s_in, v_in = s[inside], v[inside]
            fresh = ~have_prev[inside]  # inside at the very start: the box face is the surface
            s_low = np.where(fresh, s_in, s_prev[inside])
            v_low = np.where(fresh, v_in, v_prev[inside])
            weight = np.where(fresh, 0.0, v_low / np.where(fresh, 1.0, v_low - v_in))
            hit[entered] = True
            s_out[entered] = s_low + weight * (s_in - s_low)
            bracket[entered, 0], bracket[entered, 1] = s_low, s_in
            bracket_sdf[entered, 0], bracket_sdf[entered, 1] = v_low, v_in
        if reach is not None:
            delta = offset + slope * s
            covered = np.where(have_prev, r_prev + r - 2.0 * delta >= moved, r > delta)
            safe = np.where(ok & ~inside & chain & covered, s + np.maximum(r - delta, 0.0),
                            safe)
            chain &= ~(ok & ~covered)
        # the next step: plain, over-relaxed where the distance shrinks slowly, at least to
        # the secant's root (capped) where it falls; after a failed relaxation, the plain
        # step from s_prev
        with np.errstate(divide="ignore", invalid="ignore"):
            falling = have_prev & (v < v_prev)
            root = moved * v / (v_prev - v)
        target = root + 0.5 * tolerance  # just beyond the secant's root
        secant = np.where(falling, np.minimum(target, r + tolerance), 0.0)
        # A ray within the tolerance of a surface and closing in steps towards the secant's
        # root rather than by the grown smallest step, which would skip the shallow
        # crossings of grazed texture bumps (and not longer than that step).
        closing = falling & (r < tolerance)
        smallest = np.where(closing, np.minimum(min_step, np.maximum(target, tolerance)),
                            min_step)
        plain_step = np.maximum(r, smallest)
        slow = ~plain & have_prev & (r > _SLOW * r_prev)
        step = np.maximum(np.where(slow, np.maximum(_OMEGA * r, smallest), plain_step), secant)
        back = np.maximum(r_prev, tolerance)
        start = np.where(fail, s_prev, s)
        ahead = start + np.where(fail, back, step)
        checked = np.where(fail, r_prev, r)
        gap = np.maximum(np.where(fail, back, step) - checked, 0.0)
        gap = np.minimum(gap, np.maximum(np.where(fail, tolerance, smallest) - checked,
                                         np.where(falling & ok, tolerance, 0.0)))
        relaxed = ok & slow & (_OMEGA * r > np.maximum(smallest, secant))
        plain |= fail
        v_prev = np.where(fail, v_prev, v)
        s_prev = start
        # a relaxed step past the segment's end is checked at the end; a plain one leaves
        leave = ~inside & (ahead >= limit) & ~relaxed
        ahead = np.where(relaxed, np.minimum(ahead, limit), ahead)
        leave |= ok & ~inside & (s >= limit)  # a checked sample at the end
        moved = ahead - s_prev
        s_out[index[leave]] = ahead[leave]
        done = inside | leave
        if reach is not None:
            safe_out[index[done]] = safe[done]
        keep = ~done
        s = ahead
        index, b, d, limit = index[keep], b[:, keep], d[:, keep], limit[keep]
        s, s_prev, v_prev = s[keep], s_prev[keep], v_prev[keep]
        moved, gap = moved[keep], gap[keep]
        relaxed, plain = relaxed[keep], plain[keep]
        if reach is not None:
            offset, chain, safe = offset[keep], chain[keep], safe[keep]
    s_out[index] = np.where(relaxed, s_prev, s)
    if reach is not None:
        safe_out[index] = safe
    return s_out, hit, bracket, bracket_sdf, evaluations, safe_out


def _march_ahead(f: SdfFunction, base: np.ndarray, dirs: np.ndarray, limit: np.ndarray,
                 s: np.ndarray, v: np.ndarray, steps: np.ndarray, *, lipschitz: float,
                 tolerance: float, max_steps: int, exact: bool):
    """Finish the rays that crawl with _LOOKAHEAD samples per ray and SDF call.

    Rays beside a wall or along a groove need hundreds of short steps, one SDF call each,
    and with few rays left a call costs its fixed overhead, not its points. So each round
    samples every ray at ``s + k·Δ`` (k = 1…_LOOKAHEAD) and keeps the samples up to the
    first whose stretch is not certified: the spheres of radius |sdf| / lipschitz at its
    two ends must overlap (as :func:`trace` checks its over-relaxed steps) — or Δ is the
    smallest step, the sliver that plain marching may pass over too. Δ is ω·r (beside a
    parallel wall the spheres of ω·r-spaced samples overlap) or the smallest step; after a
    failed check the ray takes plain steps Δ = r, which are always covered.

    ``exact`` (tracing) stops a ray at its first sample inside the material and, like
    :func:`trace`, ends a round after a sample within the tolerance of a surface and
    closing in (the next round steps to just past the secant's root). Otherwise
    (:func:`approach`) a ray stops where the bound falls below ``tolerance``.

    Parameters
    ----------
    base, dirs : ndarray, shape (3, n)
    limit, s : ndarray, shape (n,)
        Segment length and the last certified sample (µm from the base).
    v : ndarray, shape (n,)
        The function at ``s`` (NaN: not evaluated yet).
    steps : ndarray of int, shape (n,)
        Steps taken so far (the smallest step grows with them).

    Returns
    -------
    s : ndarray, shape (n,)
        Tracing: the secant estimate of the crossing for hits, else where the ray got;
        approach: the hand-over point (or ≥ ``limit`` for rays that leave).
    hit : ndarray of bool, shape (n,)
        Tracing: inside the material; approach: near the surface.
    bracket, bracket_value : ndarray, shape (n, 2)
        Tracing hits: (last outside, first inside) distances and the function there.
    evaluations : int
    """
    count = s.size
    s, v, steps = s.astype(np.float64), v.astype(np.float64), steps.astype(np.int64)
    s_before = np.full(count, np.nan)  # the sample before s, for the secant
    v_before = np.full(count, np.nan)
    hit = np.zeros(count, dtype=bool)
    result = s.copy()
    bracket = np.zeros((count, 2))
    bracket_value = np.zeros((count, 2))
    relax = np.ones(count, dtype=bool)
    evaluations = 0
    fresh = np.flatnonzero(np.isnan(v))
    if fresh.size:
        v[fresh] = _evaluate(f, base[:, fresh], dirs[:, fresh], s[fresh])
        evaluations += fresh.size
    start_done = (v <= 0) if exact else (v / lipschitz < tolerance)
    hit |= start_done
    bracket[start_done] = s[start_done, None]
    bracket_value[start_done] = v[start_done, None]
    active = np.flatnonzero(~start_done & (s < limit) & (steps < max_steps))
    ahead = np.arange(1, _LOOKAHEAD + 1, dtype=np.float64)
    while active.size:
        sa, va, r0 = s[active], v[active], v[active] / lipschitz
        if exact:
            growth = _CRAWL_GROWTH ** np.maximum(0, steps[active] - _CRAWL_STEPS)
            smallest = tolerance * np.minimum(growth, _CRAWL_MAX_FACTOR)
            with np.errstate(divide="ignore", invalid="ignore"):
                falling = v_before[active] > va
                target = (sa - s_before[active]) * va / (v_before[active] - va)
            closing = falling & (r0 < tolerance)
            smallest = np.where(closing, np.minimum(smallest, np.maximum(
                target + 0.5 * tolerance, tolerance)), smallest)
        else:
            smallest = np.zeros(active.size)
        spacing = np.maximum(np.where(relax[active], _OMEGA * r0, r0), smallest)
        at = sa[:, None] + spacing[:, None] * ahead  # (m, K)
        points = (base[:, active, None] + dirs[:, active, None] * at[None]).reshape(3, -1)
        values = np.asarray(f(points.astype(np.float32).T), dtype=np.float64).reshape(at.shape)
        evaluations += values.size
        radius = values / lipschitz
        radius_before = np.concatenate([r0[:, None], radius[:, :-1]], axis=1)
        # the spheres at both ends of each stretch (inside the material too) overlap
        covered = ((radius_before + np.abs(radius) >= spacing[:, None])
                   | (spacing <= smallest)[:, None])
        budget = (steps[active, None] + ahead) <= max_steps
        beyond = at >= limit[active, None]  # past the segment: no surface there
        if exact:
            stop = (values <= 0) & ~beyond
            ends = stop | ((radius < radius_before) & (radius < tolerance))  # closing in
        else:
            stop = (radius < tolerance) & ~beyond
            ends = stop
        ok = covered & budget
        # samples reached: every earlier one accepted and not ending the round
        passes = ok & ~ends & ~beyond
        reached = ok & np.concatenate([np.ones((active.size, 1), dtype=bool),
                                       np.cumprod(passes[:, :-1], axis=1, dtype=bool)], axis=1)
        taken = reached.sum(axis=1)  # samples kept
        moved = taken > 0
        last = np.maximum(taken - 1, 0)
        rows = np.arange(active.size)
        s_last, v_last = at[rows, last], values[rows, last]
        s_prior = np.where(last > 0, at[rows, last - 1], sa)
        v_prior = np.where(last > 0, values[rows, last - 1], va)
        # a stretch that failed its check: plain steps (always covered) from then on
        first_unkept = np.minimum(taken, _LOOKAHEAD - 1)
        ended = moved & (ends | beyond)[rows, last]
        failed = (taken < _LOOKAHEAD) & ~ended & ~covered[rows, first_unkept]
        relax[active[failed]] = False
        stopped = moved & stop[rows, last]
        left = moved & ~stopped & beyond[rows, last]
        index = active[stopped]
        if index.size:
            hit[index] = True
            low, high = s_prior[stopped], s_last[stopped]
            v_low, v_high = v_prior[stopped], v_last[stopped]
            if exact:
                bracket[index, 0], bracket[index, 1] = low, high
                bracket_value[index, 0], bracket_value[index, 1] = v_low, v_high
                result[index] = low + v_low / (v_low - v_high) * (high - low)
            else:  # hand over at the sample, or at the edge of the last sphere
                result[index] = np.where(v_high >= 0, high, low + v_low / lipschitz)
        result[active[left]] = s_last[left]
        keep = moved & ~stopped & ~left
        index = active[keep]
        s_before[index], v_before[index] = s_prior[keep], v_prior[keep]
        s[index], v[index] = s_last[keep], v_last[keep]
        result[index] = s_last[keep]
        steps[active] += taken
        active = active[(keep | ~moved) & (steps[active] < max_steps)]
    return result, hit, bracket, bracket_value, evaluations

def refine(sdf: SdfFunction, base: np.ndarray, dirs: np.ndarray, bracket: np.ndarray,
           bracket_sdf: np.ndarray, *, iterations: int = 3,
           precision: float | None = None) -> tuple[np.ndarray, int]:
    """Locate ``sdf = 0`` inside each ray's bracket by the Illinois (regula falsi) method.

    Derivative-free and always inside the bracket, so it cannot run off at a sharp edge;
    it converges superlinearly on smooth surfaces. With ``precision`` (µm) a ray stops
    once its last guess lies within it of the surface (at most ``iterations``).

    Returns
    -------
    s : ndarray, shape (N,)
        The crossing as distance from the base (µm).
    evaluations : int
    """
    result = bracket[:, 1].copy()  # rays that started inside: the entry point
    index = np.flatnonzero(bracket_sdf[:, 0] > 0)
    low, high = bracket[index, 0], bracket[index, 1]
    f_low, f_high = bracket_sdf[index, 0], bracket_sdf[index, 1]
    b, d = base[:, index], dirs[:, index]
    side = np.zeros(index.size, dtype=np.int8)
    evaluations = 0
    for _ in range(iterations):
        if index.size == 0:
            break
        guess = low + f_low * (high - low) / (f_low - f_high)
        value = _evaluate(sdf, b, d, guess)
        evaluations += index.size
        outside = value > 0
        # Illinois: halve the stale end's value when the same end is kept twice in a row
        # (np.where's numbers, branch-free: sdf.select)
        f_high = select(outside & (side == 1), 0.5 * f_high, f_high)
        f_low = select(~outside & (side == -1), 0.5 * f_low, f_low)
        low, f_low = select(outside, guess, low), select(outside, value, f_low)
        high, f_high = select(outside, high, guess), select(outside, f_high, value)
        side = outside.astype(np.int8)
        side += side
        side -= 1  # 1 outside, −1 inside
        if precision is not None:
            done = np.abs(value) <= precision
            if done.any():
                result[index[done]] = guess[done]
                keep = ~done
                index, b, d, side = index[keep], b[:, keep], d[:, keep], side[keep]
                low, high, f_low, f_high = low[keep], high[keep], f_low[keep], f_high[keep]
    result[index] = low + f_low * (high - low) / (f_low - f_high)
    return result, evaluations
