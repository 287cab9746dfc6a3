"""A payload-scheduled fast move: backlash take-up, payload estimate, a shaped near
time-optimal current, tracking feedback, friction feed-forward and the conditional integral.

the benchmark asks for one configuration that moves the arm fast at every payload, where G_R's
gain falls ninefold from 0 to 380 g (Eq 2-4 ... 2-9). Fixed feedback gains cannot be both
fast at 380 g and stable at 0 g, so this controller schedules its move on a payload it
estimates from its own signals. A reference step of at least `min_move_deg` starts a move:

1. Take-up: `takeup_current_a` (below the 0.32 A breakaway, so the arm stays) in the move's
   direction closes the gear gap before any large current flows, so the motor does not hit
   the arm at full current (the rig's Figure 2-31 kick). It ends when the tachometer has
   seen the motor move and stop against the flank, or after `takeup_s`.
2. Estimate: the shaped step of `move_current_a` starts the move in open loop; over the
   first `estimate_s` the measured speed is compared with each candidate payload's G_R
   response to the same input (the thesis's four G_R, interpolated linearly in the mass,
   every 5 g from 0 to 380 g), and the best fit is the payload estimate.
3. Move: the bang-bang rest-to-rest move of G_R for that payload under `move_current_a`
   (`backend.design.time_optimal`, solved in the tick) over the step less `coast_deg`
   (braking, the motor crosses the 3 deg gear gap while the arm coasts on), shaped by a ZVD
   shaper on the first mode (8 Hz: 7.5-8.5 Hz at every payload, inside ZVD's robust band)
   and applied as feed-forward, plus the Coulomb and viscous friction of Eq 2-19 at the
   planned speed, plus PD feedback on the error from the planned rigid trajectory.
4. Hold: PD on the target, `hold_friction_a` towards it outside `hold_deadband_deg`, and
   the conditional integral (Sec 3.1): the friction's final error goes without a limit
   cycle.

The schedule: kp and kd are scaled on the estimate (`GAIN_REFERENCE_B1`); before the first
move, on the `prior` model the controller is built on. The move's current is planned below
the 5 A limit (`move_current_a`), leaving the rest for friction feed-forward and feedback.
A step smaller than `min_move_deg` is regulated by the hold law alone. The linear form
(`linear_system`) is the hold law as scheduled: the feedback every payload's loop has
around its target; the move's feed-forward is open loop and changes no pole.

A fixed model (the commissioning: `model_b1`, `model_a2`, `model_a3` given together)
replaces the estimate: the window still starts the move in open loop, then the move is
planned on that G_R, and kp, kd are scheduled on its b1 from the start (the `prior` is then
not used). No payload is estimated: `payload_estimate_g` and the `payload_g` term stay NaN.
The take-up then always lasts `takeup_s` (no early exit on the flank's hit), so the move's
start does not depend on where in the gear gap the motor rests - which no model knows: the
prediction of a commissioning's verification run (backend/app/commissioning/design.py)
starts on a flank, a homed rig anywhere in the gap.
`shaper_hz`, `shaper_damping` set the ZVD shaper's mode (default 8 Hz, 0.05: the thesis
payloads' first mode); the commissioning puts the identified one there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numba
import numpy as np

from backend.control.base import ANGLE, REFERENCE, SPEED, Controller
from backend.control.integral import ConditionalIntegral, check_window, integrator_paths
from backend.control.lti import channel_system, rigid_row
from backend.design.shaping import design_shaper
from backend.design.time_optimal import bang_bang_durations, first_guess, rigid_state_space
from hardware.linear import zoh
from hardware.params import (
    MOTOR_CURRENT_LIMIT_A,
    PAYLOADS,
    SAMPLE_PERIOD_S,
    PayloadModel,
    RigidBody,
)

if TYPE_CHECKING:
    import control

MASS_STEP_G = 5
SHAPED_MODE_HZ = 8.0
SHAPED_MODE_DAMPING = 0.05
SHAPER_HZ_RANGE = (2.0, 40.0)
"""The shaped mode's frequency range [Hz]: the ZVD lasts 1 / f_d (0.5 s at 2 Hz); above 40 Hz
its three taps are under five ticks apart at the 3 ms period."""
MAX_SHAPER_DAMPING = 0.5
MODEL_GAINS = ("model_b1", "model_a2", "model_a3")
"""The fixed G_R = b1 / (s (s^2 + a2 s + a3)): all three or none (None: estimate)."""
MAX_MOVE_S = 8.0
"""Longest planned move; a longer one (a huge step at a tiny current) is held instead."""
MAX_STEP_RAD = 2.0 * math.pi
MAX_ESTIMATE_S = 0.5
GAIN_REFERENCE_B1 = PAYLOADS[75].rigid.b1
"""kp and kd are the gains at 75 g; a lighter payload, whose G_R has a larger b1, gets them
scaled by GAIN_REFERENCE_B1 / b1 so the loop gain b1 kp stays that of 75 g (at 0 g: x 0.59;
unscaled the 0 g hold rang across the backlash, 100 deg settling in 2.2 s, scaled 1.3 s).
Heavier payloads keep them (more gain made the 380 g loop ring)."""
HOLD, TAKEUP, ESTIMATE, MOVE = range(4)
"""The phases, as the `phase` term records them."""


@dataclass(frozen=True)
class ScheduledGains:
    """The move's currents and times, the feedback and the friction feed-forward."""

    move_current_a: float = 4.0
    takeup_current_a: float = 0.25
    takeup_s: float = 0.2
    estimate_s: float = 0.25
    kp: float = 6.0
    kd: float = 4.0
    ki: float = 2.0
    e_window_rad: float = 0.05
    coulomb_a: float = 0.22
    """Kinetic Coulomb friction fed forward while moving (Eq 2-19: 0.22 A); 0 switches off."""
    viscous_a_per_rad_s: float = 0.1
    min_move_deg: float = 5.0
    coast_deg: float = 2.0
    """The move is planned this much short of the target: braking, the motor crosses the 3 deg
    gear gap while the arm coasts on (measured: 2.3-3.4 deg past the plan at every payload)."""
    hold_deadband_deg: float = 0.3
    """Outside it the hold law adds hold_friction_a towards the target."""
    hold_friction_a: float = 0.22
    """Friction the hold law adds outside its dead band (the 0.22 A kinetic level: the 0.32 A
    breakaway made the hold hunt at 150 and 380 g)."""
    model_b1: float | None = None
    """With model_a2 and model_a3: the fixed G_R the move is planned on and kp, kd scheduled
    on (no payload estimate); None (all three): estimate the payload."""
    model_a2: float | None = None
    model_a3: float | None = None
    shaper_hz: float = SHAPED_MODE_HZ
    """The mode the move's ZVD shaper cancels [Hz] (`SHAPER_HZ_RANGE`)."""
    shaper_damping: float = SHAPED_MODE_DAMPING
    """Its damping ratio, 0 <= damping <= `MAX_SHAPER_DAMPING`."""

    def __post_init__(self) -> None:
        check_window(self.e_window_rad)
        self._check_model()
        if not self.estimate_s <= MAX_ESTIMATE_S:
            raise ValueError(
                f"gain estimate_s must be <= {MAX_ESTIMATE_S:g} s, got {self.estimate_s!r}"
            )
        for name in ("move_current_a", "estimate_s", "min_move_deg"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"gain {name} must be positive, got {getattr(self, name)!r}")
        for name in (
            "takeup_current_a",
            "takeup_s",
            "coulomb_a",
            "viscous_a_per_rad_s",
            "hold_friction_a",
            "hold_deadband_deg",
        ):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"gain {name} must be >= 0, got {getattr(self, name)!r}")

    def _check_model(self) -> None:
        """The fixed-model and shaper gains: clear messages naming the gain."""
        given = [name for name in MODEL_GAINS if getattr(self, name) is not None]
        for name in given:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"gain {name} must be a number or null, got {value!r}")
            if not 0.0 < value < math.inf:
                raise ValueError(f"gain {name} must be positive and finite, got {value!r}")
        if given and len(given) < len(MODEL_GAINS):
            missing = ", ".join(n for n in MODEL_GAINS if n not in given)
            raise ValueError(
                f"gains {', '.join(MODEL_GAINS)} fix the model together: {missing} missing"
            )
        low, high = SHAPER_HZ_RANGE
        if isinstance(self.shaper_hz, bool) or not low <= self.shaper_hz <= high:
            raise ValueError(
                f"gain shaper_hz must be in {low:g}..{high:g} Hz, got {self.shaper_hz!r}"
            )
        if isinstance(self.shaper_damping, bool) or not (
            0.0 <= self.shaper_damping <= MAX_SHAPER_DAMPING
        ):
            raise ValueError(
                f"gain shaper_damping must be in 0..{MAX_SHAPER_DAMPING:g},"
                f" got {self.shaper_damping!r}"
            )

    @property
    def fixed_rigid(self) -> RigidBody | None:
        """The fixed G_R, or None (the payload is estimated)."""
        if self.model_b1 is None:
            return None
        return RigidBody(float(self.model_b1), float(self.model_a2), float(self.model_a3), "gains")


def interpolated_rigid(mass_g: float) -> RigidBody:
    """G_R of a payload between the thesis's four, each coefficient linear in the mass."""
    masses = sorted(PAYLOADS)
    rigid = [PAYLOADS[m].rigid for m in masses]
    b1, a2, a3 = (
        np.interp(mass_g, masses, [getattr(r, k) for r in rigid]) for k in ("b1", "a2", "a3")
    )
    return RigidBody(float(b1), float(a2), float(a3), f"interpolated at {mass_g:g} g")


@numba.njit(cache=True)
def _shaped_move(t1, t2, tf, current_a, dt, taps, Ad, Bd, raw, ff, ref) -> int:
    """Fill ff with the bang-bang (+ until t1, - until t2, + until tf), averaged over each
    tick (ZOH) and shaped by `taps`, and ref with its rigid trajectory (theta, omega, alpha)
    on the discrete model (Ad, Bd); returns the move's length in ticks. Compiled: it runs in
    the tick that plans the move (the same loops in Python took about 3 ms)."""
    n_raw = math.ceil(tf / dt)
    for k in range(n_raw + 1):
        a, b = k * dt, (k + 1) * dt
        plus = max(0.0, min(b, t1) - a) + max(0.0, min(b, tf) - max(a, t2))
        minus = max(0.0, min(b, t2) - max(a, t1))
        raw[k] = current_a * (plus - minus) / dt
    n = n_raw + len(taps)
    for k in range(n):
        total = 0.0
        for i in range(len(taps)):
            if 0 <= k - i <= n_raw:
                total += taps[i] * raw[k - i]
        ff[k] = total
    x0 = x1 = x2 = 0.0
    for k in range(n):
        ref[k, 0], ref[k, 1], ref[k, 2] = x0, x1, x2
        u = ff[k]
        y0 = Ad[0, 0] * x0 + Ad[0, 1] * x1 + Ad[0, 2] * x2 + Bd[0] * u
        y1 = Ad[1, 0] * x0 + Ad[1, 1] * x1 + Ad[1, 2] * x2 + Bd[1] * u
        y2 = Ad[2, 0] * x0 + Ad[2, 1] * x1 + Ad[2, 2] * x2 + Bd[2] * u
        x0, x1, x2 = y0, y1, y2
    return n


@numba.njit(cache=True)
def _best_fit(omega, direction, current_a, responses) -> int:
    """The candidate j whose speed response (row j of `responses`, per unit current) under
    `current_a` fits the speed gained in the window, omega - omega[0] in the move's
    `direction`, best in least squares (0 when no cost is a number). Compiled: no array is
    built in the tick."""
    best, j_best = math.inf, 0
    for j in range(responses.shape[0]):
        cost = 0.0
        for k in range(omega.shape[0]):
            d = (omega[k] - omega[0]) * direction - current_a * responses[j, k]
            cost += d * d
        if cost < best:
            best, j_best = cost, j
    return j_best


def _gain_scale(b1: float) -> float:
    """The factor on kp and kd for a G_R of gain b1 (`GAIN_REFERENCE_B1`)."""
    return min(1.0, GAIN_REFERENCE_B1 / b1)


def _model_of(rigid: RigidBody) -> PayloadModel:
    return PayloadModel(-1, rigid, (), ())


@lru_cache(maxsize=1)
def _interpolated_candidates() -> tuple[RigidBody, ...]:
    """G_R every `MASS_STEP_G` from 0 to the heaviest thesis payload."""
    return tuple(interpolated_rigid(m) for m in range(0, max(PAYLOADS) + 1, MASS_STEP_G))


@lru_cache(maxsize=16)
def _state_tables(rigids: tuple[RigidBody, ...], dt: float) -> tuple[np.ndarray, ...]:
    """A (n, 3, 3), B (n, 3) of each G_R in the states (theta, omega, alpha) and their ZOH
    at dt, Ad, Bd (built once per process: 77 discretisations)."""
    continuous = [rigid_state_space(_model_of(r)) for r in rigids]
    discrete = [zoh(A, B[:, None], dt) for A, B in continuous]
    A, B = (np.stack([c[i] for c in continuous]) for i in range(2))
    Ad, Bd = np.stack([d[0] for d in discrete]), np.stack([d[1][:, 0] for d in discrete])
    return A, B, Ad, Bd


class Scheduled(Controller):
    """The scheduled fast move; `payload_estimate_g` is the last move's estimate."""

    name = "scheduled"
    term_names = ("feedforward", "friction", "p", "d", "i", "payload_g", "phase")
    """The efforts [A] of the move's feed-forward, the friction, P, D and I; the payload
    estimate [g] (NaN before a move); the phase (HOLD 0, TAKEUP 1, ESTIMATE 2, MOVE 3)."""

    def __init__(
        self,
        gains: ScheduledGains = ScheduledGains(),
        dt: float = SAMPLE_PERIOD_S,
        current_limit_a: float = MOTOR_CURRENT_LIMIT_A,
        prior: PayloadModel | None = None,
    ) -> None:
        self._prior = prior
        """The schedule before the first move's estimate: of `prior` (the payload the lab
        says is on, e.g. the worker's), else the gains as given; a fixed model's b1 instead."""
        self._integral = ConditionalIntegral(dt)
        self._structure: tuple | None = None
        self.dt = dt
        super().__init__(gains, dt, current_limit_a)

    def set_gains(self, gains: ScheduledGains) -> None:
        """A new gain set; a new estimate window takes views of the precomputed responses
        (no computation at the tick the worker applies it). A new fixed model or shaper mode
        rebuilds the candidates and the shaper (milliseconds: the worker should build a new
        controller for those) and a move under way ends in the hold law."""
        super().set_gains(gains)
        structure = (gains.shaper_hz, gains.shaper_damping, gains.fixed_rigid)
        rebuilt = structure != self._structure
        if rebuilt:
            self._build(gains)
            self._structure = structure
            if getattr(self, "phase", HOLD) != HOLD:
                self.phase, self._n_move = HOLD, 0  # the move's plan is gone: hold the target
            if self.fixed_model is not None and hasattr(self, "_gain_scale"):
                self._gain_scale = self._prior_scale  # the hold scheduled on the new model
                self.payload_estimate_g = math.nan
        n_est = max(1, round(gains.estimate_s / self.dt))
        self._omega = self._omega_all[:n_est]
        self._responses = self._responses_all[:, :n_est]
        self._shaped_step = self._shaped_step_all[:n_est]
        if rebuilt:
            self._warm()

    def _build(self, gains: ScheduledGains) -> None:
        """The shaper, the candidate models (the one fixed model, or every `MASS_STEP_G`),
        their discrete G_R, the move's buffers and the estimate's responses."""
        dt = self.dt
        try:
            self.shaper = design_shaper(
                "zvd", [(2 * math.pi * gains.shaper_hz, gains.shaper_damping)], dt
            )
        except ValueError as exc:  # a grid tick on a textbook impulse: 0.01 Hz holes
            raise ValueError(
                f"gain shaper_hz: {exc} (shaper_hz {gains.shaper_hz:g}, shaper_damping"
                f" {gains.shaper_damping:g}); a frequency 0.01-0.05 Hz away can be shaped"
            ) from None
        self._taps = self.shaper.taps()
        fixed = gains.fixed_rigid
        self.fixed_model = None if fixed is None else _model_of(fixed)
        if self.fixed_model is None:
            self._masses = np.arange(0, max(PAYLOADS) + 1, MASS_STEP_G, dtype=float)
            self._rigids = _interpolated_candidates()
            self._prior_scale = 1.0 if self._prior is None else _gain_scale(self._prior.rigid.b1)
        else:
            self._masses = np.array([math.nan])
            self._rigids = (fixed,)
            self._prior_scale = _gain_scale(fixed.b1)
        # Stacked (one array per matrix, copies of the cache's): a prepared controller
        # pickles into a few buffers, quick to load in the worker.
        self._A, self._B, self._Ad, self._Bd = (
            np.array(a) for a in _state_tables(self._rigids, dt)
        )
        n_max = round(MAX_MOVE_S / dt) + len(self._taps)
        self._ff = np.zeros(n_max)
        self._ref = np.zeros((n_max, 3))
        self._raw = np.zeros(n_max)
        self._precompute_responses()

    def _precompute_responses(self) -> None:
        """Each candidate's speed under the shaped unit step over the longest estimate window."""
        n = round(MAX_ESTIMATE_S / self.dt)
        step = np.cumsum(self._taps)
        u = np.ones(n)
        u[: min(n, len(step))] = step[:n]
        responses = np.zeros((len(self._masses), n))
        x = np.zeros((len(self._masses), 3))
        for k in range(n):  # every candidate at once
            responses[:, k] = x[:, 1]
            x = np.einsum("jab,jb->ja", self._Ad, x) + self._Bd * u[k]
        self._responses_all, self._shaped_step_all, self._omega_all = responses, u, np.zeros(n)

    def reset(self) -> None:
        super().reset()
        self._integral.reset()
        self.phase = HOLD
        self.target = math.nan
        self.payload_estimate_g = math.nan
        self._gain_scale = self._prior_scale
        self._k = 0
        self._n_move = 0
        self._direction = 1.0
        self._start = 0.0
        self._speed_seen = 0.0

    def _begin_move(self, r: float, theta: float) -> None:
        self.target = r
        self._direction = 1.0 if r >= theta else -1.0
        self._start = theta
        self._k = 0
        self._speed_seen = 0.0
        self.phase = TAKEUP if self._gains.takeup_s > 0.0 else ESTIMATE

    def _plan(self) -> None:
        """Estimate the payload from the window's speeds (or take the fixed model), then plan
        the whole move."""
        g = self._gains
        if self.fixed_model is None:
            j = _best_fit(self._omega, self._direction, float(g.move_current_a), self._responses)
            self.payload_estimate_g = float(self._masses[j])
            estimated = math.isfinite(self.payload_estimate_g)
        else:
            j, estimated = 0, bool(np.all(np.isfinite(self._omega)))  # a reading an arm gives
        self._gain_scale = _gain_scale(self._rigids[j].b1)
        step = abs(self.target - self._start) - math.radians(g.coast_deg)
        if not (estimated and step <= MAX_STEP_RAD):
            self._n_move = 0  # a reading no arm gives: the hold law takes over
            return
        self._plan_move(j, step)

    def _plan_move(self, j: int, step: float) -> None:
        """The move of `step` [rad] on candidate j into the preallocated buffers (`_n_move`
        ticks; 0: no clean plan, the hold law takes over). Compiled kernels only: it runs in
        the tick that ends the estimate window."""
        g = self._gains
        current_a = float(g.move_current_a)
        guess = first_guess(self._rigids[j], step, current_a)
        durations, error = bang_bang_durations(self._A[j], self._B[j], step, current_a, guess)
        t1 = durations[0]
        t2 = t1 + durations[1]
        tf = t2 + durations[2]
        if error > 1e-6 or t1 < g.estimate_s or tf > MAX_MOVE_S:
            self._n_move = 0
            return
        self._n_move = _shaped_move(
            t1,
            t2,
            tf,
            current_a,
            self.dt,
            self._taps,
            self._Ad[j],
            self._Bd[j],
            self._raw,
            self._ff,
            self._ref,
        )

    def _warm(self) -> None:
        """Run the planning tick's kernels once on the buffers (a 30 deg move on
        the first candidate), so the first move's tick compiles and loads nothing: numba
        loads a cached kernel at its first call (tens of ms; seconds to compile it when the
        cache is stale)."""
        _best_fit(self._omega, 1.0, float(self._gains.move_current_a), self._responses)
        self._plan_move(0, math.radians(30.0))
        self._n_move = 0

    def _hold(self, sample: np.ndarray) -> float:
        g = self._gains
        e = self.target - sample[ANGLE]
        kp, kd = self.scheduled_pd()
        p = kp * e
        d = -kd * sample[SPEED]
        friction = 0.0
        if abs(e) > math.radians(g.hold_deadband_deg):
            friction = math.copysign(g.hold_friction_a, e)  # break the arm away towards the target
        i = self._integral.update(
            e, g.ki, g.e_window_rad, False, p + d + friction, self.current_limit_a
        )
        self.terms[1], self.terms[2], self.terms[3], self.terms[4] = friction, p, d, i
        return friction + p + d + i

    def _step(self, sample: np.ndarray) -> float:
        g = self._gains
        r, theta, omega = sample[REFERENCE], sample[ANGLE], sample[SPEED]
        self.terms[:5] = 0.0
        if r != self.target:  # a new reference, or the first sample (target NaN)
            if abs(r - theta) >= math.radians(g.min_move_deg):
                self._begin_move(r, theta)
            else:
                self.target, self.phase = r, HOLD
        if self.phase == TAKEUP:
            u = self._takeup(omega)
        elif self.phase == ESTIMATE:
            u = self._estimate(omega)
        elif self.phase == MOVE:
            u = self._move(theta, omega)
        else:
            u = self._hold(sample)
        self.terms[5] = self.payload_estimate_g
        self.terms[6] = self.phase
        return self.saturate(u)

    def _takeup(self, omega: float) -> float:
        g = self._gains
        speed = omega * self._direction
        self._speed_seen = max(self._speed_seen, speed)
        self._k += 1
        elapsed = self._k * self.dt
        hit_flank = self._speed_seen > 0.2 and speed < 0.5 * self._speed_seen
        on_flank = elapsed >= 0.03 and self._speed_seen < 0.05
        # A fixed model's take-up always lasts takeup_s: the move then starts when the model
        # says, wherever the motor rests in the gap (a homed motor may rest just short of a
        # flank, where no clear hit is seen and the early exits fired 54 ms apart).
        early = self.fixed_model is None and (hit_flank or on_flank)
        if early or elapsed >= g.takeup_s:
            self.phase, self._k = ESTIMATE, 0
        return self._direction * g.takeup_current_a

    def _estimate(self, omega: float) -> float:
        k = self._k
        self._omega[k] = omega
        self._k += 1
        if self._k == len(self._omega):
            self._plan()
            self.phase = MOVE if self._n_move > 0 else HOLD
        g = self._gains
        friction = self._direction * g.coulomb_a + g.viscous_a_per_rad_s * omega
        self.terms[0], self.terms[1] = (
            self._direction * g.move_current_a * self._shaped_step[k],
            friction,
        )
        return self.terms[0] + friction

    def _move(self, theta: float, omega: float) -> float:
        g = self._gains
        ref = self._ref[self._k]
        theta_ref = self._start + self._direction * ref[0]
        omega_ref = self._direction * ref[1]
        ff = self._direction * self._ff[self._k]
        friction = 0.0
        if abs(omega_ref) > 0.01:
            friction = math.copysign(g.coulomb_a, omega_ref) + g.viscous_a_per_rad_s * omega_ref
        kp, kd = self.scheduled_pd()
        p = kp * (theta_ref - theta)
        d = kd * (omega_ref - omega)
        self.terms[0], self.terms[1], self.terms[2], self.terms[3] = ff, friction, p, d
        self._k += 1
        if self._k >= self._n_move:
            self.phase = HOLD
        return ff + friction + p + d

    def scheduled_pd(self) -> tuple[float, float]:
        """kp, kd as scheduled on the payload estimate (the gains themselves before one)."""
        return self._gains.kp * self._gain_scale, self._gains.kd * self._gain_scale

    def linear_system(self) -> control.StateSpace:
        """The hold law as scheduled now (on the last estimate, or the prior before one): PD
        on the target plus the conditional integral inside its window."""
        g = self._gains
        return channel_system(
            self.dt,
            rigid_row(*self.scheduled_pd()),
            integrator_paths(g.ki, g.e_window_rad, self.dt),
        )
