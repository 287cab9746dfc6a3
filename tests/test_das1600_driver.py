"""The DAS-1600 driver on the emulated card: start-up, decoding, outputs, faults."""

import errno
import itertools

import numpy as np
import pytest

from hardware.daq import (
    BoardConfigurationError,
    BoardNotFoundError,
    ChannelMap,
    ConversionTimeoutError,
    DaqConfig,
    DaqError,
    DaqIOError,
    Das1600Config,
    Das1600Daq,
    EmulatedDas1600,
    MotorOutput,
    SelfCheckError,
)
from hardware.daq import das1600 as reg
from hardware.sensors import ADC_LSB_V, ANGLE, BASE_STRAIN, SECOND_STRAIN, SPEED

BASE = 0x300
DAC_LSB_V = 10.0 / 4096


def fake_clock(step_s: float = 1e-4):
    """A monotonic clock that advances `step_s` per call: timeouts without sleeping."""
    ticks = itertools.count()
    return lambda: next(ticks) * step_s


def opened(card=None, clock=None, **config):
    card = card or EmulatedDas1600(record=True)
    daq = Das1600Daq(DaqConfig(**config), port=card, clock=clock or fake_clock())
    return daq.open(), card


def outputs_zero(card: EmulatedDas1600) -> bool:
    return card.dac_codes == [0, 0] and card.do_latch == 0


def test_open_reads_the_board_id_before_writing_anything():
    _, card = opened()
    assert card.port_log[0] == ("in", BASE + reg.DIO, 0xC0)


def test_open_enables_das1600_mode_software_trigger_and_zeroes_outputs():
    card = EmulatedDas1600(record=True)
    card.dac_codes[:] = [3000, 4000]
    card.do_latch = 0xF
    daq, _ = opened(card)
    assert card.das1600_mode and not card.conversions_disabled
    assert card.control == 0
    assert ("out", BASE + 0x406, 0x40) in card.port_log
    assert outputs_zero(card)
    assert card.conversions == 4, "self-check converts every mapped input once"
    assert daq.is_open


def test_configurable_base_address():
    daq, card = opened(
        EmulatedDas1600(base_address=0x220), das1600=Das1600Config(base_address=0x220)
    )
    assert card.das1600_mode
    daq.close()


def test_no_board_at_the_address_is_a_clear_error_and_nothing_is_written():
    card = EmulatedDas1600(base_address=0x220, record=True)
    with pytest.raises(BoardNotFoundError, match=r"no DAS-1601/1602 at base address 0x300.*0xFF"):
        opened(card)
    assert all(kind == "in" for kind, _, _ in card.port_log)


def test_wrong_board_id_is_named():
    card = EmulatedDas1600(board_id=0x80, record=True)
    with pytest.raises(BoardNotFoundError, match="ID bits read 0x80"):
        opened(card)
    assert all(kind == "in" for kind, _, _ in card.port_log)


@pytest.mark.parametrize("base_address", [0x305, 0x50, 0x400, -0x10, "0x300", True])
def test_bad_base_address_is_refused_at_configuration(base_address):
    with pytest.raises(ValueError, match=r"das1600.base_address .* multiple of 0x10"):
        Das1600Config(base_address=base_address)


def test_unipolar_jumper_is_refused_with_outputs_zeroed():
    card = EmulatedDas1600(unipolar=True)
    card.dac_codes[:] = [4000, 4000]
    with pytest.raises(BoardConfigurationError, match="unipolar"):
        opened(card)
    assert outputs_zero(card)


def test_channel_map_beyond_eight_differential_inputs_is_refused():
    channels = ChannelMap(angle=9)
    with pytest.raises(BoardConfigurationError, match=r"8 differential.*angle=9"):
        opened(EmulatedDas1600(), das1600=Das1600Config(channels=channels))
    card = EmulatedDas1600(sixteen_single_ended=True)
    daq, _ = opened(card, das1600=Das1600Config(channels=channels))
    card.input_volts[9] = 1.0
    assert daq.read()[ANGLE] == pytest.approx(0.5, abs=ADC_LSB_V)


def test_conversion_that_never_finishes_fails_open_and_leaves_outputs_zero():
    card = EmulatedDas1600()
    card.stall_conversions = True
    card.dac_codes[:] = [4000, 4000]
    daq = Das1600Daq(DaqConfig(), port=card, clock=fake_clock())
    with pytest.raises(SelfCheckError, match=r"angle input \(A/D channel 0\).*did not finish"):
        daq.open()
    assert outputs_zero(card)
    assert not daq.is_open
    with pytest.raises(DaqError, match="not open"):
        daq.write(1.0)


def test_channel_map_and_calibration_give_si():
    channels = ChannelMap(angle=4, speed=6, base_strain=0, second_strain=7)
    daq, card = opened(das1600=Das1600Config(channels=channels))
    card.input_volts[[4, 6, 0, 7]] = [1.0, -2.0, 0.3, -0.4]
    measured = daq.read()
    np.testing.assert_allclose(daq.volts, [1.0, -2.0, 0.3, -0.4], atol=ADC_LSB_V / 2)
    np.testing.assert_allclose(measured, [0.5, -2.0, 0.3, -0.4], atol=ADC_LSB_V / 2)
    sample = np.zeros(5)
    assert daq.read(out=sample[1:]) is not daq.measured
    np.testing.assert_array_equal(sample[1:], measured)


def test_gain_codes_per_signal_refine_the_strain_inputs():
    config = Das1600Config(gain_codes=(0, 0, 3, 2))
    daq, card = opened(das1600=config)
    card.input_volts[[2, 3]] = [0.1234, -0.3456]
    daq.read()
    assert daq.volts[BASE_STRAIN] == pytest.approx(0.1234, abs=ADC_LSB_V / 16)
    assert daq.volts[SECOND_STRAIN] == pytest.approx(-0.3456, abs=ADC_LSB_V / 8)


def test_dac_written_low_byte_then_high_byte():
    daq, card = opened()
    card.port_log.clear()
    daq.write(2.5)
    dac0 = [(port, value) for kind, port, value in card.port_log if port in (BASE + 4, BASE + 5)]
    code = round(2.5 / 0.5 / DAC_LSB_V)
    assert dac0 == [(BASE + 4, (code & 0xF) << 4), (BASE + 5, code >> 4)]
    assert card.dac_codes[0] == code


@pytest.mark.parametrize("positive_is_high", [True, False])
def test_direction_as_a_logic_level_on_dac1(positive_is_high):
    daq, card = opened(motor=MotorOutput(positive_is_high=positive_is_high))
    high_code = round(5.0 / DAC_LSB_V)
    daq.write(1.5)
    assert card.dac_volts(0) == pytest.approx(3.0, abs=DAC_LSB_V)
    assert card.dac_codes[1] == (high_code if positive_is_high else 0)
    daq.write(-1.5)
    assert card.dac_volts(0) == pytest.approx(3.0, abs=DAC_LSB_V)
    assert card.dac_codes[1] == (0 if positive_is_high else high_code)
    daq.write(0.0)
    assert card.dac_codes == [0, 0]


def test_direction_on_a_digital_output_bit_keeps_a_shadow():
    motor = MotorOutput(direction="digital", direction_bit=2)
    daq, card = opened(motor=motor)
    daq.write(1.0)
    assert card.do_latch == 0b0100 == daq.do_shadow
    assert card.dac_codes[1] == 0
    daq.write(-1.0)
    assert card.do_latch == 0 == daq.do_shadow
    daq.write(1.0)
    daq.close()
    assert outputs_zero(card)


def test_magnitude_on_dac1_with_a_bipolar_dac():
    motor = MotorOutput(magnitude_dac=1, direction_dac=0)
    config = Das1600Config(dac_range_v=(-10.0, 10.0))
    daq, card = opened(EmulatedDas1600(dac_range_v=(-10.0, 10.0)), motor=motor, das1600=config)
    assert card.dac_codes == [2048, 2048], "0 V on a bipolar D/A is mid-scale"
    daq.write(-2.0)
    assert card.dac_volts(1) == pytest.approx(4.0, abs=20.0 / 4096)
    assert card.dac_volts(0) == pytest.approx(0.0)


def test_commanded_current_is_the_quantised_and_saturated_current():
    daq, card = opened()
    lsb_a = 0.5 * DAC_LSB_V
    for current_a in np.linspace(-4.9, 4.9, 41):
        commanded_a = daq.write(current_a)
        assert abs(commanded_a - current_a) <= lsb_a / 2
        assert commanded_a == daq.commanded_current_a
    assert daq.write(7.0) == pytest.approx(5.0, abs=lsb_a)
    assert daq.write(-7.0) == pytest.approx(-5.0, abs=lsb_a)
    assert daq.write(lsb_a / 3) == 0.0
    assert card.dac_codes == [0, 0]


def test_close_zeroes_the_outputs_and_is_idempotent():
    daq, card = opened()
    daq.write(3.0)
    assert card.dac_codes[0] > 0
    daq.close()
    daq.close()
    assert outputs_zero(card)
    assert daq.commanded_current_a == 0.0


def test_an_exception_inside_the_with_block_leaves_outputs_zero():
    card = EmulatedDas1600()
    daq = Das1600Daq(DaqConfig(), port=card, clock=fake_clock())
    with pytest.raises(RuntimeError), daq:
        daq.write(-3.0)
        raise RuntimeError("controller blew up")
    assert outputs_zero(card)


def test_port_error_mid_run_zeroes_outputs_and_latches_the_fault():
    daq, card = opened()
    daq.write(3.0)
    card.fail_io(after_accesses=5, count=1)
    with pytest.raises(DaqIOError, match=r"read failed.*Input/output error.*outputs zeroed"):
        daq.read()
    assert outputs_zero(card)
    assert daq.commanded_current_a == 0.0
    with pytest.raises(DaqError, match="failed earlier"):
        daq.write(1.0)
    daq.close()
    daq.open()
    assert daq.write(1.0) == pytest.approx(1.0, abs=0.001)


def test_persistent_port_error_says_the_motor_may_still_be_driven():
    daq, card = opened()
    daq.write(3.0)
    card.fail_io(count=None)
    with pytest.raises(DaqIOError, match="cut the amplifier power"):
        daq.write(1.0)
    assert np.isnan(daq.commanded_current_a)


def test_close_that_cannot_zero_says_so_and_still_releases():
    daq, card = opened()
    daq.write(3.0)
    card.fail_io(count=None)
    with pytest.raises(DaqIOError, match=r"at close failed.*cut the amplifier power"):
        daq.close()
    assert not daq.is_open


def test_conversion_timeout_mid_run_zeroes_outputs():
    daq, card = opened()
    daq.write(2.0)
    card.stall_conversions = True
    status_reads_before = card.port_log.count(("in", BASE + reg.STATUS, 0x80))
    with pytest.raises(ConversionTimeoutError, match="channel 0 did not finish within 1 ms"):
        daq.read()
    assert outputs_zero(card)
    polls = card.port_log.count(("in", BASE + reg.STATUS, 0x80)) - status_reads_before
    assert 5 <= polls <= 20, "the poll is bounded by the injected clock"


def test_a_late_poll_after_the_deadline_is_not_a_false_timeout():
    card = EmulatedDas1600(busy_status_reads=2)
    daq, _ = opened(card, clock=fake_clock(step_s=1.0))
    card.input_volts[0] = 1.0
    assert daq.read()[ANGLE] == pytest.approx(0.5, abs=ADC_LSB_V)


def test_keyboard_interrupt_mid_read_zeroes_outputs_and_stays_an_interrupt():
    class InterruptibleCard(EmulatedDas1600):
        interrupt_on_read = False

        def inb(self, port):
            if self.interrupt_on_read:
                raise KeyboardInterrupt
            return super().inb(port)

    daq, card = opened(InterruptibleCard())
    daq.write(3.0)
    card.interrupt_on_read = True
    with pytest.raises(KeyboardInterrupt):
        daq.read()
    assert outputs_zero(card)


def test_nan_current_is_refused_and_outputs_zeroed():
    daq, card = opened()
    daq.write(2.0)
    with pytest.raises(DaqIOError, match="NaN"):
        daq.write(float("nan"))
    assert outputs_zero(card)


def test_safe_zeroes_and_the_daq_stays_usable():
    daq, card = opened()
    daq.write(-4.0)
    daq.safe()
    assert outputs_zero(card) and daq.commanded_current_a == 0.0
    assert daq.write(1.0) > 0.0
    daq.read()
    assert daq.measured[SPEED] == pytest.approx(0.0, abs=ADC_LSB_V)


def test_open_twice_is_refused():
    daq, _ = opened()
    with pytest.raises(DaqError, match="already open"):
        daq.open()


def test_errno_of_port_failure_at_open_is_reported():
    card = EmulatedDas1600()
    card.fail_io(count=None, error=errno.EIO)
    with pytest.raises(DaqError, match=r"start-up failed.*Input/output error"):
        opened(card)
