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


@dataclass(frozen=True)
class AlternationOptions:
    """How layers alternate.

    Attributes:
        pattern: ``"A"`` (every layer the first configuration), ``"AB"``,
            ``"ABC"``… (letters index the seeder's configurations in order), or
            an explicit comma-separated list of configuration names, cycled.
        rotate_seams: rotate closed strands' starts by
            :data:`GOLDEN_FRACTION` of their length per layer.
    """

    pattern: str = "AB"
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
