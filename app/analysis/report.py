"""An ``Analysis`` as text: a long CSV, LaTeX tables, and a Markdown or HTML report.

The exports (``GET /api/export/analysis.{json,csv,tex}``) and ``pedsafe analyze`` /
``pedsafe campaign`` all format through here, so a number reads the same in every
place. Pure string building; the callers write the files. The paper's Table II (trials
pooled) is included beside the per-participant analysis when given.
"""

from __future__ import annotations

import csv
import html
import io
from collections.abc import Mapping, Sequence
from typing import Any

CSV_COLUMNS = ("section", "key", "a", "b", "factor", "term", "n", "estimate", "ci_low", "ci_high",
               "statistic", "p", "p_holm", "effect", "effect_ci_low", "effect_ci_high", "mde",
               "method", "reason")


def num(x: Any, digits: int = 3) -> str:
    """A number for people: "—" for None, p-like small values kept readable."""
    if x is None:
        return "—"
    if isinstance(x, int):
        return str(x)
    return f"{x:.{digits}f}" if abs(x) >= 10 ** -digits or x == 0 else f"{x:.1e}"


def pval(p: float | None) -> str:
    return "—" if p is None else ("< 0.001" if p < 0.001 else f"{p:.3f}")


def ci(pair: Sequence[float | None], digits: int = 3) -> str:
    lo, hi = pair
    return "—" if lo is None or hi is None else f"[{num(lo, digits)}, {num(hi, digits)}]"


def csv_rows(a: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Every statistic as one long table (one row per test, term or summary)."""
    rows: list[dict[str, Any]] = []
    for key, agg in a["aggregates"].items():
        for v, s in agg.items():
            rows.append({"section": "median_of_participant_medians", "key": key, "a": v, "n": s["n"],
                         "estimate": s["median"], "ci_low": s["q1"], "ci_high": s["q3"],
                         "method": "q1/q3 in ci_low/ci_high"})
    for t in a["paired"]:
        rows.append({"section": "wilcoxon_signed_rank", "key": t["key"], "a": t["a"], "b": t["b"],
                     "factor": t["factor"], "n": t["n"], "estimate": t["median_diff"],
                     "ci_low": t["median_diff_ci"][0], "ci_high": t["median_diff_ci"][1],
                     "statistic": t["W"], "p": t["p"], "p_holm": t["p_holm"], "effect": t["r_rb"],
                     "effect_ci_low": t["r_rb_ci"][0], "effect_ci_high": t["r_rb_ci"][1],
                     "mde": t["mde"], "method": t["method"], "reason": t["reason"] or t["ci_reason"]})
    for key, f in a["friedman"].items():
        rows.append({"section": "friedman", "key": key, "n": f["n"], "statistic": f["chi2"], "p": f["p"],
                     "p_holm": f.get("p_holm"), "effect": f["kendall_w"], "method": "Kendall's W in effect",
                     "reason": f["reason"]})
    for key, m in a["factorial"].items():
        if not m["terms"]:
            rows.append({"section": "factorial", "key": key, "reason": m["reason"]})
        for t in m["terms"]:
            rows.append({"section": "factorial", "key": key, "term": t["term"], "n": m["n"],
                         "estimate": t["estimate"], "ci_low": t["ci_low"], "ci_high": t["ci_high"],
                         "p": t["p"], "mde": t.get("mde"), "method": m["model"]})
    for key, o in a["order"].items():
        rows.append({"section": "order_position", "key": key, "n": o.get("n"),
                     "estimate": o.get("position_slope"), "p": o.get("position_p"), "reason": o.get("reason")})
        rows.append({"section": "order_previous_variant", "key": key, "n": o.get("n"),
                     "statistic": o.get("previous_chi2"), "p": o.get("previous_p"),
                     "method": f"Wald chi2, df={o.get('previous_df')}", "reason": o.get("reason")})
    al = a["reliability"]["alpha"]
    rows.append({"section": "cronbach_alpha", "key": "ratings", "n": al.get("n"), "estimate": al["value"],
                 "ci_low": al["ci"][0], "ci_high": al["ci"][1], "reason": al.get("reason")})
    for key, i in a["reliability"]["icc"].items():
        rows.append({"section": "icc", "key": key, "n": i["n"], "estimate": i["icc"], "reason": i["reason"]})
    return rows


def to_csv(a: Mapping[str, Any]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for row in csv_rows(a):
        w.writerow({k: "" if row.get(k) is None else row[k] for k in CSV_COLUMNS})
    return buf.getvalue()


def _tex(s: str) -> str:
    for ch, rep in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#"),
                    ("ρ", r"$\rho$"), ("×", r"$\times$"), ("–", "--"), ("—", "---")):
        s = s.replace(ch, rep)
    return s


def to_tex(a: Mapping[str, Any]) -> str:
    """The paired tests and the factorial model as two LaTeX tabulars (booktabs)."""
    labels = {m["key"]: m["label"] for m in a["measures"]}
    out = [r"% pedsafe repeated-measures analysis" + (" -- SIMULATED DATA" if a["simulated"] else ""),
           r"\begin{tabular}{llrrrrrr}", r"\toprule",
           r"Measure & Pair & $n$ & $\tilde\Delta$ [95\% CI] & $W$ & $p$ & $p_\mathrm{Holm}$"
           r" & $r_\mathrm{rb}$ [95\% CI] \\",
           r"\midrule"]
    for t in a["paired"]:
        out.append(" & ".join(_tex(x) for x in (
            labels.get(t["key"], t["key"]), f"{t['a']}–{t['b']}", str(t["n"]),
            f"{num(t['median_diff'])} {ci(t['median_diff_ci'])}", num(t["W"], 1), pval(t["p"]),
            pval(t["p_holm"]), f"{num(t['r_rb'], 2)} {ci(t['r_rb_ci'], 2)}")) + r" \\")
    out += [r"\bottomrule", r"\end{tabular}", "", r"\begin{tabular}{llrrr}", r"\toprule",
            r"Measure & Term & Estimate & 95\% CI & $p$ \\", r"\midrule"]
    for key, m in a["factorial"].items():
        if not m["terms"]:
            out.append(f"{_tex(labels.get(key, key))} & \\multicolumn{{4}}{{l}}{{{_tex(m['reason'] or '')}}} \\\\")
        for t in m["terms"]:
            out.append(" & ".join(_tex(x) for x in (labels.get(key, key), t["label"], num(t["estimate"]),
                                                     ci((t["ci_low"], t["ci_high"])), pval(t["p"]))) + r" \\")
    out += [r"\bottomrule", r"\end{tabular}", ""]
    return "\n".join(out)


# ----------------------------------------------------------------------------- reports


def _table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head),
            *["| " + " | ".join(r) + " |" for r in rows], ""]


def to_markdown(a: Mapping[str, Any], figures: Sequence[tuple[str, str]] = (),
                paper: Mapping[str, Any] | None = None, source: str = "") -> str:
    """The report: medians per variant, paired tests, Friedman, the factorial model,
    order effects, reliability, figures (``(title, relative path)``) and Table II."""
    labels = {m["key"]: m["label"] for m in a["measures"]}
    units = {m["key"]: m["unit"] for m in a["measures"]}
    md = ["# pedsafe — repeated-measures analysis", ""]
    if a["simulated"]:
        md += ["**SIMULATED DATA** — simulated participants, not people.", ""]
    md += [f"Source: `{source}`" if source else "", "",
           f"{len(a['participants'])} participants, variants {', '.join(a['variants'])}"
           f"{' (blinded letters)' if a['blinded'] else ''}. Each participant's repeats of a "
           "variant are reduced to their median; tests compare these medians paired by participant.", ""]
    md += [*a["notes"], ""]
    md += ["## Median of participant medians per variant", ""]
    md += _table(["Measure", "Unit", *a["variants"]],
                 [[labels[k], units[k], *[f"{num(agg[v]['median'])} (n={agg[v]['n']})" for v in a["variants"]]]
                  for k, agg in a["aggregates"].items()])
    md += ["## Paired tests (Wilcoxon signed-rank on participant medians)", "",
           "Δ = median over participants of (second − first); r_rb > 0: the second variant's values "
           "tend to be larger. CIs: participant cluster bootstrap. MDE: smallest difference "
           "detectable with 80 % power at this n.", ""]
    md += _table(["Measure", "Pair", "n", "Δ [95 % CI]", "W", "p", "p (Holm)", "r_rb [95 % CI]", "MDE", "note"],
                 [[labels[t["key"]], f"{t['a']}–{t['b']}", str(t["n"]),
                   f"{num(t['median_diff'])} {ci(t['median_diff_ci'])}", num(t["W"], 1), pval(t["p"]),
                   pval(t["p_holm"]), f"{num(t['r_rb'], 2)} {ci(t['r_rb_ci'], 2)}", num(t["mde"]),
                   t["reason"] or t["method"] or ""] for t in a["paired"]])
    md += ["## Friedman test across variants", ""]
    md += _table(["Measure", "n", "χ²", "p", "p (Holm)", "Kendall's W", "note"],
                 [[labels[k], str(f["n"]), num(f["chi2"]), pval(f["p"]), pval(f.get("p_holm")),
                   num(f["kendall_w"], 2), f["reason"] or ""] for k, f in a["friedman"].items()])
    md += ["## 2×2 factorial model (PTTC × prediction + round)", "",
           "Metrics: linear mixed model, random intercept per participant (estimates in the "
           "measure's unit). Ratings: cumulative-logit model with participant-clustered SEs "
           "(estimates are log odds ratios). PTTC and prediction coded ±½: main effects are "
           "averages over the other factor.", ""]
    rows = []
    for k, m in a["factorial"].items():
        if not m["terms"]:
            rows.append([labels[k], "—", "—", "—", "—", m["reason"] or ""])
        for t in m["terms"]:
            rows.append([labels[k], t["label"], num(t["estimate"]), ci((t["ci_low"], t["ci_high"])),
                         pval(t["p"]), num(t.get("mde"))])
    md += _table(["Measure", "Term", "Estimate", "95 % CI", "p", "MDE / note"], rows)
    md += ["## Order effects", ""]
    md += _table(["Measure", "n", "position slope", "p (position)", "χ² (preceding variant)", "p (preceding)", "note"],
                 [[labels[k], str(o.get("n", "—")), num(o.get("position_slope")), pval(o.get("position_p")),
                   num(o.get("previous_chi2")), pval(o.get("previous_p")), o.get("reason") or ""]
                  for k, o in a["order"].items()])
    al = a["reliability"]["alpha"]
    md += ["## Reliability", "",
           f"Cronbach's α = {num(al['value'], 2)} {ci(al['ci'], 2)}"
           f"{' — ' + al['reason'] if al.get('reason') else ''}", ""]
    if a["reliability"]["icc"]:
        md += _table(["Rating", "ICC by participant", "note"],
                     [[labels[k], num(i["icc"], 2), i["reason"] or ""] for k, i in a["reliability"]["icc"].items()])
    for title, path in figures:
        md += [f"## {title}", "", f"![{title}]({path})", ""]
    if paper is not None:
        md += _paper_table(paper)
    return "\n".join(md)


def _paper_table(paper: Mapping[str, Any]) -> list[str]:
    md = ["## Table II as in the paper (trials pooled)", "",
          "Mann–Whitney U over all trials of a variant pooled (as the paper computed it; trials "
          "of one participant are not independent, so read the paired tests above instead).", ""]
    t2 = paper["table2"]
    if paper["blinded"]:
        return md + ["Not computed: the study is blinded.", ""]
    head = ["Measure"]
    for c in t2["comparisons"]:
        head += [f"{c}: medians", "U", "p", "r_rb"]
    rows = []
    for r in t2["rows"]:
        a_, b_ = None, None
        row = [r["label"]]
        for c in t2["comparisons"]:
            a_, b_ = c.split(" vs ")
            cell = r["cells"][c]
            ma = paper["summaries"].get(a_, {}).get(r["key"], {}).get("median")
            mb = paper["summaries"].get(b_, {}).get(r["key"], {}).get("median")
            row += [f"{num(ma)} / {num(mb)}", num(cell["U"], 1), pval(cell["p"]), num(cell["r_rb"], 2)]
        rows.append(row)
    return md + _table(head, rows)


def to_html(markdown: str, title: str = "pedsafe analysis") -> str:
    """The Markdown report as a standalone HTML page (tables, headings, images; no
    external assets)."""
    body: list[str] = []
    lines = markdown.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("|"):
            block = []
            while i < len(lines) and lines[i].startswith("|"):
                block.append(lines[i])
                i += 1
            cells = [[html.escape(c.strip()) for c in r.strip("|").split("|")] for r in block]
            body.append("<table><thead><tr>" + "".join(f"<th>{c}</th>" for c in cells[0]) + "</tr></thead><tbody>"
                        + "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in cells[2:])
                        + "</tbody></table>")
            continue
        if line.startswith("## "):
            body.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("!["):
            alt, src = line[2:].split("](", 1)
            body.append(f'<img alt="{html.escape(alt)}" src="{html.escape(src.rstrip(")"))}">')
        elif line.strip():
            body.append(f"<p>{html.escape(line).replace('**', '')}</p>")
        i += 1
    style = ("body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
             "table{border-collapse:collapse;margin:1em 0;font-size:14px}td,th{border:1px solid #ccc;"
             "padding:3px 6px;text-align:right}td:first-child,th:first-child{text-align:left}img{max-width:100%}")
    return (f"<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body>{''.join(body)}</body></html>\n")
