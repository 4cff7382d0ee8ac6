"""Fitting many layers: :func:`fit_cache_key` (geometry, families, field and options hashed),
identical layers fitted once, similar ones warm-started along chains, chains in worker processes
(:func:`fit_layers`). Units: mm.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import shapely

from cam.fitting.options import FitOptions
from cam.fitting.reports import FitReport
from cam.fitting.solvers import fit_families
from geometry.families import FamilySet


def _field_fingerprint(field) -> bytes:
    h = hashlib.sha256()
    arrays = [getattr(field, name, None) for name in ("_x", "_y", "_values")]
    if all(a is not None for a in arrays):
        for a in arrays:
            h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    else:
        # Unknown field type: sample it on a fixed lattice of its bounds.
        b = getattr(field, "bounds", (0.0, 0.0, 1.0, 1.0))
        b = [v if math.isfinite(v) else 0.0 for v in b]
        X, Y = np.meshgrid(np.linspace(b[0], b[2] + 1, 33), np.linspace(b[1], b[3] + 1, 33))
        c, s = field.doubled(np.column_stack([X.ravel(), Y.ravel()]))
        h.update(np.round(np.concatenate([c, s]), 12).tobytes())
    return h.digest()


def fit_cache_key(family_set: FamilySet, boundary, field, options: FitOptions, start: FamilySet | None = None) -> str:
    """A hex key identifying a fit: slice geometry + configuration (families) + field + parameters.

    Geometry is normalised and rounded to 1e-6 mm so equal slices from different layers get equal keys.
    """
    from geometry.family_file import familyset_content, familyset_to_dict

    h = hashlib.sha256()
    # of the tags the fit reads only the kept pieces of each offset (cam.fitting.measures, use_spans)
    h.update(json.dumps(familyset_content(family_set, keep_tags=("spans",)), sort_keys=True).encode())
    if boundary is not None:
        g = shapely.normalize(shapely.set_precision(boundary, 1e-6))
        h.update(shapely.to_wkb(g))
    h.update(_field_fingerprint(field))
    h.update(json.dumps(options.to_dict(), sort_keys=True).encode())
    if start is not None:
        sd = familyset_to_dict(start)
        sd.pop("tags", None)
        h.update(json.dumps(sd, sort_keys=True).encode())
    return h.hexdigest()


def _structure(fs: FamilySet) -> tuple:
    return (tuple((f.id, f.root.n_knots, f.root.closed, f.offsets) for f in fs.families),
            tuple(sorted((lk.a, lk.b, lk.reversed) for lk in fs.links)))


def _similar(a, b, tol: float) -> bool:
    if a is None or b is None:
        return a is None and b is None
    area = max(a.area, b.area, 1e-12)
    return shapely.symmetric_difference(a, b).area / area <= tol


#: In a worker process of :func:`fit_layers`: the queue each finished layer is announced on (progress).
_PROGRESS_QUEUE = None


def _set_progress_queue(queue) -> None:
    global _PROGRESS_QUEUE
    _PROGRESS_QUEUE = queue


def _fit_chain(task, on_layer=None):
    """Worker: fit a chain of layers in order, each warm-started from the previous one's result.

    Each finished layer is announced as (its index in :func:`fit_layers`' input, report): to
    ``on_layer`` in this process, or on the worker's progress queue (a long chain of similar layers,
    e.g. a 750-layer block, is one task and would be silent for minutes otherwise)."""
    items, options, warm, index = task
    out = []
    prev = None
    prev_i = None
    for i, (fs, boundary, fld) in zip(index, items):
        fitted, rep = fit_families(fs, fld, options, boundary, start=prev if warm else None)
        if rep.warm_started:
            rep.warm_started_from = prev_i
        out.append((fitted, rep))
        prev, prev_i = fitted, i
        if on_layer is not None:
            on_layer(i, rep)
        elif _PROGRESS_QUEUE is not None:
            _PROGRESS_QUEUE.put((i, rep))
    return out


def _run_chains(tasks: list, jobs, on_layer) -> list:
    """:func:`_fit_chain` of every task on ``jobs`` (an int: local processes, or a
    :class:`cam.executors.Workers`, e.g. a Dask cluster), announcing layers as they finish.

    Every chain runs with BLAS on one thread, as every job of :mod:`cam.executors` does, so a fit does not
    depend on where it ran. Local processes announce each layer through a queue; a Dask cluster
    announces a chain's layers when the chain comes back."""
    from cam.executors import as_workers, one_blas_thread

    workers = as_workers(jobs)
    if workers.scheduler is None and (workers.jobs <= 1 or len(tasks) <= 1):
        with one_blas_thread():
            return [_fit_chain(t, on_layer) for t in tasks]
    if workers.scheduler is not None or on_layer is None:
        results: list = [None] * len(tasks)
        for i, res in workers.as_completed(_fit_chain, tasks):
            results[i] = res
            if on_layer is not None:
                for index, (_, rep) in zip(tasks[i][3], res):
                    on_layer(index, rep)
        return results
    import multiprocessing
    import queue as queue_mod
    from concurrent.futures import FIRST_COMPLETED, wait

    q = multiprocessing.get_context().Queue()
    with ProcessPoolExecutor(max_workers=int(workers.jobs), initializer=_set_progress_queue, initargs=(q,)) as ex:
        futures = [ex.submit(_fit_chain_one_thread, t) for t in tasks]
        pending = set(futures)
        while pending:
            _done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            while True:
                try:
                    on_layer(*q.get_nowait())
                except queue_mod.Empty:
                    break
        results = [f.result() for f in futures]
    while True:  # what the last workers put after the final poll
        try:
            on_layer(*q.get(timeout=0.05))
        except queue_mod.Empty:
            break
    return results


def _fit_chain_one_thread(task):
    from cam.executors import one_blas_thread

    with one_blas_thread():
        return _fit_chain(task)


def fit_layers(layers: Sequence[tuple[FamilySet, object]], field_for_layer, options: FitOptions | None = None,
               jobs: int = 1, warm_start: bool = True, similar_tolerance: float = 0.05, on_layer=None
               ) -> list[tuple[FamilySet, FitReport]]:
    """Fit many layers: identical ones once, similar ones warm-started, chains in parallel processes.

    Args:
        layers: ``(family_set, boundary)`` per layer, bottom first (boundary a shapely polygon or None).
        field_for_layer: one OrientationField for all layers, a sequence with one per layer, or a
            callable ``index -> field`` (called here, in the parent process).
        options: FitOptions.
        jobs: worker processes (1: in this process), or a :class:`cam.executors.Workers` (e.g. a Dask cluster).
        warm_start: a layer whose configuration matches the previous distinct layer of that
            configuration and whose slice differs from it by at most ``similar_tolerance`` (symmetric
            difference / area) starts from that layer's solution.
        on_layer: called ``on_layer(index, report)`` in this process as each distinct layer's fit
            finishes (progress; finishing order, not input order).

    Returns:
        ``(fitted, report)`` per layer, in input order. Reused layers get a copy with ``report.cached``.
        Results do not depend on ``jobs``: the chains and their order are fixed by the data alone.
    """
    options = options or FitOptions()
    n = len(layers)
    if callable(field_for_layer):
        fields = [field_for_layer(i) for i in range(n)]
    elif isinstance(field_for_layer, (list, tuple)):
        if len(field_for_layer) != n:
            raise ValueError(f"need one field per layer ({n}), got {len(field_for_layer)}")
        fields = list(field_for_layer)
    else:
        fields = [field_for_layer] * n
    keys = [fit_cache_key(fs, b, f, options) for (fs, b), f in zip(layers, fields)]
    first: dict[str, int] = {}
    reps = []
    for i, k in enumerate(keys):
        if k not in first:
            first[k] = i
            reps.append(i)
    # Chains over distinct layers: same configuration and a similar slice continue the chain.
    chains: list[list[int]] = []
    last_of: dict[tuple, int] = {}
    chain_of: dict[int, int] = {}
    for i in reps:
        st = _structure(layers[i][0])
        j = last_of.get(st)
        if warm_start and j is not None and _similar(layers[j][1], layers[i][1], similar_tolerance):
            chains[chain_of[j]].append(i)
            chain_of[i] = chain_of[j]
        else:
            chains.append([i])
            chain_of[i] = len(chains) - 1
        last_of[st] = i
    tasks = [([(layers[i][0], layers[i][1], fields[i]) for i in ch], options, warm_start, list(ch)) for ch in chains]
    results = _run_chains(tasks, jobs, on_layer)
    done: dict[int, tuple[FamilySet, FitReport]] = {}
    for ch, res in zip(chains, results):
        for i, r in zip(ch, res):
            done[i] = r
    out = []
    for i, k in enumerate(keys):
        j = first[k]
        fitted, rep = done[j]
        if j != i:
            rep = dataclasses.replace(rep, cached=True)
            fitted = fitted.copy()
        out.append((fitted, rep))
    return out
