"""Table II (and later Table I): means with 95 % Student-t confidence intervals, beside the paper.

The confidence interval of a mean over n episodes is the half-width t_{0.975, n-1} * s / sqrt(n),
s the sample standard deviation (ddof = 1); it is undefined (NaN) for n < 2.
"""
from __future__ import annotations

import functools
import json
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from .maps import splits

COMBINED = "Combined"

#: table names of the rule planners that are not in the paper (mapexrl.planners), after its six
RULE_NAMES = {"utility_greedy": "Utility Greedy", "prediction_greedy": "Prediction Greedy",
              "random_utility_top_n": "Random (utility top-N)",
              "lookahead_optimistic_1": "Lookahead (optimistic)",
              "lookahead_predicted_1": "Lookahead (predicted)"}
#: the successors of issue 15 (mapexrl.rl.plus; docs/deviations.md, "MapExRL+"): not the paper's
SUCCESSOR_NAMES = {"mapexrl_plus": "MapExRL+", "no_pred_plus": "No-Pred+",
                   "mapexrl_plus_lookahead": "MapExRL+ (lookahead)",
                   "no_pred_plus_lookahead": "No-Pred+ (lookahead)"}


@functools.lru_cache(maxsize=1)
def paper_results() -> dict:
    with resources.files("mapexrl.data").joinpath("paper_results.json").open() as f:
        return json.load(f)


def method_names() -> dict[str, str]:
    """Table name of every named method, in Table II order: the paper's six, the successors,
    then the rules."""
    return {**paper_results()["method_names"], **SUCCESSOR_NAMES, **RULE_NAMES}


def table2_order(methods) -> list[str]:
    """``methods`` in Table II order (:func:`method_names`; other methods last, sorted)."""
    present = set(methods)
    return [m for m in method_names() if m in present] + sorted(present - set(method_names()))


def mean_ci(values, confidence: float = 0.95) -> tuple[float, float, int]:
    """(mean, CI half-width, n) of ``values``."""
    x = np.asarray(values, dtype=np.float64)
    n = len(x)
    if n == 0:
        return float("nan"), float("nan"), 0
    if n < 2:
        return float(x.mean()), float("nan"), n
    half = stats.t.ppf(0.5 + confidence / 2, n - 1) * x.std(ddof=1) / np.sqrt(n)
    return float(x.mean()), float(half), n


def map_label(map_id: str) -> str:
    return splits()["paper_names"].get(map_id, map_id)


def summarise(rows: pd.DataFrame, metrics=("reward", "final_iou"), paper: bool = True
              ) -> pd.DataFrame:
    """Tidy table: one row per (method, map label, metric) with mean, ci, n, and the paper's
    mean/ci where the paper has them (``paper=False``, e.g. other maps than the KTH test maps:
    none). Maps keep the paper's Map 1..5 order; Combined last."""
    use_paper = paper
    paper = paper_results() if use_paper else {"table2": {}}
    out = []
    labels = sorted({map_label(m) for m in rows["map"]},
                    key=lambda s: (not s.startswith("Map "), s))
    for method, g in rows.groupby("method", sort=False):
        for label in labels + [COMBINED]:
            sub = g if label == COMBINED else g[g["map"].map(map_label) == label]
            if not len(sub):
                continue
            for metric in metrics:
                mean, ci, n = mean_ci(sub[metric])
                p = paper["table2"].get(method, {}).get(label)
                if p is not None and metric == "reward":
                    pm, pc = p[0], p[1]
                elif p is not None and metric == "final_iou":
                    pm, pc = p[2], paper["table2_iou_ci"][method][label]
                else:
                    pm = pc = np.nan
                out.append({"method": method, "map": label, "metric": metric, "mean": mean,
                            "ci95": ci, "n": n, "paper_mean": pm, "paper_ci95": pc})
    return pd.DataFrame(out)


def _percent(rew, a, b, label) -> float:
    if (a, label) in rew.index and (b, label) in rew.index and rew[(b, label)] != 0:
        return 100.0 * (rew[(a, label)] / rew[(b, label)] - 1.0)
    return np.nan


def _has_paper(summary: pd.DataFrame) -> bool:
    """Whether the summary carries the paper's numbers (built with ``paper=True``)."""
    return bool(summary["paper_mean"].notna().any())


def improvements(summary: pd.DataFrame, every_method: bool = False) -> pd.DataFrame:
    """% reward improvements of MapExRL, ours beside the paper's, where both methods ran: the
    four the paper quotes (its own figures), and with ``every_method`` also MapExRL over every
    other method, per map and combined (the paper's % computed from its Table II; ``quoted``
    says which)."""
    rew = summary[summary.metric == "reward"].set_index(["method", "map"])["mean"]
    paper = paper_results() if _has_paper(summary) else {"improvements": [], "table2": {}}
    names = method_names()
    out = []
    for item in paper["improvements"]:
        out.append({"comparison": item["what"], "ours_percent": _percent(rew, item["a"], item["b"],
                                                                        item["map"]),
                    "paper_percent": item["paper_percent"], "quoted": True})
    if every_method:
        t2 = paper["table2"]
        for b in dict.fromkeys(summary["method"]):
            if b == "mapexrl":
                continue
            for label in dict.fromkeys(summary["map"]):
                pa, pb = t2.get("mapexrl", {}).get(label), t2.get(b, {}).get(label)
                pp = 100.0 * (pa[0] / pb[0] - 1.0) if pa and pb and pb[0] else np.nan
                out.append({"comparison": f"MapExRL over {names.get(b, b)}, {label}",
                            "ours_percent": _percent(rew, "mapexrl", b, label),
                            "paper_percent": pp, "quoted": False})
    return pd.DataFrame(out, columns=["comparison", "ours_percent", "paper_percent", "quoted"])


def _fmt(mean, ci, digits):
    if np.isnan(mean):
        return ""
    ci_s = "" if np.isnan(ci) else f" ± {ci:.{digits}f}"
    return f"{mean:.{digits}f}{ci_s}"


def markdown_table2(summary: pd.DataFrame, title: str = "") -> str:
    """Table II in Markdown: per map and combined, reward and IoU (ours), the paper's beside."""
    names = method_names()
    maps_ = list(dict.fromkeys(summary["map"]))
    lines = []
    if title:
        lines += [f"**{title}**", ""]
    note = "; *paper in italics*" if _has_paper(summary) else ""
    for metric, digits, label in (("reward", 0, "Reward"), ("final_iou", 2, "IoU")):
        sub = summary[summary.metric == metric]
        lines.append(f"{label} (mean ± 95 % CI{note})")
        lines.append("")
        lines.append("| method | " + " | ".join(maps_) + " |")
        lines.append("|---" * (len(maps_) + 1) + "|")
        for method in dict.fromkeys(sub["method"]):
            cells = []
            for m in maps_:
                r = sub[(sub["method"] == method) & (sub["map"] == m)]
                if not len(r):
                    cells.append("")
                    continue
                r = r.iloc[0]
                ours = _fmt(r["mean"], r["ci95"], digits)
                paper = _fmt(r["paper_mean"], r["paper_ci95"], digits)
                cells.append(ours + (f" (*{paper}*)" if paper else ""))
            lines.append(f"| {names.get(method, method)} | " + " | ".join(cells) + " |")
        lines.append("")
    imp = improvements(summary)
    imp = imp[~imp.ours_percent.isna()]
    if len(imp):
        lines += ["Reward improvement of MapExRL (ours vs the paper's):", "",
                  "| comparison | ours | paper |", "|---|---|---|"]
        lines += [f"| {r.comparison} | {r.ours_percent:+.1f} % | {r.paper_percent:+g} % |"
                  for r in imp.itertuples()]
        lines.append("")
    return "\n".join(lines)


def write_table2(rows: pd.DataFrame, out_dir: str | Path, title: str = "",
                 paper: bool = True) -> dict[str, Path]:
    """Write table2.md and table2.csv (tidy) into ``out_dir``; returns their paths. ``paper``:
    the paper's numbers beside ours (only for the KTH test maps)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = summarise(rows, paper=paper)
    paths = {"csv": out_dir / "table2.csv", "md": out_dir / "table2.md"}
    summary.to_csv(paths["csv"], index=False)
    paths["md"].write_text(markdown_table2(summary, title) + "\n")
    return paths


def build_table2(rows: pd.DataFrame, out_dir: str | Path, title: str = "",
                 untrained=(), paper: bool = True) -> dict:
    """Table II and what goes with it, from the episode rows, into ``out_dir``: ``table2.md``,
    ``table2.csv`` (tidy), ``table2.tex``, ``improvements.csv`` (MapExRL over every method, the
    paper's beside) and ``ranking.csv``. Methods in Table II order (:func:`table2_order`).
    ``untrained``: methods left out for want of a trained policy (noted under the table). Returns
    the paths, the ``summary`` (:func:`summarise`) and ``ranking`` tables and the ``rows`` in
    Table II order. ``paper=False`` (maps other than the KTH test maps): no paper numbers."""
    out_dir = Path(out_dir)
    order = table2_order(rows["method"])
    rows = rows.assign(method=pd.Categorical(rows["method"], order, ordered=True))
    rows = rows.sort_values(["method", "map", "start_index"]).assign(
        method=lambda d: d["method"].astype(str))
    paths = write_table2(rows, out_dir, title, paper)
    summary = summarise(rows, paper=paper)
    paths["tex"] = out_dir / "table2.tex"
    paths["tex"].write_text(latex_table2(summary))
    paths["improvements"] = out_dir / "improvements.csv"
    improvements(summary, every_method=True).to_csv(paths["improvements"], index=False)
    rank = ranking(summary)
    paths["ranking"] = out_dir / "ranking.csv"
    rank.to_csv(paths["ranking"], index=False)
    if untrained:
        paths["md"].write_text(paths["md"].read_text() + "\n\nNot in this table (no trained policy "
                               "yet): " + ", ".join(method_names().get(m, m) for m in untrained) + ".\n")
    return {**paths, "summary": summary, "ranking": rank, "rows": rows}


def write_report(path: str | Path, source: str, seconds: float, text: str) -> Path:
    """A Markdown report with what produced it and its wall time on top."""
    path = Path(path)
    path.write_text(f"Command: {source} (2-core CPU, {seconds:.0f} s). {text}")
    return path


def df_to_markdown(df: pd.DataFrame, digits: int = 3, index: bool = True) -> str:
    """A DataFrame as a Markdown table (no extra dependency)."""
    def fmt(v):
        if isinstance(v, (float, np.floating)):
            return "" if np.isnan(v) else f"{v:.{digits}f}"
        return str(v)
    cols = ([df.index.name or ""] if index else []) + [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for idx, row in df.iterrows():
        cells = ([fmt(idx)] if index else []) + [fmt(v) for v in row.values]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _tex(text: str) -> str:
    return "".join("\\" + ch if ch in "_%&#$" else ch for ch in str(text))


def latex_table2(summary: pd.DataFrame) -> str:
    """Table II as a LaTeX tabular (booktabs): reward ± CI and IoU per map, paper values beside."""
    names = method_names()
    maps_ = list(dict.fromkeys(summary["map"]))
    rew = summary[summary.metric == "reward"].set_index(["method", "map"])
    iou = summary[summary.metric == "final_iou"].set_index(["method", "map"])
    lines = [r"\begin{tabular}{l" + "c" * len(maps_) + "}", r"\toprule",
             " & " + " & ".join(rf"\textbf{{{_tex(m)}}}" for m in maps_) + r" \\ \midrule"]
    for method in dict.fromkeys(summary["method"]):
        sources = (("mean", _tex(names.get(method, method))),) + (
            (("paper_mean", "\\quad paper"),) if _has_paper(summary) else ())
        for source, label in sources:
            cells = []
            for m in maps_:
                if (method, m) not in rew.index:
                    cells.append("")
                    continue
                r, i = rew.loc[(method, m)], iou.loc[(method, m)]
                ci_key = "ci95" if source == "mean" else "paper_ci95"
                if np.isnan(r[source]):
                    cells.append("--")
                    continue
                ci = "" if np.isnan(r[ci_key]) else rf"$\pm${r[ci_key]:.0f}"
                cells.append(rf"{r[source]:.0f}{ci}, {i[source]:.2f}")
            lines.append(f"{label} & " + " & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


# --- Table I (user study) -------------------------------------------------------------------
def summarise_table1(rows: pd.DataFrame) -> pd.DataFrame:
    """Rows (columns ``row``, ``map`` label, ``reward_user_study``) -> one line per (row, map)
    and Combined with mean, ci95, n, and the paper's mean/ci where the paper has them."""
    paper = paper_results()["table1"]["rows"]
    out = []
    for row, g in rows.groupby("row", sort=False):
        labels = [m for m in paper_results()["table1"]["maps"] if m != COMBINED
                  and m in set(g["map"])] + sorted(set(g["map"]) - set(paper_results()["table1"]["maps"]))
        for label in labels + [COMBINED]:
            sub = g if label == COMBINED else g[g["map"] == label]
            mean, ci, n = mean_ci(sub["reward_user_study"])
            pm, pc = paper.get(row, {}).get(label, (np.nan, np.nan))
            out.append({"row": row, "map": label, "mean": mean, "ci95": ci, "n": n,
                        "paper_mean": pm, "paper_ci95": pc})
    return pd.DataFrame(out)


def _row_name(row: str) -> str:
    names = method_names()
    method, _, rnd = row.partition(" ")
    return f"{names[method]} {rnd}" if method in names else row


def markdown_table1(summary: pd.DataFrame) -> str:
    """Table I in Markdown: the paper's human rows (quoted), our MapEx and MapExRL rows with the
    paper's beside in italics, and any human sessions recorded with our interface."""
    t1 = paper_results()["table1"]
    maps_ = t1["maps"]
    ours = {r: g.set_index("map") for r, g in summary.groupby("row", sort=False)}
    lines = ["User-study reward IoU x 1000 + B_r (mean ± 95 % CI; *paper in italics*; rows marked "
             "*quoted* are the paper's human participants, not rerun)", "",
             "| | " + " | ".join(maps_) + " |", "|---" * (len(maps_) + 1) + "|"]

    def cells(row):
        out = []
        for m in maps_:
            s = ""
            if row in ours and m in ours[row].index:
                r = ours[row].loc[m]
                s = _fmt(r["mean"], r["ci95"], 0) + (f" (n={int(r['n'])})" if m == COMBINED else "")
            p = t1["rows"].get(row, {}).get(m)
            if p is not None:
                s += (" " if s else "") + f"(*{p[0]} ± {p[1]}*)"
            out.append(s)
        return out

    for block in ("R1", "R2", "R1&2", "R3"):
        for row in [r for r in t1["rows"] if r.endswith(" " + block)] + \
                [r for r in ours if r.endswith(" " + block) and r not in t1["rows"]]:
            quoted = row in t1["quoted_rows"]
            name = _row_name(row) + (" *(quoted)*" if quoted else "")
            if not quoted and row not in ours:
                name += " (not run)"
            lines.append(f"| {name} | " + " | ".join(cells(row)) + " |")
    return "\n".join(lines) + "\n"


def ranking(summary: pd.DataFrame) -> pd.DataFrame:
    """Methods by combined reward, ours beside the paper's ranking of the same methods."""
    names = method_names()
    comb = summary[(summary.metric == "reward") & (summary["map"] == COMBINED)]
    ours = comb.sort_values("mean", ascending=False)
    paper = paper_results()["table2"] if _has_paper(summary) else {}
    theirs = sorted((m for m in ours["method"] if m in paper),
                    key=lambda m: -paper[m][COMBINED][0])
    out = []
    for i, r in enumerate(ours.itertuples()):
        p = theirs[i] if i < len(theirs) else None
        out.append({"rank": i + 1, "ours": names.get(r.method, r.method), "our reward": r.mean,
                    "paper": names.get(p, "") if p else "",
                    "paper reward": paper[p][COMBINED][0] if p else np.nan})
    return pd.DataFrame(out)
