"""The plant simulator: the thesis's identified linear model plus friction, backlash and sensors.

How the nonlinear parts attach to the identified transfer functions
-------------------------------------------------------------------
The thesis gives the equations of its nonlinear parts (Eq 2-19 … 2-23) but not the block
diagram of its Figure 2-30. This module assumes the following, each assumption named:

A1. One drive input. G_R, G_2 and G_3 (Eq 2-24) were identified from the motor current
    reference u with the gears engaged and the arm moving, so they are driven by one
    signal: the *drive current* u_d [A] that reaches the arm. Without friction and backlash
    u_d = u (u clamped to the +-5 A motor limit while that limit is switched on).

A2. Friction acts at the drive input, as the thesis simulated it ("replacing u in the
    earlier simulation with u_T of Equation (2-19)"): u_d = u_t - u_C sgn(omega) - K omega,
    where u_t is the current transmitted through the gears, u_C = 0.22 A while moving and
    K = 0.1 A/(rad/s). Stiction: an arm at rest stays at rest - rigid states frozen,
    u_d = 0 - while |u_t| <= 0.32 A; it breaks away when |u_t| exceeds 0.32 A. A moving arm
    whose speed reverses within a sub-step while |u_t| <= 0.32 A sticks (Karnopp). So an
    arm at rest neither creeps nor chatters.

A3. Backlash separates the motor (inertia J_M, reflected to the arm side) from the arm by a
    3 deg gap. Engaged, the motor rides on one flank (theta_M = theta_A +- gap/2) and the
    identified model, whose inertia already contains J_M, describes the whole drive
    (Eq 2-23): u_t = u. The flank stays loaded while the contact torque, from the motor's
    own equation J_M alpha = k_t u - T_c, keeps its sign: T_c = k_t u - J_M alpha. When it
    changes sign the gears separate. Disengaged, the motor moves freely,
    J_M theta_M'' = k_t u (Eq 2-20), and the arm receives no drive, u_t = 0, only friction
    (Eq 2-21). k_t = 0.0625 N m/A follows from Eq 2-6 (see `params.Backlash`). With the
    default gear model a film holds a hard-pushed flank beyond this rule (A6).

A4. Engagement is a plastic impact with the common velocity of Eq 2-22,
    omega_MA = (J_M omega_M + J_A omega_A) / (J_M + J_A). The arm's speed state jumps by
    d_omega = omega_MA - omega_A, and the impulsive torque J_A d_omega - as an impulse of
    drive current of area J_A d_omega / k_t - enters the strain modes through their input
    matrix, so every impact rings the beam. Impacts are located to one sub-step
    (dt / substeps, 0.25 ms by default), never rounded to a tick.

A5. Sensors: the pot measures the arm angle theta_A; the tachometer sits on the motor
    shaft (Sec 2.1) and measures omega_M, which equals the arm speed while engaged. The
    strain signals are the outputs of G_2 and G_3. Each channel passes a calibration to
    volts, seeded Gaussian noise, then the 12-bit +-10 V A/D (4.88 mV).

A6. A lubricant film holds a loaded flank ("lubricated", the default gear model). A flank
    pushed with the forming torque (contact torque T_c = k_t u - J_M alpha of A3 of at
    least k_t 1.5 A) gets a film that resists the teeth's separation viscously: pulled apart
    by T_c, the flank opens at T_c / c (c = 10 N m s/rad, far above the motor's reduced
    inertia at 46 Hz, 0.78 N m s/rad, so the held motor follows the arm: u_t = u), pushed
    it closes again. The film tears when the opening reaches d_break = 0.15 deg (a tensile
    impulse c d_break = 0.026 N m s), and lapses 0.2 s after the flank last carried the
    forming torque; then A3/A4 hold as written (the motor free where the film left it).
    No film at reset. `params.GearFilm` holds the four numbers; gear_model="rigid"
    switches A6 off (A3/A4 exactly as before it, bit for bit).
    Why: under A3/A4 alone the free motor cannot follow a zero-mean 4 A sine above ~6 Hz
    across the 3 deg gap (its free excursion k_t 4 A / (J_M w^2) is below the gap) and
    settles, after a plastic impact, on an orbit that grazes a flank: the beam gets almost
    no drive (contact fraction 0.005 at 22 Hz, base-strain fundamental 1 % of the
    backlash-free drive's), and Algorithm II on the default simulator misses every mode
    (0 g: frequency errors to 42 %, damping to 350 %), while the rig showed every mode to
    46 Hz and its sine-identified G_2 matched a PD step (Figure 2-15). Weighed on a
    scratch two-body model of each (noise off), with (a)
    the 22/46 Hz transmission, (b) Algorithm II's mode errors at 0 g, (c) Figure 2-31's
    kick after the PD's effort reverses: motor-side viscous + Coulomb friction (all of
    G_1's viscous term and 0.1 A on the motor) and a compliant damped mesh (dead-zone
    spring) act at the motor or at contact only and leave it floating: (a) 0 and <= 34 %,
    (b) errors to 97 % and 104 %; a constant anti-backlash bias (0.5 or 1 A) transmits one
    half-wave: (a) 26 %, (b) to 51 %; a viscous coupling across the whole gap (3 N m s/rad)
    or a rate-independent preload holding 4.5 A pass (a) and (b) (<= 2 % / 14 %) but then
    no PD step opens the gap: (c) absent; a 1 A preload lets the reversal through but
    clips and delays the sine, (b) to 16 % / 78 %. Only a holding that depends on how long
    and how hard the flank was loaded tells the sine from the PD's reversal: the sine's
    half-waves are short (held from 3 Hz up) and each pushes the flank with up to 4 A,
    while a PD step's effort decays below 1.5 A well before it reverses, and near rest the
    PD's and the conditional I's currents and Sec 3.1's 0.35 A dither never form a film.
    So the validations of the rigid gears hold - Figure 2-31's kicks (setpoint 4.6x,
    reversal 126x the backlash-off run; rigid 4.6x, 179x), Algorithm I and Figure 2-7
    (identical fits), Sec 3.1's dither (1.47 -> 0.15 deg), PD IAE gain (31 %) and
    conditional I (1.29 deg; rigid 1.31) - and Algorithm II at 0 g and 380 g and the
    multisine at 0 g find every mode within 0.6 % in frequency and 12 % in damping.
    d_break: at 0.1 deg sines below 4.5 Hz rattle, and at 380 g the rattle's impacts
    saturate the A/D at every point below the 7.5 Hz mode of G_3, which Algorithm II then
    no longer finds; 0.2 or 0.3 deg change none of the numbers above, so the smallest
    value with margin is kept (a strong pull still tears the film soon: 5 A in 83 ms).

Inside a tick the commanded current is held (zero-order hold). The linear states advance
by the exact ZOH matrices of the sub-step period; with friction and backlash both off a
tick is one exact ZOH step at dt. The numerical core is one numba kernel that steps N
independent plants (a batch): one plant is a batch of one, so batch and single runs share
every line. It allocates nothing.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numba
import numpy as np

from hardware.linear import ALPHA, OMEGA, RIGID_STATES, THETA, linear_plant, zoh
from hardware.params import (
    BACKLASH,
    FRICTION,
    GEAR_FILM,
    GEAR_MODELS,
    MOTOR_CURRENT_LIMIT_A,
    SAMPLE_PERIOD_S,
    Backlash,
    Friction,
    GearFilm,
    PayloadModel,
    payload_model,
)
from hardware.sensors import SensorCalibration, adc_code, code_volts

# Columns of the per-plant parameter table passed to the kernel.
(
    P_FRICTION,
    P_BACKLASH,
    P_LIMIT,
    P_BREAKAWAY,
    P_KINETIC,
    P_VISCOUS,
    P_HALF_GAP,
    P_JM,
    P_JA,
    P_KT,
    P_QUANTISE,
    P_SUBSTEPS,
    P_SUBSTEP_S,
    P_DT,
    P_FILM,
    P_FILM_VISCOUS,
    P_FILM_BREAK,
    P_FILM_FORM,
    P_FILM_LAPSE,
) = range(19)
N_PARAMS = 19

# Columns of the mechanical state. M_FILM: -1 no film holds the flank (rigid gears, or
# none formed), else the flank's opening d >= 0 [rad]; M_FILM_AGE: time since the held
# flank last carried the forming torque [s] (A6).
M_THETA_M, M_OMEGA_M, M_CONTACT, M_STUCK, M_CURRENT, M_FILM, M_FILM_AGE = range(7)
N_MECH = 7

# Rows of the output block: true values, analogue volts, A/D volts, measured SI.
O_TRUE, O_ANALOG, O_VOLTS, O_MEASURED = range(4)

NOISE_CHUNK = 1024
"""Ticks of sensor noise drawn at once (in place) per plant."""


@dataclass(frozen=True)
class PlantOptions:
    """Which nonlinear parts are on, and the sensor set-up."""

    friction: bool = True
    backlash: bool = True
    noise: bool = True
    quantisation: bool = True
    current_limit: bool = True
    """Clamp the commanded current to +-current_limit_a (the motor amplifier's limit)."""
    current_limit_a: float = MOTOR_CURRENT_LIMIT_A
    substeps: int = 12
    friction_params: Friction = FRICTION
    backlash_params: Backlash = BACKLASH
    gear_model: str = "lubricated"
    """"lubricated": a loaded flank is held by the lubricant film (A6); "rigid": the thesis's
    Eq 2-20 … 2-23 alone (A3/A4), under which zero-mean sines above ~6 Hz leave the gears apart."""
    film_params: GearFilm = GEAR_FILM
    initial_contact: int = -1
    """Flank the motor rests on at reset: -1 (thesis: theta_M = theta_A - 3 deg) or +1."""
    noise_std_v: tuple[float, float, float, float] = (0.002, 0.005, 0.01, 0.01)
    """RMS noise per channel in volts at the A/D input (angle, speed, base, second)."""
    calibration: SensorCalibration = field(default_factory=SensorCalibration)

    def __post_init__(self) -> None:
        if not 0.0 < self.current_limit_a < float("inf"):
            raise ValueError(
                f"current_limit_a must be positive and finite (switch the limit off with"
                f" current_limit=False), got {self.current_limit_a!r}"
            )
        if not isinstance(self.substeps, int) or not 1 <= self.substeps <= 1000:
            raise ValueError(f"substeps must be an integer in 1..1000, got {self.substeps!r}")
        if self.initial_contact not in (-1, 1):
            raise ValueError(f"initial_contact must be -1 or 1, got {self.initial_contact!r}")
        if len(self.noise_std_v) != 4 or not all(0.0 <= s < float("inf") for s in self.noise_std_v):
            raise ValueError(f"noise_std_v must be four finite values >= 0: {self.noise_std_v}")
        f, b = self.friction_params, self.backlash_params
        if not 0.0 <= f.kinetic_a <= f.breakaway_a or f.viscous_a_per_rad_s < 0.0:
            raise ValueError(f"friction needs 0 <= kinetic <= breakaway, viscous >= 0: {f}")
        if min(b.gap_deg, b.motor_inertia_kg_m2, b.arm_inertia_kg_m2) <= 0.0:
            raise ValueError(f"backlash gap and inertias must be positive: {b}")
        if b.torque_constant_nm_per_a <= 0.0:
            raise ValueError(f"torque constant must be positive: {b}")
        if self.gear_model not in GEAR_MODELS:
            raise ValueError(
                f"gear_model must be one of {', '.join(GEAR_MODELS)}, got {self.gear_model!r}"
            )
        g = self.film_params
        if not (
            0.0 < g.viscous_nm_s_per_rad < float("inf")
            and 0.0 < g.break_deg < b.gap_deg
            and 0.0 < g.form_a < float("inf")
            and 0.0 < g.lapse_s < float("inf")
        ):
            raise ValueError(
                f"film needs viscous, form_a and lapse_s > 0 and 0 < break_deg < gap_deg: {g}"
            )


@numba.njit(cache=True)
def _advance(x, Ad, Bd, u_d, cols, counts, tmp):
    """x <- Ad x + Bd u_d in place; row r of Ad is non-zero only in cols[r, :counts[r]]."""
    n = x.shape[0]
    for r in range(n):
        acc = Bd[r] * u_d
        for j in range(counts[r]):
            c = cols[r, j]
            acc += Ad[r, c] * x[c]
        tmp[r] = acc
    for r in range(n):
        x[r] = tmp[r]


@numba.njit(cache=True)
def _phase(xi, m, p, Ad, Bd, cols, counts, bstrain, u, h, sub, tmp):
    """Advance one plant by h with the mode (stuck, flank) fixed at the start.

    Ad/Bd[2 * sub + viscous] are the ZOH matrices of period h; viscous = 1 holds the exact
    -K omega friction term. Returns True if an event (separation, breakaway, stick or
    reversal, impact) happened, i.e. the mode was not constant over the phase.
    """
    friction = p[P_FRICTION] != 0.0
    backlash = p[P_BACKLASH] != 0.0
    jm = p[P_JM]
    kt = p[P_KT]
    event = False
    contact = m[M_CONTACT]
    stuck = m[M_STUCK] != 0.0
    # A3: is the loaded flank still loaded? (A held film lets go only at its break, A6.)
    if backlash and contact != 0.0 and m[M_FILM] < 0.0:
        alpha = 0.0 if stuck else xi[ALPHA]
        if (kt * u - jm * alpha) * contact < 0.0:
            contact = 0.0
            m[M_CONTACT] = 0.0
            m[M_OMEGA_M] = 0.0 if stuck else xi[OMEGA]
            event = True
    u_t = u if (not backlash or contact != 0.0) else 0.0
    w_start = xi[OMEGA]
    # A2: friction at the drive input; stiction locks the rigid states.
    if friction and stuck and abs(u_t) > p[P_BREAKAWAY]:
        stuck = False
        m[M_STUCK] = 0.0
        event = True
    if friction and stuck:
        theta = xi[THETA]
        _advance(xi, Ad[2 * sub], Bd[2 * sub], 0.0, cols, counts, tmp)
        xi[THETA] = theta
        xi[OMEGA] = 0.0
        xi[ALPHA] = 0.0
    elif friction:
        w = xi[OMEGA]
        sgn = 1.0 if w > 0.0 else -1.0 if w < 0.0 else (1.0 if u_t > 0.0 else -1.0)
        k = 2 * sub + 1
        _advance(xi, Ad[k], Bd[k], u_t - p[P_KINETIC] * sgn, cols, counts, tmp)
        if w * xi[OMEGA] <= 0.0:
            event = True
            if abs(u_t) <= p[P_BREAKAWAY]:
                m[M_STUCK] = 1.0
                xi[OMEGA] = 0.0
                xi[ALPHA] = 0.0
    else:
        _advance(xi, Ad[2 * sub], Bd[2 * sub], u_t, cols, counts, tmp)
    if not backlash:
        return event
    if contact != 0.0:
        alpha = 0.0 if m[M_STUCK] != 0.0 else xi[ALPHA]
        push = (kt * u - jm * alpha) * contact
        if m[M_FILM] < 0.0:
            m[M_THETA_M] = xi[THETA] + contact * p[P_HALF_GAP]
            m[M_OMEGA_M] = xi[OMEGA]
            if p[P_FILM] != 0.0 and push >= p[P_FILM_FORM]:
                # A6: a flank pushed with the forming torque gets a film.
                m[M_FILM] = 0.0
                m[M_FILM_AGE] = 0.0
                event = True
            return event or push < 0.0
        # A6: the film opens by the impulse of the contact torque pulling the flank apart,
        # k_t u h - J_M (omega_end - omega_start), over its viscous coefficient; it tears
        # at d_break, and lapses once the flank has not carried the forming torque for
        # the lapse time.
        d_start = m[M_FILM]
        d = d_start - contact * (kt * u * h - jm * (xi[OMEGA] - w_start)) / p[P_FILM_VISCOUS]
        d = max(d, 0.0)
        m[M_OMEGA_M] = xi[OMEGA] - contact * (d - d_start) / h
        m[M_FILM_AGE] = 0.0 if push >= p[P_FILM_FORM] else m[M_FILM_AGE] + h
        if d >= p[P_FILM_BREAK] or m[M_FILM_AGE] > p[P_FILM_LAPSE]:
            d = min(d, p[P_FILM_BREAK])
            m[M_FILM] = -1.0
            if d > 0.0:
                m[M_CONTACT] = 0.0  # the motor is free where the film leaves it (A3)
            event = True
        else:
            m[M_FILM] = d
        m[M_THETA_M] = xi[THETA] + contact * (p[P_HALF_GAP] - d)
        return event
    # A3/A4: the free motor, and the impact when it reaches a flank.
    acc = kt * u / jm
    m[M_THETA_M] += m[M_OMEGA_M] * h + 0.5 * acc * h * h
    m[M_OMEGA_M] += acc * h
    half = p[P_HALF_GAP]
    gap = m[M_THETA_M] - xi[THETA]
    side = 1.0 if gap >= half else -1.0 if gap <= -half else 0.0
    if side == 0.0:
        return event
    w_arm = xi[OMEGA]
    w_m = m[M_OMEGA_M]
    if (w_m - w_arm) * side > 0.0:
        ja = p[P_JA]
        w_common = (jm * w_m + ja * w_arm) / (jm + ja)
        q = ja * (w_common - w_arm) / kt
        xi[OMEGA] = w_common
        for r in range(RIGID_STATES, xi.shape[0]):
            xi[r] += bstrain[r] * q
        m[M_STUCK] = 0.0
        m[M_OMEGA_M] = w_common
    m[M_CONTACT] = side
    m[M_THETA_M] = xi[THETA] + side * half
    return True


@numba.njit(cache=True)
def _step_kernel(
    integrate,
    x,
    mech,
    u_cmd,
    par,
    Ad,
    Bd,
    cols,
    counts,
    bstrain,
    C,
    noise,
    noise_std,
    cal,
    out,
    tmp,
    saved,
):
    """Advance every plant one tick under its held current u_cmd, then sample its sensors.

    A tick is first tried as one phase of length dt; if the mode changed inside it, the
    tick is redone in `substeps` phases so that the event is placed to one sub-step.
    cal[i] holds the calibration gains (row 0) and offsets (row 1) of plant i.
    """
    n_states = x.shape[1]
    for i in range(x.shape[0]):
        p = par[i]
        xi = x[i]
        m = mech[i]
        limit = p[P_LIMIT]
        u = min(max(u_cmd[i], -limit), limit)
        m[M_CURRENT] = u
        if integrate:
            for r in range(n_states):
                saved[r] = xi[r]
            for r in range(N_MECH):
                saved[n_states + r] = m[r]
            if _phase(xi, m, p, Ad[i], Bd[i], cols[i], counts[i], bstrain[i], u, p[P_DT], 0, tmp):
                for r in range(n_states):
                    xi[r] = saved[r]
                for r in range(N_MECH):
                    m[r] = saved[n_states + r]
                h = p[P_SUBSTEP_S]
                for _ in range(int(p[P_SUBSTEPS])):
                    _phase(xi, m, p, Ad[i], Bd[i], cols[i], counts[i], bstrain[i], u, h, 1, tmp)
        # A5: sensors.
        for ch in range(4):
            acc = 0.0
            for c in range(n_states):
                acc += C[i, ch, c] * xi[c]
            out[i, O_TRUE, ch] = acc
        if p[P_BACKLASH] != 0.0:
            out[i, O_TRUE, 1] = m[M_OMEGA_M]
        for ch in range(4):
            analog = cal[i, 0, ch] * out[i, O_TRUE, ch] + cal[i, 1, ch]
            analog += noise_std[i, ch] * noise[i, ch]
            out[i, O_ANALOG, ch] = analog
            volts = code_volts(adc_code(analog)) if p[P_QUANTISE] != 0.0 else analog
            out[i, O_VOLTS, ch] = volts
            out[i, O_MEASURED, ch] = (volts - cal[i, 1, ch]) / cal[i, 0, ch]


def _sparsity(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the columns where any of the matrices (…, n, n) is non-zero, and their count."""
    nz = np.any(matrices != 0.0, axis=tuple(range(matrices.ndim - 2)))
    n = nz.shape[0]
    cols = np.zeros((n, n), dtype=np.int64)
    counts = np.zeros(n, dtype=np.int64)
    for r in range(n):
        idx = np.flatnonzero(nz[r])
        cols[r, : len(idx)] = idx
        counts[r] = len(idx)
    return cols, counts


@functools.lru_cache(maxsize=64)
def _discretised(
    model: PayloadModel, dt: float, substeps: int, viscous_a_per_rad_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """ZOH matrices [2 * sub + viscous] of one model (cached: a gain search shares one model)."""
    lin = linear_plant(model)
    viscous = np.zeros_like(lin.A)
    viscous[:, OMEGA] = -viscous_a_per_rad_s * lin.B[:, 0]
    h = dt / substeps
    pairs = [zoh(A, lin.B, period) for period in (dt, h) for A in (lin.A, lin.A + viscous)]
    Ad = np.array([a for a, _ in pairs])
    Bd = np.array([b[:, 0] for _, b in pairs])
    Ad.flags.writeable = False
    Bd.flags.writeable = False
    return Ad, Bd


def _as_model(model: PayloadModel | int) -> PayloadModel:
    return model if isinstance(model, PayloadModel) else payload_model(model)


class BatchPlant:
    """N independent plants (own model, options and noise seed each) stepped together.

    After `reset` and after every `step`, the sensor block holds the sample the DAQ would
    read at the start of the next tick: `true_outputs`, `analog_volts` (noise on, before
    the A/D), `volts` (after the A/D) and `measured` (volts back to SI through the
    calibration), each shaped (N, 4) in channel order angle, speed, base, second strain.
    """

    def __init__(
        self,
        models: Sequence[PayloadModel | int],
        dt: float = SAMPLE_PERIOD_S,
        options: PlantOptions | Sequence[PlantOptions] = PlantOptions(),
        seeds: int | Sequence[int] = 0,
    ) -> None:
        if not 0.0 < dt < float("inf"):
            raise ValueError(f"period dt must be positive, got {dt!r}")
        models = [_as_model(m) for m in models]
        n_plants = len(models)
        if n_plants == 0:
            raise ValueError("a batch needs at least one plant")
        opts = [options] * n_plants if isinstance(options, PlantOptions) else list(options)
        if isinstance(seeds, int):
            seeds = [seeds + k for k in range(n_plants)]
        seeds = list(seeds)
        if len(opts) != n_plants or len(seeds) != n_plants:
            raise ValueError("models, options and seeds must have one entry per plant")
        self.dt = dt
        self.models = models
        self.options = opts
        plants = [linear_plant(m) for m in models]
        n = max(p.n_states for p in plants)
        self.n = n_plants
        # [plant, 2 * sub + viscous]: ZOH at dt (sub 0) or dt / substeps (sub 1), without
        # and with the viscous friction term folded into A (exact, see _phase).
        self._Ad = np.zeros((n_plants, 4, n, n))
        self._Bd = np.zeros((n_plants, 4, n))
        self._cols = np.zeros((n_plants, n, n), dtype=np.int64)
        self._counts = np.zeros((n_plants, n), dtype=np.int64)
        self._Bstrain = np.zeros((n_plants, n))
        self._C = np.zeros((n_plants, 4, n))
        self._par = np.zeros((n_plants, N_PARAMS))
        self._cal = np.zeros((n_plants, 2, 4))
        self._noise_std = np.zeros((n_plants, 4))
        for i, (lin, o) in enumerate(zip(plants, opts, strict=True)):
            k = lin.n_states
            h = dt / o.substeps
            Ad, Bd = _discretised(models[i], dt, o.substeps, o.friction_params.viscous_a_per_rad_s)
            self._Ad[i, :, :k, :k] = Ad
            self._Bd[i, :, :k] = Bd
            self._cols[i, :k, :k], self._counts[i, :k] = _sparsity(Ad)
            self._Bstrain[i, RIGID_STATES:k] = lin.B[RIGID_STATES:, 0]
            self._C[i, :, :k] = lin.C
            f, b = o.friction_params, o.backlash_params
            self._par[i] = [
                o.friction,
                o.backlash,
                o.current_limit_a if o.current_limit else np.inf,
                f.breakaway_a,
                f.kinetic_a,
                f.viscous_a_per_rad_s,
                b.gap_rad / 2.0,
                b.motor_inertia_kg_m2,
                b.arm_inertia_kg_m2,
                b.torque_constant_nm_per_a,
                o.quantisation,
                o.substeps,
                h,
                dt,
                o.gear_model == "lubricated",
                o.film_params.viscous_nm_s_per_rad,
                o.film_params.break_rad,
                o.film_params.form_a * b.torque_constant_nm_per_a,
                o.film_params.lapse_s,
            ]
            self._cal[i, 0] = o.calibration.gains
            self._cal[i, 1] = o.calibration.offsets
            if o.noise:
                self._noise_std[i] = o.noise_std_v
        self._rngs = [np.random.default_rng(s) for s in seeds]
        self._noise = np.zeros((n_plants, NOISE_CHUNK, 4))
        self._tick_noise = np.zeros((n_plants, 4))
        self._noise_index = NOISE_CHUNK
        self.x = np.zeros((n_plants, n))
        self.mech = np.zeros((n_plants, N_MECH))
        self._u = np.zeros(n_plants)
        self._out = np.zeros((n_plants, 4, 4))
        self._tmp = np.zeros(n)
        self._saved = np.zeros(n + N_MECH)
        self.true_outputs = self._out[:, O_TRUE]
        self.analog_volts = self._out[:, O_ANALOG]
        self.volts = self._out[:, O_VOLTS]
        self.measured = self._out[:, O_MEASURED]
        self.applied_current_a = self.mech[:, M_CURRENT]
        self.reset()

    def reset(self, angle_rad: float | np.ndarray = 0.0) -> None:
        """All plants at rest at `angle_rad`, strain free, motor on its initial flank."""
        self.x[:] = 0.0
        self.x[:, THETA] = angle_rad
        half = self._par[:, P_HALF_GAP]
        contact = np.array([o.initial_contact for o in self.options], dtype=float)
        self.mech[:, M_THETA_M] = self.x[:, THETA] + contact * half
        self.mech[:, M_OMEGA_M] = 0.0
        self.mech[:, M_CONTACT] = contact
        self.mech[:, M_STUCK] = self._par[:, P_FRICTION]
        self.mech[:, M_FILM] = -1.0
        self.mech[:, M_FILM_AGE] = 0.0
        self._u[:] = 0.0
        self._run(integrate=False)

    def step(self, current_a: np.ndarray) -> None:
        """Advance every plant one period with its commanded current held."""
        self._u[:] = current_a
        self._run(integrate=True)

    def _run(self, integrate: bool) -> None:
        if self._noise_index == NOISE_CHUNK:
            for i, rng in enumerate(self._rngs):
                rng.standard_normal(out=self._noise[i])
            self._noise_index = 0
        self._tick_noise[:] = self._noise[:, self._noise_index]
        self._noise_index += 1
        _step_kernel(
            integrate,
            self.x,
            self.mech,
            self._u,
            self._par,
            self._Ad,
            self._Bd,
            self._cols,
            self._counts,
            self._Bstrain,
            self._C,
            self._tick_noise,
            self._noise_std,
            self._cal,
            self._out,
            self._tmp,
            self._saved,
        )

    @property
    def motor_angle_rad(self) -> np.ndarray:
        return self.mech[:, M_THETA_M]

    @property
    def engaged_flank(self) -> np.ndarray:
        """-1 / +1: flank in contact, 0: motor free in the gap."""
        return self.mech[:, M_CONTACT]

    @property
    def film_holds(self) -> np.ndarray:
        """True where the lubricant film holds the motor on its flank (A6)."""
        return self.mech[:, M_FILM] >= 0.0

    @property
    def stuck(self) -> np.ndarray:
        """True where stiction holds the arm."""
        return self.mech[:, M_STUCK] != 0.0


class Plant(BatchPlant):
    """One plant: a batch of one with scalar-shaped views of its signals."""

    def __init__(
        self,
        model: PayloadModel | int = 0,
        dt: float = SAMPLE_PERIOD_S,
        options: PlantOptions = PlantOptions(),
        seed: int = 0,
    ) -> None:
        super().__init__([model], dt, [options], [seed])
        self.model = self.models[0]
        self.true_outputs = self._out[0, O_TRUE]
        self.analog_volts = self._out[0, O_ANALOG]
        self.volts = self._out[0, O_VOLTS]
        self.measured = self._out[0, O_MEASURED]

    def step(self, current_a: float) -> None:
        """Advance one period with the commanded current [A] held."""
        self._u[0] = current_a
        self._run(integrate=True)

    @property
    def applied_current(self) -> float:
        """Current after the motor limit in the last tick [A]."""
        return float(self.mech[0, M_CURRENT])
