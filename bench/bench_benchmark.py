"""The full benchmark's wall time (every controller x 4 payloads x 2 steps, 10 s runs, one
seed): in this process, on the local 2-process pool and on a 2-worker Dask LocalCluster."""

from __future__ import annotations

import time

from backend.control.registry import CONTROLLERS
from backend.simulation.benchmark import benchmark_grid, benchmark_row, run_benchmark
from backend.simulation.executor import executor_from

WORKERS = 2


def _timed(executor) -> tuple[float, dict]:
    """Wall time of the benchmark on `executor`, its workers' start-up (spawn, imports)
    included: what a user waits for."""
    start = time.perf_counter()
    try:
        data = run_benchmark(executor=executor)
    finally:
        executor.shutdown()
    return time.perf_counter() - start, data


def run() -> dict:
    import distributed

    figures: dict = {"controllers": len(CONTROLLERS), "rows": len(benchmark_grid())}
    start = time.perf_counter()
    serial = [benchmark_row(*args) for args in benchmark_grid()]
    figures["serial_in_process_s"] = time.perf_counter() - start
    figures["local_pool_2_s"], local = _timed(executor_from("", WORKERS))
    start = time.perf_counter()
    with distributed.LocalCluster(
        n_workers=WORKERS, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        figures["dask_cluster_start_s"] = time.perf_counter() - start
        figures["dask_local_cluster_2_s"], dask = _timed(executor_from(cluster.scheduler_address))
    rows = [{k: v for k, v in r.items() if k != "seed"} for r in serial]
    figures["identical_results"] = dask == local and local["rows"] == rows
    return figures
