"""The ``pedsafe`` command line: one subcommand per module in ``app.commands``.

Each command module exposes ``add_parser(subparsers)`` and ``run(args) -> int``.
Bad arguments or parameters print one line naming the problem and exit with 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import NoReturn

# Order = order in ``pedsafe --help``.
COMMANDS = ("serve", "check", "emulate", "demo", "sim", "campaign", "analyze", "sweep", "calibrate", "power",
            "params", "replay", "score", "import_bag", "export")


class UsageError(Exception):
    """A problem with what the user asked for (exit code 2, one line, no traceback)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # argparse would print the whole usage
        raise UsageError(f"{self.prog}: error: {message}")


DESCRIPTION = ("Run human-robot passing trials with social-force navigators and score them: "
               "the trial console, the robot link and its emulator, simulations, recorded bags, "
               "and the paper's statistics. `pedsafe COMMAND --help` for each command.")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pedsafe", description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser,
                                metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"app.commands.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return int(args.run(args) or 0)
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, IsADirectoryError) as exc:
        print(f"pedsafe: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
