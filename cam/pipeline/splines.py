"""The spline planner: seed, phase-shift, fit and order each layer's families, reusing work for repeated slices
and configurations.
"""

from __future__ import annotations

import time

from cam.pipeline.fallback import _Fallback
from cam.pipeline.model import Plan, _grouped_warnings
from cam.pipeline.options import NO_FIELD_MESSAGE, PlanOptions
from cam.pipeline.progress import _map, _ticker
from geometry.errors import InputError


def _seed_job(args):
    from cam.seeding import seed_layer

    polygon, field, seed_options, configurations = args
    t0 = time.perf_counter()
    if polygon.is_empty:  # an empty slice, or a layer all floor, roof or plastic region (cam.regions): no fiber
        from geometry.families import FamilySet

        return {c: FamilySet([], [], {}) for c in configurations}, [], time.perf_counter() - t0
    result = seed_layer(polygon, field, seed_options, quality=False, configurations=configurations)
    return result.configurations, result.warnings, time.perf_counter() - t0



def _order_job(args):
    from cam.joining import join_strands
    from cam.ordering import OrderingOptions, order_layer

    fitted, polygon, r_min, strategy, kind, policy, field, budget, join_options = args
    t0 = time.perf_counter()
    # The layer's field prices each connection's misalignment exactly (against the alignment budget).
    strands, rep = order_layer(fitted, strategy, OrderingOptions(r_min=r_min, boundary=polygon, kind=kind,
                                                                 turn_policy=policy,
                                                                 field=field, budget_alignment=budget))
    rep = rep.to_dict()
    if join_options is not None:  # fiber only: plastic roads have no cuts to save
        strands, rep["joining"] = join_strands(strands, polygon, field, join_options)
    return strands, rep, time.perf_counter() - t0



def _shifted(family_set, phase: int, road_width: float, seed_opts, polygon):
    """The seeded set moved by the half-spacing phase (odd phase), its spans re-cut to the slice (the side
    moving out is cut back ``seed_opts.margin`` inside; the side that gained room gets one more road where
    it fits) and then to r_min (the shift tightens the inner offsets of every bend; the added roads are
    checked too)."""
    from cam.alternation import phase_shift_families, trim_spans_to_slice
    from cam.seeding import trim_spans_to_radius

    if not phase:
        return family_set
    moved = phase_shift_families(family_set, phase, road_width)
    moved = trim_spans_to_slice(moved, polygon, road_width, seed_opts.margin, seed_opts.piece_min,
                                add_offsets=True, clearance=(1.0 - seed_opts.overlap_tolerance) * road_width)
    return trim_spans_to_radius(moved, seed_opts)



def run_splines(plan: Plan, process, options: PlanOptions, progress=None) -> None:
    """Seed, fit and order every layer in place (the spline planner), then link layers.

    Distinct slices are seeded once; each (slice, configuration, phase) triple is
    fitted and ordered once and reused by every layer that has it. Where fiber cannot be laid the
    layer falls back (:class:`_Fallback`), recorded in ``LayerPlan.fallbacks``.
    """
    from cam.alternation import AUTO, GOLDEN_FRACTION, PHASE_FRACTION, layer_configurations, layer_phase
    from cam.fitting import FitOptions, fit_layers
    from cam.ordering import link_layers, rotate_starts
    from cam.seeding import CONFIGURATIONS, NARROW_PART, SeedOptions
    from cam.strands import FIBER, PLASTIC

    if plan.inputs.field is None:
        raise InputError(plan.inputs.part.source, NO_FIELD_MESSAGE)
    field = plan.inputs.field
    w = process.process.road_width
    r_min = process.fiber.min_turning_radius
    layers = [lp.layer for lp in plan.layers]
    n = len(layers)
    phases = [layer_phase(i, options.phase_shift) for i in range(n)]
    fallback = _Fallback(plan, CONFIGURATIONS)
    seed_opts = SeedOptions(road_width=w, min_radius=r_min if process.fiber.enabled else 0.0)
    # No reachable-radius search: a family that breaks r_min prints plastic whatever radius it could reach
    # alone, and the search (a second optimisation per such family) took from seconds to over a minute each
    # (most of the 8.5 minutes a 750-layer block spent before failing, issue #18); `fiberslice fit` keeps it.
    fit_opts = FitOptions(min_radius=r_min if process.fiber.enabled else 0.0, reachable_radius=False)
    kind = FIBER if process.fiber.enabled else PLASTIC
    from cam.joining import JoinOptions

    # joining after ordering (fiber only: plastic roads have no cuts to save)
    join_options = None if kind != FIBER else JoinOptions(
        cut_cost=options.cut_cost, r_min=r_min, road_width=w,
        min_fiber_length=max(process.fiber.dead_length, process.fiber.min_strand_length))
    # What each stage has done, per distinct slice or (slice, configuration, phase) key: `--alternate auto`
    # runs the stages on every configuration of a few slices first, and the plan reuses what it chose.
    seeds: dict = {}
    fits: dict = {}
    by_key: dict = {}
    ordered_as: dict = {}  # (slice, cam.pipeline.dedup.ordering_key) -> (the key ordered for it, its set)
    tickers: dict = {}

    def ticker(stage: str, total: int, what: str = "slices"):
        """The stage's progress counter, one per stage however many times it runs (``auto`` runs it twice)."""
        if stage not in tickers:
            tickers[stage] = _ticker(progress, stage, total, what)
        elif tickers[stage] is not None:
            tickers[stage].more(total)
        return tickers[stage]

    def seed(needed: dict) -> None:
        """Seed each slice of ``needed`` (slice -> configurations) not seeded yet."""
        todo = [i for i in sorted(needed) if i not in seeds]
        t0 = time.perf_counter()
        tick = ticker("seed", len(todo))
        on_seed = None if tick is None else (lambda j, res: tick(todo[j], n, ", ".join(
            f"{k} {len(v.families)} families" for k, v in res[0].items())))
        seeds.update(zip(todo, _map(_seed_job, [(layers[i].polygon, field.for_z(layers[i].z), seed_opts, needed[i])
                                                for i in todo], options.workers, on_seed)))
        plan.timings["seed"] = plan.timings.get("seed", 0.0) + time.perf_counter() - t0

    def fit(idx: list[tuple], tick):
        """fit_layers of the keys ``idx``, announcing each fit as it finishes."""
        announce = None if tick is None else (lambda j, rep: tick(idx[j][0], n, (
            f"{idx[j][1]}{' shifted' if idx[j][2] else ''}: f {rep.f_before:.4f} -> {rep.f_after:.4f}, "
            f"{rep.iterations} evaluations, {rep.seconds:.2f} s" + ("" if rep.constraint_satisfied else
                                                                    ", breaks r_min"))))
        out = fit_layers([(_shifted(seeds[s][0][c], ph, w, seed_opts, layers[s].polygon), layers[s].polygon)
                          for s, c, ph in idx], [field.for_z(layers[s].z) for s, _, _ in idx], fit_opts,
                         jobs=options.workers, on_layer=announce)
        for _, rep in out:  # the report names the layer a fit was warm-started from, not its place in idx
            if rep.warm_started_from is not None:
                rep.warm_started_from = idx[rep.warm_started_from][0]
        return out

    def fit_new(keys: list[tuple]):
        """Fit the keys not fitted yet; returns the stage's ticker (the fallback's refits count on it)."""
        todo = [k for k in keys if k not in fits]
        t0 = time.perf_counter()
        tick = ticker("fit", len(todo), "fits")
        for shifted in (False, True):  # unshifted first: the order fit_layers' warm-start chains were built in
            idx = [k for k in todo if bool(k[2]) == shifted]
            if idx:
                fits.update(zip(idx, fit(idx, tick)))
        plan.timings["fit"] = plan.timings.get("fit", 0.0) + time.perf_counter() - t0
        return tick

    def order(keys: list[tuple], resolved: dict) -> None:
        """Order each fitted set of ``keys`` not ordered yet (a key with no family: no strands)."""
        import copy

        from cam.pipeline.dedup import ordering_key, renamed

        wanted = [k for k in keys if k not in by_key and k in resolved and resolved[k][0].families]
        t0 = time.perf_counter()
        # a slice's configurations that seeded the same families under other ids are ordered once (cam.pipeline.dedup)
        content = {k: (k[0], ordering_key(resolved[k][0])) for k in wanted}
        todo = [k for k in wanted if ordered_as.setdefault(content[k], (k, resolved[k][0]))[0] == k]
        tick = ticker("order", len(todo), "sets")
        on_order = None if tick is None else (lambda j, res: tick(todo[j][0], n, f"{todo[j][1]}: "
                                                                                 f"{len(res[0])} strand(s)"))
        by_key.update(zip(todo, _map(_order_job, [(resolved[k][0], layers[k[0]].polygon, r_min, options.ordering,
                                                   kind, options.turn_policy, field.for_z(layers[k[0]].z),
                                                   options.alignment_budget, join_options) for k in todo],
                                     options.workers, on_order)))
        for k in wanted:
            c, ordered = ordered_as[content[k]]
            if c != k:
                strands, rep, _ = by_key[c]
                by_key[k] = (renamed(strands, ordered, resolved[k][0]), copy.deepcopy(rep), 0.0)
        plan.timings["order"] = plan.timings.get("order", 0.0) + time.perf_counter() - t0

    if options.alternate == AUTO:
        # Plan every configuration of the slices most layers print, score it, and alternate the best
        # pattern that staggers seams (cam.alternation_auto); the plan below reuses those seeds, fits, orders.
        from cam.pipeline.auto import choose_pattern

        pattern, plan.alternation = choose_pattern(plan, process, options, seeds, seed, fit_new, fits, order,
                                                   by_key, progress)
    else:
        pattern = options.alternate
    configs = layer_configurations(n, pattern, CONFIGURATIONS)

    # Seed each distinct slice once, each only in the configurations its layers print.
    distinct = sorted(set(plan.same_as))
    seed({i: tuple(c for c in CONFIGURATIONS if any(plan.same_as[j] == i and configs[j] == c for j in range(n)))
          for i in distinct})
    configs = fallback.seeded(seeds, configs, phases)
    plan.warnings.extend(_grouped_warnings([(i, msg) for i in distinct for msg in seeds[i][1]
                                            # those parts are fallbacks, warned once (record_plastic_regions)
                                            if NARROW_PART not in msg]))
    plan.stages_run.append("seed")

    # Fit each (slice, configuration, phase) once; fit_layers reuses identical keys, warm-starts similar ones.
    # A shifted layer (phase 1) fits the seeded set with its offsets moved by w/2. A key whose configuration
    # seeded no family (no configuration of its slice did) has nothing to fit: no fiber.
    all_keys = sorted({(plan.same_as[i], configs[i], phases[i]) for i in range(n)})
    keys = [k for k in all_keys if seeds[k[0]][0][k[1]].families]
    tick = fit_new(keys)
    t0 = time.perf_counter()

    def refit(more: list[tuple]):
        todo = [k for k in more if k not in fits]  # `auto` may have fitted some already
        if tick is not None:
            tick.more(len(todo))
        if todo:
            fits.update(zip(todo, fit(todo, tick)))
        return [fits[k] for k in more]

    # only the keys the layers print: configurations scored by `auto` and not chosen are no fallback
    resolved, configs, phases = fallback.fitted({k: fits[k] for k in keys}, refit, configs, phases, w)
    plan.timings["fit"] = plan.timings.get("fit", 0.0) + time.perf_counter() - t0
    plan.stages_run.append("fit")

    order(sorted({(plan.same_as[i], configs[i], phases[i]) for i in range(n)}), resolved)
    plan.stages_run.append("order")

    strand_layers = []
    for i, lp in enumerate(plan.layers):
        key = (plan.same_as[i], configs[i], phases[i])
        fitted, fit_rep, unshifted, dropped = resolved.get(key, (None, None, False, []))
        strands, order_rep, order_s = by_key.get(key, ([], {}, 0.0))
        first_use = next(j for j in range(n) if (plan.same_as[j], configs[j], phases[j]) == key)
        if options.rotate_seams:
            strands = rotate_starts(strands, i, GOLDEN_FRACTION)
        strand_layers.append(strands)
        lp.reused_from = None if first_use == i else first_use
        fit_info = None if fit_rep is None else {k: v for k, v in fit_rep.to_dict().items() if k != "families"}
        if fit_info is not None and dropped:
            fit_info["dropped_families"] = list(dropped)
        lp.info = {"name": "splines", "configuration": configs[i],
                   "phase_shift": 0.0 if unshifted else phases[i] * PHASE_FRACTION,
                   "fit": fit_info, "order": order_rep}
        lp.timings = {} if first_use != i else {"fit": 0.0 if fit_rep is None else fit_rep.seconds, "order": order_s}
        lp.fallbacks = [dict(e) for e in fallback.entries[i]]
    allow = process.machine.allow_layer_continuation and process.fiber.enabled
    linked, cont = link_layers(strand_layers, r_min, [l.height for l in layers], enabled=allow)
    for lp, strands in zip(plan.layers, linked):
        lp.strands = strands
    plan.continuation = {"enabled": allow, "continuations": cont.continuations, "cuts_per_layer": cont.cuts_per_layer,
                         "cuts": cont.cuts_total}
