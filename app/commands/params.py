"""``pedsafe params``: print the parameters in force as TOML (``--params`` reads it back)."""

from __future__ import annotations

from app.commands.common import add_params_option, load_params, variant_arg
from nav_core import params_to_toml


def add_parser(sub) -> None:
    p = sub.add_parser("params", help="print the parameters in force as TOML")
    p.add_argument("--variant", type=variant_arg, default=None,
                   help="SFM, TSFM, PSFM or PTSFM (T_h is 0 for the plain variants)")
    add_params_option(p)
    p.set_defaults(run=run)


def run(args) -> int:
    print(params_to_toml(load_params(args.params, args.variant), args.variant), end="")
    return 0
