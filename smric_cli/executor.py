"""Where batch work runs: in this process, in local worker processes, or on a Dask cluster.

One interface, :class:`Executor`: ``map(fn, tasks)`` returns ``fn(task)`` for every task, in the order
of ``tasks``, and ``imap`` yields ``(index, result)`` as tasks finish (so a caller interrupted by Ctrl-C
keeps what finished).  ``fn`` must be a module-level function and each task picklable: the work of a
task depends on the task alone (its seeds travel with it), so the results are the same bits whichever
worker ran what, serially, with ``--workers N`` or on a cluster (``tests/test_tune.py`` checks it).

* :class:`SerialExecutor`: in this process.
* :class:`ProcessExecutor` (``--workers N``): :class:`concurrent.futures.ProcessPoolExecutor` with the
  ``spawn`` start method (a fresh interpreter: no inherited numba threads or locks).
* :class:`DaskExecutor` (``--scheduler ADDRESS``): a running ``dask.distributed`` scheduler, e.g.
  ``dask scheduler`` plus ``dask worker ADDRESS --nworkers 8 --nthreads 1`` on each node, or a
  ``dask_jobqueue.SLURMCluster`` / ``PBSCluster`` (its ``scheduler_address``).

Every worker compiles or loads the generated loops in a cache folder of its own,
``<cache>/workers/<slot>`` beside this process's loop cache (``SMRIC_CACHE_DIR``): a local worker
holds the lowest free slot ``local-<i>`` (a lock file) for its lifetime, a Dask worker uses
``dask-<name>``; so two workers never race on one numba cache file, and a worker started again finds
its loops compiled.  A slot is seeded with the loops the starting process's cache holds
(:func:`smric_cli.cache.seed_loops`): a worker compiles only what its parent has not.  Workers run
numba with one thread each (``NUMBA_NUM_THREADS=1``): the parallelism is the workers'.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence, TypeVar

from smric_cli.errors import ConfigError

T = TypeVar("T")
R = TypeVar("R")

#: The worker's slot (its cache folder), set once per worker process.
_SLOT: str | None = None


def worker_cache_base() -> Path:
    """The folder under which each worker gets its own cache: beside this process's loop cache."""
    from smric_cli.cache import workers_root

    return workers_root()


def _enter_slot(base: str, slot: str) -> None:
    """Point this worker's loop cache at ``base/slot`` (before anything compiles)."""
    global _SLOT
    if _SLOT == slot:
        return
    path = Path(base) / slot
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(path.parent, 0o700)
    os.environ["SMRIC_CACHE_DIR"] = str(path)
    _SLOT = slot
    from smric_cli.cache import seed_loops

    seed_loops(Path(base).parent)  # what the starting process compiled is loaded, not compiled again


#: The lock that holds this worker's slot for its lifetime (released when the process ends).
_SLOT_LOCK: Any = None


def _claim_slot(base: str) -> int:
    """The lowest local slot no live worker holds (an exclusive ``flock`` per slot), so two pools running
    at once never share a cache folder, and a pool started again finds its slots compiled."""
    import fcntl

    global _SLOT_LOCK
    Path(base).mkdir(mode=0o700, parents=True, exist_ok=True)
    for slot in range(4096):
        f = open(Path(base) / f"local-{slot}.lock", "a")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        if os.fstat(f.fileno()).st_nlink == 0:  # `smric cache clear` removed this slot meanwhile: not ours
            f.close()
            continue
        _SLOT_LOCK = f
        return slot
    raise RuntimeError(f"no free worker slot under {base}")


def _init_process(base: str) -> None:
    """``ProcessPoolExecutor`` initializer: one thread of numba, a free slot's cache, and Ctrl-C left to
    the parent (which cancels what has not started and keeps what finished)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ["NUMBA_NUM_THREADS"] = "1"
    _enter_slot(base, f"local-{_claim_slot(base)}")


def _run_on_dask(fn: Callable[[Any], Any], task: Any, base: str) -> Any:
    """A task on a Dask worker: its cache slot named after the worker."""
    from distributed import get_worker

    name = str(get_worker().name).replace(os.sep, "_")
    _enter_slot(base, f"dask-{name}")
    return fn(task)


class Executor(ABC):
    """Runs ``fn`` over tasks somewhere; a context manager that closes its workers."""

    #: A label for progress lines and reports.
    where: str = ""
    #: How many tasks run at once.
    slots: int = 1

    @abstractmethod
    def imap(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterator[tuple[int, R]]:
        """Yield ``(index, fn(tasks[index]))`` as tasks finish (any order)."""

    def map(self, fn: Callable[[T], R], tasks: Sequence[T]) -> list[R]:
        """``[fn(t) for t in tasks]``, in the order of ``tasks``."""
        out: dict[int, R] = dict(self.imap(fn, list(tasks)))
        return [out[i] for i in range(len(tasks))]

    def close(self, abort: bool = False) -> None:
        """Stop the workers (pending tasks are cancelled); ``abort``: at once, running tasks too."""

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        # leaving on an exception (Ctrl-C, SIGTERM as Terminated, an error): nothing more is wanted of the
        # workers, so none is left running (or waited for) past this process
        self.close(abort=exc_type is not None)


class SerialExecutor(Executor):
    """Every task in this process, in order."""

    where = "serial"

    def imap(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterator[tuple[int, R]]:
        for i, t in enumerate(tasks):
            yield i, fn(t)


class ProcessExecutor(Executor):
    """``workers`` local processes (spawned), each with its own loop cache and one numba thread."""

    def __init__(self, workers: int) -> None:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        ctx = mp.get_context("spawn")
        self._others = set(mp.active_children())  # children that are not this pool's workers
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_process,
                                         initargs=(str(worker_cache_base()),))
        self.where = f"{workers} local worker processes"
        self.slots = workers

    def imap(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterator[tuple[int, R]]:
        from concurrent.futures import as_completed

        futures = {self._pool.submit(fn, t): i for i, t in enumerate(tasks)}
        try:
            for f in as_completed(futures):
                yield futures[f], f.result()
        finally:
            for f in futures:
                f.cancel()

    def close(self, abort: bool = False) -> None:
        import multiprocessing as mp

        if not abort:
            self._pool.shutdown(wait=True, cancel_futures=True)
            return
        # The pool's manager thread must be joined before this returns.  shutdown(wait=False) drops the
        # pool's reference to it unjoined, and on CPython 3.11 the thread then closed its wake-up pipe while
        # the interpreter's exit hook wrote to it ("OSError: Bad file descriptor", a traceback after the stop
        # line).  The handle is the pool's own attribute (no public one); absent, the old behaviour.  The
        # order stays: shutdown first, so the manager drops the cancelled futures before it sees the workers
        # gone (3.11 would otherwise set an exception on a cancelled future and print that).
        manager = getattr(self._pool, "_executor_manager_thread", None)
        self._pool.shutdown(wait=False, cancel_futures=True)
        workers = [p for p in mp.active_children() if p not in self._others]
        for p in workers:
            p.terminate()  # SIGTERM: a worker holds nothing that must outlive its task (results travel back)
        for p in workers:
            p.join(5.0)
            if p.is_alive():
                p.kill()
                p.join()
        if manager is not None:
            manager.join(5.0)  # it sees the workers gone and ends
        self._pool.shutdown(wait=True)


class DaskExecutor(Executor):
    """Tasks on a running Dask distributed scheduler at ``address`` (or on a given ``client``)."""

    def __init__(self, address: str | None = None, client: Any = None) -> None:
        try:
            from distributed import Client
        except ImportError:  # pragma: no cover - the optional extra
            raise ConfigError("needs dask.distributed: pip install 'smric[dask]'", "--scheduler") from None
        if client is None:
            try:
                client = Client(address, timeout="10s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise ConfigError(f"cannot reach a Dask scheduler at {address!r} ({exc})", "--scheduler") from None
            self._own = True
        else:
            self._own = False
        self._client = client
        self.where = f"Dask scheduler {client.scheduler.address}"
        self.slots = max(1, sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values()))

    def imap(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterator[tuple[int, R]]:
        from distributed import as_completed

        base = str(worker_cache_base())
        futures = [self._client.submit(_run_on_dask, fn, t, base, pure=False) for t in tasks]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for f in as_completed(futures):
                yield index[f.key], f.result()
        finally:
            self._client.cancel(futures)

    def close(self, abort: bool = False) -> None:
        if self._own:  # imap cancelled its futures; the cluster's workers are not this process's to stop
            self._client.close()


def make_executor(workers: int | None = None, scheduler: str | None = None) -> Executor:
    """The executor the flags ask for: ``--scheduler`` (Dask), ``--workers N`` (N > 1: processes), else serial."""
    if scheduler and workers not in (None, 0, 1):
        raise ConfigError("give either --workers or --scheduler, not both", "--workers")
    if scheduler:
        return DaskExecutor(scheduler)
    if workers is None or workers == 1:
        return SerialExecutor()
    if workers < 1:
        raise ConfigError(f"must be >= 1, got {workers}", "--workers")
    return ProcessExecutor(workers)


def chunks(items: Sequence[T], n: int) -> list[list[T]]:
    """``items`` in ``n`` nearly equal consecutive pieces (none empty)."""
    n = max(1, min(n, len(items)))
    k, r = divmod(len(items), n)
    out, a = [], 0
    for i in range(n):
        b = a + k + (1 if i < r else 0)
        out.append(list(items[a:b]))
        a = b
    return out



# ------------------------------------------------------------------ a Monte Carlo batch in parts

def _batch_part(task: tuple[dict[str, Any], str, Any, float, float, Any]) -> Any:
    """One slice of a Monte Carlo batch: the run rebuilt from its resolved config, then the batch."""
    from smric_cli.config import build_run
    from smric_cli.sim.batch import simulate_batch

    cfg, origin, params, onset, residual_from, vector_math = task
    run = build_run(cfg, origin)
    return simulate_batch(run.plant, run.law, run.scenario, params, onset=onset, residual_from=residual_from,
                          vector_math=vector_math, sensor=run.sensor)


def concat_batches(parts: Sequence[Any]) -> Any:
    """Batch results of consecutive parameter slices as one (array fields stacked, the rest the first's)."""
    import dataclasses

    import numpy as np

    first = parts[0]
    out = {}
    for f in dataclasses.fields(first):
        v = getattr(first, f.name)
        out[f.name] = np.concatenate([getattr(p, f.name) for p in parts]) if isinstance(v, np.ndarray) else v
    return type(first)(**out)


def batch_over(ex: Executor, run: Any, params: Any, onset: float, residual_from: float,
               vector_math: Any = "auto", progress: Callable[[int], None] | None = None) -> Any:
    """:func:`~smric_cli.sim.batch.simulate_batch` of ``run`` on ``params``, in slices on ``ex``'s workers.

    Every plant is independent, so the slices give the bits of one call; serially it is one call.
    """
    from smric_cli.sim.batch import simulate_batch

    if ex.slots == 1 and isinstance(ex, SerialExecutor):
        return simulate_batch(run.plant, run.law, run.scenario, params, onset=onset, residual_from=residual_from,
                              progress=progress, vector_math=vector_math, sensor=run.sensor)
    rows = chunks(list(range(len(params))), 2 * ex.slots)
    tasks = [(run.config, "monte carlo", params[r[0]:r[-1] + 1], onset, residual_from, vector_math) for r in rows]
    parts: dict[int, Any] = {}
    for i, res in ex.imap(_batch_part, tasks):
        parts[i] = res
        if progress is not None:
            progress(len(rows[i]))
    return concat_batches([parts[i] for i in range(len(tasks))])
