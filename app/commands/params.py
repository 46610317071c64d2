"""``pedsafe params``: print the parameters in force as TOML (``--params`` reads it back);
``--ped`` prints the simulated pedestrians' instead (``--ped-params`` reads that back)."""

from __future__ import annotations

from app.commands.common import add_params_option, add_ped_params_option, load_params, load_ped_params, variant_arg
from nav_core import params_to_toml


def add_parser(sub) -> None:
    p = sub.add_parser("params", help="print the parameters in force as TOML")
    p.add_argument("--variant", type=variant_arg, default=None,
                   help="SFM, TSFM, PSFM or PTSFM (T_h is 0 for the plain variants)")
    add_params_option(p)
    p.add_argument("--ped", action="store_true",
                   help="print the simulated pedestrians' model and trait overrides instead")
    add_ped_params_option(p)
    p.set_defaults(run=run)


def run(args) -> int:
    if args.ped:
        print(load_ped_params(args.ped_params).to_toml(), end="")
        return 0
    print(params_to_toml(load_params(args.params, args.variant), args.variant), end="")
    return 0
