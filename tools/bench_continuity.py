"""Continuity against issue 19's targets: fiber strands per layer, fiber share, f of the fiber and voids of the
spline planner and the streamline and concentric baselines on each target fixture.

    python tools/bench_continuity.py [--fixtures mbb,mbb025,kirsch,lbracket,mbbbeam] [--jobs 2]
                                     [--planners splines,streamlines,concentric] [--json PATH]

Plans each fixture with the default process (w 0.9 mm, r_min 3 mm unless the row says), every planner with the
plastic gap fill, and prints one Markdown table: per planner the fiber strands per layer (cuts), fiber share
(fiber road length × w / the fiber region), f of the fiber (eq. 5 over the fiber roads), void after gap fill and
the least turning radius of the fiber roads; then the issue's target for the row and whether the spline plan has
fewer fiber strands than the streamlines at an equal or higher fiber share and at most 2× the concentric
baseline's; then the spline plan against the continuity bound (tools/bound_continuity.py, docs/continuity-bound.md):
the bound in strands per layer at the target's fiber share and at the plan's own, the model figure with every
member at the target share, today's fiber ends by place and the share of member fiber within 20° of its member.
The verdict columns appear only when all three planners run. ``--json`` also writes every figure unrounded, with the area the
ordering's connections laid outside the part (the sum over layers of the budget's ``outside.spent``, mm²). Planning a fixture takes 10 s to a minute; the whole table a few minutes.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIX = ROOT / "fixtures"

#: name: (label, part, field or None, r_min override or None, target text)
FIXTURES = {
    "mbb": ("MBB TOO", FIX / "mbb" / "too.npz", None, None, "≤ 9 strands, share ≥ 0.85, f ≥ 0.98"),
    "mbb025": ("MBB TOO, r_min 0.25", FIX / "mbb" / "too.npz", None, 0.25, "≤ 3 strands, share ≥ 0.90, f ≥ 0.98"),
    "kirsch": ("plate with hole, Kirsch field", FIX / "parts" / "plate_hole.stl", FIX / "plate_hole" / "kirsch.csv",
               None, "≤ 25 strands, share ≥ 0.90, f ≥ 0.975"),
    "lbracket": ("L bracket, contour", FIX / "parts" / "l_bracket.stl", "contour", None,
                 "≤ ½ of today, share ≥ 0.85"),
    "mbbbeam": ("MBB beam, contour", FIX / "parts" / "mbb_beam.stl", "contour", None, "≤ ½ of today, share ≥ 0.85"),
}
PLANNERS = ("splines", "streamlines", "concentric")
#: the fiber share each target asks for, at which the continuity bound is taken
TARGET_SHARE = {"mbb": 0.85, "mbb025": 0.90, "kirsch": 0.90, "lbracket": 0.85, "mbbbeam": 0.85}


def measure(part, field, r_min, planner: str, jobs: int, target_share: float | None = None) -> dict:
    import dataclasses

    from cam.pipeline import PlanOptions, load_inputs, plan
    from cam.process import load_process
    from geometry.slicing import SliceOptions

    process = load_process(None)
    if r_min is not None:
        process = dataclasses.replace(process, fiber=dataclasses.replace(process.fiber, min_turning_radius=r_min))
    inputs = load_inputs(str(part), None if field is None else str(field))
    sl = SliceOptions(layer_height=process.process.layer_height, first_layer_height=process.process.first_layer_height)
    t0 = time.perf_counter()
    result = plan(inputs, sl, process, PlanOptions(planner=planner, jobs=jobs))
    seconds = time.perf_counter() - t0
    t = result.totals
    n = max(1, len(result.layers))
    against = None
    if target_share is not None:
        if str(ROOT) not in sys.path:
            sys.path.insert(0, str(ROOT))
        from tools.bound_continuity import BoundOptions, plan_against_bound

        shares = (target_share, round(t.get("fiber_share") or 0.0, 3))
        against = plan_against_bound(result, BoundOptions(road_width=process.process.road_width,
                                                          min_radius=process.fiber.min_turning_radius), shares)
        against["shares"] = shares
    radii = [lp.metrics.get("min_turning_radius_mm") for lp in result.layers if lp.metrics.get("fiber_strands")]
    radii = [r for r in radii if r is not None]
    spent = [((lp.info or {}).get("order") or {}).get("budget") or {} for lp in result.layers]
    outside = sum((b.get("outside") or {}).get("spent") or 0.0 for b in spent)
    return {"connections_outside_mm2": outside, "strands": t.get("fiber_strands", 0) / n, "share": t.get("fiber_share"), "f": t.get("alignment_fiber"),
            "void": t.get("void"), "r": min(radii) if radii else None, "s": seconds,
            "ledger": t.get("cut_ends_by_reason"), "against": against}


def _f(v, fmt):
    return "–" if v is None else fmt.format(v)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fixtures", default=",".join(FIXTURES))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--planners", default=",".join(PLANNERS), help="comma-separated, of " + ", ".join(PLANNERS))
    ap.add_argument("--json", help="write every figure, unrounded, to this file")
    args = ap.parse_args(argv)
    planners = [p.strip() for p in args.planners.split(",") if p.strip()]
    if any(p not in PLANNERS for p in planners):
        ap.error(f"--planners: choose from {', '.join(PLANNERS)}")
    raw: dict = {}
    names = [n.strip() for n in args.fixtures.split(",") if n.strip()]
    head = ("| fixture | planner | fiber strands / layer | fiber share | f of the fiber | void after gap fill "
            "| least fiber radius (mm) | planning time (s) |")
    rows = [head, "|" + "---|" * 8]
    verdicts = ["", "| fixture | target | splines fewer strands than streamlines at ≥ share | splines ≤ 2× concentric "
                "| fiber strand ends of the spline plan, by reason |", "|---|---|---|---|---|"]
    bounds = ["", "| fixture | continuity bound, strands / layer ≥ (at the target share) | the bound at today's share "
              "| model figure: every member at the target share | splines today | today's fiber ends by place "
              "| member fiber within 20° of the member |", "|---|---|---|---|---|---|---|"]
    for name in names:
        label, part, field, r_min, target = FIXTURES[name]
        got = {}
        for planner in planners:
            print(f"{label}: {planner} ...", file=sys.stderr, flush=True)
            m = got[planner] = raw.setdefault(name, {})[planner] = measure(
                part, field, r_min, planner, args.jobs, TARGET_SHARE.get(name) if planner == "splines" else None)
            rows.append(f"| {label} | {planner} | {m['strands']:.1f} | {_f(m['share'], '{:.3f}')} | "
                        f"{_f(m['f'], '{:.4f}')} | {_f(m['void'], '{:.3f}')} | {_f(m['r'], '{:.2f}')} | {m['s']:.1f} |")
        s = got.get("splines")
        a = s["against"] if s is not None else None
        if a is not None:
            share_t, today = a["shares"]
            places = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in a["ends_by_place"].items())
            bounds.append(f"| {label} | {_f(a['bounds'][share_t], '{:.2f}')} ({share_t:.2f}) | "
                          f"{_f(a['bounds'][today], '{:.2f}')} ({today:.3f}) | {_f(a['local'][share_t], '{:.2f}')} | "
                          f"{s['strands']:.1f} | {places} | {_f(a['aligned_share'], '{:.3f}')} |")
        if set(got) != set(PLANNERS):
            continue
        st, c = got["streamlines"], got["concentric"]
        fewer = s["strands"] < st["strands"] and (s["share"] or 0) >= (st["share"] or 0)
        within = s["strands"] <= 2 * c["strands"]
        ledger = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in (s["ledger"] or {}).items() if v) or "–"
        verdicts.append(f"| {label} | {target} | {'yes' if fewer else 'no'} | {'yes' if within else 'no'} | {ledger} |")
    print("\n".join(rows + (verdicts if len(verdicts) > 3 else []) + (bounds if len(bounds) > 3 else [])))
    if args.json:
        import json

        Path(args.json).write_text(json.dumps(raw, indent=1, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
