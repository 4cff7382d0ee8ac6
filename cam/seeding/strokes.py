"""The ``"branches"`` configuration: open (or closed) families along strokes through junctions, a stroke's
end bent onto the through member's knot and shared through a :class:`~geometry.families.KnotLink`
(paper Fig. 5). Units: mm and radians.
"""

from __future__ import annotations

import math

import numpy as np

from cam.seeding.forks import FORK_TRIM_STANDOFF, _fork_chains, _fork_end, _fork_layout, _uncross
from cam.seeding.offsets import _refine_root
from cam.seeding.options import MIN_CUT_SEGMENT, SeedOptions
from cam.seeding.packer import _Candidate
from cam.seeding.phase import _arc_weights, _displace, _fit_stroke, _fits_as_well, _phase_offsets, _phase_profile
from cam.seeding.roots import _arc_handles, _cum, _polyline_length, _rownorm
from cam.seeding.skeleton import _Groups, _branch_points, _offset_count, _pair_ends, _strokes, _trim_polyline
from geometry.bezier import Spline
from geometry.families import Family
from geometry.medial_axis import MedialAxis


def _stroke_candidates(ma: MedialAxis, grp: _Groups, field, opts: SeedOptions, allowed: set[int],
                       prefix: str, cap: int, fit_memo: dict | None = None) -> list[_Candidate]:
    """Open (or closed) families along strokes, with merge links at terminating junction ends."""
    partner, ends_at = _pair_ends(ma, grp, field, opts, allowed)
    partner = _uncross(ma, grp, partner, ends_at, opts)
    chains, forks = _fork_chains(ma, grp, partner, ends_at, _strokes(ma, partner, allowed, grp), opts)
    w = opts.w
    clear = opts.margin + 0.25 * w
    bodies = []
    for chain, closed in chains:
        pts_list, rad_list, pass_groups = [], [], []
        # fork_trim: how a fork ends at its member Q's far node ("link", "cut" or None: as any stroke).
        trim = _fork_end(forks.get(len(bodies))) if opts.fork_trim else None
        for pos, (b, fwd) in enumerate(chain):
            p, r = _branch_points(ma, b, clear)
            br = ma.branches[b]
            if not fwd:
                p, r = p[::-1], r[::-1]
            start_node = br.start_node if fwd else br.end_node
            end_node = br.end_node if fwd else br.start_node
            # Skip the junction core where the stroke passes through: the fit bridges it.
            g0 = grp.node_group.get(start_node)
            g1 = grp.node_group.get(end_node)
            cut0 = 0.5 * grp.radius[g0] if (g0 is not None and (pos > 0 or closed)) else 0.0
            cut1 = 0.5 * grp.radius[g1] if (g1 is not None and (pos < len(chain) - 1 or closed)) else 0.0
            if trim == "cut" and g1 is not None and pos == len(chain) - 1:
                # The fork's lanes stop short of Q's far node, where Q's own stroke takes Q's lanes on
                # through it; the two meet end to end on Q, in line (a straight join).
                cut1 = grp.radius[g1] + FORK_TRIM_STANDOFF * w
            if _polyline_length(p) > cut0 + cut1 + 2 * opts.axis_resolution:
                p, r = _trim_polyline(p, r, cut0, cut1)
            pts_list.append(p)
            rad_list.append(r)
            if pos < len(chain) - 1 or closed:
                if g1 is not None:
                    pass_groups.append((g1, pos))
        # Ends of the stroke that stop at a junction (not paired).
        first_b, first_f = chain[0]
        last_b, last_f = chain[-1]
        bs, be = ma.branches[first_b], ma.branches[last_b]
        g_start = None if closed else grp.node_group.get(bs.start_node if first_f else bs.end_node)
        g_end = None if closed or trim == "cut" else grp.node_group.get(be.end_node if last_f else be.start_node)
        bodies.append(dict(chain=chain, closed=closed, pts=pts_list, rad=rad_list, passes=pass_groups,
                           g_start=g_start, g_end=g_end, fork=forks.get(len(bodies)), trim=trim))

    cands: list[_Candidate] = []
    knot_at: dict[tuple[int, int], int] = {}  # (group, stroke) -> knot index in body fit
    side_at: dict[tuple[int, int], list[int]] = {}  # (group, stroke) -> knots one tangent length away
    ends_groups = {body[e] for body in bodies for e in ("g_start", "g_end") if body[e] is not None}
    reach = _merge_reach(opts)
    fits = []
    for si, body in enumerate(bodies):
        pts = np.vstack(body["pts"])
        rad = np.concatenate(body["rad"])
        if _polyline_length(pts) < max(opts.min_family_length * 0.5, 2 * w):
            fits.append(None)
            continue
        # Required knots where the stroke passes through a junction (merge targets). With a
        # radius limit, a stroke ending there joins the through member one arc tangent length
        # past the junction (a 90° join of radius R needs about R), so knots go there too.
        closed = body["closed"]
        s = _cum(pts)
        req, req_groups = [], []
        for g, _pos in body["passes"]:
            i = int(np.argmin(_rownorm(pts - grp.centre[g])))
            req.append(float(s[i]))
            req_groups.append((g, 0))
            if reach > 0 and g in ends_groups:
                for side in (-1, 1):
                    r_side = float(s[i]) + side * reach
                    if (0.0 < r_side < s[-1]) or closed:
                        req.append(r_side % s[-1] if closed else r_side)
                        req_groups.append((g, side))
        m = _offset_count(rad, w, cap)
        delta = _phase_profile(body["pts"], body["rad"], closed, opts, m)
        fork_ks = None
        if body["fork"] is not None:
            extra, fork_ks = _fork_layout(body["fork"], body["chain"], body["pts"], delta, grp, ma, w)
            delta = delta + extra
        fitted = _fit_stroke(pts, closed, req, opts, fit_memo)
        if fitted is None:
            fits.append(None)
            continue
        if delta.any():
            # The root runs on the centre line moved by the phase, so that its offsets at k·w
            # sit at δ + k·w from the centre line; knots, merge targets and spans all follow
            # from this root. Kept only if it fits its moved line about as well as the centred
            # root fits the centre line (a stroke that doubles back on itself near a junction
            # can smooth into a hairpin once moved).
            moved = _displace(pts, delta, closed, max(2.0 * w, opts.root_radius))
            sm = _cum(moved)
            req_m = []
            for g, side in req_groups:
                i = int(np.argmin(_rownorm(moved - grp.centre[g])))
                r_side = float(sm[i]) + side * reach
                req_m.append(r_side % sm[-1] if closed else min(max(r_side, 0.0), float(sm[-1])))
            shifted = _fit_stroke(moved, closed, req_m, opts, fit_memo)
            # A fork's or its through stroke's root must move (centred, its lanes miss their member).
            if shifted is not None and (body["fork"] is not None or _fits_as_well(shifted[0], moved, fitted[0], pts, w)):
                fitted = shifted
            else:
                delta = np.zeros(len(pts))
        spline, where = fitted
        ks, order = _phase_offsets(delta, _arc_weights(pts), m, w)
        if fork_ks is not None:  # a fork lays only its own lanes of the shared member
            ks = tuple(k for k in ks if k in fork_ks) or ks
            order = [k for k in order if k in ks]
        spline, mapping = _refine_root(spline, [ks[0] * w, ks[-1] * w], opts.refine_tolerance * w, r_min=opts.min_radius, step=w)
        for (g, side), k in zip(req_groups, where):
            if side == 0:
                knot_at.setdefault((g, si), int(mapping[k]))
            else:
                side_at.setdefault((g, si), []).append(int(mapping[k]))
        fits.append((spline, ks, order, bool(fork_ks)))

    # Which stroke passes through each group (for merges): prefer the longest.
    through: dict[int, int] = {}
    for (g, si) in sorted(knot_at):
        if fits[si] is None:
            continue
        cur = through.get(g)
        if cur is None or fits[si][0].length() > fits[cur][0].length():
            through[g] = si

    ids = {}
    for si, body in enumerate(bodies):
        if fits[si] is None:
            continue
        ids[si] = f"{prefix}{len(ids)}"
    pending = []
    for si, body in enumerate(bodies):
        if fits[si] is None:
            continue
        spline, ks, order, is_fork = fits[si]
        merges = []
        for end, g in (("start", body["g_start"]), ("end", body["g_end"])):
            own = _own_stroke(bodies, fits, si, g, side_at) if (end == "end" and body["trim"] == "link") else None
            if own is not None:
                # The fork ends on Q before Q's far node, on a knot of Q's own stroke (shared, so the two stay
                # in line through the fit) instead of bending onto the stroke through the node.
                tspline = fits[own][0]
                end_xy, end_t = spline.knots[-1], np.array([math.cos(spline.angles[-1]), math.sin(spline.angles[-1])])
                # The side knot on Q (behind the fork's end at the node), not the one past the node.
                targets = [(tk, tspline.knots[tk].copy(), float(tspline.angles[tk])) for tk in side_at[(g, own)]
                           if float(np.dot(tspline.knots[tk] - end_xy, end_t)) < 0]
                merges.append((end, own, targets, grp.radius[g]))
                continue
            if g is None or g not in through or through[g] == si:
                continue
            tgt = through[g]
            tspline = fits[tgt][0]
            targets = [(tk, tspline.knots[tk].copy(), float(tspline.angles[tk]))
                       for tk in [knot_at[(g, tgt)]] + side_at.get((g, tgt), [])]
            merges.append((end, tgt, targets, grp.radius[g]))
        spline, link_specs = _attach_merges(spline, merges, opts)
        fam = Family(spline, w, ks, id=ids[si], tags={"source": "branch", **({"fork": True} if is_fork else {})})
        pending.append((si, fam, order, link_specs))
    # Knot indices of merge targets shift by the merge knots prepended to the target.
    # Merges cut and extend stroke ends, which renumbers knots: find each target knot again by
    # its (copied, hence identical) position in the final root; a knot cut away loses its link.
    final = {si: fam.root for si, fam, _, _ in pending}
    for si, fam, order, specs in pending:
        links = []
        for my_knot, tgt, tk, rev, _end in specs:
            if tgt not in ids or tgt not in final:
                continue
            pos = fits[tgt][0].knots[tk]
            hit = np.flatnonzero(np.all(np.abs(final[tgt].knots - pos) <= 1e-12, axis=1))
            if hit.size:
                links.append((my_knot, ids[tgt], int(hit[0]), rev))
        cands.append(_Candidate(fam, order, "branch", True, links))
    return cands


def _own_stroke(bodies: list, fits: list, si: int, g, side_at: dict) -> int | None:
    """For a fork ``si`` ending at group ``g`` (its member Q's far node): the stroke Q itself belongs to, when
    that stroke passes through ``g`` with side knots there (merge targets on Q and beyond), else None."""
    role = bodies[si]["fork"]
    if g is None or role is None or role["role"] != "fork":
        return None
    for sj, body in enumerate(bodies):
        if sj == si or fits[sj] is None or (body["fork"] or {}).get("role") == "fork":
            continue
        if any(b == role["diverge"] for b, _f in body["chain"]) and side_at.get((g, sj)):
            return sj
    return None


def _merge_reach(opts: SeedOptions) -> float:
    """Distance (mm) from a junction to the extra merge knots of a through member: a little more
    than the tangent length R·tan(θ/2) of a join turning by θ ≤ 90° at radius R (0: no limit)."""
    return 1.2 * opts.root_radius


def _cut_end(s: Spline, cut_len: float) -> Spline:
    """The spline up to arc length ``cut_len`` (mm) from its start, cut at a knot when the cut
    falls within 2 % or :data:`MIN_CUT_SEGMENT` of a segment's end (no sliver segments)."""
    u_cut = float(s.parameters_at_lengths(np.array([cut_len]))[0])
    seg = min(int(u_cut), s.n_segments - 1)
    t = u_cut - seg
    seg_len = float(s.segment_lengths()[seg])
    edge = max(0.02, min(0.49, MIN_CUT_SEGMENT / max(seg_len, 1e-9)))
    if edge < t < 1.0 - edge:
        s = s.split(seg, t)
        keep = seg + 2
    else:
        keep = seg + (1 if t <= 0.5 else 2)
    keep = max(2, min(keep, s.n_knots))
    return Spline(s.knots[:keep], s.angles[:keep], s.d_plus[:keep].copy(), s.d_minus[:keep].copy(), False)


def _bend_to(s: Spline, pos, ang: float, alpha: float, beta: float) -> Spline:
    """``s`` extended by one segment to knot ``pos`` with tangent angle ``ang`` and handles."""
    d_plus = s.d_plus.copy()
    d_plus[-1] = alpha
    return Spline(np.vstack([s.knots, pos]), np.r_[s.angles, math.atan2(math.sin(ang), math.cos(ang))],
                  np.r_[d_plus, beta], np.r_[s.d_minus, beta], False)


def _attach_merges(spline: Spline, merges, opts: SeedOptions):
    """Bend a stroke's end(s) onto a through member's knot (paper Fig. 5). Each merge is
    (end "start"|"end", target stroke, [(target knot, position, angle), ...], junction radius).
    The stroke leaves its centre line ``merge_radius`` junction radii before its end and joins
    a target knot along the target's tangent line.

    Without a radius limit the join goes to the first target (the junction knot) in whichever
    sense turns less, handles 0.38 chord. With one (``opts.root_radius``), every target and sense
    is tried with arc-like handles (:func:`_arc_handles`), leaving the centre line earlier and
    earlier until the bend keeps the radius; the shortest such bend wins. If none does, the end
    is not merged (the stroke ends on its centre line, no link): no kink is ever made.
    Returns the spline and link specs (my knot, target stroke, target knot, reversed)."""
    done = {}
    radius = opts.root_radius
    for end, tgt, targets, r_j in sorted(merges, key=lambda m: m[0] != "end"):
        s = spline if end == "end" else spline.reversed()
        length = s.length()
        base = max(opts.merge_radius * r_j, opts.w)
        if radius <= 0:
            tk, pos, ang = targets[0]
            body = _cut_end(s, max(length - base, 0.5 * length))
            t_end = np.array([math.cos(body.angles[-1]), math.sin(body.angles[-1])])
            rev = float(np.dot(t_end, np.array([math.cos(ang), math.sin(ang)]))) < 0
            hd = max(0.38 * float(np.linalg.norm(pos - body.knots[-1])), 1e-3)
            s = _bend_to(body, pos, ang + math.pi if rev else ang, hd, hd)
        else:
            best = None
            for factor in (1.0, 1.5, 2.0, 3.0, 4.0, 6.0):
                cut = base * factor
                if cut > 0.5 * length:
                    break
                body = _cut_end(s, length - cut)
                p0 = body.knots[-1]
                t0 = np.array([math.cos(body.angles[-1]), math.sin(body.angles[-1])])
                for tk, pos, ang in targets:
                    for rev in (False, True):
                        a_new = ang + math.pi if rev else ang
                        t1 = np.array([math.cos(a_new), math.sin(a_new)])
                        if float(np.dot(pos - p0, t1)) < 0 and float(np.dot(pos - p0, t0)) < 0:
                            continue  # the knot lies behind both tangents: a loop, not a bend
                        al, be, r = _arc_handles(p0, t0, pos, t1)
                        if r < radius:
                            continue
                        bend = _bend_to(body, pos, a_new, al, be)
                        blen = float(bend.segment_lengths()[-1])
                        if best is None or blen < best[0]:
                            best = (blen, bend, tk, rev)
                if best is not None:
                    break
            if best is None:
                continue
            _, s, tk, rev = best
        spline = s if end == "end" else s.reversed()
        # Reversing back turns the start knot's angle by pi, so its orientation flips too.
        done[end] = (tgt, tk, rev if end == "end" else not rev)
    specs = []
    for end, (tgt, tk, rev) in sorted(done.items()):
        specs.append((0 if end == "start" else spline.n_knots - 1, tgt, tk, rev, end))
    return spline, specs
