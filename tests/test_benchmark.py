"""The benchmark's rows equal `flexlab simulate`'s report, the metrics
follow their definitions on the recorded signals, a real Dask `LocalCluster` gives exactly
the local pool's results, and the Monte Carlo draws are the stated perturbations."""

from __future__ import annotations

import json
import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from test_worker_process import wait_for

from backend.app.jobs import Jobs
from backend.app.settings import Settings
from backend.cli import main
from backend.design.time_optimal import time_optimal_move
from backend.simulation.benchmark import (
    METRIC_KEYS,
    TARGETS,
    benchmark_job,
    benchmark_row,
    model_uncertainty,
    robustness,
    run_benchmark,
)
from backend.simulation.executor import SCHEDULER_ENV, DaskExecutor, executor_from
from hardware.linear import linear_plant
from hardware.params import BACKLASH, FRICTION, payload_model
from hardware.plant import Plant

distributed = pytest.importorskip("distributed")

TINY = {"payloads": (0,), "steps_deg": (30.0,), "controllers": ("pidp", "lqr"), "duration_s": 2.0}
"""Two controllers x one payload x one step, 2 s runs: a benchmark in a few seconds."""


@pytest.fixture(scope="module")
def cluster():
    """A real two-process Dask cluster on this machine (one thread per worker)."""
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as c:
        yield c


def test_a_benchmark_row_equals_flexlab_simulate_and_its_definitions(capsys, tmp_path):
    """ "flexlab simulate --controller NAME with the same options must give the
    same metrics as the benchmark's row" - exactly equal (PID, thesis gains, 0 g, 30 deg,
    seed 3, 3 s). And each metric recomputed from simulate's CSV (9 significant digits) by its
    definition, within 1e-6: settling into +-1 deg, the mean error over the last 0.5 s,
    the second strain's RMS about its mean from the time-optimal move's end + 0.5 s."""
    csv = tmp_path / "run.csv"
    argv = "simulate --controller pid --payload 0 --step-deg 30 --seed 3 --duration 3 --json"
    assert main([*argv.split(), "--csv", str(csv)]) == 0
    report = json.loads(capsys.readouterr().out)
    row = benchmark_row("pid", 0, 30.0, 3, duration_s=3.0)
    assert {k: row[k] for k in METRIC_KEYS} == {k: report[k] for k in METRIC_KEYS}
    assert row["gains"] == report["gains"]
    assert (row["gains"]["kp"], row["gains"]["ki"]) == (2.9, 1.5)
    t, r, angle, _, _, second, _ = np.loadtxt(csv, delimiter=",", skiprows=1).T
    outside = np.flatnonzero(np.abs(angle - r[-1]) > math.radians(1.0))
    assert outside[-1] < len(t) - 1  # it settles
    settle = t[outside[-1] + 1]
    assert row["settle_1deg_s"] == pytest.approx(settle, abs=1e-6)
    optimal = time_optimal_move(0, math.radians(30.0)).duration_s
    assert row["settle_ratio_to_optimal"] == pytest.approx(settle / optimal, rel=1e-6)
    assert row["final_error_deg"] == pytest.approx(
        np.degrees(np.mean((r - angle)[-167:])), abs=1e-6
    )
    window = second[t >= optimal + 0.5 - 1e-9]
    rms = np.sqrt(np.mean((window - window.mean()) ** 2))
    assert row["second_strain_residual_rms_v"] == pytest.approx(rms, abs=1e-6)
    assert row["adc_saturated_ticks"] == 0 and row["stable_linear"] is True


def test_dask_local_cluster_gives_exactly_the_local_pools_benchmark(cluster):
    """ "results identical to the local pool" on a real LocalCluster - the whole
    JSON (rows, limits, decimated responses) compared exactly; PIDP and the LQR (designed
    in the worker), whose margins' last bits would follow the BLAS's thread count (one on
    a Dask worker) but for their 6 significant digits."""
    local = executor_from("", workers=1)
    assert isinstance(local, ProcessPoolExecutor)
    try:
        on_pool = run_benchmark(executor=local, responses=True, **TINY)
    finally:
        local.shutdown()
    dask = executor_from(cluster.scheduler_address)
    assert isinstance(dask, DaskExecutor)
    try:
        on_dask = run_benchmark(executor=dask, responses=True, **TINY)
    finally:
        dask.shutdown()
    assert on_dask == on_pool
    assert [(r["controller"], r["payload_g"], r["step_deg"]) for r in on_pool["rows"]] == [
        ("pidp", 0, 30.0),
        ("lqr", 0, 30.0),
    ]
    assert on_pool["time_optimal_s"] == {"0": {"30": pytest.approx(0.726, abs=0.001)}}
    response = on_pool["responses"]["0"]["30"]["lqr"]
    assert len(response["t"]) == len(response["angle_deg"]) <= 500


def test_the_scheduler_setting_selects_the_executor_and_the_apps_jobs_run_there(
    cluster, monkeypatch
):
    """FLEXLAB_DASK_SCHEDULER names the cluster: executor_from() and the app's Settings
    follow it, "" is the local pool whatever it says; a Jobs pool on the cluster runs a
    job's parts and combines them as the local pool does (tests/test_jobs.py), the
    benchmark's job too."""
    monkeypatch.delenv(SCHEDULER_ENV, raising=False)
    pool = executor_from()
    assert isinstance(pool, ProcessPoolExecutor)
    pool.shutdown()
    monkeypatch.setenv(SCHEDULER_ENV, cluster.scheduler_address)
    assert Settings().dask_scheduler == cluster.scheduler_address
    with pytest.raises(ValueError, match="unknown address scheme 'nope'"):
        Settings(dask_scheduler="nope://x:1")  # refused at start, not at the first job
    pool = executor_from()
    assert isinstance(pool, DaskExecutor) and pool.address == cluster.scheduler_address
    assert list(pool.map(pow, [2, 3], [10, 2])) == [1024, 9]
    pool.shutdown()
    pool = executor_from("")
    assert isinstance(pool, ProcessPoolExecutor)
    pool.shutdown()
    jobs = Jobs(scheduler=cluster.scheduler_address)
    try:
        sizes = (10, 100, 1000, 5, 7)
        job = jobs.submit("sums", [(sum, (range(n),)) for n in sizes], list)
        assert jobs.run(sum, range(4)) == 6
        wait_for(lambda: job.status != "running", what="the job on the cluster")
        # two parts at a time (the cluster's two worker threads), combined in their order
        assert jobs._lanes() == 2
        assert (job.status, job.done, job.result) == ("completed", 5, [45, 4950, 499500, 10, 21])
        parts, combine = benchmark_job(**TINY, responses=False)
        job = jobs.submit("benchmark", parts, combine)
        wait_for(lambda: job.status != "running", timeout_s=60.0, what="the benchmark job")
        assert job.status == "completed" and job.done == 2
        assert [r["controller"] for r in job.result["rows"]] == ["pidp", "lqr"]
    finally:
        jobs.shutdown()


def test_draws_of_model_uncertainty_are_the_stated_perturbations_and_reproducible():
    """The robustness study's uncertainty: mode frequencies x U(0.9, 1.1) (the plant's G_L poles
    move with them: |s| = 2 pi f within 1e-9), damping x U(0.7, 1.3), friction x U(0.7,
    1.3), backlash U(0, 4) deg; the same seed and draw give the same plant, another draw
    another."""
    nominal = payload_model(380)
    u = model_uncertainty(380, seed=5, draw=2)
    assert u == model_uncertainty(380, seed=5, draw=2)
    assert u != model_uncertainty(380, seed=5, draw=3) != model_uncertainty(380, seed=6, draw=2)
    for i, (m, m0) in enumerate(zip(u.model.base_modes, nominal.base_modes, strict=True)):
        assert m.frequency_hz == pytest.approx(m0.frequency_hz * u.frequency_factors[i])
        assert m.damping == pytest.approx(m0.damping * u.damping_factors[i])
        assert m.frequency_hz != m0.frequency_hz
    assert all(0.9 <= f <= 1.1 for f in u.frequency_factors)
    assert all(0.7 <= z <= 1.3 for z in u.damping_factors)
    assert 0.7 <= u.friction_factor <= 1.3 and 0.0 < u.backlash_deg < 4.0
    plant = Plant(u.model, options=u.options, seed=u.noise_seed)
    f = u.options.friction_params
    assert f.breakaway_a == pytest.approx(FRICTION.breakaway_a * u.friction_factor)
    assert f.kinetic_a == pytest.approx(FRICTION.kinetic_a * u.friction_factor)
    assert u.options.backlash_params.gap_deg == u.backlash_deg != BACKLASH.gap_deg
    assert u.options.film_params.break_deg < u.backlash_deg
    poles_hz = np.abs(np.linalg.eigvals(linear_plant(plant.model).A)) / (2 * math.pi)
    for m in plant.model.base_modes + plant.model.second_modes:
        assert np.min(np.abs(poles_hz - m.frequency_hz)) < 1e-9


def test_robustness_is_deterministic_by_seed_on_any_executor(cluster):
    """The study's shares from two draws per payload are equal on the cluster and in this
    process (no executor state reaches the results); each share is a fraction of the draws
    and "every target" is met no more often than any one target."""
    dask = executor_from(cluster.scheduler_address)
    try:
        study = robustness("pd", (0,), draws=2, seed=1, executor=dask, duration_s=2.0)
        again = robustness("pd", (0,), draws=2, seed=1, executor=dask, duration_s=2.0)
    finally:
        dask.shutdown()
    assert study == again
    assert (study["controller"], study["draws"]) == ("pd", 2)
    share = study["payloads"]["0"]
    assert set(share["per_target"]) == set(TARGETS)
    assert all(v in (0.0, 0.5, 1.0) for v in share["per_target"].values())
    assert share["share_meeting_targets"] <= min(share["per_target"].values())
    assert share["per_target"]["peak_current"] == 1.0  # the controller clamps at 5 A


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--payload", "42"], "--payload: invalid choice: 42"),
        (["--seeds", "0"], "--seeds: must be positive"),
        (["--controller", "nope"], "--controller: invalid choice: 'nope'"),
        (["--step-deg", "0"], "--step-deg: must be non-zero"),
        (["--scheduler", "nope://x:1"], "--scheduler nope://x:1: unknown address scheme"),
        (["--scheduler", "tcp://127.0.0.1:1"], "--scheduler tcp://127.0.0.1:1: "),
    ],
)
def test_bad_input_is_one_line_and_exit_status_2(capsys, argv, message):
    try:
        status = main(["benchmark", *argv])
    except SystemExit as exc:
        status = exc.code
    err = capsys.readouterr().err
    assert status == 2
    assert message in err and err.count("\n") == 1


def test_the_cli_prints_the_json_or_a_table(capsys, cluster):
    """`flexlab benchmark ... --json` prints the benchmark's JSON (one row per controller,
    payload and step); without --json a table with one line per row."""
    argv = ["benchmark", "--payload", "0", "--step-deg", "30", "--controller", "pd", "vssmc"]
    argv += ["--duration", "1", "--scheduler", cluster.scheduler_address]
    assert main([*argv, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [r["controller"] for r in data["rows"]] == ["pd", "vssmc"]
    assert data["rows"][1]["stable_linear"] is None  # the switching law: no linear form
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "time-optimal move [s]:" and len(lines) == 5


def test_the_pd_gain_surface_on_the_cluster_is_the_local_one(cluster):
    """The PD gain surface (Sec 3.1, Eq 3-1) through the executor interface -
    a 4 x 4 grid of 2 s runs on the full simulator, every array equal to the in-process
    surface's."""
    from backend.design.pd_gains import optimise_pd

    grid = {"kp": np.linspace(1.0, 2.9, 4), "kd": np.linspace(0.5, 1.4, 4), "duration_s": 2.0}
    dask = executor_from(cluster.scheduler_address)
    try:
        remote = optimise_pd(executor=dask, **grid)
    finally:
        dask.shutdown()
    local = optimise_pd(**grid)
    for name in ("cost", "iae", "peak_current_a", "overshoot", "settling_time_s", "feasible"):
        np.testing.assert_array_equal(getattr(remote, name), getattr(local, name))
    assert remote.best == local.best


def test_with_seeds_each_row_is_the_mean_over_the_noise_seeds(cluster):
    """The benchmark's "--seeds N": PD at 0 g, 30 deg, 1.5 s, seeds 0 and 1 - the row's metrics
    are the two seeds' rows' means (exactly: the same arithmetic), "seeds": 2, the linear
    analysis (no noise in it) the same for both."""
    dask = executor_from(cluster.scheduler_address)
    try:
        data = run_benchmark(
            (0,), (30.0,), seeds=2, controllers=("pd",), executor=dask, duration_s=1.5
        )
    finally:
        dask.shutdown()
    (row,) = data["rows"]
    one, two = (benchmark_row("pd", 0, 30.0, seed, duration_s=1.5) for seed in (0, 1))
    assert row["seeds"] == 2 and "seed" not in row
    for key in ("overshoot", "final_error_deg", "second_strain_residual_rms_v"):
        assert row[key] == float(np.mean([one[key], two[key]]))
    assert one["final_error_deg"] != two["final_error_deg"]  # the noise differs
    assert row["gain_margin"] == one["gain_margin"] == two["gain_margin"]
