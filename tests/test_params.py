"""The parameter sets reproduce the thesis's own tables."""

import numpy as np
import pytest

from hardware.params import PAYLOADS, payload_model

# Table 2-1: dc gain of G_1 [dB] and its two poles, printed to 4-5 significant digits.
TABLE_2_1 = {
    0: (7.0981, [-3.4455, -1.2190]),
    75: (2.6567, [-1.7990 - 0.9449j, -1.7990 + 0.9449j]),
    150: (0.7413, [-1.5664 - 1.1015j, -1.5664 + 1.1015j]),
    380: (-4.5845, [-0.7919 - 1.0708j, -0.7919 + 1.0708j]),
}


@pytest.mark.parametrize("payload", sorted(TABLE_2_1))
def test_table_2_1_dc_gain_and_poles(payload):
    rigid = payload_model(payload).rigid
    dc_db, poles = TABLE_2_1[payload]
    assert rigid.dc_gain_db == pytest.approx(dc_db, abs=1e-3)
    computed = np.sort_complex(np.roots([1.0, rigid.a2, rigid.a3]))
    np.testing.assert_allclose(computed, np.sort_complex(poles), atol=1e-3)


def test_eq_2_24_numerators_follow_from_the_mode_tables():
    """Eq 2-24 writes the 0 g modes as polynomials: A w^2 and 2 z w match it."""
    m = payload_model(0)
    printed = [(1025.1, 6.6, 2852.3), (6758.3, 19.0, 19108), (7802.3, 44.0, 83536)]
    for mode, (num, damp, w2) in zip(m.base_modes, printed, strict=True):
        assert mode.gain * mode.omega**2 == pytest.approx(num, rel=2e-3)
        assert 2 * mode.damping * mode.omega == pytest.approx(damp, rel=0.02)
        assert mode.omega**2 == pytest.approx(w2, rel=1e-3)
    printed = [(-1419, 9.154, 2852.3), (4434.3, 21.6129, 17410)]
    for mode, (num, damp, w2) in zip(m.second_modes, printed, strict=True):
        assert mode.gain * mode.omega**2 == pytest.approx(num, rel=2e-3)
        assert 2 * mode.damping * mode.omega == pytest.approx(damp, rel=2e-3)
        assert mode.omega**2 == pytest.approx(w2, rel=1e-3)


def test_every_payload_has_three_base_and_two_second_modes():
    assert sorted(PAYLOADS) == [0, 75, 150, 380]
    for m in PAYLOADS.values():
        assert len(m.base_modes) == 3 and len(m.second_modes) == 2


def test_unknown_payload_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown payload 5 g"):
        payload_model(5)
