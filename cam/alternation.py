"""Which seeding configuration each layer gets, and where its seams go.

The paper's print showed delayed fiber starts lining up into a seam and gaps
where truss families converge; it proposes alternating qualitatively
different configurations and start points between layers. A pattern names
the configuration per layer; closed strands' starts rotate by the golden
ratio of their length per layer, so no two nearby layers share a seam.
"""

from __future__ import annotations

from dataclasses import dataclass

from geometry.errors import InputError

#: Start-point rotation per layer, as a fraction of a closed strand's length:
#: the golden ratio's fractional part spreads any number of layers evenly.
GOLDEN_FRACTION = 0.6180339887498949


#: The default pattern: the ``loops`` and ``field`` configurations, whose roads end in different places
#: (around the holes' junctions, where the field leaves the slice). On the MBB (7 layers) it stacks 0.21
#: of the fiber seams and 0.35 of the gaps of plain ``A`` (``AB``, branches and loops: 0.38 and 0.53) at
#: the same alignment f (0.975).
DEFAULT_PATTERN = "loops,field"


@dataclass(frozen=True)
class AlternationOptions:
    """How layers alternate.

    Attributes:
        pattern: ``"A"`` (every layer the first configuration), ``"AB"``,
            ``"ABC"``… (letters index the seeder's configurations in order), or
            an explicit comma-separated list of configuration names, cycled;
            default :data:`DEFAULT_PATTERN`.
        rotate_seams: rotate closed strands' starts by
            :data:`GOLDEN_FRACTION` of their length per layer.
    """

    pattern: str = DEFAULT_PATTERN
    rotate_seams: bool = True


def layer_configurations(n_layers: int, pattern: str, available: tuple[str, ...] | list[str]) -> list[str]:
    """The configuration name of each of ``n_layers`` layers under ``pattern``.

    Raises:
        InputError: an empty pattern, a letter beyond the available
            configurations, or an unknown name.
    """
    available = list(available)
    text = pattern.strip()
    if not text:
        raise InputError(None, "--alternate: empty pattern")
    if "," in text or text in available:
        names = [p.strip() for p in text.split(",") if p.strip()]
        unknown = [n for n in names if n not in available]
        if unknown:
            raise InputError(None, f"--alternate: unknown configuration(s) {', '.join(unknown)}; "
                             f"the seeder offers {', '.join(available)}")
    else:
        if not text.isalpha() or not text.isupper():
            raise InputError(None, f"--alternate: {pattern!r} is neither letters (A, AB, ABC…) nor a list of "
                             f"configuration names ({', '.join(available)})")
        idx = [ord(c) - ord("A") for c in text]
        if max(idx) >= len(available):
            raise InputError(None, f"--alternate {pattern}: the seeder offers {len(available)} configuration(s) "
                             f"({', '.join(available)}), so letters A–{chr(ord('A') + len(available) - 1)}")
        names = [available[i] for i in idx]
    return [names[i % len(names)] for i in range(n_layers)]


# --------------------------------------------------------------------------- half-spacing phase shift

#: Shift of a phase-shifted layer's offsets, as a fraction of the road width: half a spacing puts
#: every road of the shifted layer over a seam between two roads of the layer below.
PHASE_FRACTION = 0.5


#: Radii of curvature beyond this (mm) count as straight when comparing shift directions.
_STRAIGHT_RADIUS = 1e6


def layer_phase(layer_index: int, enabled: bool) -> int:
    """0 for an unshifted layer, 1 for a phase-shifted one (odd layers when ``enabled``)."""
    return int(layer_index) % 2 if enabled else 0


def _tightest_radius(family, distance: float) -> float:
    """Smallest radius of curvature (mm) over a family's listed roads after moving its root by ``distance``."""
    from geometry.families import offset_spline

    root = offset_spline(family.root, distance)
    r = min(offset_spline(root, family.distance(k)).min_radius(16) for k in family.offsets)
    # Rounding leaves straight roads a huge finite radius; they must compare equal, as straight.
    return min(r, _STRAIGHT_RADIUS)


def shift_signs(family_set, road_width: float = 1.0, fraction: float = PHASE_FRACTION) -> tuple[dict[str, int], int]:
    """The side each family's root moves to under a phase shift, consistent across shared knots.

    Two linked knots share one position and tangent line, so their left normals agree when the
    families travel the same way through the knot and are opposite when the link is reversed. Every
    linked pair of families must therefore move with equal signs (plain link) or opposite signs
    (reversed link) for the shared knot to move as one: a two-colouring of the link graph, found
    breadth first over families and links in set order. That leaves one free choice per connected
    group of families, the direction of the whole group: it goes the way whose tightest road (the
    smallest radius of curvature over every listed offset of the group's families, after the
    shift) is the larger, because moving rings towards their centre of curvature can push a road
    below the fiber's minimum turning radius; on a tie (straight roads) the group's first family
    moves to its left.

    Args:
        family_set: a :class:`~geometry.families.FamilySet`.
        road_width, fraction: the shift is ``fraction · road_width`` mm (used to compare the two
            directions).

    Returns:
        ({family id: +1 (left of its root's travel) or -1 (right)}, number of links whose
        orientation contradicts an earlier one — an odd cycle of reversed links; those knots are
        made consistent by :meth:`geometry.families.FamilySet.synchronize` afterwards).
    """
    ids = [f.id for f in family_set.families]
    adj: dict[str, list[tuple[str, int]]] = {fid: [] for fid in ids}
    for lk in family_set.links:
        rel = -1 if lk.reversed else 1
        adj[lk.a[0]].append((lk.b[0], rel))
        adj[lk.b[0]].append((lk.a[0], rel))
    signs: dict[str, int] = {}
    conflicts = 0
    d = float(fraction) * float(road_width)
    for f in family_set.families:
        if f.id in signs:
            continue
        signs[f.id] = 1
        group, queue = [f.id], [f.id]
        while queue:
            cur = queue.pop(0)
            for other, rel in adj[cur]:
                want = signs[cur] * rel
                if other not in signs:
                    signs[other] = want
                    group.append(other)
                    queue.append(other)
                elif signs[other] != want:
                    conflicts += 1
        members = [family_set.family(fid) for fid in group]
        left = min(_tightest_radius(m, signs[m.id] * d) for m in members)
        right = min(_tightest_radius(m, -signs[m.id] * d) for m in members)
        if right > left * (1 + 1e-9):
            for fid in group:
                signs[fid] = -signs[fid]
    # Each contradicting link was seen from both of its ends.
    return signs, conflicts // 2


def phase_shift_families(family_set, layer_index: int, road_width: float, fraction: float = PHASE_FRACTION):
    """A layer's seeded families with every offset moved by ``fraction · road_width`` on odd layers.

    Offsets are integer multiples of the spacing from their root (:class:`geometry.families.Family`
    has no half-integer indices), so the shift moves the root instead: each root is replaced by its
    Tiller–Hansen offset at ``± fraction · road_width`` mm (:func:`geometry.families.offset_spline`),
    and the offset indices are kept. Because a Tiller–Hansen offset keeps the knot tangents and the
    control-polygon leg directions, offsetting the shifted root by ``k·w`` is the same construction
    as offsetting the original root by ``(k ± fraction)·w``: every road of the family moves by the
    same half spacing. The sign per family comes from :func:`shift_signs` (linked knots move to the
    same point; each linked group moves the way that keeps its tightest road loosest); the set is then :meth:`~geometry.families.FamilySet.synchronize`-d so shared
    knots, tangents and shared segments' handles stay bit-identical.

    The kept spans (``tags["spans"]``, root parameters) are kept as they are: the shifted root has
    the same parameterisation. Roads on one side of each family move ``fraction · w`` nearer to
    whatever bounds them (the fitter's stay-inside term pushes back), and the other side gains the
    same gap; this is the price of staggering the gaps between layers, and the study measures it.

    Args:
        family_set: the seeded :class:`~geometry.families.FamilySet` of one slice and configuration.
        layer_index: the layer's index; even layers are returned unshifted.
        road_width: w, mm.
        fraction: of w; 0.5 (half a spacing) by default.

    Returns:
        A new FamilySet (the input is not modified); a shifted one carries ``tags["phase"] =
        fraction`` and per family ``tags["phase_shift_mm"]`` (signed, + to the left of its root).
    """
    from geometry.families import FamilySet, offset_spline

    out = family_set.copy()
    if layer_phase(layer_index, True) == 0 or fraction == 0.0:
        return out
    signs, conflicts = shift_signs(family_set, road_width, fraction)
    fams = []
    for f in out.families:
        d = signs[f.id] * float(fraction) * float(road_width)
        g = f.with_root(offset_spline(f.root, d))
        g.tags["phase_shift_mm"] = d
        fams.append(g)
    shifted = FamilySet(fams, list(out.links), dict(out.tags) | {"phase": float(fraction)})
    if conflicts:
        shifted.tags["phase_conflicts"] = conflicts
    return shifted.synchronize()
