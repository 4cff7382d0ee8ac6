"""``--alternate auto``: which configurations a part alternates, chosen from their plans (issue #19).

Each configuration of a few of the part's slices is planned (seed, fit, order: the spline planner's own
stages, :func:`cam.pipeline.auto.choose_pattern`) and scored here from its ordered strands; the chosen
pattern is the best-scoring single configuration or pair whose seams still stagger between layers.
Everything here is plain functions over plain data: strands, areas (mm²) and fields in, dicts out.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class AutoOptions:
    """The score of a configuration and what a pattern must keep to be chosen.

    A configuration scores its fiber cover − ``cut_price`` × its fiber strands per layer; a pattern (one
    configuration repeated, or a pair) its configurations' mean fiber cover − ``cut_price`` × its cuts per
    layer as printed (layer continuation saves some). The fiber cover is the fraction of the fiber region
    the fiber roads cover (:func:`cam.metrics.coverage`): the fiber share (fiber length × w / area) less
    the overlap, which it counts twice (on a small ring the share reached 1.06; overlapping fiber is
    over-extrusion, not more fiber carrying load). A pattern is chosen when each of its configurations
    fits within r_min, keeps its fiber's alignment f at most ``alignment_slack`` below the best
    configuration's, and its seams stagger (:func:`staggers`); :func:`choose` says what is given up first.

    Attributes:
        cut_price: fiber cover (fraction of the fiber region under fiber) one cut per layer costs. Trades
            fiber laid against cuts: at 0.005 ten more cuts per layer must buy 5 % more of the region in fiber.
            None (the default): the plan's ``--cut-cost`` (mm of fiber one cut is worth) × w over the scored
            slices' mean fiber-region area, so joining and alternation price a cut alike.
        alignment_slack: f (eq. 5) a candidate's fiber may fall below the best configuration's. Trades
            alignment against fiber and cuts: the score never buys fiber with more than this much f (on the
            MBB the three configurations' f spread over 0.009: 0.01 lets each stand on its fiber and cuts).
        max_stacked_seams: fraction of a layer's fiber seams that may sit on seams of the layer below
            (within 2 w, :func:`cam.metrics.stacked_seams`). Trades seam stagger against fiber: identical
            layers score 1.0; at 0.5 at least half of each layer's seams move off those below.
        seam_allowance: stacked seams per layer accepted whatever the fraction. Trades a ring's one strand
            against alternating for its own sake: 2 are the two ends of the one open strand a layer of a
            ring prints (a single seam point; ``loops,field`` stacks them too).
        slices: how many distinct slices are scored, those most layers print; the rest follow the choice.
            Trades planning time against a choice that sees every slice of the part.
    """

    cut_price: float | None = None
    alignment_slack: float = 0.01
    max_stacked_seams: float = 0.5
    seam_allowance: float = 2.0
    slices: int = 3


def printed_fiber(strands, shortest: float) -> list:
    """The fiber strands of ``strands`` long enough to carry fiber (``shortest`` mm, ``fiber.shortest_strand``):
    what the short-strand policy leaves fiber (:func:`cam.pipeline.apply_short_strand_policy`); a run
    chained into the next layer is counted on its own, so this may count a chained short piece as plastic."""
    from cam.strands import FIBER

    return [s for s in strands if s.kind == FIBER and s.length >= shortest]


def _seams(fiber) -> int:
    """Seam points of a layer's fiber strands (:func:`cam.metrics.stacked_seams`): 2 per open strand, 1 per closed."""
    return sum(1 if s.closed else 2 for s in fiber if len(s.points))


def configuration_score(samples: list[dict], config: str, shortest: float, road_width: float,
                        options: AutoOptions) -> dict:
    """One configuration's score over the scored slices.

    Args:
        samples: per scored slice ``{"weight": layers printing it, "polygon": its fiber region (shapely,
            mm), "area": that region's area mm², "field": its orientation field, "strands": {configuration: ordered strands, or None}, "why":
            {configuration: why there are none}}``.
        config: the configuration's name.
        shortest: mm, the shortest run that carries fiber.
        road_width: w, mm.

    Returns:
        ``{"feasible", "fiber_strands" (per layer), "fiber_share", "fiber_cover", "alignment" (f of the fiber),
        "score"}``,
        layer-weighted over the slices; an infeasible one has ``"why"`` instead of figures.
    """
    from cam.metrics import alignment, coverage

    missing = [s["why"][config] for s in samples if s["strands"].get(config) is None]
    if missing:
        return {"feasible": False, "why": missing[0]}
    weight = area = fiber_mm = covered = n = f_sum = f_len = 0.0
    for s in samples:
        fiber = printed_fiber(s["strands"][config], shortest)
        length = sum(x.length for x in fiber)
        weight += s["weight"]
        area += s["weight"] * s["area"]
        fiber_mm += s["weight"] * length
        n += s["weight"] * len(fiber)
        if length > 0:
            covered += s["weight"] * s["area"] * coverage(fiber, s["polygon"], road_width)["covered"]
            f_sum += s["weight"] * length * alignment(fiber, s["field"])
            f_len += s["weight"] * length
    share = fiber_mm * road_width / area if area > 0 else 0.0
    cover = covered / area if area > 0 else 0.0
    strands = n / weight if weight else 0.0
    f = f_sum / f_len if f_len else math.nan
    return {"feasible": True, "fiber_strands": round(strands, 3), "fiber_share": round(share, 5),
            "fiber_cover": round(cover, 5), "alignment": None if math.isnan(f) else round(f, 5),
            "score": round(cover - options.cut_price * strands, 5)}


def pattern_layers(pattern: list[str], samples: list[dict], shortest: float, road_width: float, rotate: bool,
                   r_min: float = 0.0, continuation: bool = False) -> dict:
    """A pattern's cuts and stacked seams over three layers of each scored slice, as the plan prints them.

    Layer i prints ``pattern[i % len(pattern)]``, its closed strands' starts rotated as the plan rotates them
    (``rotate``: :data:`cam.alternation.GOLDEN_FRACTION` per layer), and with ``continuation`` each layer's last
    strand carries on into the next where :func:`cam.ordering.link_layers` allows (``r_min`` mm, the slice's
    ``"height"`` mm); the fiber is then what the short-strand rule leaves (:func:`printed_fiber`). Layers 0 → 1
    → 2 give two layer changes: a repeated configuration and a pair are measured alike. The half-spacing
    phase shift is left out (it only moves roads by w/2, within the 2 w a stacked seam allows).

    Returns:
        ``{"cuts_per_layer": fiber strands ending in a cut per layer (layers 0, 1), "stacked_seams": fraction
        of an upper layer's fiber seams within 2 w of one below (mean of the two changes), "stacked_per_layer":
        how many seams that is}``, layer-weighted over the slices.
    """
    from cam.alternation import GOLDEN_FRACTION
    from cam.metrics import stacked_seams
    from cam.ordering import link_layers, rotate_starts

    frac = count = cuts = weight = 0.0
    for s in samples:
        raw = [s["strands"][pattern[i % len(pattern)]] for i in range(3)]
        raw = [rotate_starts(x, i, GOLDEN_FRACTION) if rotate else x for i, x in enumerate(raw)]
        linked, _ = link_layers(raw, r_min, s.get("height", 0.25), enabled=continuation)
        fiber = [printed_fiber(x, shortest) for x in linked]
        for i in range(2):
            x = stacked_seams(fiber[i], fiber[i + 1], road_width)
            frac += s["weight"] * x / 2
            count += s["weight"] * x * _seams(fiber[i + 1]) / 2
            cuts += s["weight"] * sum(not f.continues_to_next_layer for f in fiber[i]) / 2
        weight += s["weight"]
    if not weight:
        return {"cuts_per_layer": 0.0, "stacked_seams": 0.0, "stacked_per_layer": 0.0}
    return {"cuts_per_layer": round(cuts / weight, 3), "stacked_seams": round(frac / weight, 4),
            "stacked_per_layer": round(count / weight, 3)}


def staggers(stacking: dict, options: AutoOptions) -> bool:
    """Whether a pattern's seams stagger: at most ``max_stacked_seams`` of a layer's seams on those below, or
    at most ``seam_allowance`` stacked seams per layer."""
    return (stacking["stacked_seams"] <= options.max_stacked_seams + 1e-9
            or stacking["stacked_per_layer"] <= options.seam_allowance + 1e-9)


def choose(samples: list[dict], configurations, shortest: float, road_width: float, rotate: bool,
           options: AutoOptions, fallback: str, r_min: float = 0.0, continuation: bool = False) -> tuple[str, dict]:
    """The pattern ``auto`` prints, and the report's record of why.

    Candidates are every configuration that fits alone and every pair of them (the better-scoring first, so it
    gets the first and, on an odd layer count, the extra layer). A pattern scores the mean fiber cover of its
    configurations less ``cut_price`` per cut per layer, its cuts counted over its layers as printed
    (:func:`pattern_layers`: a layer that carries on into the next saves one). The chosen pattern is, in this
    order of what is given up first: the best-scoring one that staggers seams and keeps f (each of its
    configurations within ``alignment_slack`` of the best configuration's f); else the best-scoring one that
    staggers seams (f is given up before stagger: the alternation exists for it); else, when nothing staggers,
    ``fallback`` (the fixed pair, as planned without ``auto``: nothing is given up for a stagger no pattern
    reaches) or, if one of its configurations does not fit, the pattern that stacks fewest seams per layer;
    ``fallback`` too when no configuration fits.

    Returns:
        (pattern for :func:`cam.alternation.layer_configurations`, ``{"mode": "auto", "chosen": [names],
        "scores": {configuration: configuration_score}, "patterns": {pattern: figures}, "weights": the options,
        "reason": one sentence}``).
    """
    scores = {c: configuration_score(samples, c, shortest, road_width, options) for c in configurations}
    ok = [c for c in configurations if scores[c]["feasible"] and scores[c]["alignment"] is not None]
    best_f = max((scores[c]["alignment"] for c in ok), default=None)
    for c in ok:
        scores[c]["keeps_alignment"] = scores[c]["alignment"] >= best_f - options.alignment_slack - 1e-12
    ranked = sorted(ok, key=lambda c: -scores[c]["score"])  # stable: configuration order on ties
    candidates = [[c] for c in ranked] + [[a, b] for i, a in enumerate(ranked) for b in ranked[i + 1:]]

    def figures(cand: list[str]) -> dict:
        fig = pattern_layers(cand, samples, shortest, road_width, rotate, r_min, continuation)
        cover = sum(scores[c]["fiber_cover"] for c in cand) / len(cand)
        return {"score": round(cover - options.cut_price * fig["cuts_per_layer"], 5), "fiber_cover": round(cover, 5),
                **fig, "staggers": staggers(fig, options),
                "keeps_alignment": all(scores[c]["keeps_alignment"] for c in cand)}

    patterns = {",".join(cand): figures(cand) for cand in candidates}
    record = {"mode": "auto", "slices": [s["layer"] for s in samples], "scores": scores, "patterns": patterns,
              "weights": asdict(options)}
    if not patterns:
        return fallback, record | {"chosen": fallback.split(","),
                                   "reason": f"no configuration fits within r_min with fiber; printed {fallback}"}
    best = lambda names: max(names, key=lambda p: patterns[p]["score"])  # noqa: E731 - first of equals: singles
    tiers = [([p for p, v in patterns.items() if v["staggers"] and v["keeps_alignment"]], ""),
             ([p for p, v in patterns.items() if v["staggers"]],
              f"; no pattern that staggers seams keeps f within {options.alignment_slack:g} of the best "
              f"configuration's ({best_f:.4f})"),
             (list(patterns), "")]
    for names, caveat in tiers:
        if names:
            break
    fixed = next((q for q in patterns if sorted(q.split(",")) == sorted(fallback.split(","))), None)
    if names is tiers[2][0] and fixed is not None:
        chosen, caveat = fallback, f"; no pattern staggers seams: printed the fixed pair {fallback}"
        if fallback not in patterns:  # the same pair, the other configuration first
            patterns[fallback] = figures(fallback.split(","))
    elif names is tiers[2][0]:
        low = min(patterns[p]["stacked_per_layer"] for p in names)
        chosen = best([p for p in names if patterns[p]["stacked_per_layer"] <= low + 1e-9])
        caveat = "; no pattern staggers seams: the one that stacks fewest"
    else:
        chosen = best(names)
    p = patterns[chosen]
    f = [scores[c]["alignment"] for c in chosen.split(",")]
    # the next best of the same tier (none when nothing staggers: the scores did not choose)
    runner = None if names is tiers[2][0] else max((q for q in names if q != chosen),
                                                   key=lambda q: patterns[q]["score"], default=None)
    reason = (f"{chosen}{' repeated' if ',' not in chosen else ''} scores {p['score']:.4f} (fiber cover "
              f"{p['fiber_cover']:.3f} less {options.cut_price:g} per cut, {p['cuts_per_layer']:.1f} cuts/layer; "
              f"f {'/'.join(f'{x:.4f}' for x in f)}) with {p['stacked_seams']:.2f} of its seams stacked "
              f"({p['stacked_per_layer']:.1f}/layer)"
              + (f"; next best {runner} {patterns[runner]['score']:.4f}" if runner else "") + caveat)
    return chosen, record | {"chosen": chosen.split(","), "reason": reason}
