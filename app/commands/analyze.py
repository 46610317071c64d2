"""``pedsafe analyze TRIALS.csv``: the repeated-measures analysis of a study's trial table.

Reads the console's export (``GET /api/export/trials.csv``, blinded or not) or
``pedsafe campaign``'s ``trials.csv``, runs ``app.analysis.analyze`` and prints a
summary, the JSON (``--json``) or writes a report with its figures (``--out DIR``).
A file that is not such a table is one line naming the column or row, exit 2.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("analyze", help="per-participant tests, factorial model and report of a trial table")
    p.add_argument("trials", type=Path, metavar="TRIALS.csv",
                   help="the console's trials export or a campaign's trials.csv")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="write report, figures and analysis.{json,csv,tex} here")
    p.add_argument("--json", action="store_true", help="print the whole analysis as JSON")
    p.add_argument("--format", choices=("md", "html"), default="md", help="report format (default md)")
    p.add_argument("--pair", action="append", default=[], metavar="A:B",
                   help="an extra comparison, e.g. SFM:PTSFM (repeatable)")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    p.set_defaults(run=run)


def read_table(path: Path):
    """The CSV as a ``TidyTable``; ``TableError`` (one line) if it is not a trial table."""
    from app.analysis.tidy import TableError, from_records

    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise TableError(f"{path}: not a UTF-8 text file") from None
    if not text.strip():
        raise TableError(f"{path}: the file is empty")
    reader = csv.DictReader(text.splitlines())
    try:
        rows = list(reader)
    except csv.Error as exc:
        raise TableError(f"{path}: not a CSV table ({exc})") from None
    if any(None in r for r in rows):
        bad = next(i for i, r in enumerate(rows, 1) if None in r)
        raise TableError(f"{path}: row {bad} has more cells than the header")
    try:
        return from_records(rows)
    except TableError as exc:
        raise TableError(f"{path}: {exc}") from None


def parse_pairs(items: list[str]) -> list[tuple[str, str]]:
    out = []
    for item in items:
        a, sep, b = item.partition(":")
        if not sep or not a or not b:
            raise ValueError(f"--pair: expected A:B, got {item!r}")
        out.append((a.strip().upper(), b.strip().upper()))
    return out


def run(args) -> int:
    from app.analysis.analyze import analyze

    pairs = parse_pairs(args.pair)
    table = read_table(args.trials)
    try:
        result = analyze(table, pairs=pairs, seed=args.seed).as_dict()
    except ValueError as exc:  # an extra pair naming a variant not in the table
        raise ValueError(f"--{exc}") from None
    if args.out is not None:
        paths = write_report(args.out, table, result, fmt=args.format, source=str(args.trials))
        if not args.json:
            print(f"report → {paths[0]} (+ {', '.join(p.name for p in paths[1:])})")
    if args.json:
        json.dump(result, sys.stdout, indent=1, allow_nan=False)
        sys.stdout.write("\n")
    elif args.out is None:
        print_summary(result)
    return 0


def write_report(out: Path, table, result: dict, fmt: str = "md", source: str = "") -> list[Path]:
    """Report (Markdown or HTML), three figures, analysis.{json,csv,tex}; paths, report first."""
    from app.analysis import repeated_figures, report
    from app.analysis.paper_stats import compute_results
    from app.analysis.tidy import paper_trials

    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: {out} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    figures = [("Participant medians per variant", "participants"),
               ("Interaction plot", "interaction")]
    if result["likert"]:
        figures.append(("Ratings (diverging stacked bars)", "likert"))
    written = []
    for _, kind in figures:
        path = out / f"fig-{kind}.png"
        path.write_bytes(repeated_figures.render(kind, result, "png"))
        written.append(path)
    paper = compute_results(paper_trials(table))
    md = report.to_markdown(result, [(t, f"fig-{k}.png") for t, k in figures], paper, source)
    main = out / f"report.{fmt}"
    main.write_text(report.to_html(md) if fmt == "html" else md)
    for name, text in (("analysis.json", json.dumps(result, indent=1, allow_nan=False)),
                       ("analysis.csv", report.to_csv(result)), ("analysis.tex", report.to_tex(result))):
        (out / name).write_text(text)
        written.append(out / name)
    return [main, *written]


def print_summary(result: dict) -> None:
    from app.analysis.report import num, pval

    print(f"{len(result['participants'])} participants; variants {', '.join(result['variants'])}"
          f"{' (blinded)' if result['blinded'] else ''}{'; SIMULATED' if result['simulated'] else ''}")
    print(f"{'measure':>10} {'pair':>12} {'n':>3} {'Δ median':>9} {'p':>7} {'p_holm':>7} {'r_rb':>6}")
    for t in result["paired"]:
        print(f"{t['key']:>10} {t['a'] + '–' + t['b']:>12} {t['n']:>3} {num(t['median_diff']):>9} "
              f"{pval(t['p']):>7} {pval(t['p_holm']):>7} {num(t['r_rb'], 2):>6}"
              + (f"  ({t['reason']})" if t["reason"] else ""))
    for key, m in result["factorial"].items():
        pttc = next((t for t in m["terms"] if t["term"] == "pttc"), None)
        if pttc:
            print(f"{key:>10} model PTTC effect {num(pttc['estimate'])} "
                  f"[{num(pttc['ci_low'])}, {num(pttc['ci_high'])}] p {pval(pttc['p'])}")
        else:
            print(f"{key:>10} model: {m['reason']}")
