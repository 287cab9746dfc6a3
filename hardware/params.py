"""The thesis's identified model of the flexible-link manipulator: the one source of truth.

Every number below is traceable to an equation or table of Yu (1997), "Control of
Flexible-Link Manipulator" (`shared/seed/000_c3ce96c58b1bb44b.txt`), Chapter 2:

- rigid body G_1 = b1 / (s^2 + a2 s + a3), u [A] -> shaft speed [rad/s]:
  Eq 2-4 (0 g), 2-7 (75 g), 2-8 (150 g), 2-9 (380 g); Table 2-1. G_R = G_1 / s.
- base strain G_2 = sum_i A_i w_i^2 / (s^2 + 2 z_i w_i s + w_i^2) [V/A]:
  Eq 2-11 … 2-14, Table 2-2 (three modes).
- second strain G_3, same form: Eq 2-15 … 2-18, Table 2-3 (two modes).
- Coulomb + viscous friction: Eq 2-19 and the text after it.
- backlash: Eq 2-20 … 2-23 and the text after them; the gear film (`GearFilm`) is not in
  the thesis but follows from its Sec 2.2.2 and Figure 2-31 (see the class).

Units are SI except where a name says otherwise; efforts are motor current in A.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

SAMPLE_PERIOD_S = 0.003
"""Loop period of the thesis rig: 333 samples/s (Sec 2.2.1)."""

MOTOR_CURRENT_LIMIT_A = 5.0
"""Motor current limit of the apparatus (Sec 3.1, penalty 1)."""


@dataclass(frozen=True)
class RigidBody:
    """G_1 = b1 / (s^2 + a2 s + a3) from current u [A] to shaft speed [rad/s]."""

    b1: float
    a2: float
    a3: float
    source: str

    @property
    def dc_gain_db(self) -> float:
        """DC gain of G_1 in dB (Table 2-1, column 3)."""
        return 20.0 * math.log10(self.b1 / self.a3)


@dataclass(frozen=True)
class Mode:
    """One lightly damped mode A w^2 / (s^2 + 2 z w s + w^2) [V/A] of a strain signal."""

    frequency_hz: float
    gain: float
    damping: float
    source: str

    @property
    def omega(self) -> float:
        """Natural frequency in rad/s."""
        return 2.0 * math.pi * self.frequency_hz


@dataclass(frozen=True)
class PayloadModel:
    """The identified linear part G_L of Eq 2-1 for one tip payload."""

    payload_g: int
    rigid: RigidBody
    base_modes: tuple[Mode, ...]
    second_modes: tuple[Mode, ...]


@dataclass(frozen=True)
class Friction:
    """Coulomb friction with stiction plus the viscous term, Eq 2-19 (in motor amps)."""

    breakaway_a: float = 0.32
    kinetic_a: float = 0.22
    viscous_a_per_rad_s: float = 0.1


@dataclass(frozen=True)
class Backlash:
    """Gear backlash, Eq 2-20 … 2-23.

    The torque constant is not printed in the thesis. It follows from the first-order
    fit of G_1, Eq 2-6, 2.0817/(s + 0.8746): a current step accelerates the engaged
    drive at k_t / (J_M + J_A) = 2.0817 rad/s^2 per A, so k_t = 2.0817 * 0.030 N m/A.
    The motor is the same for every payload, so k_t is too.
    """

    gap_deg: float = 3.0
    motor_inertia_kg_m2: float = 0.003
    arm_inertia_kg_m2: float = 0.027
    torque_constant_nm_per_a: float = 2.0817 * 0.030

    @property
    def gap_rad(self) -> float:
        return math.radians(self.gap_deg)


@dataclass(frozen=True)
class GearFilm:
    """The lubricant film that holds a hard-pushed gear flank (A6 of `hardware.plant`).

    Not printed in the thesis; chosen from its observations (the evidence is in
    `hardware.plant`'s derivation):

    - Algorithm II (Sec 2.2.2) saw every mode, 7.5 … 46 Hz, under a zero-mean 4 A sine:
      the film holds a 4 A half-wave, a tensile impulse 2 k_t 4 A / (2 pi f) = 0.080 N m s
      / f, from 3 Hz up (c d_break = 10 N m s/rad * 0.15 deg = 0.026 N m s), and outlives
      the gaps between a 3.1 Hz sine's pushes above form_a ((0.5 + asin(1.5 / 4) / pi) /
      3.1 Hz = 0.2 s = lapse_s);
      c is far above the motor's reduced inertia at 46 Hz, J_M J_A / (J_M + J_A) 2 pi
      46 Hz = 0.78 N m s/rad, so the held motor follows the arm.
    - Figure 2-31 and Sec 3.1: a PD step's effort decays below form_a well before it
      reverses, and the currents near rest (the 0.32 A breakaway plus the 0.35 A dither,
      the conditional I's stick-slip) stay below it, so the gears hit, float and rattle
      there as with the rigid gears. (1 A already changes the conditional I's limit cycle,
      mean error 1.31 -> 1.46 deg; 2 A lets the multisine's weaker pushes lapse, its fit
      70.7 %, 46 Hz 2 % off.)
    """

    viscous_nm_s_per_rad: float = 10.0
    break_deg: float = 0.15
    form_a: float = 1.5
    """A flank pushed with at least this drive current's torque gets a film [A]."""
    lapse_s: float = 0.2
    """A film lapses this long after its flank last carried the forming torque [s]."""

    @property
    def break_rad(self) -> float:
        return math.radians(self.break_deg)


GEAR_MODELS = ("lubricated", "rigid")
"""Gear models of the simulator (`hardware.plant`): the film of A6 on A3/A4 (the default),
or the thesis's Eq 2-20 … 2-23 alone (A3/A4)."""

FRICTION = Friction()
BACKLASH = Backlash()
GEAR_FILM = GearFilm()


def _mode(hz: float, gain: float, damping: float, source: str) -> Mode:
    return Mode(hz, gain, damping, source)


PAYLOADS: dict[int, PayloadModel] = {
    0: PayloadModel(
        0,
        RigidBody(9.5097, 4.6645, 4.2001, "Eq 2-4"),
        (
            _mode(8.5, 0.3594, 0.0616, "Eq 2-11"),
            _mode(22.0, 0.3537, 0.0681, "Eq 2-11"),
            _mode(46.0, 0.0934, 0.0766, "Eq 2-11"),
        ),
        (
            _mode(8.5, -0.4975, 0.0857, "Eq 2-15"),
            _mode(21.0, 0.2547, 0.0819, "Eq 2-15"),
        ),
    ),
    75: PayloadModel(
        75,
        RigidBody(5.6070, 3.5981, 4.1295, "Eq 2-7"),
        (
            _mode(8.5, 0.8464, 0.0394, "Eq 2-12"),
            _mode(22.0, 0.3508, 0.0263, "Eq 2-12"),
            _mode(42.0, 0.1203, 0.0147, "Eq 2-12"),
        ),
        (
            _mode(8.0, -1.4220, 0.0435, "Eq 2-16"),
            _mode(22.0, 0.8525, 0.2011, "Eq 2-16"),
        ),
    ),
    150: PayloadModel(
        150,
        RigidBody(3.9938, 3.1329, 3.6671, "Eq 2-8"),
        (
            _mode(8.0, 1.0688, 0.0359, "Eq 2-13"),
            _mode(23.0, 0.3901, 0.0233, "Eq 2-13"),
            _mode(40.0, 0.0950, 0.0290, "Eq 2-13"),
        ),
        (
            _mode(8.0, -1.4010, 0.0426, "Eq 2-17"),
            _mode(23.0, 0.8336, 0.2071, "Eq 2-17"),
        ),
    ),
    380: PayloadModel(
        380,
        RigidBody(1.0463, 1.5837, 1.7737, "Eq 2-9"),
        (
            _mode(8.0, 0.7330, 0.0457, "Eq 2-14"),
            _mode(23.0, 0.7163, 0.0346, "Eq 2-14"),
            _mode(42.0, 0.2292, 0.0539, "Eq 2-14"),
        ),
        (
            _mode(7.5, -2.0682, 0.0406, "Eq 2-18"),
            _mode(23.0, 0.3669, 0.0607, "Eq 2-18"),
        ),
    ),
}


def payload_model(payload_g: int) -> PayloadModel:
    """The thesis model for a payload in grams; a clear error for any other value."""
    try:
        return PAYLOADS[payload_g]
    except KeyError:
        known = ", ".join(str(p) for p in PAYLOADS)
        raise ValueError(f"unknown payload {payload_g!r} g (known: {known})") from None
