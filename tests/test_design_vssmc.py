"""VSSMC design check, Sec 4.2: the surface of Eq 4-6 and the reaching condition."""

import numpy as np
import pytest

from backend.control.base import new_sample
from backend.control.vssmc import VSSMC, VSSMCGains
from backend.design.vssmc import check_sliding_design


def test_surface_eigenvalues_are_eq_4_6():
    """Roots of 0.0152 s^2 + 0.2830 s + 1.0508: -13.496 and -5.1223 (to 1e-3)."""
    check = check_sliding_design()
    np.testing.assert_allclose(
        sorted(check.surface_eigenvalues.real), [-13.496, -5.1223], atol=1e-3
    )
    assert check.surface_stable


def test_reaching_condition_holds_for_eq_4_7():
    check = check_sliding_design(points=21)
    assert check.reaching and check.worst_s_sdot < 0.0
    assert check.grid_points > 9000


def test_reaching_fails_with_the_gains_swapped():
    g = VSSMCGains()
    check = check_sliding_design(VSSMCGains(k_pos=g.k_neg, k_neg=g.k_pos))
    assert not check.reaching


def test_switching_law_is_eq_4_7():
    controller = VSSMC(current_limit_a=1e9)
    s = new_sample()
    s[0] = 1.0  # x1 = theta - r = -1, S < 0, S x1 > 0: K1 = -0.0951
    assert controller.step(s) == pytest.approx(-0.0951 * -1.0)
    assert controller.terms[0] == pytest.approx(-1.0508)


def test_boundary_layer_smooths_the_switch():
    g = VSSMCGains(boundary_layer=0.1)
    assert g.switch(0.05) == pytest.approx(0.5)
    assert g.switch(-3.0) == -1.0
    with pytest.raises(ValueError, match="boundary_layer"):
        VSSMCGains(boundary_layer=-1.0)
