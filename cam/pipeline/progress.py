"""Running the per-slice jobs (:func:`_map`, local processes or a Dask cluster, order kept) and counting them as
they finish (:func:`_ticker`, the progress lines).
"""

from __future__ import annotations

import time


def _map(fn, items: list, jobs, on_done=None) -> list:
    """``[fn(x) for x in items]`` on ``jobs``: an int (up to that many local processes) or a
    :class:`cam.executors.Workers` (local processes or a Dask cluster); order kept, so output does not
    depend on where it ran. ``on_done(i, result)`` is called in this process as each item finishes
    (progress)."""
    from cam.executors import as_workers

    out: list = [None] * len(items)
    for i, res in as_workers(jobs).as_completed(fn, items):
        out[i] = res
        if on_done is not None:
            on_done(i, res)
    return out



def _ticker(progress, stage: str, total: int, what: str = "slices"):
    """A progress callback counting finished items of one stage: ``tick(layer_index, n_layers, text)``
    prints the stage, layer, how many of ``total`` are done and the stage's elapsed seconds (None when
    ``progress`` is None: silent). ``tick.more(k)`` adds k items to the total (the fallback's refits)."""
    if progress is None:
        return None
    t0 = time.perf_counter()
    done, tot = [0], [total]

    def tick(layer: int, n_layers: int, text: str) -> None:
        done[0] += 1
        progress(f"{stage} layer {layer + 1}/{n_layers} ({done[0]}/{tot[0]} {what}, "
                 f"{time.perf_counter() - t0:.1f} s): {text}")

    tick.more = lambda k: tot.__setitem__(0, tot[0] + k)
    return tick
