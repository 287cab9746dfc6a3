"""LQR design, Sec 4.1: the nine-state model of Eq 4-3 and the gain of Eq 4-5."""

import dataclasses

import numpy as np
import pytest

from backend.control.lqr import LQR, THESIS_Q, THESIS_R, design_lqr, state_model
from backend.design.frequency import analyse_loop
from hardware.params import PAYLOADS, payload_model

EQ_4_5 = [2.72, 1.29, 0.40, 0.0, 0.0, 1.03, 0.05, 0.0008, 0.0]


def test_state_model_reproduces_eq_4_3():
    """Our A, B from Table 2-1..2-3 + the 10 Hz filter against Eq 4-3's printed values
    (0.1 %, 0.4 % for the base mode's 6.6 which the thesis rounds from 6.58), including
    B(9) = +5601928, the sign that makes X6 = -f."""
    A, B = state_model(payload_model(0))
    np.testing.assert_allclose(A[2, 1:3], [-4.2, -4.665], rtol=1e-3)
    np.testing.assert_allclose(A[4, 3:5], [-2852.0, -6.6], rtol=4e-3)  # 2 zeta w = 6.58
    np.testing.assert_allclose(A[8, 5:9], [-11259125, -289681, -7614, -98], rtol=1e-3)
    np.testing.assert_allclose(B[[2, 4, 8], 0], [9.5097, 1025.0, 5601928.0], rtol=1e-3)


def test_dlqr_gives_eq_4_5():
    """K from (Eq 4-3, Eq 4-4 Q and R, ZOH at 3 ms) matches Eq 4-5 to +-0.006 per element
    (ours: 2.721 1.296 0.401 0 0 1.028 0.0491 0.00077 0.00001; the thesis prints 1.29 for
    1.2956, so it truncates rather than rounds in places)."""
    design = design_lqr(payload_model(0), THESIS_Q, THESIS_R, 0.003)
    np.testing.assert_allclose(design.K, EQ_4_5, atol=0.006)
    np.testing.assert_allclose(design.K[[0, 1, 2, 5]], [2.72, 1.29, 0.40, 1.03], rtol=0.005)
    assert np.all(np.abs(design.closed_loop_poles) < 1.0)


def test_controller_computes_its_gain_from_the_model():
    for payload in PAYLOADS:
        model = payload_model(payload)
        assert tuple(design_lqr(model).K) == LQR(model).gains.K
    assert LQR(payload_model(380)).gains.K != LQR(payload_model(0)).gains.K


def test_bad_weights_are_refused():
    with pytest.raises(ValueError, match="Q must be 9x9"):
        design_lqr(Q=np.eye(3))
    with pytest.raises(ValueError, match="R must be one positive number"):
        design_lqr(R=[[0.0]])
    with pytest.raises(ValueError, match="positive semidefinite"):
        design_lqr(Q=-np.eye(9))


def _first_modes_only(model):
    return dataclasses.replace(
        model, base_modes=model.base_modes[:1], second_modes=model.second_modes[:1]
    )


def test_lqr_with_differences_is_stable_on_its_design_model_but_not_on_the_full_one():
    """The thesis's LQR omits G_3's 21 Hz mode (Sec 4.1, last paragraph). On the plant it
    was designed for (first modes only) the implemented loop, differences and all, is
    stable with wide margins (gain margin ~16, phase ~54 deg). On the full Eq 2-24 model
    the 21 Hz mode of the second gauge (residue 4434, three times the first's) spills over:
    the K7..K9 derivative gains amplify it and the loop is unstable, a closed-loop pair
    near 18 Hz with negative damping. Recorded here as a fact of the thesis's design."""
    model = payload_model(0)
    lqr = LQR(model, observer="difference")
    own = analyse_loop(lqr, _first_modes_only(model))
    assert own.stable and own.gain_margin > 10.0 and own.phase_margin_deg > 45.0
    full = analyse_loop(lqr, model)
    assert not full.stable
    worst = min(full.mode_damping, key=lambda m: m.damping)
    assert worst.damping < 0.0 and 12.0 < worst.frequency_hz < 22.0
