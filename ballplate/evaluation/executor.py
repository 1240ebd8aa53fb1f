"""Where a sweep's runs run: in this process, in local processes, or on a Dask cluster.

Why one executor for every sweep (the held-out plants of ``bench control``, the tuner's
trials, the benchmark scripts): each is a list of independent, seeded runs whose
results are gathered in job order, so where they run cannot change a row. The
executor only decides where: here (one worker), a local process pool (several), or
the workers of a Dask scheduler (``cluster="tcp://host:8786"``) on many machines.

Each run in a pool or on a cluster gets one BLAS thread: a sweep already fills the
cores with runs, and two runs of two threads each on a 2-core machine were several
times slower than two of one. Before a cluster runs anything, every worker's
ballplate sources are checked against this one's: a worker with other code would
give other rows.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from ballplate.core.errors import ClusterError

CONNECT_TIMEOUT_S = 5.0
_BLAS_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_blas_limited = False


def one_blas_thread() -> None:
    """Limit this process to one BLAS thread: the variables for a BLAS loaded later, threadpoolctl for one
    already loaded (numpy, inherited through a fork)."""
    global _blas_limited
    if _blas_limited:
        return
    for var in _BLAS_VARIABLES:
        os.environ[var] = "1"
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")
    _blas_limited = True


@dataclass(frozen=True)
class _Job:
    """One run as the cluster receives it: boxed, so that Dask takes a tuple of arguments as data, not as a task."""

    fn: object
    args: object


def _run_job(job: _Job):
    one_blas_thread()
    return job.fn(job.args)


def source_fingerprint() -> str:
    """A digest of the ballplate package's sources and the numeric libraries' versions: two processes with the
    same digest compute the same rows."""
    import hashlib
    from pathlib import Path

    import numpy
    import scipy

    import ballplate

    root = Path(ballplate.__file__).parent
    digest = hashlib.sha256(f"numpy {numpy.__version__} scipy {scipy.__version__}".encode())
    for path in sorted(root.rglob("*")):
        if path.suffix in (".py", ".toml") and "__pycache__" not in path.parts:
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _progress_bar(total: int, progress: bool, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, leave=False, disable=not progress)


class SweepExecutor:
    """Runs ``fn(job)`` for each job of a sweep and returns the results in job order.

    Parameters
    ----------
    workers : int
        Local processes (1: in this process, one run after another). Ignored with ``cluster``.
    cluster : str, optional
        A Dask scheduler's address (``tcp://host:8786``): the runs go to its workers.
    connect_timeout_s : float
        How long to wait for the scheduler before giving up with a :class:`ClusterError`.

    Use it as a context manager (or call :meth:`close`): a pool's processes and a cluster's
    connection are kept between :meth:`map` calls, which a tuner makes once a trial.
    """

    def __init__(self, workers: int = 1, cluster: str | None = None,
                 connect_timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        if cluster is None and (not isinstance(workers, int) or workers < 1):
            raise ClusterError(f"--jobs: need at least 1 worker, got {workers}")
        if cluster is not None and not str(cluster).strip():
            raise ClusterError("--cluster: needs a scheduler address, e.g. tcp://host:8786")
        self.workers = workers
        self.cluster = cluster.strip() if cluster is not None else None
        self.connect_timeout_s = connect_timeout_s
        self._pool = None
        self._client = None

    def __enter__(self) -> SweepExecutor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop the local pool's processes and drop the cluster connection (the cluster itself keeps running)."""
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None
        if self._client is not None:
            self._client.close()
            self._client = None

    def map(self, fn, jobs, *, progress: bool = False, desc: str = "runs") -> list:
        """``[fn(job) for job in jobs]``, wherever this executor runs them.

        ``fn`` must be picklable by reference (a module-level function) or by value (a script's own,
        for a cluster); an exception a run raises is raised here, the first in job order.
        """
        jobs = list(jobs)
        if self.cluster:
            return self._map_cluster(fn, jobs, progress, desc)
        if self.workers == 1 or len(jobs) < 2:
            with _progress_bar(len(jobs), progress, desc) as bar:
                results = []
                for job in jobs:
                    results.append(fn(job))
                    bar.update(1)
                return results
        return self._map_pool(fn, jobs, progress, desc)

    def _map_pool(self, fn, jobs: list, progress: bool, desc: str) -> list:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        if self._pool is None:
            self._pool = ProcessPoolExecutor(self.workers, initializer=one_blas_thread)
        futures = [self._pool.submit(fn, job) for job in jobs]
        with _progress_bar(len(jobs), progress, desc) as bar:
            for _ in as_completed(futures):
                bar.update(1)
        return [f.result() for f in futures]

    def _map_cluster(self, fn, jobs: list, progress: bool, desc: str) -> list:
        client = self.connect()
        from distributed import as_completed

        futures = client.map(_run_job, [_Job(fn, job) for job in jobs], pure=False)
        try:
            with _progress_bar(len(jobs), progress, desc) as bar:
                for _ in as_completed(futures, loop=client.loop):
                    bar.update(1)
            return [f.result() for f in futures]
        except Exception as exc:
            lost = _cluster_failure(exc)
            if lost is None:
                raise  # the run's own error (a BallplateError the caller handles, or a bug to see in full)
            raise ClusterError(f"--cluster {self.cluster}: {lost}") from None
        finally:
            client.cancel(futures)

    def connect(self):
        """The client of ``self.cluster``, checked once: reachable, and every worker running this ballplate."""
        if self._client is not None:
            return self._client
        try:
            from distributed import Client
        except ImportError:
            raise ClusterError("--cluster: needs Dask distributed (pip install 'ballplate[cluster]')") from None
        import warnings

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a version mismatch is reported below, as the rows it would change
                client = Client(self.cluster, timeout=f"{self.connect_timeout_s}s", set_as_default=False)
        except Exception as exc:  # OSError, TimeoutError, ValueError for a malformed address
            reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise ClusterError(f"--cluster {self.cluster}: no Dask scheduler answered within "
                               f"{self.connect_timeout_s:g} s ({reason[:160]})") from None
        try:
            self._check_workers(client)
        except BaseException:
            client.close()
            raise
        self._client = client
        return client

    def _check_workers(self, client) -> None:
        """A cluster with no workers, or one whose workers cannot import this ballplate or run other code, is refused."""
        workers = client.scheduler_info().get("workers", {})
        if not workers:
            raise ClusterError(f"--cluster {self.cluster}: the scheduler has no workers "
                               f"(start some with `dask worker {self.cluster} --nthreads 1`)")
        try:
            prints = client.run(source_fingerprint, on_error="return")
        except Exception as exc:
            raise ClusterError(f"--cluster {self.cluster}: the workers could not be asked for their ballplate "
                               f"({type(exc).__name__})") from None
        mine = source_fingerprint()
        for address, theirs in sorted(prints.items()):
            if isinstance(theirs, BaseException):
                raise ClusterError(f"--cluster {self.cluster}: worker {address} cannot run ballplate "
                                   f"({type(theirs).__name__}: {str(theirs)[:120]}); install this ballplate there")
            if theirs != mine:
                raise ClusterError(f"--cluster {self.cluster}: worker {address} runs other ballplate sources or "
                                   f"numpy/scipy versions than this one (its rows would differ); install the same there")


def _cluster_failure(exc: BaseException) -> str | None:
    """What went wrong with the cluster itself (a worker lost, the connection dropped), or None for the run's
    own error."""
    from concurrent.futures import CancelledError

    from distributed import KilledWorker
    from distributed.comm.core import CommClosedError

    if isinstance(exc, KilledWorker):
        return "a run's workers died while running it (out of memory or stopped)"
    if isinstance(exc, (CommClosedError, CancelledError, TimeoutError)):
        return f"the connection to the scheduler was lost ({type(exc).__name__})"
    return None


def map_runs(fn, jobs, *, cluster: str | None = None, workers: int | None = None, progress: bool = False,
             desc: str = "runs") -> list:
    """``[fn(job) for job in jobs]`` in job order: in local processes (``workers``, default one per core) or on
    the Dask cluster at ``cluster``. A one-off :class:`SweepExecutor`."""
    with SweepExecutor(workers or os.cpu_count() or 1, cluster) as executor:
        return executor.map(fn, jobs, progress=progress, desc=desc)
