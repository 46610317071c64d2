"""``pedsafe score BAG...``: the paper's metrics of the trials in recorded rosbag2 bags.

Each bag (a rosbag2 directory, or a bare .db3 / .mcap file) is read with the topic names of
robot.toml (``--config``), replayed through the robot's own perception pipeline (or a
recorded ``--tracks`` topic), split into trials (``--markers TOPIC``, ``--window START:END``,
or cmd_vel activity) and scored (robot_link.bags.score). The table has the columns of the
console's ``GET /api/export/trials.csv``, so ``pedsafe analyze`` reads it as it reads the
console's; the per-trial report (messages per topic, gaps, malformed, track coverage) goes
to stderr, and to ``--report FILE`` as JSON.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from dataclasses import asdict, replace
from pathlib import Path

from app.commands.common import variant_arg


def add_parser(sub) -> None:
    p = sub.add_parser("score", help="score the trials recorded in ROS 2 bags (sqlite3 or mcap)",
                       description=__doc__.splitlines()[0])
    p.add_argument("bags", nargs="+", type=Path, metavar="BAG", help="rosbag2 directory or .db3/.mcap file")
    p.add_argument("--config", type=Path, metavar="FILE",
                   help="robot.toml whose [topics] and [[cameras]] name the bag's topics (default: packaged)")
    p.add_argument("--out", type=Path, metavar="FILE", help="write the trials table here (default: stdout)")
    p.add_argument("--report", type=Path, metavar="FILE", help="write the per-trial report as JSON")
    p.add_argument("--markers", metavar="TOPIC", help="std_msgs/String topic with start/end markers")
    p.add_argument("--window", action="append", metavar="START:END",
                   help="a trial's span [s] from the bag's first message (repeatable)")
    p.add_argument("--tracks", metavar="TOPIC",
                   help="a recorded ZED objects topic in the odom frame instead of perception")
    p.add_argument("--goal", metavar="X,Y", help="the goal in odom [m] (default: the robot's end pose)")
    p.add_argument("--participant", metavar="CODE", help="participant code for the table (default: the bag's name)")
    p.add_argument("--variant", type=variant_arg, help="the navigator the trials ran")
    p.set_defaults(run=run)


def _goal(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        x = y = math.nan
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"--goal {text!r}: expected X,Y in metres")
    return x, y


def score_args(args):
    """Every bag's ``BagScore`` (robot_link.bags.score); ValueError with one line on bad input."""
    from robot_link.bags.score import score_bag
    from robot_link.bags.split import parse_window
    from robot_link.config import load_config

    if args.config is not None and not args.config.is_file():
        raise ValueError(f"--config: {args.config} is not a readable file")
    cfg = load_config(args.config)
    explicit = [parse_window(w) for w in args.window] if args.window else None
    goal = _goal(args.goal)
    return [score_bag(b, cfg, explicit=explicit, markers=args.markers, tracks=args.tracks, goal=goal)
            for b in args.bags]


def rows(scores, participant: str | None, variant: str | None) -> list[list]:
    """The trials as rows of the console's CSV export (``CSV_COLUMNS``)."""
    from app.web.routes.results import METRIC_COLUMNS, RATING_COLUMNS, csv_cell, iso_time

    out, trial_id = [], 0
    for s in scores:
        code = participant or Path(s.path).name.removesuffix(".mcap").removesuffix(".db3")
        for k, t in enumerate(s.trials, 1):
            trial_id += 1
            m = t.metrics or {}
            start_ns = s.start_ns
            state = "finished" if t.metrics is not None else "invalid"
            out.append([trial_id, code, "", "", "", "", "", k, "", k, len(s.trials), "", variant or "",
                        state, t.error, t.window.how, "", "", iso_time(start_ns * 1e-9 + t.window.start),
                        iso_time(start_ns * 1e-9 + t.window.end), 0,
                        *[csv_cell(m.get(c)) for c in METRIC_COLUMNS], *["" for _ in RATING_COLUMNS]])
    return out


def report_lines(scores) -> list[str]:
    lines = []
    for s in scores:
        if s.truncated:
            lines.append(f"{s.path}: {s.truncated}; scored up to there")
        for name in s.missing:
            lines.append(f"{s.path}: no {name} (optional: not used)")
        for k, t in enumerate(s.trials, 1):
            head = (f"{s.path} trial {k} of {len(s.trials)} [{t.window.start:.2f}, {t.window.end:.2f}] s "
                    f"({t.window.how}): {t.samples} samples, track coverage {100 * t.coverage:.0f} %")
            lines.append(head + (f"; not scored: {t.error}" if t.error else ""))
            for name, r in t.topics.items():
                gap = "-" if math.isinf(r.max_gap) else f"{r.max_gap:.3f} s"
                lines.append(f"  {name}: {r.messages} msgs, longest gap {gap}, {r.gaps} gaps, "
                             f"{r.malformed} malformed, {r.unplaced} before odometry")
    return lines


def _json(scores) -> str:
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v

    return json.dumps([clean(asdict(replace(s, replayed=None))) for s in scores], indent=2)


def run(args: argparse.Namespace) -> int:
    from app.web.routes.results import CSV_COLUMNS

    scores = score_args(args)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    w.writerows(rows(scores, args.participant, args.variant.value if args.variant else None))
    if args.out is not None:
        args.out.write_text(buf.getvalue())
    else:
        sys.stdout.write(buf.getvalue())
    if args.report is not None:
        args.report.write_text(_json(scores))
    for line in report_lines(scores):
        print(line, file=sys.stderr)
    return 0
