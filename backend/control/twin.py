"""The digital twin: the selected model run beside the loop, and its residual monitor.

The twin is the model's linear part G_L (`hardware.linear.linear_plant`: 13 states, outputs
angle, speed, base strain, second strain), discretised by zero-order hold at the loop's
period as the LQG does (`backend.design.lqg`), driven by the applied current minus the
model's friction, and corrected from the measurements as an observer. Each tick:

- Prediction: C x_pred of this tick, before its correction (`Twin.predicted`: angle, base
  strain, second strain); innovation y - C x_pred (`Twin.innovation`, all four channels),
  the prediction clipped to the A/D's range first (a saturated strain reads 10 V where the
  model says 30: PIDP at 150 g, 380 g's gear impacts).
- Correction: only the rigid states (theta, omega, alpha), from the angle only, by the
  steady-state Kalman gain of the rigid body (`kalman_update_gain`; a white disturbance of
  `RIGID_INPUT_A` on the current, the simulator's angle noise). The strain states are the
  model's own response to the drive, so the predicted strains are what the model says the
  beam does and their innovations measure the model. Why not the speed: the tachometer sits
  on the motor (A5 of `hardware.plant`), which crosses the 3 deg gear gap on its own;
  corrected from it the angle's normal residual is 0.033 rad rms (gear gap transients), from
  the angle alone 0.0015 rad (0 g). Why not the strains (a full Kalman filter as the LQG's):
  measured, its margins are mixed (0 g twin on 380 g / 75 g plants: 32x / 4x its
  threshold vs 7x / 1.6x; 150 g or 380 g twins on 0 g: flagged later, by the angle, 0.87 /
  0.95 s vs 0.47 / 0.56 s by the base strain), and its predicted strains follow the
  measurement a tick ahead, which the live overlay would show as agreement.
- Drive: u_d = u - kinetic_a sgn(omega) - viscous omega (A2 of `hardware.plant`: friction at
  the drive input) with omega the corrected speed estimate (the tach reads the motor: in
  the gear gap it drifts at a few 0.01 rad/s while the arm is stuck). At rest (|omega|
  below REST_SPEED_SIGMAS speed-channel sigmas) with |u| <= breakaway_a the arm does not
  move (stiction, A2): u_d = 0 and the predicted rigid state is held (angle kept, speed and
  acceleration zero); at rest above breakaway it breaks away, u_d = u - kinetic_a sgn(u).
- Residual monitor: per signal the innovation, low-passed (`LOWPASS_HZ`, 2nd-order
  Butterworth), its RMS over a sliding window (`WINDOW_S`; running sums of squares in a
  ring buffer, re-summed exactly once per window against drift). The low-pass because the
  gear impacts (backlash, A4) ring the beam's modes, 8 Hz and up, far beyond anything the
  linear model predicts: unfiltered, the normal strain levels are 1-2.4 V rms at 0 g (30x
  the backlash-free ones) and a 380 g plant under the 0 g twin stays within 2x of them;
  filtered, the normal levels are 0.18 / 0.08 V and the 380 g plant reaches 7-25x the
  thresholds: a wrong payload shows in the strains' slow, quasi-static response to the
  drive. A signal is over its threshold when its RMS exceeds THRESHOLD_FACTOR x its level
  in normal operation + a floor (FLOOR_NOISE_MULTIPLE sensor sigmas); a mismatch starts
  when a signal stays over for `HOLD_S` and clears when every signal stayed below
  `CLEAR_FRACTION` of its threshold for `CLEAR_S`.
- Stuck channel: the A/D of a stuck channel returns the code it last converted, so its
  measured value repeats bit for bit; with the sensor noise above an LSB a live channel's
  code repeats only by chance. A channel whose value stayed identical for `frozen_ticks`
  ticks (the run a live channel reaches with probability < FROZEN_PROBABILITY when its mean
  sits on a code's centre, its best case) is a mismatch too, moving or at rest (at rest its
  innovation stays small: the stuck value is a noise sample). Values at the A/D's rails
  repeat legitimately (saturation) and do not count. With noise below an LSB the check
  cannot tell a stuck code from a quiet one and is off for that channel.

"Level in normal operation" is measured, not assumed: `design_twin` runs the model itself
(`hardware.plant.Plant`, the sensors' noise, the model's friction, the default backlash)
through NORMAL_SEQUENCE (30 deg and 100 deg steps both ways) under the lab's default PD, the
scheduled controller and the PIDP, this twin beside it, and takes each signal's largest
windowed RMS (cached per model, friction, period and sensors).

`Twin.step` allocates nothing: one compiled kernel (numba) over preallocated buffers, 2 us
a tick (bench/bench_twin.py; the same step in numpy calls 14 us, p99 61 us).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numba
import numpy as np

from backend.control.base import Controller, new_sample
from backend.control.filters import butterworth2
from backend.control.observer import kalman_update_gain
from backend.control.registry import build_controller
from backend.design.lqg import sensor_noise_std
from hardware.linear import RIGID_STATES, linear_plant, zoh
from hardware.params import SAMPLE_PERIOD_S, Friction, Mode, PayloadModel
from hardware.plant import Plant, PlantOptions
from hardware.sensors import ADC_LSB_V, ADC_RANGE_V

TWIN_SIGNALS = ("angle", "base_strain", "second_strain")
PREDICTED_FIELDS = ("predicted_angle", "predicted_base_strain", "predicted_second_strain")
SIGNAL_CHANNELS = (0, 2, 3)
"""Measured channel (angle, speed, base, second) of each of TWIN_SIGNALS."""
UNITS = {"angle": "deg", "base_strain": "V", "second_strain": "V"}
"""Units `reason` writes each signal's residual in (the angle in degrees)."""

WINDOW_S = 0.25
"""Sliding window of the residual RMS [s]."""
HOLD_S = 0.03
"""A signal must stay over its threshold this long to start a mismatch [s] (no flicker)."""
CLEAR_S = 0.5
"""Every signal must stay below CLEAR_FRACTION of its threshold this long to clear it [s]."""
CLEAR_FRACTION = 0.7
THRESHOLD_FACTOR = 2.5
"""Threshold = factor x the level in normal operation + the floor."""
FLOOR_NOISE_MULTIPLE = 3.0
"""The floor of each signal: this many times its channel's sensor noise (A/D noise and
quantisation), so a noise-free normal level cannot make the threshold vanish."""
LOWPASS_HZ = 2.0
"""Innovations pass a 2nd-order low-pass before their RMS: gear impacts ring the beam's
modes (8 Hz and up) beyond anything the linear model predicts, while a wrong payload shows
in the strains' slow, quasi-static response to the drive."""
CORRECTIONS = ("rigid", "rigid+speed", "full")
"""What the observer corrects (see the module docstring; "rigid" is the twin's, the others
are kept for the measurements that chose it): the rigid states from the angle, from the
angle and the speed, or every state from every channel (the LQG's filter)."""
RIGID_INPUT_A = 1.0
"""RMS of the white disturbance on the current the rigid observer assumes [A]."""
REST_SPEED_SIGMAS = 3.0
"""|speed estimate| below this many sigmas of the speed channel counts as at rest."""
FROZEN_PROBABILITY = 1e-12
"""A live channel's code repeats for frozen_ticks ticks with less than this probability."""
SIMULATOR_SENSORS = PlantOptions()


def channel_noise_v(options: PlantOptions = SIMULATOR_SENSORS) -> np.ndarray:
    """Each channel's noise at the A/D input [V] (zero when the options switch noise off)."""
    return np.asarray(options.noise_std_v, dtype=float) * float(options.noise)


def sensor_sigma(options: PlantOptions = SIMULATOR_SENSORS) -> np.ndarray:
    """Standard deviation of each measured channel in SI (`backend.design.lqg`'s: the A/D
    input noise and the quantisation), without the noise when the options switch it off."""
    return sensor_noise_std(options if options.noise else replace(options, noise_std_v=(0.0,) * 4))


def frozen_run_ticks(noise_v: float, max_ticks: int) -> int:
    """Ticks a channel must repeat its value bit for bit to count as stuck: the run a live
    channel with Gaussian noise noise_v [V] at the A/D reaches with probability below
    FROZEN_PROBABILITY at the worst (mean on a code's centre: each tick stays on that code
    with q = P(|n| < LSB/2)); 0 (check off) when that needs more than max_ticks."""
    if not noise_v > 0.0:
        return 0
    q = math.erf(ADC_LSB_V / 2.0 / (noise_v * math.sqrt(2.0)))
    ticks = math.ceil(math.log(FROZEN_PROBABILITY) / math.log(q)) + 1
    return ticks if ticks <= max_ticks else 0


@dataclass(frozen=True, eq=False)
class TwinDesign:
    """Everything the worker needs to run a twin: built off the loop, picklable.

    Ad, Bd, C: the ZOH of G_L at dt (C rows angle, speed, base, second strain); M: the
    update gain, shape (n, 4), x = x_pred + M (y - C x_pred) (the twin's: the rigid rows'
    angle column only, `twin_matrices`). normal_rms, floor, thresholds: per TWIN_SIGNALS
    (SI: rad, V); threshold = factor x normal_rms + floor."""

    model_id: str
    dt: float
    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    M: np.ndarray
    friction: Friction
    rest_speed: float
    window_ticks: int
    hold_ticks: int
    clear_ticks: int
    clear_fraction: float
    normal_rms: np.ndarray
    floor: np.ndarray
    factor: float
    rails: np.ndarray
    """Per TWIN_SIGNALS (low, high) [SI]: values at or beyond them are the A/D at its rail
    (a saturated channel repeats its code legitimately: not stuck), and the prediction is
    clipped to them before it is compared (the measurement cannot leave them)."""
    lowpass: tuple[float, float, float, float, float]
    """(b0, b1, b2, a1, a2): the low-pass of the innovations before their RMS."""
    frozen_ticks: np.ndarray
    """Per TWIN_SIGNALS: run of identical values that counts as stuck (0: check off)."""
    thresholds: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "thresholds", self.factor * self.normal_rms + self.floor)

    @property
    def window_s(self) -> float:
        return self.window_ticks * self.dt

    def public(self) -> dict:
        """{"model", "window_s", "normal_rms", "thresholds", "frozen_s"} (SI: rad, V, s)."""
        return {
            "model": self.model_id,
            "window_s": self.window_s,
            "normal_rms": dict(zip(TWIN_SIGNALS, map(float, self.normal_rms), strict=True)),
            "thresholds": dict(zip(TWIN_SIGNALS, map(float, self.thresholds), strict=True)),
            "frozen_s": {
                s: float(k) * self.dt
                for s, k in zip(TWIN_SIGNALS, self.frozen_ticks, strict=True)
                if k
            },
        }


# Integer state of a twin (Twin._state).
S_PRIMED, S_MISMATCH, S_INDEX, S_FILLED, S_CLEAR_COUNT = range(5)
N_STATE = 5
# Parameters of the kernel (TwinDesign flattened).
(
    P_BREAKAWAY,
    P_KINETIC,
    P_VISCOUS,
    P_REST_SPEED,
    P_WINDOW,
    P_HOLD,
    P_CLEAR,
    P_CLEAR_FRACTION,
    P_B0,
    P_B1,
    P_B2,
    P_A1,
    P_A2,
) = range(13)
N_PAR = 13


@numba.njit(cache=True)
def _twin_step(
    y, u, Ad, Bd, C, M, par, thresholds, frozen_ticks, rails, x, xp, e, pred, ring, sums,
    rms, last, same, over, flagged, state, lp, z,
):  # fmt: skip
    """One tick of the twin (see the module docstring); returns 1 when the mismatch state
    changed. x: the corrected state; xp: this tick's predicted state (next tick's on return)."""
    n = x.shape[0]
    if state[S_PRIMED] == 0:
        for i in range(n):
            xp[i] = 0.0
        xp[0] = y[0]
        xp[1] = y[1]
        for j in range(3):
            last[j] = y[SIGNAL_CHANNELS[j]] + 1.0  # no run yet
            same[j] = 0
        state[S_PRIMED] = 1
    # prediction of this tick and innovations
    for r in range(4):
        acc = 0.0
        for i in range(n):
            acc += C[r, i] * xp[i]
        if r == 1:
            e[r] = y[r] - acc
        else:  # the monitored signals, compared as the A/D would read the prediction
            j = 0 if r == 0 else r - 1
            pred[j] = acc
            e[r] = y[r] - min(max(acc, rails[j, 0]), rails[j, 1])
    # correction of the rigid states
    for i in range(n):
        x[i] = xp[i]
    for i in range(n):
        x[i] += M[i, 0] * e[0] + M[i, 1] * e[1] + M[i, 2] * e[2] + M[i, 3] * e[3]
    # drive: applied current minus friction
    speed = x[1]
    at_rest = abs(speed) < par[P_REST_SPEED]
    stuck = at_rest and abs(u) <= par[P_BREAKAWAY]
    if stuck:
        ud = 0.0
    elif at_rest:
        ud = u - par[P_KINETIC] * (1.0 if u > 0.0 else -1.0)
    else:
        ud = u - par[P_KINETIC] * (1.0 if speed > 0.0 else -1.0) - par[P_VISCOUS] * speed
    for r in range(n):
        acc = Bd[r] * ud
        for i in range(n):
            acc += Ad[r, i] * x[i]
        xp[r] = acc
    if stuck:
        xp[0] = x[0]
        xp[1] = 0.0
        xp[2] = 0.0
    # windowed RMS of the innovations (ring of squares, exact re-sum once per window)
    window = int(par[P_WINDOW])
    k = state[S_INDEX]
    for j in range(3):
        v = e[SIGNAL_CHANNELS[j]]
        w = par[P_B0] * v + z[j, 0]
        z[j, 0] = par[P_B1] * v - par[P_A1] * w + z[j, 1]
        z[j, 1] = par[P_B2] * v - par[P_A2] * w
        lp[j] = w
        sq = w * w
        sums[j] += sq - ring[k, j]
        ring[k, j] = sq
    k += 1
    if k == window:
        k = 0
        for j in range(3):
            total = 0.0
            for i in range(window):
                total += ring[i, j]
            sums[j] = total
    state[S_INDEX] = k
    if state[S_FILLED] < window:
        state[S_FILLED] += 1
    filled = state[S_FILLED]
    full = filled == window
    # signals over their thresholds, stuck channels
    hold = int(par[P_HOLD])
    mismatch = state[S_MISMATCH]
    quiet = True
    for j in range(3):
        rms[j] = math.sqrt(max(sums[j], 0.0) / filled)
        value = y[SIGNAL_CHANNELS[j]]
        if value == last[j] and rails[j, 0] < value < rails[j, 1]:
            same[j] += 1
        else:
            same[j] = 0
            last[j] = value
        frozen = frozen_ticks[j] > 0 and same[j] + 1 >= frozen_ticks[j]
        bad = frozen or (full and rms[j] > thresholds[j])
        if bad:
            over[j] += 1
        else:
            over[j] = 0
        if frozen or rms[j] > par[P_CLEAR_FRACTION] * thresholds[j]:
            quiet = False
        if over[j] >= hold or (frozen and over[j] > 0):
            flagged[j] = 1
    changed = 0
    if mismatch == 0:
        for j in range(3):
            if flagged[j]:
                state[S_MISMATCH] = 1
                changed = 1
    else:
        if quiet:
            state[S_CLEAR_COUNT] += 1
        else:
            state[S_CLEAR_COUNT] = 0
        if state[S_CLEAR_COUNT] >= int(par[P_CLEAR]):
            state[S_MISMATCH] = 0
            state[S_CLEAR_COUNT] = 0
            for j in range(3):
                flagged[j] = 0
            changed = 1
    return changed


class Twin:
    """The per-tick twin of a `TwinDesign`: preallocated, `step` allocates nothing.

    Construct it off the loop: the constructor loads (or compiles) the kernel by running it
    once on scratch buffers."""

    def __init__(self, design: TwinDesign) -> None:
        d = design
        self.design = d
        n = d.Ad.shape[0]
        # Copies, never the design's arrays (read-only where cached): the kernel is
        # compiled per array type, and a read-only array is another type than the
        # writable one an unpickled design has; loaded at start-up for one of them only,
        # the other would load in the command thread, holding up the loop.
        self._Ad = np.array(d.Ad, dtype=float, order="C")
        self._Bd = np.array(d.Bd, dtype=float).reshape(-1)
        self._C = np.array(d.C, dtype=float, order="C")
        self._M = np.array(d.M, dtype=float, order="C")
        f = d.friction
        self._par = np.array(
            [
                f.breakaway_a,
                f.kinetic_a,
                f.viscous_a_per_rad_s,
                d.rest_speed,
                d.window_ticks,
                d.hold_ticks,
                d.clear_ticks,
                d.clear_fraction,
                *d.lowpass,
            ],
            dtype=float,
        )
        self._thresholds = np.array(d.thresholds, dtype=float)
        self._frozen = np.array(d.frozen_ticks, dtype=np.int64)
        self._rails = np.array(d.rails, dtype=float, order="C")
        self.x = np.zeros(n)
        self.x_pred = np.zeros(n)
        self.innovation = np.zeros(4)
        """y - C x_pred of this tick (angle, speed, base, second strain)."""
        self.predicted = np.full(3, np.nan)
        self.residual_rms = np.zeros(3)
        self._ring = np.zeros((d.window_ticks, 3))
        self._sums = np.zeros(3)
        self._last = np.zeros(3)
        self._same = np.zeros(3, dtype=np.int64)
        self._over = np.zeros(3, dtype=np.int64)
        self._flagged = np.zeros(3, dtype=np.int64)
        self._state = np.zeros(N_STATE, dtype=np.int64)
        self.filtered = np.zeros(3)
        """The low-passed innovations of TWIN_SIGNALS whose windowed RMS is monitored."""
        self._z = np.zeros((3, 2))
        self.step(np.zeros(4), 0.0)  # load the compiled kernel now, not in the loop
        self.reset()

    @property
    def mismatch(self) -> bool:
        return bool(self._state[S_MISMATCH])

    @property
    def primed(self) -> bool:
        return bool(self._state[S_PRIMED])

    def reset(self) -> None:
        """Forget the state and the residuals: the next step primes from the measurement
        (angle and speed; the strain states from rest). Clears a mismatch."""
        self._state[:] = 0
        self._z[:] = 0.0
        self.filtered[:] = 0.0
        self._ring[:] = 0.0
        self._sums[:] = 0.0
        self._same[:] = 0
        self._over[:] = 0
        self._flagged[:] = 0
        self.residual_rms[:] = 0.0
        self.innovation[:] = 0.0
        self.predicted[:] = np.nan

    def step(self, measured: np.ndarray, applied_a: float) -> bool:
        """One tick: measured (angle, speed, base_strain, second_strain) of this tick, the
        current written this tick (DAQ-clamped). Fills predicted and residual_rms; True
        when the mismatch state changed this tick. `measured` must be a float64 array of
        4 (the kernel is compiled for it; another dtype would compile in the loop)."""
        return bool(
            _twin_step(
                measured,
                float(applied_a),
                self._Ad,
                self._Bd,
                self._C,
                self._M,
                self._par,
                self._thresholds,
                self._frozen,
                self._rails,
                self.x,
                self.x_pred,
                self.innovation,
                self.predicted,
                self._ring,
                self._sums,
                self.residual_rms,
                self._last,
                self._same,
                self._over,
                self._flagged,
                self._state,
                self.filtered,
                self._z,
            )
        )

    def mismatched_signals(self) -> tuple[str, ...]:
        """The signals that started or joined the current mismatch (empty when none)."""
        if not self.mismatch:
            return ()
        return tuple(s for s, f in zip(TWIN_SIGNALS, self._flagged, strict=True) if f)

    def frozen_signals(self) -> tuple[str, ...]:
        """The signals whose measured value is stuck (repeats bit for bit) right now."""
        d = self.design
        return tuple(
            s
            for s, k, same in zip(TWIN_SIGNALS, d.frozen_ticks, self._same, strict=True)
            if k and same + 1 >= k
        )

    def reason(self) -> str | None:
        """Why the twin disagrees, naming each signal with its value and threshold (allocates:
        call it on a change only); None without a mismatch."""
        if not self.mismatch:
            return None
        d = self.design
        frozen = self.frozen_signals()
        parts = []
        for j, name in enumerate(TWIN_SIGNALS):
            if not self._flagged[j]:
                continue
            scale = math.degrees(1.0) if name == "angle" else 1.0
            unit = UNITS[name]
            if name in frozen:
                value = self._last[j] * scale
                held = (self._same[j] + 1) * d.dt
                parts.append(
                    f"{name} stuck at {value:.4g} {unit} for {held:.2f} s (no sensor noise)"
                )
            else:
                v, thr, normal = (
                    self.residual_rms[j] * scale,
                    d.thresholds[j] * scale,
                    d.normal_rms[j] * scale,
                )
                parts.append(
                    f"{name} residual {v:.3g} {unit} rms > {thr:.3g} {unit}"
                    f" ({v / normal if normal > 0 else math.inf:.1f}x normal {normal:.3g})"
                )
        return "; ".join(parts)

    def status(self) -> dict:
        """{"model", "residual_rms": {signal: v}, "mismatch", "reason"} (allocates)."""
        return {
            "model": self.design.model_id,
            "residual_rms": dict(zip(TWIN_SIGNALS, map(float, self.residual_rms), strict=True)),
            "mismatch": self.mismatch,
            "reason": self.reason(),
        }


def _check_number(name: str, value: object, positive: bool = False) -> None:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or not (value > 0.0 if positive else value >= 0.0)
    ):
        kind = "a positive finite number" if positive else "a finite number >= 0"
        raise ValueError(f"twin model: {name} must be {kind}, got {value!r}")


def check_model(model: object, friction: object) -> None:
    """ValueError naming every bad value of a twin's model and friction."""
    if not isinstance(model, PayloadModel):
        raise ValueError(f"twin model must be a PayloadModel, got {type(model).__name__}")
    if not isinstance(friction, Friction):
        raise ValueError(f"twin friction must be a Friction, got {type(friction).__name__}")
    errors = []
    for name, value, positive in (
        ("rigid.b1", model.rigid.b1, True),
        ("rigid.a2", model.rigid.a2, False),
        ("rigid.a3", model.rigid.a3, False),
        ("friction.breakaway_a", friction.breakaway_a, False),
        ("friction.kinetic_a", friction.kinetic_a, False),
        ("friction.viscous_a_per_rad_s", friction.viscous_a_per_rad_s, False),
    ):
        try:
            _check_number(name, value, positive)
        except ValueError as exc:
            errors.append(str(exc).removeprefix("twin model: "))
    for group in ("base_modes", "second_modes"):
        modes = getattr(model, group)
        if not isinstance(modes, tuple) or not all(isinstance(m, Mode) for m in modes):
            errors.append(f"{group} must be a tuple of modes")
            continue
        for i, m in enumerate(modes):
            for attr, positive in (("frequency_hz", True), ("damping", True)):
                try:
                    _check_number(f"{group}[{i}].{attr}", getattr(m, attr), positive)
                except ValueError as exc:
                    errors.append(str(exc).removeprefix("twin model: "))
            g = m.gain
            if isinstance(g, bool) or not isinstance(g, int | float) or not math.isfinite(g):
                errors.append(f"{group}[{i}].gain must be a finite number, got {g!r}")
    if not errors and not friction.kinetic_a <= friction.breakaway_a:
        errors.append(
            f"friction.kinetic_a ({friction.kinetic_a}) must not exceed breakaway_a"
            f" ({friction.breakaway_a})"
        )
    if errors:
        raise ValueError("twin model: " + "; ".join(errors))


def twin_matrices(
    model: PayloadModel,
    dt: float,
    sensors: PlantOptions = SIMULATOR_SENSORS,
    correction: str = CORRECTIONS[0],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(Ad, Bd, C, M): G_L's ZOH at dt and the update gain M (n x 4: x = x_pred + M (y -
    C x_pred)) of `correction` (one of CORRECTIONS)."""
    if correction not in CORRECTIONS:
        raise ValueError(f"correction must be one of {', '.join(CORRECTIONS)}, got {correction!r}")
    plant = linear_plant(model)
    Ad, Bd = zoh(plant.A, plant.B, dt)
    r = slice(0, RIGID_STATES)
    Ar, Br, Cr = Ad[r, r], Bd[r], plant.C[:2, r]
    RN = np.diag(np.square(sensor_sigma(sensors)[:2]))
    M = np.zeros((plant.n_states, 4))
    if correction == "full":
        RN = np.diag(np.square(sensor_sigma(sensors)))
        M[:] = kalman_update_gain(Ad, Bd * RIGID_INPUT_A, plant.C, RN)
    elif correction == "rigid+speed":
        M[r, :2] = kalman_update_gain(Ar, Br * RIGID_INPUT_A, Cr, RN)
    else:
        M[r, :1] = kalman_update_gain(Ar, Br * RIGID_INPUT_A, Cr[:1], RN[:1, :1])
    return Ad, np.ascontiguousarray(Bd[:, 0]), np.ascontiguousarray(plant.C), M


def design_twin(
    model_id: str,
    model: PayloadModel,
    friction: Friction,
    dt: float = SAMPLE_PERIOD_S,
    *,
    sensors: PlantOptions = SIMULATOR_SENSORS,
) -> TwinDesign:
    """The twin of `model` (its friction) at period dt, with its levels in normal operation
    measured on the simulated model (`normal_levels`, cached per model). `sensors`: the
    sensor set-up whose noise the observer, the floors and the stuck check assume."""
    if not isinstance(model_id, str) or not model_id:
        raise ValueError(f"twin model id must be a non-empty string, got {model_id!r}")
    if isinstance(dt, bool) or not isinstance(dt, int | float) or not 0.0 < dt < math.inf:
        raise ValueError(f"twin period dt must be positive and finite, got {dt!r}")
    check_model(model, friction)
    return _design(model_id, model, friction, float(dt), sensors)


def _design(
    model_id: str, model: PayloadModel, friction: Friction, dt: float, sensors: PlantOptions
) -> TwinDesign:
    bare = base_design(model_id, model, friction, dt, sensors)
    levels = normal_levels(model, friction, dt, sensors)
    return TwinDesign(
        **{**_fields(bare), "normal_rms": levels},
    )


def _fields(design: TwinDesign) -> dict:
    return {
        f: getattr(design, f)
        for f in TwinDesign.__dataclass_fields__
        if TwinDesign.__dataclass_fields__[f].init
    }


def base_design(
    model_id: str,
    model: PayloadModel,
    friction: Friction,
    dt: float,
    sensors: PlantOptions = SIMULATOR_SENSORS,
) -> TwinDesign:
    """The twin with zero normal levels (thresholds at the floors): the design the normal
    levels are measured with (its residuals do not depend on the thresholds)."""
    Ad, Bd, C, M = _matrices(model, dt, sensors)
    sigma = sensor_sigma(sensors)
    window = max(1, round(WINDOW_S / dt))
    noise = channel_noise_v(sensors)
    max_frozen = int(0.45 / dt)
    frozen = np.array([frozen_run_ticks(noise[c], max_frozen) for c in SIGNAL_CHANNELS])
    return TwinDesign(
        model_id=model_id,
        dt=dt,
        Ad=Ad,
        Bd=Bd,
        C=C,
        M=M,
        friction=friction,
        rest_speed=REST_SPEED_SIGMAS * float(sigma[1]),
        window_ticks=window,
        hold_ticks=max(1, round(HOLD_S / dt)),
        clear_ticks=max(1, round(CLEAR_S / dt)),
        clear_fraction=CLEAR_FRACTION,
        normal_rms=np.zeros(3),
        floor=FLOOR_NOISE_MULTIPLE * sigma[list(SIGNAL_CHANNELS)],
        factor=THRESHOLD_FACTOR,
        frozen_ticks=frozen,
        rails=adc_rails(sensors),
        lowpass=butterworth2(LOWPASS_HZ, dt),
    )


def adc_rails(sensors: PlantOptions = SIMULATOR_SENSORS) -> np.ndarray:
    """(low, high) [SI] of each of TWIN_SIGNALS: 2 LSB inside the A/D's +-range, through the
    calibration (volts = gain si + offset)."""
    edge = ADC_RANGE_V - 2.0 * ADC_LSB_V
    gains, offsets = sensors.calibration.gains, sensors.calibration.offsets
    rails = np.zeros((3, 2))
    for j, c in enumerate(SIGNAL_CHANNELS):
        ends = ((-edge - offsets[c]) / gains[c], (edge - offsets[c]) / gains[c])
        rails[j] = min(ends), max(ends)
    return rails


@lru_cache(maxsize=32)
def _matrices(model: PayloadModel, dt: float, sensors: PlantOptions):
    matrices = twin_matrices(model, dt, sensors)
    for a in matrices:
        a.setflags(write=False)  # shared by every design of the model (cached)
    return matrices


NORMAL_SEQUENCE = ((30.0, 2.5), (130.0, 3.5), (30.0, 3.5), (-70.0, 3.5), (-40.0, 2.5))
"""The standard sequence of `normal_levels`: (set point [deg], hold [s]) from rest at 0:
30 deg steps and 100 deg steps in both directions (the gear impacts' strain, which sets the
normal levels, depends on the direction and on the flank the motor starts on)."""
NORMAL_CONTROLLERS = ("pd", "scheduled", "pidp")
"""The lab's default controller (PD, thesis gains), the issue-12 scheduled controller and
the thesis's PIDP (without it a PIDP 100 deg step at 380 g reached 1.24x the threshold)."""


def run_beside(
    twin: Twin,
    plant: Plant,
    controller: Controller,
    sequence: tuple[tuple[float, float], ...],
    peaks: np.ndarray,
) -> None:
    """Run `controller` on `plant` through `sequence` ((set point [deg], hold [s]) ...) tick
    by tick as the worker does, the twin beside it; peaks = the largest residual RMS seen
    once the window is full."""
    sample = new_sample()
    measured = plant.measured
    limit = controller.current_limit_a
    window = twin.design.window_ticks
    tick = 0
    for target_deg, hold_s in sequence:
        sample[0] = math.radians(target_deg)
        for _ in range(round(hold_s / plant.dt)):
            sample[1:] = measured
            u = controller.step(sample)
            applied = min(max(u, -limit), limit)
            twin.step(measured, applied)
            tick += 1
            if tick >= window:
                np.maximum(peaks, twin.residual_rms, out=peaks)
            plant.step(u)


_CONTROLLERS_IN_USE = threading.Lock()
"""`_controller`'s instances are shared: one design steps them at a time."""


@lru_cache(maxsize=8)
def _controller(name: str, dt: float) -> Controller:
    """The controller `name` with its default gains, built once per period (reset before
    each use): none depends on the model (the scheduled one estimates the payload at the
    start of every move; its prior only schedules the hold before the first)."""
    return build_controller(name, dt=dt)


@lru_cache(maxsize=32)
def normal_levels(
    model: PayloadModel, friction: Friction, dt: float, sensors: PlantOptions = SIMULATOR_SENSORS
) -> np.ndarray:
    """Each signal's level in normal operation: its largest windowed innovation RMS while the
    simulated model (its friction, the default backlash, `sensors`' noise) runs
    NORMAL_SEQUENCE under each of NORMAL_CONTROLLERS, the twin beside it (read-only)."""
    bare = Twin(base_design("normal", model, friction, dt, sensors))
    options = replace(sensors, friction_params=friction)
    peaks = np.zeros(3)
    with _CONTROLLERS_IN_USE:  # two designs at once (the start-up twin's, a request's)
        for seed, name in enumerate(NORMAL_CONTROLLERS):
            plant = Plant(model, dt, options, seed=seed)
            controller = _controller(name, dt)
            controller.reset()
            bare.reset()
            run_beside(bare, plant, controller, NORMAL_SEQUENCE, peaks)
    peaks.setflags(write=False)
    return peaks
