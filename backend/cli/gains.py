"""Controller and gain flags shared by `simulate` and `analyze`; unset flags keep the
controller's thesis defaults (`backend.control.registry`)."""

from __future__ import annotations

import argparse
import re
from typing import TYPE_CHECKING

from backend.cli.args import finite_float, non_negative_float, positive_float
from backend.control.names import OBSERVERS, SAMPLE_FIELDS, SHAPER_CHOICES
from hardware.params import PAYLOADS, PayloadModel

if TYPE_CHECKING:
    from backend.control.base import Controller

GAIN_FLAGS = (
    ("kp", finite_float, "P gain [A/rad]"),
    ("kd", finite_float, "D gain on the speed [A s/rad]"),
    ("ki", finite_float, "conditional I gain [A/(rad s)]"),
    ("e_window_rad", non_negative_float, "error window of the I term [rad]"),
    ("kb", finite_float, "base strain gain [A/V]"),
    ("ks", finite_float, "second strain gain [A/V]"),
    ("lpf_hz", positive_float, "second-strain low-pass frequency [Hz]"),
    ("q_angle", positive_float, "lqg: weight of the angle error [1/rad^2]"),
    ("q_speed", non_negative_float, "lqg: weight of the speed [s^2/rad^2]"),
    ("q_strain", non_negative_float, "lqg: weight of each strain signal [1/V^2]"),
    ("r", positive_float, "lqg: weight of the current [1/A^2]"),
    ("kalman_input_a", positive_float, "lqg: Kalman filter's current disturbance [A rms]"),
    ("dither_a", non_negative_float, "dither amplitude [A]"),
    ("dither_hz", positive_float, "dither frequency [Hz]"),
)


def channel_list(text: str) -> tuple[str, ...]:
    """Comma-separated measurement channel names."""
    channels = tuple(c.strip() for c in text.split(",") if c.strip())
    unknown = [c for c in channels if c not in SAMPLE_FIELDS[1:]]
    if unknown or not channels:
        known = ",".join(SAMPLE_FIELDS[1:])
        raise argparse.ArgumentTypeError(f"channels must be some of {known}, got {text!r}")
    return channels


def flag(key: str) -> str:
    return "--" + key.replace("_", "-")


def add_gain_arguments(p: argparse.ArgumentParser, controllers: tuple[str, ...]) -> None:
    p.add_argument("--controller", choices=controllers, default=controllers[0])
    for key, kind, text in GAIN_FLAGS:
        p.add_argument(flag(key), dest=key, type=kind, default=None, help=text)
    p.add_argument("--no-lpf", action="store_true", help="no low-pass on the second strain")
    p.add_argument(
        "--observer",
        choices=OBSERVERS,
        default=None,
        help="lqr: how the unmeasured states are built (default model: propagated by the design"
        " model from the applied current, corrected by the measured outputs, Sec 4.1)",
    )
    p.add_argument(
        "--prefilter",
        type=channel_list,
        default=(),
        metavar="CHANNELS",
        help="Eq 3-2 noise pre-filter on these channels, e.g. angle,speed",
    )
    p.add_argument(
        "--shaper",
        choices=SHAPER_CHOICES,
        default=None,
        help="input shaper on the reference, designed on the 3 ms grid for the modes of"
        " --shaper-payload's thesis model (default none)",
    )
    p.add_argument(
        "--shaper-payload",
        dest="shaper_payload",
        type=int,
        choices=tuple(PAYLOADS),
        default=None,
        help="the thesis payload [g] whose modes the shaper cancels (default --payload)",
    )


def gains_from_args(args: argparse.Namespace) -> dict[str, float | None]:
    """The gains the flags set (the registry's flat dict)."""
    gains = {k: getattr(args, k) for k, _, _ in GAIN_FLAGS if getattr(args, k) is not None}
    if args.prefilter:
        gains["prefilter"] = list(args.prefilter)
    if args.observer is not None:
        gains["observer"] = args.observer
    if args.shaper is not None:
        gains["shaper"] = args.shaper
    if args.shaper_payload is not None:
        if args.shaper in (None, "none"):
            raise ValueError("--shaper-payload needs --shaper zv, zvd or ei")
        gains["shaper_payload"] = args.shaper_payload
    if args.no_lpf:
        if "lpf_hz" in gains:
            raise ValueError("--no-lpf and --lpf-hz exclude each other")
        gains["lpf_hz"] = None
    return gains


def controller_from_args(args: argparse.Namespace, model: PayloadModel) -> Controller:
    """The controller the flags describe; a bad combination names its flag."""
    from backend.control.registry import build_controller

    gains = gains_from_args(args)
    try:
        return build_controller(args.controller, gains, model=model)
    except ValueError as exc:
        message = re.sub(r"\bgain (\w+)", lambda m: flag(m.group(1)), str(exc))
        if args.no_lpf:
            message = message.replace("--lpf-hz", "--no-lpf")
        raise ValueError(message) from None
