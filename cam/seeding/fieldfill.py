"""Field fill: field streamlines traced from seeds (closed orbits kept as one turn), and the uncovered
region seeded along them, the seed with the most free room and the longest free streamline first
(:func:`_field_fill`). Units: mm and radians.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from scipy.spatial import cKDTree

from cam.seeding.offsets import _refine_root
from cam.seeding.options import SeedOptions
from cam.seeding.packer import _Candidate, _Packer, _tree
from cam.seeding.roots import fit_root, _polyline_length, _rowdot, _rownorm
from geometry.families import Family


def _streamline_halves(seeds: np.ndarray, field, packer: _Packer, step: float, max_steps: int):
    """Integrate field streamlines both ways from each seed (midpoint rule), stopping outside
    the slice or near kept roads. Returns per seed (forward, backward) polylines (mm), each
    starting at the seed.

    Both directions are traced together (seeds stacked twice, the second copy reversed): every
    step is elementwise, so each point follows the path it would alone, in half the calls.

    A path that comes back to its seed (the return :func:`_orbit_return` finds: the first approach
    within a step after going 2 steps away, heading the same way) stops once that approach is
    over: beyond it a closed orbit only goes round again, and only its first turn is used."""
    thr = (1.0 - packer.opts.overlap_tolerance) * packer.opts.w
    n = len(seeds)
    x = np.concatenate([seeds, seeds]).astype(float)  # stepped in place below
    start = x.copy()
    sign = np.concatenate([np.full(n, 1.0), np.full(n, -1.0)])[:, None]
    v_prev = field.direction(x) * sign
    live = np.arange(len(x))  # the paths still growing: a stopped path is not stepped again
    path = [x.copy()]
    first = np.zeros_like(x)  # each path's first step
    away = np.zeros(len(x), dtype=bool)  # has been 2 steps from its seed
    decided = np.zeros(len(x), dtype=bool)  # its first approach back to the seed is over
    in_run = np.zeros(len(x), dtype=bool)
    best = np.full(len(x), np.inf)  # nearest approach in the current run, and the heading there
    heading = np.zeros(len(x))
    for it in range(max_steps):
        if not live.size:
            break
        xa, va = x[live], v_prev[live]
        v = field.direction(xa)
        v *= np.where(_rowdot(v, va) < 0, -1.0, 1.0)[:, None]
        xm = xa + 0.5 * step * v
        v2 = field.direction(xm)
        v2 *= np.where(_rowdot(v2, v) < 0, -1.0, 1.0)[:, None]
        xn = xa + step * v2
        ok = shapely.contains_xy(packer.inner, xn[:, 0], xn[:, 1])
        ok &= packer.clearance(xn) >= thr
        ok &= _rowdot(v2, va) > 0.5  # no sudden reversal (a field singularity)
        live = live[ok]
        x[live] = xn[ok]
        v_prev[live] = v2[ok]
        grown = np.full(x.shape, np.nan)
        grown[live] = xn[ok]
        path.append(grown)
        moved = xn[ok] - xa[ok]
        if it == 0:
            first[live] = moved
        d = _rownorm(x[live] - start[live])
        watch = away[live] & ~decided[live]
        near = watch & (d < step)
        closer = near & (~in_run[live] | (d < best[live]))
        best[live[closer]] = d[closer]
        heading[live[closer]] = _rowdot(moved[closer], first[live[closer]])
        ended = watch & ~near & in_run[live]
        in_run[live[near]] = True
        decided[live[ended]] = True
        away[live] |= d > 2.0 * step
        stop = ended & (heading[live] > 0)
        if stop.any():
            live = live[~stop]
    paths = np.stack(path, axis=1)  # (2n, steps, 2)
    out = []
    for i in range(n):
        fwd = paths[i]
        bwd = paths[n + i]
        out.append((fwd[~np.isnan(fwd[:, 0])], bwd[~np.isnan(bwd[:, 0])]))
    return out


def _streamlines(seeds: np.ndarray, field, packer: _Packer, step: float, max_steps: int):
    """Integrate field streamlines both ways from each seed (midpoint rule), stopping outside
    the slice or near kept roads. Returns a list of (M, 2) polylines."""
    return [np.vstack([bwd[::-1], fwd[1:]]) for fwd, bwd in _streamline_halves(seeds, field, packer, step, max_steps)]


def _traced_lines(top: np.ndarray, grid: np.ndarray, traced: dict, field, packer: _Packer, step: float,
                  max_steps: int) -> list[tuple[np.ndarray, bool]]:
    """The streamlines of seeds ``grid[top]`` as (polyline mm, closed) pairs: a closed orbit's one turn
    (:func:`_orbit_return`), else :func:`_streamlines`' line kept off itself (:func:`_self_clear`).

    The halves traced for a seed before are reused (``traced``: grid index -> (forward, backward,
    samples committed then, the line made of them or None)). Roads committed since can only end a
    streamline earlier: a traced half is cut before its first point within the clearance of the new
    samples, which is where tracing it again would stop (every other test of a step depends on the
    field and the slice only); the line is made again only when a half was cut."""
    need = [int(g) for g in top if int(g) not in traced]
    if need:
        for g, (fwd, bwd) in zip(need, _streamline_halves(grid[need], field, packer, step, max_steps)):
            traced[g] = (fwd, bwd, len(packer.pts), None)
    thr = (1.0 - packer.opts.overlap_tolerance) * packer.opts.w
    trees: dict[int, cKDTree] = {}
    lines = []
    for g in top:
        fwd, bwd, n0, line = traced[int(g)]
        if len(packer.pts) > n0:
            if n0 not in trees:
                trees[n0] = _tree(packer.pts[n0:])
            halves = []
            for half in (fwd, bwd):
                near = np.flatnonzero(trees[n0].query(half[1:], distance_upper_bound=thr)[0] < thr)
                halves.append(half[:1 + near[0]] if near.size else half)
            if len(halves[0]) < len(fwd) or len(halves[1]) < len(bwd):
                line = None
            fwd, bwd = halves
        if line is None:
            j = _orbit_return(fwd, step)
            line = (fwd[:j], True) if j else (_self_clear(np.vstack([bwd[::-1], fwd[1:]]), len(bwd) - 1, thr), False)
        traced[int(g)] = (fwd, bwd, len(packer.pts), line)
        lines.append(line)
    return lines


def _orbit_return(fwd: np.ndarray, step: float) -> int | None:
    """Index at which a forward streamline half comes back to its seed, or None: a closed orbit
    (a contour field round a hole or a boss). Untraced, both halves would wind round it until
    ``max_steps``, a road lying on itself that the packer cuts everywhere. The return is the
    nearest approach to the seed, within one step of it and heading the same way (a path that
    only passes by, a U-turn, heads back), once the path has gone 2 steps from it; a spiral whose
    turns are less than a step apart therefore closes too, with a seam that short."""
    if len(fwd) < 5:
        return None
    d = _rownorm(fwd - fwd[0])
    away = np.flatnonzero(d > 2.0 * step)
    if not away.size:
        return None
    near = np.flatnonzero(d[away[0]:] < step) + away[0]
    if not near.size:
        return None
    # the closest point of the first pass near the seed
    run_end = near[0]
    while run_end + 1 < len(d) and d[run_end + 1] < step:
        run_end += 1
    j = int(near[0] + np.argmin(d[near[0]:run_end + 1]))
    if _rowdot((fwd[1] - fwd[0])[None], (fwd[j] - fwd[j - 1])[None])[0] <= 0:
        return None
    return j


def _self_clear(line: np.ndarray, seed: int, thr: float) -> np.ndarray:
    """A stretch of an open streamline round its seed point that never comes within ``thr`` mm of
    itself further along (a spiral round a field's centre, or a near-closed orbit whose two halves
    meet): grown from ``seed`` one point at a time on either side, shorter side first, a side stops
    at its first point too close to the part already kept. Closeness is point to segment, so two
    passes whose samples are staggered are caught too. The packer checks a road against the others
    but not against itself, so a winding root would lay its offsets on one another."""
    n = len(line)
    if n < 4:
        return line
    seg = np.diff(line, axis=0)
    s = np.concatenate([[0.0], np.cumsum(_rownorm(seg))])
    pairs = _tree(line).query_pairs(thr + 0.5 * float(_rownorm(seg).max()), output_type="ndarray")
    if len(pairs):
        pairs = pairs[np.abs(s[pairs[:, 1]] - s[pairs[:, 0]]) > 3.0 * thr]
    if len(pairs):
        # both ways round: point i against the segments either side of point j, and j against i's
        i, j = np.concatenate([pairs[:, 0], pairs[:, 1]]), np.concatenate([pairs[:, 1], pairs[:, 0]])
        dist = np.full(len(i), np.inf)
        for k in (j - 1, j):  # segment k runs from point k to point k + 1
            ok = (k >= 0) & (k < n - 1)
            kk = np.clip(k, 0, n - 2)
            rel, d = line[i] - line[kk], seg[kk]
            t = np.clip(_rowdot(rel, d) / np.maximum(_rowdot(d, d), 1e-18), 0.0, 1.0)
            dist = np.where(ok, np.minimum(dist, _rownorm(rel - t[:, None] * d)), dist)
        close = dist < thr
        pairs = np.column_stack([i[close], j[close]])
    if not len(pairs):
        return line
    near: dict[int, list[int]] = {}
    for a, b in pairs.tolist():
        near.setdefault(a, []).append(b)
        near.setdefault(b, []).append(a)
    lo = hi = int(seed)
    open_lo, open_hi = lo > 0, hi < n - 1
    while open_lo or open_hi:
        grow_lo = open_lo and (not open_hi or s[seed] - s[lo] <= s[hi] - s[seed])
        nxt = lo - 1 if grow_lo else hi + 1
        if any(lo <= o <= hi for o in near.get(nxt, ())):
            if grow_lo:
                open_lo = False
            else:
                open_hi = False
            continue
        if grow_lo:
            lo = nxt
            open_lo = lo > 0
        else:
            hi = nxt
            open_hi = hi < n - 1
    return line[lo:hi + 1]


def _field_fill(packer: _Packer, polygon, field, opts: SeedOptions, prefix: str,
                accept, grid_step: float = 1.5, min_free: float = 1.5, min_length: float | None = None,
                max_families: int | None = None, trace_step: float = 1.0,
                cos_limit: float | None = None, tag: str = "field", max_pieces: int | None = None) -> int:
    """Seed the uncovered region along the field; ``accept(candidate, spans, length, pts)``
    records each family placed. Returns the number of families added.

    grid_step, min_free: seeds lie on a grid this many w apart and need this many w of free room
    (distance to kept roads, or to the boundary plus w/2); min_length: shortest streamline and
    kept road of a family, mm (default ``opts.min_family_length``); max_families: default
    ``opts.max_field_families``; trace_step: streamline step, w; cos_limit: the alignment filter's
    threshold (None: ``max_misalignment``); tag: the families' ``tags["source"]``; max_pieces:
    most kept pieces (spans) of all families added (a family that would pass it is not laid). The void fill (:func:`_void_fill`) uses a finer grid, less
    room and shorter roads."""
    w = opts.w
    minx, miny, maxx, maxy = polygon.bounds
    g = grid_step * w
    min_len = opts.min_family_length if min_length is None else float(min_length)
    cap = opts.max_field_families if max_families is None else int(max_families)
    gx, gy = np.meshgrid(np.arange(minx + g / 2, maxx, g), np.arange(miny + g / 2, maxy, g))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    grid = grid[shapely.contains_xy(packer.inner, grid[:, 0], grid[:, 1])]
    if len(grid) == 0:
        return 0
    boundary = shapely.union_all([polygon.boundary])
    d_edge = shapely.distance(shapely.points(grid), boundary)
    blocked = np.zeros(len(grid), dtype=bool)
    step = trace_step * w
    diag = math.hypot(maxx - minx, maxy - miny)
    max_steps = int(2 * diag / step) + 2
    added = pieces = 0
    # The grid's clearance is kept up to date from the newly committed samples only: the
    # nearest distance to all samples is the smaller of those to the old and to the new ones.
    clear = packer.clearance(grid)
    seen = len(packer.pts)
    traced: dict[int, tuple] = {}  # streamline halves per seed, see _traced_lines
    for _ in range(cap * 3):
        if added >= cap or (max_pieces is not None and pieces >= max_pieces):
            break  # every family lays at least one piece: none fits once the pieces are spent
        if len(packer.pts) > seen:
            clear = np.minimum(clear, _tree(packer.pts[seen:]).query(grid)[0])
            seen = len(packer.pts)
        free = np.minimum(clear, d_edge + w / 2)
        free[blocked] = 0.0
        ok = free >= min_free * w
        if not ok.any():
            break
        idx = np.flatnonzero(ok)
        top = idx[np.argsort(-free[idx], kind="stable")[:12]]
        traced_lines = _traced_lines(top, grid, traced, field, packer, step, max_steps)
        lengths = np.array([_polyline_length(np.vstack([p, p[:1]]) if c else p) for p, c in traced_lines])
        score = lengths * np.minimum(free[top], opts.max_offsets * w)
        best = int(np.argmax(score))
        seed_i = top[best]
        line, closed = traced_lines[best]
        # a closed orbit shorter than a circle of radius r_min cannot be printed round
        if lengths[best] < max(min_len, 2 * w, 2 * math.pi * opts.root_radius if closed else 0.0):
            blocked[_rownorm(grid - grid[seed_i]) < max(free[seed_i], 2 * w)] = True
            continue
        try:
            root, _ = fit_root(line, closed, opts.fit_tolerance, opts.max_knots,
                    min_radius=opts.root_radius)
        except ValueError:
            blocked[seed_i] = True
            continue
        m = min(opts.max_offsets, int(math.ceil(2 * free[seed_i] / w)) + 2)
        dmax = (m + 1) * w
        root, _ = _refine_root(root, [-dmax, dmax], opts.refine_tolerance * w, r_min=opts.min_radius, step=w)
        order = [0] + [k for i in range(1, m + 1) for k in (i, -i)]
        fam = Family(root, w, tuple(range(-m, m + 1)), id=f"{prefix}{added}", tags={"source": tag})
        cand = _Candidate(fam, order, "field", True, [], cos_limit)
        spans, length, pts = packer.place(cand)
        n_pieces = sum(len(v) for v in spans.values())
        if length < min_len or (max_pieces is not None and pieces + n_pieces > max_pieces):
            blocked[_rownorm(grid - grid[seed_i]) < max(0.5 * free[seed_i], 2 * w)] = True
            continue
        packer.commit(pts)
        accept(cand, spans, length, pts)
        added += 1
        pieces += n_pieces
    return added
