"""Where the per-variant and per-slice work runs: this process, local processes, or a Dask cluster.

One small interface, :class:`Workers`, for the three: ``Workers(jobs, scheduler).map(fn, items)`` is
``[fn(x) for x in items]`` in input order, and :meth:`Workers.as_completed` yields ``(index, result)``
as results arrive (for progress lines). ``fn`` must be a module-level function of an installed module
(``cam.pipeline._seed_job``, ``cam.study._run_variant``, …): it travels by name, and a Dask worker
imports fiberslice itself. The items travel as plain data (shapely polygons, orientation fields,
option dataclasses), pickled; nothing live (clients, pools, caches) goes with them.

The results do not depend on where they ran: every job is a pure function of its item, results are
put back in input order, and every job runs with BLAS limited to one thread (threadpoolctl). The last
matters: OpenBLAS splits its sums by thread count, so the fits of a plan came out differently (in the
4th decimal of f, and in cuts) on a machine with another core count, and on Dask workers, whose nanny
sets ``OMP_NUM_THREADS=1``; one thread everywhere makes them agree, on any machine.

Dask (``distributed``) is an optional dependency (``pip install "fiberslice[dask]"``), imported only
when a scheduler address is given, so the CLI's start-up does not pay for it. A worker that dies in
the middle of a task (killed, out of memory, machine gone) is handled by the Dask scheduler: the task
runs again on another worker, up to ``distributed.scheduler.allowed-failures`` times (Dask's default
3); the result is the same since the job is pure. Exceptions the job itself raises are not retried
(they are deterministic: running again gives the same error) and reach the caller as they would
locally.
"""

from __future__ import annotations

import atexit
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator

from geometry.errors import InputError

#: What to install for ``--scheduler`` (said in the error when ``distributed`` is missing).
DASK_INSTALL = 'pip install "fiberslice[dask]"'
#: Seconds to wait for the scheduler before saying it cannot be reached.
CONNECT_TIMEOUT = 5.0
#: The option name used in error messages.
OPTION = "--scheduler"

#: --jobs and --scheduler together.
NOT_BOTH = "give --jobs (local processes) or --scheduler (a Dask cluster), not both"

_NO_COMMON = object()
_clients: dict = {}


@dataclass(frozen=True)
class Workers:
    """Where to run a batch of jobs: ``scheduler`` (a Dask scheduler address, e.g. ``tcp://host:8786``)
    if given, else ``jobs`` local processes (1: in this process). Plain data: it pickles and compares."""

    jobs: int = 1
    scheduler: str | None = None

    def __post_init__(self) -> None:
        if self.jobs < 1:
            raise InputError(None, f"--jobs must be at least 1, got {self.jobs}")
        if self.scheduler is not None and self.jobs > 1:
            raise InputError(None, NOT_BOTH)

    @property
    def kind(self) -> str:
        """``"dask"``, ``"processes"`` or ``"serial"``."""
        return "dask" if self.scheduler else "processes" if self.jobs > 1 else "serial"

    def describe(self) -> str:
        """Where the work runs, for a progress line."""
        if self.scheduler:
            n = len(client(self.scheduler).scheduler_info().get("workers", {}))
            return f"the Dask scheduler at {self.scheduler} ({n} worker(s))"
        return f"{self.jobs} process(es)"

    def map(self, fn: Callable, items: Iterable, common=_NO_COMMON) -> list:
        """``[fn(x) for x in items]`` (or ``fn(common, x)``), in input order.

        ``common`` is one object every job needs (e.g. the loaded part): on Dask it is sent to the
        cluster once, not with every job.
        """
        items = list(items)
        out: list = [None] * len(items)
        for i, res in self.as_completed(fn, items, common):
            out[i] = res
        return out

    def as_completed(self, fn: Callable, items: Iterable, common=_NO_COMMON) -> Iterator[tuple[int, object]]:
        """``(index, fn(items[index]))`` as each job finishes (in input order when serial).

        An exception raised by a job is raised here (the other jobs are cancelled).
        """
        items = list(items)
        if self.scheduler:
            yield from _dask_as_completed(client(self.scheduler), fn, items, common)
            return
        call = fn if common is _NO_COMMON else _Bound(fn, common)
        if self.jobs > 1 and len(items) > 1:
            with ProcessPoolExecutor(max_workers=min(self.jobs, len(items))) as pool:
                futures = {pool.submit(_run, call, x): i for i, x in enumerate(items)}
                try:
                    for fut in as_completed(futures):
                        yield futures[fut], fut.result()
                except BaseException:
                    for fut in futures:
                        fut.cancel()
                    raise
            return
        for i, x in enumerate(items):
            yield i, _run(call, x)


@dataclass(frozen=True)
class _Bound:
    """``fn(common, x)`` as a picklable one-argument callable."""

    fn: Callable
    common: object

    def __call__(self, x):
        return self.fn(self.common, x)


def one_blas_thread():
    """A context in which BLAS runs on one thread (see the module docstring: results then do not depend
    on the core count or on where a job ran)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def _run(fn, x):
    """``fn(x)`` with BLAS on one thread, wherever it runs (see the module docstring)."""
    with one_blas_thread():
        return fn(x)


def _run_with(fn, common, x):
    return _run(_Bound(fn, common), x)


def as_workers(jobs) -> Workers:
    """An int (local processes) or a :class:`Workers` as a :class:`Workers`."""
    return jobs if isinstance(jobs, Workers) else Workers(int(jobs))


def map_ordered(fn: Callable, items: Iterable, jobs=1) -> list:
    """``[fn(x) for x in items]`` on ``jobs`` (an int: local processes, or a :class:`Workers`), in input order."""
    return as_workers(jobs).map(fn, items)


# ----------------------------------------------------------------------------- Dask


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise InputError(OPTION, f"running on a Dask cluster needs the distributed package: {DASK_INSTALL}") from None
    return distributed


def client(address: str):
    """A connected ``distributed.Client`` for ``address``, made once per process and reused.

    Raises:
        InputError: ``distributed`` is not installed, or the scheduler cannot be reached within
            :data:`CONNECT_TIMEOUT` seconds.
    """
    c = _clients.get(address)
    if c is not None and c.status == "running":
        return c
    distributed = _import_distributed()
    try:
        c = distributed.Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except Exception as exc:  # OSError, TimeoutError, ValueError (a malformed address), ...
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise InputError(OPTION, f"cannot reach the Dask scheduler at {address}: {reason}") from None
    _clients[address] = c
    return c


def check_scheduler(address: str | None) -> None:
    """Connect to ``address`` now (before any work or output), so a wrong address fails at once."""
    if address:
        client(address)


@atexit.register
def close_clients() -> None:
    """Close every client this process opened (tests; also at exit)."""
    while _clients:
        _, c = _clients.popitem()
        try:
            c.close(timeout=CONNECT_TIMEOUT)
        except Exception:  # pragma: no cover - closing a client whose scheduler is gone
            pass


def _dask_as_completed(c, fn, items: list, common) -> Iterator[tuple[int, object]]:
    import distributed

    if not items:
        return
    if common is _NO_COMMON:
        futures = c.map(_run, [fn] * len(items), items, pure=False)
    else:
        shared = c.scatter(common, broadcast=False, hash=False)
        futures = c.map(_run_with, [fn] * len(items), [shared] * len(items), items, pure=False)
    index = {f.key: i for i, f in enumerate(futures)}
    try:
        for fut in distributed.as_completed(futures, loop=c.loop):
            yield index[fut.key], fut.result()
    except BaseException:
        c.cancel([f for f in futures if not f.done()])
        raise
