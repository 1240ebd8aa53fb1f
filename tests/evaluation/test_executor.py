"""The sweeps' executor: the same rows here, in a local pool and on a Dask cluster the test starts itself."""

import socket
import time
import pytest

from ballplate.cli import main
from ballplate.core.config import load_rig
from ballplate.core.errors import ClusterError, ControllerError
from ballplate.evaluation import tuning
from ballplate.evaluation.executor import SweepExecutor, map_runs, source_fingerprint
from ballplate.evaluation.held_out import held_out_jobs, held_out_run, known_rig, run_held_out_job
from ballplate.sim.plant import HELD_OUT_SEEDS, random_plant

RIG = load_rig("default")


@pytest.fixture(scope="module")
def cluster():
    """A scheduler and two single-threaded worker processes on this machine, as `dask scheduler` and
    `dask worker` would start them on others."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as local:
        yield local.scheduler_address


def _free_port() -> int:
    """A port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_held_out_rows_are_the_same_in_this_process_a_local_pool_and_a_cluster(cluster):
    # one plant run on the rig's nominal model and one on its own, a job for each of the two workers (rows in
    # job order whatever order they finish in: test_results_come_back_in_job_order_whatever_order_they_finish_in)
    jobs = held_out_jobs(RIG, "lqr-rg", 1) + held_out_jobs(RIG, "lqr-rg", 1, rig_known=True)
    direct = [repr(held_out_run(known_rig(RIG, random_plant(s)) if known else RIG, "lqr-rg", random_plant(s),
                                s).metrics) for known in (False, True) for s in HELD_OUT_SEEDS[:1]]
    with SweepExecutor(2) as pool:
        pooled = [repr(m) for m, _ in pool.map(run_held_out_job, jobs)]
    with SweepExecutor(cluster=cluster) as remote:
        clustered = [repr(m) for m, _ in remote.map(run_held_out_job, jobs)]
    assert pooled == direct and clustered == direct


def test_a_small_tuning_run_finds_the_same_trials_on_a_cluster(cluster):
    kwargs = dict(seeds=2, budget=2, randomize=False, progress=False, prune_after=0)
    local = tuning.tune(RIG, "lqr", workers=2, **kwargs)
    remote = tuning.tune(RIG, "lqr", cluster=cluster, **kwargs)
    assert remote.history == local.history
    assert remote.best.params == local.best.params and remote.best.cost == local.best.cost
    assert remote.default.runs == local.default.runs and remote.trials == local.trials == 2


def _figure_rows(table: str) -> list[str]:
    """The table's rows less the CPU timings (per frame, in us), which no two runs share."""
    return [line for line in table.splitlines() if "(us)" not in line]


def test_bench_control_prints_the_same_table_on_a_cluster(cluster, capsys):
    argv = ["bench", "control", "--quick", "--rig", "default", "--controllers", "lqr", "--held-out-plants", "2"]
    assert main(argv) == 0
    here = _figure_rows(capsys.readouterr().out)
    assert main(argv + ["--cluster", cluster]) == 0
    assert _figure_rows(capsys.readouterr().out) == here and any("seeds 10000-10001" in r for r in here)


def test_a_runs_own_error_comes_back_as_itself_not_as_a_cluster_error(cluster):
    bad = (RIG, "no-such-controller", HELD_OUT_SEEDS[0], None, False)
    with pytest.raises(ControllerError, match="no-such-controller"):
        map_runs(run_held_out_job, [bad, bad], cluster=cluster)
    with pytest.raises(ControllerError, match="no-such-controller"):
        map_runs(run_held_out_job, [bad, bad], workers=2)


def test_results_come_back_in_job_order_whatever_order_they_finish_in(cluster):
    # the first job is the slowest (300 x the work of the last), so on two workers it finishes last
    jobs = [range(3_000_000), range(2_000_000), range(1_000_000), range(10_000)]
    expect = [n * (n - 1) // 2 for n in (3_000_000, 2_000_000, 1_000_000, 10_000)]
    assert map_runs(sum, jobs, cluster=cluster) == expect
    assert map_runs(sum, jobs, workers=2) == expect == map_runs(sum, jobs, workers=1)


def test_an_unreachable_scheduler_is_a_one_line_error_within_seconds(capsys):
    address = f"tcp://127.0.0.1:{_free_port()}"
    start = time.monotonic()
    with pytest.raises(ClusterError, match="no Dask scheduler answered within 1 s"):
        SweepExecutor(cluster=address, connect_timeout_s=1.0).map(sum, [range(2), range(3)])
    assert time.monotonic() - start < 15
    assert main(["bench", "control", "--quick", "--controllers", "lqr", "--held-out-plants", "1",
                 "--cluster", address]) == 2
    err = capsys.readouterr().err.strip()
    assert address in err and "\n" not in err


class _FakeClient:
    """A scheduler that answers with ``prints`` when asked for its workers' sources."""

    def __init__(self, prints: dict) -> None:
        self.prints = prints

    def scheduler_info(self) -> dict:
        return {"workers": {a: {} for a in self.prints}}

    def run(self, fn, on_error="raise"):
        return self.prints


def test_a_worker_with_other_sources_or_no_ballplate_is_refused():
    ex = SweepExecutor(cluster="tcp://h:8786")
    mine = source_fingerprint()
    ex._check_workers(_FakeClient({"tcp://a:1": mine, "tcp://b:1": mine}))  # all alike: accepted
    with pytest.raises(ClusterError, match="tcp://b:1 runs other ballplate sources"):
        ex._check_workers(_FakeClient({"tcp://a:1": mine, "tcp://b:1": "0" * 16}))
    with pytest.raises(ClusterError, match="tcp://a:1 cannot run ballplate.*ModuleNotFoundError"):
        ex._check_workers(_FakeClient({"tcp://a:1": ModuleNotFoundError("No module named 'ballplate'")}))
    with pytest.raises(ClusterError, match="no workers"):
        ex._check_workers(_FakeClient({}))


def test_bad_worker_counts_and_empty_addresses_are_refused():
    with pytest.raises(ClusterError, match="at least 1"):
        SweepExecutor(0)
    with pytest.raises(ClusterError, match="needs a scheduler address"):
        SweepExecutor(cluster="  ")
    assert main(["bench", "control", "--quick", "--jobs", "0"]) == 2


def test_every_run_in_a_pool_or_on_a_cluster_has_one_blas_thread(cluster):
    import operator

    import numpy  # noqa: F401  (its BLAS loaded here, before the pool forks)
    from threadpoolctl import threadpool_info

    for where in (dict(workers=2), dict(cluster=cluster)):
        infos = map_runs(operator.call, [threadpool_info] * 4, **where)
        blas = [lib["num_threads"] for info in infos for lib in info if lib["user_api"] == "blas"]
        assert blas and set(blas) == {1}, where
