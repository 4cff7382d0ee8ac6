"""Family sets equal up to their names, ordered once.

Two configurations of one slice can seed the very same families under other ids (on the plate with a hole the
``branches`` configuration finds no branch and falls back to the field fill, as ``field`` does). Ordering
(:mod:`cam.ordering`) and joining (:mod:`cam.joining`) read the families by their place in the set, never by
their id (graph nodes are keyed by family index), and of the tags only the kept pieces (``spans``), so such
sets give the same strands; only each
strand's ``source`` names the families. :func:`ordering_key` finds such sets, :func:`renamed` carries one
set's strands over to the other's names.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import replace


def ordering_key(family_set) -> str:
    """A hex key equal for family sets that differ only in their families' ids and in tags other than
    ``spans``: the set's JSON (:func:`geometry.family_file.familyset_content`, full float precision) with
    every id replaced by the family's index in the set."""
    from geometry.family_file import familyset_content

    # the pieces of each offset the ordering prints (cam.ordering.graph.offset_pieces) are in the spans tag
    d = familyset_content(family_set, keep_tags=("spans",), by_position=True)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()


def renamed(strands: list, source_set, target_set) -> list:
    """``strands`` ordered from ``source_set`` with the family ids in their ``source`` changed to those of
    ``target_set`` (family i of one is family i of the other); the strands are copies, points shared."""
    names = {a.id: b.id for a, b in zip(source_set.families, target_set.families) if a.id != b.id}
    if not names:
        return [replace(s) for s in strands]
    # whole space-separated tokens only ("f1" is not the start of "f10"), in one pass (names may swap)
    pattern = re.compile(r"(?<!\S)(" + "|".join(re.escape(n) for n in sorted(names, key=len, reverse=True))
                         + r")(?!\S)")
    return [replace(s, source=pattern.sub(lambda m: names[m.group(1)], s.source)) for s in strands]
