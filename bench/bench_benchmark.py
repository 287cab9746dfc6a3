"""The full benchmark's wall time (every controller x 4 payloads x 2 steps, 10 s runs, one
seed): in this process, on the local 2-process pool and on a 2-worker Dask LocalCluster;
with the CPU time each took (this process's plus its ended children's: the pool's workers,
the cluster's nannies and workers; two runs on the pools, the second on warm workers)."""

from __future__ import annotations

import resource
import time

from backend.control.registry import CONTROLLERS
from backend.simulation.benchmark import benchmark_grid, benchmark_row, run_benchmark
from backend.simulation.executor import executor_from

WORKERS = 2


def _cpu_s() -> float:
    """CPU seconds of this process and of its children that have ended."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def _timed(executor) -> tuple[float, float, dict]:
    """Wall times of the benchmark on `executor`: the first run, its workers' start-up
    (spawn, imports) included - what a user waits for - then a second one on the warm
    workers (what each further study on them costs)."""
    try:
        start = time.perf_counter()
        data = run_benchmark(executor=executor)
        cold = time.perf_counter() - start
        start = time.perf_counter()
        again = run_benchmark(executor=executor)
        warm = time.perf_counter() - start
    finally:
        executor.shutdown()
    assert again == data
    return cold, warm, data


def run() -> dict:
    import distributed

    figures: dict = {"controllers": len(CONTROLLERS), "rows": len(benchmark_grid())}
    start, cpu = time.perf_counter(), _cpu_s()
    serial = [benchmark_row(*args) for args in benchmark_grid()]
    figures["serial_in_process_s"] = time.perf_counter() - start
    figures["serial_in_process_cpu_s"] = _cpu_s() - cpu
    cpu = _cpu_s()
    figures["local_pool_2_s"], figures["local_pool_2_warm_s"], local = _timed(
        executor_from("", WORKERS)
    )
    figures["local_pool_2_cpu_s"] = _cpu_s() - cpu
    start, cpu = time.perf_counter(), _cpu_s()
    with distributed.LocalCluster(
        n_workers=WORKERS, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        figures["dask_cluster_start_s"] = time.perf_counter() - start
        cold, warm, dask = _timed(executor_from(cluster.scheduler_address))
        figures["dask_local_cluster_2_s"], figures["dask_local_cluster_2_warm_s"] = cold, warm
    figures["dask_local_cluster_2_cpu_s"] = _cpu_s() - cpu
    rows = [{k: v for k, v in r.items() if k != "seed"} for r in serial]
    figures["identical_results"] = dask == local and local["rows"] == rows
    return figures
