"""Where the runs of a study execute: in this process, on a local process pool, or on a Dask cluster.

Every backend has the same small interface (``Backend``):

    with PoolBackend(workers=4) as backend:        # or SerialBackend(), DaskBackend(client=...)
        for results in backend.run_batches(batches, settle_tolerance_mm):
            ...                                     # one list of (index, summary) per batch, as each completes

``run_batches`` may be called any number of times on one backend (a tuner
evaluates generation after generation on the same warm workers); ``close``
(or the end of the ``with``) stops what the backend started, never what it
was given (a ``dask.distributed.Client`` passed in stays open).

Each worker process runs drsc_rt.study._worker.run_batch: it warms up
once (loads the kernels numba compiled into NUMBA_CACHE_DIR: the pool's
workers get the parent's, and the parent warms up first, so the cache is
filled before they start), then runs its batch and sends back only the
summaries. Results do not depend on the backend: a run is deterministic
(its noise seed is ``scenario.seed``), and the engine sorts the rows by
their index. Not RT-safe.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing
import os
import sys
import threading
from collections.abc import Iterator

from drsc_rt.errors import ConfigError
from drsc_rt.study import _worker
from drsc_rt.vocabulary import CONNECT_TIMEOUT_S  # how long a DaskBackend tries to reach a scheduler, s

__all__ = [
    "CONNECT_TIMEOUT_S",
    "Backend",
    "SerialBackend",
    "PoolBackend",
    "DaskBackend",
    "cpu_count",
    "fork_is_safe",
    "make_backend",
]

Batch = list[tuple[int, dict]]


def cpu_count() -> int:
    """The CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def fork_is_safe() -> bool:
    """Whether a pool may fork this process: Linux, one thread, no numba thread pool started.

    A fork copies only the calling thread; a lock another thread held (a
    Dask client's, a progress bar's monitor) stays locked in the child, and
    numba's thread pools (workqueue, OpenMP, TBB) are not fork-safe once
    launched. macOS's system libraries are not fork-safe at all.
    """
    if not sys.platform.startswith("linux") or threading.active_count() != 1:
        return False
    numba = sys.modules.get("numba")
    if numba is not None:
        try:
            numba.threading_layer()  # raises ValueError until a parallel kernel has launched the pool
            return False
        except ValueError:
            pass
    return True


class Backend:
    """The interface: ``name``, ``workers`` (runs at a time), ``run_batches``, ``start``, ``close``."""

    name = "backend"
    workers = 1
    local = True  # the workers share this machine's memory (the engine's memory check counts them)

    def start(self) -> Backend:
        """Start the workers and warm them up now (otherwise on the first ``run_batches``)."""
        return self

    def run_batches(
        self, batches: list[Batch], settle_tolerance_mm: float, extra: tuple[str, ...] = ()
    ) -> Iterator[list[tuple[int, dict]]]:
        """Run every batch; yield each one's ``(index, summary)`` list as it completes (``extra``: _worker's)."""
        raise NotImplementedError

    def map(self, fn, items: list) -> list:
        """``[fn(item) for item in items]`` on the workers, in order (a picklable module-level ``fn``): work that
        is not a batch of scenario runs (drsc_rt.identify's per-axis fits)."""
        raise NotImplementedError

    def close(self) -> None:
        """Stop what this backend started."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def describe(self) -> str:
        return f"{self.name} ({self.workers} worker{'s' if self.workers != 1 else ''})"


class SerialBackend(Backend):
    """Every run in this process, one after the other."""

    name = "serial"

    def map(self, fn, items):
        return [fn(item) for item in items]

    def run_batches(self, batches, settle_tolerance_mm, extra=()):
        for batch in batches:
            yield _worker.run_batch(batch, settle_tolerance_mm, tuple(extra))


class PoolBackend(Backend):
    """A local process pool (concurrent.futures) of ``workers`` processes (default: every CPU).

    ``context``, how the processes start: by default "fork" where that is
    safe (``fork_is_safe``: Linux, this process has one thread and no numba
    thread pool), else "spawn"; or as given ("fork", "forkserver",
    "spawn"). The parent warms up first (loads, or once on a machine
    compiles, the kernels into NUMBA_CACHE_DIR), so a forked worker starts
    with the kernels loaded: the pool is up in ~0.05 s instead of the ~1.5 s
    two spawned workers took to import numba and load the kernels (on
    2 CPUs). A spawned or forkserver worker gets the parent's
    NUMBA_CACHE_DIR and warms up once in the pool's initializer. Every
    worker resets SIGTERM to its default (a fork inherits the parent's
    handler, e.g. drsc's SIGTERM-raises). The rows do not depend on the
    context (tests/test_study.py).
    """

    name = "pool"

    def __init__(self, workers: int | None = None, context: str | None = None):
        self.workers = int(workers) if workers else cpu_count()
        if self.workers < 1:
            raise ValueError(f"PoolBackend: workers = {workers!r}, at least 1")
        self.context = context
        self._started: str | None = None  # the context the running pool was started with
        self._executor: cf.ProcessPoolExecutor | None = None

    def start(self) -> PoolBackend:
        if self._executor is None:
            _worker.warm_up()  # fills the numba cache the workers load (a forked worker: has loaded)
            context = self._started = self.context or ("fork" if fork_is_safe() else "spawn")
            self._executor = cf.ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context(context),
                initializer=_worker.init_worker,
                initargs=(os.environ.get("NUMBA_CACHE_DIR"),),
            )
            # one task per worker, so every process is started and warm before the first batch
            for f in [self._executor.submit(_worker.warm_up) for _ in range(self.workers)]:
                f.result()
        return self

    def map(self, fn, items):
        self.start()
        return list(self._executor.map(fn, items))

    def run_batches(self, batches, settle_tolerance_mm, extra=()):
        self.start()
        futures = [self._executor.submit(_worker.run_batch, b, settle_tolerance_mm, tuple(extra)) for b in batches]
        try:
            for f in cf.as_completed(futures):
                yield f.result()
        finally:
            for f in futures:
                f.cancel()  # an interrupted or failed study leaves nothing queued

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None

    def describe(self) -> str:
        how = self._started or self.context or ("fork" if fork_is_safe() else "spawn")
        return f"{self.name} ({self.workers} worker{'s' if self.workers != 1 else ''}, {how})"


class DaskBackend(Backend):
    """A Dask cluster (dask.distributed): a ``client`` passed in, a scheduler ``address``, or a LocalCluster.

    With neither, a LocalCluster of ``workers`` processes (default: every
    CPU), one thread each, is started and closed with the backend. Each
    worker warms up once (``Client.run`` of _worker.warm_up on all of them;
    a worker that joins later warms up on its first batch). A remote
    cluster's workers need drsc_rt installed and, to skip compiling, a
    NUMBA_CACHE_DIR of their own.
    """

    name = "dask"

    def __init__(
        self,
        client=None,
        address: str | None = None,
        workers: int | None = None,
        connect_timeout_s: float | None = None,
    ):
        from drsc_rt import _extras

        _extras.require("distributed", "the Dask backend")
        self._given = client
        self._address = address
        self._connect_timeout_s = connect_timeout_s
        self._n = int(workers) if workers else None
        self._client = client
        self._cluster = None
        self._started = False
        self.workers = self._n or 0

    def start(self) -> DaskBackend:
        if self._started:
            return self
        from distributed import Client, LocalCluster

        if self._client is None:
            if self._address is not None:
                self._client = self._connect(Client)
            else:
                _worker.warm_up()  # the LocalCluster's workers inherit NUMBA_CACHE_DIR: fill it first
                self._cluster = LocalCluster(
                    n_workers=self._n or cpu_count(),
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=":0",  # a free port: never a clash with a running one
                    silence_logs=logging.ERROR,
                )
                self._client = Client(self._cluster)
        self._client.run(_worker.warm_up)
        self.workers = sum(w.get("nthreads", 1) for w in self._client.scheduler_info()["workers"].values())
        self._started = True
        return self

    def _connect(self, client_class):
        """A Client of the scheduler at the address, or ConfigError in one line within the connect timeout.

        A ``tcp://host:port`` (or ``host:port``) address is first tried with a plain TCP connection: a name
        that does not resolve or a port that refuses says so at once, without starting Dask's IO thread
        (which a failed Client leaves running)."""
        timeout = self._connect_timeout_s if self._connect_timeout_s is not None else CONNECT_TIMEOUT_S

        def refuse(exc: BaseException):
            why = " ".join(str(exc).split()) or type(exc).__name__
            if len(why) > 160:
                why = why[:157] + "..."
            return ConfigError(
                f"cannot reach the Dask scheduler at {self._address} within {timeout:g} s ({why}); "
                "check the address (tcp://host:8786) and that the scheduler runs, or use --workers N"
            )

        scheme, sep, rest = self._address.rpartition("://")
        host, colon, port = (rest if sep else self._address).rpartition(":")
        if (not sep or scheme == "tcp") and colon and port.isdigit():
            import socket

            try:
                socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
            except OSError as exc:
                raise refuse(exc) from None
        try:
            return client_class(self._address, timeout=timeout)
        except (OSError, TimeoutError, ValueError) as exc:
            raise refuse(exc) from None

    @property
    def local(self) -> bool:
        return self._cluster is not None or (self._given is None and self._address is None)

    @property
    def client(self):
        return self.start()._client

    def map(self, fn, items):
        client = self.client
        return client.gather(client.map(fn, items, pure=False))

    def run_batches(self, batches, settle_tolerance_mm, extra=()):
        from distributed import as_completed

        client = self.client
        futures = [client.submit(_worker.run_batch, b, settle_tolerance_mm, tuple(extra), pure=False) for b in batches]
        try:
            for f in as_completed(futures):
                yield f.result()
        finally:
            client.cancel(futures)

    def close(self) -> None:
        if self._client is not None and self._client is not self._given:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client, self._cluster, self._started = self._given, None, False

    def describe(self) -> str:
        where = "a client given" if self._given is not None else (self._address or "a LocalCluster")
        return f"dask ({where}, {self.workers} worker threads)"


def make_backend(
    workers: int | None = None, scheduler: str | None = None, client=None, connect_timeout_s: float | None = None
) -> Backend:
    """The backend for these options: Dask with a client or a scheduler address (reached within
    ``connect_timeout_s``, default CONNECT_TIMEOUT_S); else a pool of ``workers`` (None: every CPU);
    ``workers=1``: serial, in this process."""
    if client is not None or scheduler is not None:
        return DaskBackend(client=client, address=scheduler, connect_timeout_s=connect_timeout_s)
    if workers == 1:
        return SerialBackend()
    return PoolBackend(workers)
