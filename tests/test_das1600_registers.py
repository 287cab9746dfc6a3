"""Register semantics of the emulated DAS-1601/1602 and the driver's codecs."""

import errno

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hardware.daq import EmulatedDas1600
from hardware.daq import das1600 as reg
from hardware.sensors import ADC_LSB_V, adc_code

BASE = 0x300


def convert(card: EmulatedDas1600, channel: int, gain_code: int = 0) -> tuple[int, int]:
    """One software conversion by hand: mux, gain, trigger, poll busy, read hi then lo."""
    card.outb(BASE + reg.MUX, channel | channel << 4)
    card.outb(BASE + reg.GAIN, gain_code)
    card.outb(BASE + reg.TRIGGER, 0)
    while card.inb(BASE + reg.STATUS) & reg.STATUS_BUSY:
        pass
    return card.inb(BASE + reg.AI_HIGH), card.inb(BASE + reg.AI_LOW)


def test_board_id_in_the_high_nibble_of_base_plus_3_and_di_bits_below():
    card = EmulatedDas1600()
    card.di_bits = 0b0101
    assert card.inb(BASE + reg.DIO) == 0xC5
    assert EmulatedDas1600(board_id=0x80).inb(BASE + reg.DIO) & 0xF0 == 0x80


def test_only_the_cards_own_ports_are_decoded():
    card = EmulatedDas1600(base_address=0x220)
    assert card.inb(0x300 + reg.DIO) == 0xFF
    card.outb(0x300 + 0x406, 0x40)
    assert not card.das1600_mode
    card.outb(0x220 + 0x406, 0x40)
    assert card.das1600_mode


def test_do_latch_is_write_only():
    card = EmulatedDas1600()
    card.outb(BASE + reg.DIO, 0x0A)
    assert card.do_latch == 0x0A
    assert card.inb(BASE + reg.DIO) == 0xC0


def test_offset_binary_left_justified_with_channel_in_low_nibble():
    card = EmulatedDas1600()
    card.input_volts[5] = 0.0
    high, low = convert(card, 5)
    assert (high, low) == (0x80, 0x05)
    card.input_volts[5] = 1.0
    high, low = convert(card, 5)
    code = 2048 + round(1.0 / ADC_LSB_V)
    assert high == code >> 4 and low == (code & 0xF) << 4 | 5
    assert reg.ai_code(high, low) == code


def test_full_scale_saturates():
    card = EmulatedDas1600()
    card.input_volts[0], card.input_volts[1] = 12.0, -12.0
    assert reg.ai_code(*convert(card, 0)) == 4095
    assert reg.ai_code(*convert(card, 1)) == 0


@given(st.floats(-10.5, 10.5))
def test_gain_code_0_quantises_like_the_sensor_model(volts):
    card = EmulatedDas1600()
    card.input_volts[2] = volts
    assert reg.ai_code(*convert(card, 2)) == adc_code(volts)


@pytest.mark.parametrize(
    ("model", "ranges_v"),
    [("1602", (10.0, 5.0, 2.5, 1.25)), ("1601", (10.0, 1.0, 0.1, 0.01))],
)
def test_gain_codes_scale_the_input(model, ranges_v):
    card = EmulatedDas1600(model=model)
    for gain_code, range_v in enumerate(ranges_v):
        card.input_volts[3] = 0.5 * range_v
        code = reg.ai_code(*convert(card, 3, gain_code))
        assert code == 2048 + 1024
        volts = (code - 2048) * reg.ai_volts_per_code(range_v)
        assert volts == pytest.approx(0.5 * range_v)


def test_busy_bit_set_after_trigger_then_clears_and_data_changes_only_then():
    card = EmulatedDas1600(busy_status_reads=2)
    card.input_volts[0] = 2.0
    card.outb(BASE + reg.MUX, 0x00)
    card.outb(BASE + reg.TRIGGER, 0)
    assert card.inb(BASE + reg.AI_HIGH) == 0x00
    assert card.inb(BASE + reg.STATUS) & reg.STATUS_BUSY
    assert card.inb(BASE + reg.STATUS) & reg.STATUS_BUSY
    assert not card.inb(BASE + reg.STATUS) & reg.STATUS_BUSY
    assert reg.ai_code(card.inb(BASE + reg.AI_HIGH), card.inb(BASE + reg.AI_LOW)) == adc_code(2.0)


def test_mux_scans_from_first_to_last_channel_and_wraps():
    card = EmulatedDas1600()
    card.outb(BASE + reg.MUX, 0x42)
    assert card.inb(BASE + reg.MUX) == 0x42
    converted, selected = [], []
    for _ in range(5):
        card.outb(BASE + reg.TRIGGER, 0)
        while card.inb(BASE + reg.STATUS) & reg.STATUS_BUSY:
            pass
        converted.append(card.inb(BASE + reg.AI_LOW) & 0x0F)
        selected.append(card.inb(BASE + reg.STATUS) & 0x0F)
    assert converted == [2, 3, 4, 2, 3]
    assert selected == [3, 4, 2, 3, 4]


def test_status_reports_jumpers():
    assert EmulatedDas1600().inb(BASE + reg.STATUS) & 0x60 == 0
    status = EmulatedDas1600(unipolar=True, sixteen_single_ended=True).inb(BASE + reg.STATUS)
    assert status & reg.STATUS_UNIPOLAR and status & reg.STATUS_SIXTEEN_SINGLE_ENDED


def test_dac_latches_on_the_high_byte():
    card = EmulatedDas1600()
    code = 0xABC
    card.outb(BASE + 0x4, (code & 0xF) << 4)
    assert card.dac_codes[0] == 0
    card.outb(BASE + 0x5, code >> 4)
    assert card.dac_codes[0] == code
    assert card.dac_volts(0) == pytest.approx(code * 10.0 / 4096)
    card.outb(BASE + 0x7, 0x12)
    card.outb(BASE + 0x6, 0x30)
    assert card.dac_codes[1] == 0x120, "high then low latches the stale low nibble"


def test_conversion_disable_register_blocks_triggers():
    card = EmulatedDas1600()
    card.outb(BASE + reg.CONVERSION_DISABLE, 0x40)
    card.outb(BASE + reg.TRIGGER, 0)
    assert card.conversions == 0
    assert not card.inb(BASE + reg.STATUS) & reg.STATUS_BUSY


def test_stalled_conversion_stays_busy():
    card = EmulatedDas1600()
    card.stall_conversions = True
    card.outb(BASE + reg.TRIGGER, 0)
    assert all(card.inb(BASE + reg.STATUS) & reg.STATUS_BUSY for _ in range(1000))


def test_io_fault_raises_the_kernels_oserror_after_some_accesses():
    card = EmulatedDas1600()
    card.fail_io(after_accesses=2, count=1)
    card.inb(BASE + reg.DIO)
    card.outb(BASE + reg.DIO, 0)
    with pytest.raises(OSError) as caught:
        card.inb(BASE + reg.DIO)
    assert caught.value.errno == errno.EIO
    assert card.inb(BASE + reg.DIO) == 0xC0


def test_bytes_out_of_range_are_refused():
    with pytest.raises(ValueError, match="range"):
        EmulatedDas1600().outb(BASE, 256)


@pytest.mark.parametrize("dac_range_v", [(0.0, 10.0), (-10.0, 10.0), (0.0, 5.0), (-5.0, 5.0)])
def test_dac_code_and_volts_are_inverse_within_half_an_lsb(dac_range_v):
    lsb_v = (dac_range_v[1] - dac_range_v[0]) / 4096
    for volts in np.linspace(dac_range_v[0], dac_range_v[1] - lsb_v, 37):
        code = reg.dac_code(volts, dac_range_v)
        assert abs(reg.dac_volts(code, dac_range_v) - volts) <= lsb_v / 2 + 1e-12
    assert reg.dac_code(0.0, dac_range_v) == (2048 if dac_range_v[0] < 0 else 0)
    assert reg.dac_code(99.0, dac_range_v) == 4095
