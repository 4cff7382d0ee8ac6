"""Family sets equal up to their names are ordered once (cam.pipeline.dedup): the key finds them, and the
ordering it then skips really is the same."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from cam.ordering import OrderingOptions, order_layer
from cam.pipeline.dedup import ordering_key, renamed
from cam.strands import Strand
from geometry.families import FamilySet, KnotLink
from tests.test_ordering import mbb_like, scattered_set


def _renamed_set(fs: FamilySet, prefix: str) -> FamilySet:
    names = {f.id: f"{prefix}{i}" for i, f in enumerate(fs.families)}
    fams = [replace(f, id=names[f.id], tags={**f.tags, "configuration": prefix}) for f in fs.families]
    links = [KnotLink((names[lk.a[0]], lk.a[1]), (names[lk.b[0]], lk.b[1]), lk.reversed) for lk in fs.links]
    return FamilySet(fams, links, {"configuration": prefix})


def test_key_ignores_names_and_tags_but_not_geometry():
    fs = mbb_like()
    assert ordering_key(_renamed_set(fs, "x")) == ordering_key(fs)
    fams = list(fs.families)
    fams[1] = replace(fams[1], spacing=fams[1].spacing * (1 + 1e-12))  # any change of a number counts
    assert ordering_key(FamilySet(fams, fs.links, fs.tags)) != ordering_key(fs)
    # the order of the families is the set's own (the graph is keyed by index): another order, another key
    assert ordering_key(FamilySet(fs.families[::-1], fs.links, fs.tags)) != ordering_key(fs)
    # the ordering prints only the kept pieces (tags["spans"]): other spans, other strands, another key
    spanned = [replace(f, tags={**f.tags, "spans": {"0": [[0.0, 0.5]]}}) if i == 0 else f for i, f in enumerate(fams)]
    assert ordering_key(FamilySet(spanned, fs.links, fs.tags)) != ordering_key(FamilySet(fams, fs.links, fs.tags))


def test_a_renamed_set_orders_to_the_same_strands_named_after_it():
    for fs in (mbb_like(), scattered_set()):
        other = _renamed_set(fs, "z")
        opts = OrderingOptions(r_min=0.5)
        a, ra = order_layer(fs, "improved", opts)
        b, rb = order_layer(other, "improved", opts)
        assert ra.to_dict() == rb.to_dict()
        moved = renamed(a, fs, other)
        assert len(moved) == len(b)
        for s, t in zip(moved, b):  # one process: the same floats exactly
            assert np.array_equal(s.points, t.points) and s.connections == t.connections
            assert s.source == t.source and s.closed == t.closed
        assert any(s.source != t.source for s, t in zip(a, moved))


def test_renaming_takes_whole_names_only_and_may_swap_them():
    src = FamilySet([replace(f, id=n) for f, n in zip(scattered_set().families, ("f1", "f10", "a", "b", "c", "d"))])
    dst = FamilySet([replace(f, id=n) for f, n in zip(src.families, ("f10", "f1", "a", "b", "c", "q"))])
    s = Strand(np.zeros((2, 2)), source="joined: f1 k=0; f10 k=2 | d k=1")
    assert renamed([s], src, dst)[0].source == "joined: f10 k=0; f1 k=2 | q k=1"
