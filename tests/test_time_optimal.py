"""The physical limit: the time-optimal rest-to-rest move of G_R (Eq 2-4 ... 2-9)
under |u| <= 5 A, checked against an independent shooting of the ODE and a linear programme
on a 1 ms grid."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.integrate
import scipy.optimize

from backend.design.time_optimal import (
    rigid_state_space,
    time_optimal_move,
    time_optimal_table,
)
from hardware.params import PAYLOADS, payload_model

CASES = [(p, s) for p in PAYLOADS for s in (30.0, 100.0)]


def test_the_issues_figures_100_deg_in_1_12_s_at_0_g_and_2_25_s_at_380_g():
    """ "about 1.12 s at 0 g and 2.25 s at 380 g" (G_R's gain falls ninefold),
    within 0.01 s; the table is keyed as the benchmark's `time_optimal_s`."""
    table = time_optimal_table(PAYLOADS, (30, 100))
    assert table["0"]["100"] == pytest.approx(1.12, abs=0.01)
    assert table["380"]["100"] == pytest.approx(2.25, abs=0.01)
    assert set(table) == {"0", "75", "150", "380"} and set(table["75"]) == {"30", "100"}
    for p in table:  # heavier is slower, longer is slower
        assert table[p]["30"] < table[p]["100"]
    assert table["0"]["100"] < table["75"]["100"] < table["150"]["100"] < table["380"]["100"]


@pytest.mark.parametrize(("payload", "step_deg"), CASES)
def test_shooting_the_ode_with_the_bang_bang_input_ends_at_rest_on_target(payload, step_deg):
    """Independent of the matrix exponential: theta''' = -a2 theta'' - a3 theta' + b1 u
    integrated interval by interval (solve_ivp, rtol 1e-11) with the move's current ends
    within 1e-6 rad of the step with speed and acceleration under 1e-6."""
    move = time_optimal_move(payload, math.radians(step_deg))
    r = payload_model(payload).rigid
    t1, t2 = move.switch_times_s
    x = np.zeros(3)
    for start, end in ((0.0, t1), (t1, t2), (t2, move.duration_s)):
        u = float(move.current(np.array([0.5 * (start + end)]))[0])

        def ode(_t, y, u=u):
            return [y[1], y[2], -r.a3 * y[1] - r.a2 * y[2] + r.b1 * u]

        x = scipy.integrate.solve_ivp(ode, (start, end), x, rtol=1e-11, atol=1e-13).y[:, -1]
    assert x[0] == pytest.approx(math.radians(step_deg), abs=1e-6)
    assert abs(x[1]) < 1e-6 and abs(x[2]) < 1e-6
    during = np.linspace(0, move.duration_s, 1000, endpoint=False)
    assert np.all(np.abs(move.current(during)) == 5.0)


def _reachable(payload: int, step_rad: float, n: int, h: float) -> bool:
    """Whether some |u| <= 5 A held for n periods h (ZOH) ends at rest at step_rad: an LP."""
    A, B = rigid_state_space(payload_model(payload))
    sysd = control.c2d(control.ss(A, B.reshape(3, 1), np.eye(3), np.zeros((3, 1))), h)
    Ad, Bd = np.asarray(sysd.A), np.asarray(sysd.B)[:, 0]
    # x_n = sum_k Ad^(n-1-k) Bd u_k
    columns = np.empty((3, n))
    v = Bd.copy()
    for k in range(n - 1, -1, -1):
        columns[:, k] = v
        v = Ad @ v
    result = scipy.optimize.linprog(
        np.zeros(n), A_eq=columns, b_eq=[step_rad, 0.0, 0.0], bounds=[(-5.0, 5.0)] * n
    )
    return result.status == 0


@pytest.mark.parametrize(("payload", "step_deg"), [(0, 100.0), (380, 100.0), (75, 30.0)])
def test_no_input_on_a_1_ms_grid_gets_there_sooner(payload, step_deg):
    """Optimality, by a linear programme over every |u| <= 5 A input on a 1 ms ZOH grid: no
    input of floor(t_f / 1 ms) periods ends at rest on target, one of two periods more does."""
    h = 1e-3
    move = time_optimal_move(payload, math.radians(step_deg))
    n = math.floor(move.duration_s / h)
    assert not _reachable(payload, math.radians(step_deg), n, h)
    assert _reachable(payload, math.radians(step_deg), n + 2, h)


def test_a_negative_step_mirrors_and_bad_input_is_named():
    up = time_optimal_move(0, math.radians(100))
    down = time_optimal_move(0, -math.radians(100))
    assert down.duration_s == pytest.approx(up.duration_s, rel=1e-12)
    assert down.current(np.array([0.1]))[0] == -5.0 and up.current(np.array([0.1]))[0] == 5.0
    with pytest.raises(ValueError, match="step_rad"):
        time_optimal_move(0, 0.0)
    with pytest.raises(ValueError, match="current_limit_a"):
        time_optimal_move(0, 1.0, current_limit_a=-1.0)
