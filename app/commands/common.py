"""Options shared by several subcommands."""

from __future__ import annotations

import argparse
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
        raise argparse.ArgumentTypeError(f"unknown variant {text!r} (choose from {names})")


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
