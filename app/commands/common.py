"""Options shared by several subcommands."""

from __future__ import annotations

import argparse
import math
import re
import tomllib
from pathlib import Path

from nav_core import Params, Variant, params_for


def int_in(lo: int, hi: int | None = None):
    """An argparse type: an integer in [lo, hi] (no upper bound when ``hi`` is None)."""
    bounds = f"an integer >= {lo}" if hi is None else f"an integer in {lo}..{hi}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < lo or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"expected {bounds}, got {text!r}")
        return value

    return parse


def variant_arg(text: str) -> Variant:
    try:
        return Variant(text.upper())
    except ValueError:
        names = ", ".join(v.value for v in Variant)
        raise argparse.ArgumentTypeError(f"unknown variant {text!r} (choose from {names})") from None


def positive_up_to(hi: float, what: str = "a number"):
    """An argparse type: a finite number in (0, hi]; ``what`` names it in the error."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and 0 < value <= hi):
            raise argparse.ArgumentTypeError(f"expected {what} in (0, {hi:g}], got {text!r}")
        return value

    return parse


def add_robot_options(parser: argparse.ArgumentParser, when: str = "") -> None:
    """``--robot-config`` and ``--zenoh-config``, as every command that opens the real robot
    link takes them (``when``: a help prefix such as ``"with --link zenoh: "``)."""
    parser.add_argument("--zenoh-config", type=Path, metavar="FILE",
                        help=f"{when}a zenoh JSON5 config (mode, endpoints) instead of robot.toml's")
    parser.add_argument("--robot-config", type=Path, metavar="FILE",
                        help=f"{when}the lab's robot.toml (topics, cameras, limits; "
                             "default: the packaged robot_link/robot.toml)")
    parser.add_argument("--zenoh-mode", choices=("client", "peer"),
                        help=f"{when}zenoh session mode (overrides both files)")
    parser.add_argument("--zenoh-connect", action="append", metavar="ENDPOINT",
                        help=f"{when}endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable; "
                             "overrides both files)")
    parser.add_argument("--zenoh-listen", action="append", metavar="ENDPOINT",
                        help=f"{when}endpoint to listen on (repeatable; overrides both files)")


def zenoh_flags(args) -> dict:
    """The zenoh session flags given: ``{mode, connect, listen}``, None where not given."""
    return {"mode": args.zenoh_mode,
            "connect": None if args.zenoh_connect is None else tuple(args.zenoh_connect),
            "listen": None if args.zenoh_listen is None else tuple(args.zenoh_listen)}


def robot_files(args) -> dict:
    """The robot options given (flag -> path or value); ValueError naming the flag of a
    file that is not readable."""
    given = {flag: path for flag, path in (("--zenoh-config", args.zenoh_config),
                                           ("--robot-config", args.robot_config)) if path is not None}
    for flag, path in given.items():
        if not path.is_file():
            raise ValueError(f"{flag}: {path} is not a readable file")
    flags = {f"--zenoh-{k}": v for k, v in zenoh_flags(args).items() if v is not None}
    return {**given, **flags}


def robot_link_config(args):
    """The ``LinkConfig`` the zenoh link will run with: robot.toml (``--robot-config`` or the
    packaged one) with ``--zenoh-config`` in place of its session settings, the zenoh config
    parsed too, so that a bad file is a one-line error before anything connects."""
    from robot_link.config import link_config
    from robot_link.zenoh.session import zenoh_config

    robot_files(args)
    try:
        cfg = link_config(args.robot_config, args.zenoh_config, **zenoh_flags(args))
    except ValueError as exc:  # name the flag, not robot.toml's key, when a flag was wrong
        flag = next((f"--zenoh-{k}" for k in ("mode", "connect", "listen")
                     if str(exc).startswith(f"zenoh.{k}") and getattr(args, f"zenoh_{k}") is not None), None)
        raise ValueError(f"{flag}: {exc}" if flag else str(exc)) from None
    try:
        zenoh_config(cfg)
    except ValueError as exc:  # zenoh's parse errors span lines and end in its source path
        raise ValueError(one_line(exc)) from None
    return cfg


def one_line(exc: BaseException) -> str:
    """An error message on one line, without the Rust source location zenoh appends."""
    return re.sub(r"\s+at \S+\.rs:\d+\.?$", "", " ".join(str(exc).split()))


def add_params_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--params", metavar="FILE", type=Path,
                        help="TOML file of parameters (as printed by `pedsafe params`)")


def load_params(path: Path | None, variant: Variant | None = None) -> Params:
    """Parameters in force: Table I, overridden by ``path``; T_h zeroed for SFM/TSFM.

    A file that sets ``t_h`` explicitly keeps it for the predictive variants only.
    """
    base = Params()
    if path is not None:
        try:
            values = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not valid TOML ({exc})") from None
        try:
            base = Params.from_mapping(values)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{path}: {exc}") from None
    return params_for(variant, base) if variant is not None else base


def add_ped_params_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ped-params", metavar="FILE", type=Path,
                        help="TOML file of the simulated pedestrians: [model] constants and [traits] set on "
                             "every participant, merged onto the defaults (as printed by `pedsafe params --ped`)")


def load_ped_params(path: Path | None):
    """The simulated pedestrians in force: the defaults, with ``path``'s [model] and [traits]
    merged in (nav_core.ped_settings). ValueError naming the file and the key."""
    from nav_core.ped_settings import PedSettings

    if path is None:
        return PedSettings()
    try:
        values = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None
    try:
        return PedSettings.from_mapping(values)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def add_navigator_option(parser: argparse.ArgumentParser, repeat: bool = False) -> None:
    more = (" (repeatable: each is one more variant beside the paper's four)" if repeat
            else " instead of --variant")
    parser.add_argument("--navigator", metavar="MODULE:NAME", action="append" if repeat else "store",
                        help="your own navigator, e.g. nav_core.examples.velocity_obstacle:VelocityObstacle"
                             f" (nav_core.navigators.Navigator){more}")


def load_navigator_arg(spec: str):
    """The navigator ``--navigator`` names; ValueError naming the option, one line."""
    from nav_core.navigators import load_navigator

    try:
        return load_navigator(spec)
    except ValueError as exc:
        raise ValueError(f"--{exc}") from None
