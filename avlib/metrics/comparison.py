"""Our results side by side with the paper's (docs/method.md M7.5): the tables of `comparison.md` (written by the
report) and of the README's "Results vs the paper" section.

Each table function takes an episode table (one row per episode, from `python -m avlib bench`) and returns a
DataFrame; `comparison_markdown` assembles them into markdown. The paper's numbers and claims are in
`avlib.metrics.paper`. Only the step-wise policies are ranked and divided by BFS; information gain, which jumps
between fixed views (`tables.JUMP_POLICIES`), is in Table 1 and, in effective steps, in a separate column of the
average steps.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from avlib.metrics import paper as P
from avlib.metrics import tables as T
from avlib.metrics.markdown import to_markdown

ALL_OBJECTS = "all objects"
_TOL = 1e-9
_PAPER_PLACE = {"heuristic3d": "1", "pca_lda": "2", "pca_lr": "2", "dqn": "3", "heuristic2d": "4",
                "random": "last (all beat it)", "bfs": "bound (oracle)"}


def _contender(policy: str) -> bool:
    """A step-wise policy other than the BFS oracle: what the paper ranks."""
    return T.is_stepwise(policy) and policy != "bfs"


def class_comparison(df: pd.DataFrame) -> pd.DataFrame:
    """object, ratio (Random/BFS success fraction at step 2), class (ours), paper_class, agrees (None where the
    paper did not test the object). Needs random and bfs episodes (ValueError)."""
    return T.difficulty_classes(df)[["object", "ratio", "class", "paper_class", "agrees"]]


def agreement_line(classes: pd.DataFrame) -> str:
    """'N of M agree', M = the objects with a paper class."""
    a = classes["agrees"].dropna().astype(bool)
    return f"{int(a.sum())} of {len(a)} agree"


def average_steps_comparison(df: pd.DataFrame, paper: dict | None = None) -> pd.DataFrame:
    """Average steps (failures = 6) per object and policy, then per policy over all episodes (object "all
    objects"): object, policy, unit ("moves"; "effective steps" for information gain), average_steps,
    success_rate, n, paper_average_steps (the paper's Figure 10 legend value where `paper` has one, else NaN;
    default `paper.PAPER_FIG10_AVERAGE_STEPS`)."""
    paper = P.PAPER_FIG10_AVERAGE_STEPS if paper is None else paper
    out = pd.concat([T.average_steps(df), T.average_steps(df.assign(object=ALL_OBJECTS))], ignore_index=True)
    out["paper_average_steps"] = [float(paper.get((P.prefix(o), p), np.nan)) for o, p in zip(out["object"],
                                                                                            out["policy"])]
    return out


def best_per_object(df: pd.DataFrame) -> pd.DataFrame:
    """Per object: best (the non-oracle step-wise policies with the fewest average steps; ties joined by ","),
    best_average_steps, heuristic3d_average_steps, heuristic3d_best (the 3D heuristic among the best; None
    without its episodes), paper_heuristic3d_best (paper §5.1; None for objects it did not name), agrees."""
    a = T.average_steps(df)
    a = a[a["policy"].map(_contender).astype(bool)]
    rows = []
    for obj, g in a.groupby("object", sort=True):
        m = g["average_steps"].min()
        best = T.ordered_policies(g.loc[g["average_steps"] <= m + _TOL, "policy"])
        h3 = g.loc[g["policy"] == "heuristic3d", "average_steps"]
        h3_best = None if h3.empty else bool(h3.iloc[0] <= m + _TOL)
        pre = P.prefix(obj)
        pb = True if pre in P.PAPER_3D_BEST else False if pre in P.PAPER_3D_NOT_BEST else None
        rows.append((obj, ",".join(best), m, h3.iloc[0] if len(h3) else np.nan, h3_best, pb,
                     None if h3_best is None or pb is None else h3_best == pb))
    return pd.DataFrame(rows, columns=["object", "best", "best_average_steps", "heuristic3d_average_steps",
                                       "heuristic3d_best", "paper_heuristic3d_best", "agrees"])


def stepwise_ranking(df: pd.DataFrame) -> pd.DataFrame:
    """The step-wise policies by average steps over all their episodes (failures = 6): bfs first (the bound, rank
    NA), then the others best first. Columns policy, average_steps, success_rate, n, rank (1 = fewest steps, ties
    share a rank), paper_place (paper §5.1: 1 3D heuristic, 2 the self-supervised pair, 3 DQN, 4 2D heuristic,
    random last; None where the paper places none, e.g. brick). Information gain is not ranked."""
    a = T.average_steps(df[df["policy"].map(T.is_stepwise).astype(bool)], by=("policy",))
    a = a.drop(columns="unit")
    a["_bfs"] = a["policy"] != "bfs"
    a = a.sort_values(["_bfs", "average_steps"], kind="stable").drop(columns="_bfs").reset_index(drop=True)
    c = a["policy"].map(_contender).astype(bool)
    a["rank"] = pd.array([pd.NA] * len(a), dtype="Int64")
    a.loc[c, "rank"] = a.loc[c, "average_steps"].round(9).rank(method="min").astype(int).to_numpy()
    a["paper_place"] = a["policy"].map(_PAPER_PLACE)
    return a


def _yes(holds) -> str:
    return "n/a" if holds is None else "yes" if holds else "no"


def _fmt_list(items: list[str], n: int = 4) -> str:
    return "; ".join(items[:n]) + (f"; and {len(items) - n} more" if len(items) > n else "")


def ranking_checks(df: pd.DataFrame) -> pd.DataFrame:
    """The paper's §5.1 claims about the step-wise policies, checked on df: claim, ours (what we measured),
    holds ("yes", "no", or "n/a" when the policies or objects needed are missing)."""
    rk = stepwise_ranking(df)
    c = rk[rk["rank"].notna()]
    avg = dict(zip(c["policy"], c["average_steps"]))
    rows = []
    # 1. the 3D heuristic is best
    claim = "the 3D heuristic needs the fewest average steps of the non-oracle policies"
    if "heuristic3d" in avg:
        h = c[c["policy"] == "heuristic3d"].iloc[0]
        best = c[c["rank"] == 1]
        fewest = f"fewest: {', '.join(best['policy'])} {best['average_steps'].iloc[0]:.2f}"
        ours = f"{fewest} (rank 1 of {len(c)})" if list(best["policy"]) == ["heuristic3d"] else \
            f"{fewest}; heuristic3d {h['average_steps']:.2f} (rank {int(h['rank'])} of {len(c)})"
        rows.append((claim, ours, _yes(h["rank"] == 1)))
    else:
        rows.append((claim, "no heuristic3d episodes", "n/a"))
    # 2. the order of the ranked policies
    groups = [[p for p in g if p in avg] for g in P.PAPER_RANKING]
    groups = [g for g in groups if g]
    present = [p for g in groups for p in g]
    claim = "order: 3D heuristic, then the self-supervised (pca_lda, pca_lr), Q-learning (dqn), 2D heuristic"
    if len(groups) >= 2:
        ok = all(max(avg[p] for p in g1) <= min(avg[q] for q in g2) + _TOL for g1, g2 in zip(groups, groups[1:]))
        ours = ", ".join(f"{p} {avg[p]:.2f}" for p in sorted(present, key=lambda p: (avg[p], T.policy_sort_key(p))))
        rows.append((claim, ours, _yes(ok)))
    else:
        rows.append((claim, f"needs two of {[p for g in P.PAPER_RANKING for p in g]}", "n/a"))
    # 3. all beat random
    claim = "every policy beats random: fewer average steps over all objects, and no more on any object"
    others = [p for p in avg if p != "random"]
    if "random" in avg and others:
        per = T.average_steps(df).set_index(["object", "policy"])["average_steps"]
        bad = [f"{p} overall ({avg[p]:.2f} vs {avg['random']:.2f})" for p in others if avg[p] >= avg["random"] - _TOL]
        for obj in sorted(df["object"].unique()):
            r = per.get((obj, "random"))
            bad += [f"{p} on {obj} ({per[(obj, p)]:.2f} vs {r:.2f})" for p in others
                    if r is not None and (obj, p) in per.index and per[(obj, p)] > r + _TOL]
        rows.append((claim, "yes for " + ", ".join(others) if not bad else _fmt_list(bad), _yes(not bad)))
    else:
        rows.append((claim, "needs random and another step-wise policy", "n/a"))
    # 4. brick
    claim = "brick finds a grasp in every pose of every object except 072-a"
    b = df[df["policy"] == "brick"]
    if len(b):
        sr = b.groupby("object")["success"].agg(lambda s: s.astype(bool).mean())
        fails = [f"{o} {100 * v:.0f} %" for o, v in sr.items() if P.prefix(o) not in P.PAPER_BRICK_UNSOLVED and v < 1]
        air = {o: v for o, v in sr.items() if P.prefix(o) in P.PAPER_BRICK_UNSOLVED}
        ours = ("every pose of the other objects" if not fails else "poses solved: " + _fmt_list(fails))
        ours += "".join(f"; {o} {100 * v:.0f} %" for o, v in air.items())
        rows.append((claim, ours, _yes(not fails and all(v < 1 for v in air.values()))))
    else:
        rows.append((claim, "no brick episodes", "n/a"))
    # 5. the objects where the 3D heuristic is best
    claim = "the 3D heuristic is best on 005, 006, 008, 024, 035, 072-a; another policy on 003, 010, 013, 021, 025, 055"
    bp = best_per_object(df)
    bp = bp[bp["agrees"].notna()]
    if len(bp):
        diff = [f"{o}: ours {'3D best' if h else 'best ' + b}" for o, h, b, a in
                zip(bp["object"], bp["heuristic3d_best"], bp["best"], bp["agrees"]) if not a]
        ours = f"as the paper on {int(bp['agrees'].astype(bool).sum())} of {len(bp)} objects"
        rows.append((claim, ours + ("; " + _fmt_list(diff) if diff else ""), _yes(not diff)))
    else:
        rows.append((claim, "needs heuristic3d episodes on the paper's objects", "n/a"))
    rows.append(bfs_bound_check(df))
    return pd.DataFrame(rows, columns=["claim", "ours", "holds"])


def bfs_bound_check(df: pd.DataFrame) -> tuple[str, str, str]:
    """(claim, ours, holds): BFS, the optimum, needs no more steps (failures = 6) than any step-wise policy on
    any pose (object, pose_number)."""
    claim = "BFS is optimal: no step-wise policy needs fewer steps on any pose"
    need = {"object", "pose_number", "policy", "success", "steps"}
    if not need <= set(df.columns) or not (df["policy"] == "bfs").any():
        return (claim, "needs bfs episodes with pose numbers", "n/a")
    d = df[df["policy"].map(T.is_stepwise).astype(bool)].assign(_s=T.effective_step_count(df))
    w = d.pivot_table(index=["object", "pose_number"], columns="policy", values="_s", aggfunc="min")
    if "bfs" not in w.columns or len(w.columns) < 2:
        return (claim, "needs bfs and another step-wise policy", "n/a")
    beaten = w.drop(columns="bfs").min(axis=1) < w["bfs"] - _TOL
    ours = (f"on {int(beaten.sum())} of {len(w)} poses a policy needs fewer steps than BFS"
            + (": " + _fmt_list([f"{o} pose {k}" for o, k in w.index[beaten]]) if beaten.any() else ""))
    return (claim, ours, _yes(not beaten.any()))


def fig11_comparison(df: pd.DataFrame, classes="paper", paper: dict | None = None) -> pd.DataFrame:
    """Figure 11: per class and step-wise policy, the mean per-object policy/BFS ratio at steps 1 and 3
    (`tables.policy_bfs_ratios`, the paper's classes by default so that each class holds the paper's objects):
    class, policy, step1, step3, paper_step1, paper_step3 (NaN where the paper gives no number; default
    `paper.PAPER_FIG11_RATIOS`), objects (those in either mean)."""
    paper = P.PAPER_FIG11_RATIOS if paper is None else paper
    cols = ["class", "policy", "step1", "step3", "paper_step1", "paper_step3", "objects"]
    r = T.policy_bfs_ratios(df, (1, 3), classes=classes)
    rows = []
    for (cls, pol), g in r.groupby(["class", "policy"], sort=False):
        v = g.set_index("step")["ratio"]
        objs = sorted({o for s in g["objects"] for o in str(s).split(",") if o})
        rows.append((cls, pol, v.get(1, np.nan), v.get(3, np.nan), paper.get((cls, pol, 1), np.nan),
                     paper.get((cls, pol, 3), np.nan), ",".join(objs)))
    return pd.DataFrame(rows, columns=cols)


def fig11_checks(df: pd.DataFrame, classes="paper") -> pd.DataFrame:
    """The paper's §5.1 claims around Figure 11: claim, ours, holds (as `ranking_checks`)."""
    rows = []
    po = T.per_object_bfs_ratios(df, (P.HARDEST_STEP,))
    po = po[po["ratio"].notna()]
    hard = [o for o in df["object"].unique() if P.prefix(o) == P.PAPER_HARDEST]
    claim = "072-a is the only object where most policies reach less than 80 % of BFS by step 5"
    if hard and len(po):
        share = po.assign(low=po["ratio"] < P.HARDEST_MIN_RATIO - _TOL).groupby("object")["low"].mean()
        most = sorted(share[share > 0.5].index)
        rows.append((claim, f"objects where most are below: {', '.join(most) or 'none'}", _yes(most == hard)))
    else:
        rows.append((claim, "needs bfs episodes and 072-a_toy_airplane", "n/a"))
    claim = "072-a has the lowest random/BFS ratio at step 5"
    rr = po[po["policy"] == "random"].set_index("object")["ratio"]
    if hard and hard[0] in rr.index:
        low = P.prefix(rr.idxmin()) == P.PAPER_HARDEST
        rows.append((claim, f"lowest: {rr.idxmin()} {rr.min():.2f}" + ("" if low else f"; {hard[0]} {rr[hard[0]]:.2f}"),
                     _yes(low)))
    else:
        rows.append((claim, "needs random and bfs episodes of 072-a_toy_airplane", "n/a"))
    claim = "easy and medium objects come very close to optimal performance around step 3"
    r = T.policy_bfs_ratios(df, (3,), classes=classes) if (df["policy"] == "bfs").any() else pd.DataFrame()
    r = r[r["class"].isin(["easy", "medium"]) & (r["policy"] != "random")].dropna(subset=["ratio"]) if len(r) else r
    if len(r):
        lo = r.loc[r["ratio"].idxmin()]
        rows.append((claim, f"mean ratio {r['ratio'].mean():.2f} (non-random policies); lowest {lo['policy']} "
                            f"({lo['class']}) {lo['ratio']:.2f}", "n/a (no number in the paper)"))
    else:
        rows.append((claim, "needs bfs episodes of easy or medium objects", "n/a"))
    return pd.DataFrame(rows, columns=["claim", "ours", "holds"])


TABLE1_PAIRS = (("nVPs", "infogain_nVPs"), ("nEffSteps", "infogain_nEffSteps"), ("nSteps", "heuristic3d_nSteps"),
                ("steps_reduction_pct", "steps_reduction_pct"), ("time_reduction_pct", "time_reduction_pct"))


def table1_comparison(df: pd.DataFrame, time: str = "policy") -> pd.DataFrame:
    """Table 1 per object, ours next to the paper's: nVPs and nEffSteps (information gain), nSteps (3D
    heuristic), steps_reduction_pct and time_reduction_pct (%), each followed by paper_<name> (NaN for objects
    not in the paper's Table 1). Then "Average" (the mean of our per-object reductions; paper 41 % and 73 %) and,
    when our objects are not the paper's nine, "Average (paper's objects)": the means of ours and of the paper's
    per-object reductions over the objects we share."""
    t = T.table1(df, time=time, average_row=False)
    cols = ["object"] + [c for name, _ in TABLE1_PAIRS for c in (name, f"paper_{name}")]
    rows = []
    for _, r in t.iterrows():
        pv = dict(zip(P.PAPER_TABLE1_COLUMNS, P.PAPER_TABLE1.get(P.prefix(r["object"]), ())))
        row = {"object": r["object"]}
        for name, ours in TABLE1_PAIRS:
            row[name], row[f"paper_{name}"] = float(r[ours]), float(pv.get(name, np.nan))
        rows.append(row)
    out = pd.DataFrame(rows, columns=cols)
    red = ("steps_reduction_pct", "time_reduction_pct")

    def average(label: str, part: pd.DataFrame, published: bool) -> dict:
        row = {c: np.nan for c in cols}
        row.update(object=label, **{c: part[c].mean() for c in red},
                   **{f"paper_{c}": float(P.PAPER_TABLE1_AVERAGE[c]) if published else part[f"paper_{c}"].mean()
                      for c in red})
        return row

    if len(out):
        avgs = [average("Average", out, True)]
        shared = out[out["paper_nSteps"].notna()]
        if 0 < len(shared) and (len(shared) < len(out) or len(shared) < len(P.PAPER_TABLE1)):
            avgs.append(average("Average (paper's objects)", shared, False))
        out = pd.concat([out, pd.DataFrame(avgs, columns=cols)], ignore_index=True)
    return out


def table1_checks(t1: pd.DataFrame) -> pd.DataFrame:
    """The paper's §5.2 claim on a `table1_comparison`: the 3D heuristic moves less than information gain."""
    per = t1[~t1["object"].astype(str).str.startswith("Average")]
    claim = "the 3D heuristic needs less camera movement than information gain on every object (41 % on average)"
    if not len(per):
        return pd.DataFrame([(claim, "no object with both policies", "n/a")], columns=["claim", "ours", "holds"])
    less = per["steps_reduction_pct"] > _TOL
    worse = list(per.loc[~less, "object"])
    ours = (f"on {int(less.sum())} of {len(per)} objects, {per['steps_reduction_pct'].mean():.0f} % on average"
            + (f"; more on {', '.join(worse)}" if worse else ""))
    return pd.DataFrame([(claim, ours, _yes(not worse))], columns=["claim", "ours", "holds"])


# ---- markdown ---------------------------------------------------------------------------------------------------

def _num(v, digits: int = 2) -> str:
    return "–" if v is None or pd.isna(v) else f"{float(v):.{digits}f}"


def _with_paper(ours, theirs, digits: int = 2) -> str:
    """"2.28" or "2.28 (paper 1.90)"."""
    return _num(ours, digits) + ("" if pd.isna(theirs) else f" (paper {_num(theirs, digits)})")


def _checks_md(c: pd.DataFrame) -> str:
    return to_markdown(c.rename(columns={"claim": "the paper says", "ours": "we measure", "holds": "holds"}))


def class_intervals(df: pd.DataFrame, classes: pd.DataFrame) -> tuple[list[str], list[str]]:
    """Per row of `classes`: the 95 % bootstrap interval of the ratio over poses ("lo-hi") and the classes that
    interval spans ("medium/easy": a class boundary lies within the sampling noise)."""
    ivs, spans = [], []
    for obj in classes["object"]:
        lo, hi = T.class_ratio_interval(df, obj)
        if np.isnan(lo):
            ivs.append("–")
            spans.append("–")
            continue
        ivs.append(f"{lo:.2f}-{hi:.2f}")
        cls = list(dict.fromkeys(T.classify_ratio(v) for v in (lo, 0.40, 0.80, hi) if lo <= v <= hi))
        spans.append("/".join(cls))
    return ivs, spans


def _classes_md(df: pd.DataFrame) -> str:
    c = class_comparison(df)
    ivs, spans = class_intervals(df, c)
    md = pd.DataFrame({"object": c["object"], "Random/BFS at step 2": [_num(v) for v in c["ratio"]],
                       "95 % interval": ivs, "class (ours)": c["class"], "classes in the interval": spans,
                       "class (paper)": c["paper_class"], "agrees": c["agrees"]})
    within = sum(1 for a, s_, pc in zip(c["agrees"], spans, c["paper_class"])
                 if a is False and pc is not None and pc in s_.split("/"))
    return (f"Random/BFS success fraction at step 2 (<= 0.40 hard, <= 0.80 medium, > 0.80 easy); the interval "
            f"is a 95 % bootstrap over poses (2000 resamples). **{agreement_line(c)}** with the paper's class; "
            f"of the others, {within} have the paper's class inside their interval.\n\n" + to_markdown(md))


def _steps_md(df: pd.DataFrame, paper: dict | None) -> str:
    a = average_steps_comparison(df, paper)
    pols = T.ordered_policies(a["policy"])
    step, jump = [p for p in pols if T.is_stepwise(p)], [p for p in pols if not T.is_stepwise(p)]
    best = best_per_object(df).set_index("object")
    rk = stepwise_ranking(df)
    overall_best = ",".join(rk.loc[rk["rank"] == 1, "policy"]) or "–"
    objs = sorted(set(a["object"]) - {ALL_OBJECTS}) + [ALL_OBJECTS]
    rows = []
    for o in objs:
        row = {"object": o}
        for p in step + jump:
            x = a[(a["object"] == o) & (a["policy"] == p)]
            row[T.lane_label(p)] = _with_paper(x["average_steps"].iloc[0], x["paper_average_steps"].iloc[0]) \
                if len(x) else "–"
        b = best.loc[o] if o in best.index else None
        row["fewest (ours)"] = ("–" if b is None else b["best"]) if o != ALL_OBJECTS else overall_best
        row["3D best: ours"] = "–" if b is None else b["heuristic3d_best"]
        row["3D best: paper"] = "–" if b is None else b["paper_heuristic3d_best"]
        rows.append(row)
    given = a["paper_average_steps"].notna().any()
    note = ("Paper values (Figure 10 legend) in parentheses." if given else
            "The paper prints these averages only inside Figure 10's image, not in its text, so there is no paper "
            "value per cell; its claims about them are checked below.")
    rmd = pd.DataFrame({"rank": ["–" if pd.isna(r) else str(int(r)) for r in rk["rank"]], "policy": rk["policy"],
                        "average steps": [_num(v) for v in rk["average_steps"]],
                        "success rate": [_num(v) for v in rk["success_rate"]],
                        "paper's place": rk["paper_place"]})
    jump_note = (f" {', '.join(jump)} jumps between fixed viewpoints: its column is in effective steps (travelled "
                 "distance / one 20-degree step), it is not ranked and BFS does not bound it." if jump else "")
    return (f"Failures count as 6 steps; step-wise policies in moves.{jump_note} {note}\n\n" + to_markdown(pd.DataFrame(rows))
            + "\nRanking of the step-wise policies by average steps over all objects (BFS is the bound):\n\n"
            + to_markdown(rmd) + "\n" + _checks_md(ranking_checks(df)))


def _fig11_md(df: pd.DataFrame, classes, paper: dict | None) -> str:
    f = fig11_comparison(df, classes, paper)
    given = f[["paper_step1", "paper_step3"]].notna().any().any() if len(f) else False
    md = pd.DataFrame({"class": f["class"], "policy": f["policy"],
                       "step 1": [_with_paper(a, b) for a, b in zip(f["step1"], f["paper_step1"])],
                       "step 3": [_with_paper(a, b) for a, b in zip(f["step3"], f["paper_step3"])],
                       "objects": f["objects"]})
    note = ("Paper values in parentheses." if given else
            "Figure 11 is a bar chart without printed numbers, so there is no paper value per cell.")
    table = to_markdown(md) if len(md) else f"No object has an easy/medium/hard class ({classes} classes).\n"
    return (f"Mean over a class's objects of (policy / BFS success fraction), {classes} classes; step-wise "
            f"policies only (information gain is not bounded by BFS). {note}\n\n" + table + "\n"
            + _checks_md(fig11_checks(df, classes)))


def _table1_md(df: pd.DataFrame, time: str) -> str:
    t = table1_comparison(df, time)
    md = pd.DataFrame({"object": t["object"]})
    for name, label, d in (("nVPs", "IG nVPs", 2), ("nEffSteps", "IG nEffSteps", 2), ("nSteps", "3D nSteps", 2),
                           ("steps_reduction_pct", "movement reduction %", 0),
                           ("time_reduction_pct", "time reduction %", 0)):
        md[label] = [_num(v, d) for v in t[name]]
        md[f"{label} (paper)"] = [_num(v, d) for v in t[f"paper_{name}"]]
    return (f"nVPs and nEffSteps over the successful information-gain episodes, nSteps over all 3D-heuristic "
            f"episodes (failures = 6), time: {time} seconds per search (docs/method.md M7.3).\n\n" + to_markdown(md)
            + "\n" + _checks_md(table1_checks(t)))


def comparison_markdown(df: pd.DataFrame, classes="paper", time: str = "policy", paper_fig10: dict | None = None,
                        paper_fig11: dict | None = None) -> str:
    """The comparison tables as markdown with "###" headings; a section whose policies are missing says so."""
    pols = set(df["policy"])

    def section(title: str, needs: tuple, make) -> str:
        miss = sorted(set(needs) - pols)
        if miss:
            return f"### {title}\n\nNeeds {' and '.join(needs)} episodes (missing: {', '.join(miss)}).\n"
        try:
            return f"### {title}\n\n" + make()
        except ValueError as exc:  # e.g. a hand-made table without the timing columns Table 1 needs
            return f"### {title}\n\nNot computed: {exc}.\n"

    return "\n".join([
        section("Difficulty classes (paper §5.1)", ("random", "bfs"), lambda: _classes_md(df)),
        section("Average steps per object and policy (paper Figure 10, §5.1)", (), lambda: _steps_md(df, paper_fig10)),
        section("Figure 11: policy/BFS ratio per class at steps 1 and 3", ("bfs",),
                lambda: _fig11_md(df, classes, paper_fig11)),
        section("Table 1: information gain vs 3D heuristic (paper §5.2)", ("infogain", "heuristic3d"),
                lambda: _table1_md(df, time))])


def manifest_commits(manifest: dict | None) -> list[str]:
    """The git commits (`code_version.git`) of the runs in a result folder's manifest that wrote rows; [] when
    there is no manifest."""
    if not manifest:
        return []
    runs = [r for r in manifest.get("runs", []) if r.get("new_rows", 1)]
    found = [(r.get("code_version") or {}).get("git") for r in runs]
    found = [c for c in found if c] or [(manifest.get("code_version") or {}).get("git")]
    return list(dict.fromkeys(c for c in found if c))


def provenance(df: pd.DataFrame, results: str | Path, manifest: dict | None, command: str | None = None) -> str:
    """One line: which results folder, how many episodes, which commit(s) the numbers come from."""
    commits = manifest_commits(manifest)
    commit = ("commit unknown (no manifest.json)" if manifest is None else "commit unknown" if not commits else
              f"commit `{commits[0]}`" if len(commits) == 1 else
              "commits " + ", ".join(f"`{c}`" for c in commits) + " (rows from several commits)")
    by = f" by `{command}`" if command else ""
    return (f"Generated{by} from `{results}` ({len(df)} episodes: {df['object'].nunique()} objects x "
            f"{df['policy'].nunique()} policies; {commit}); regenerate it rather than edit it.")
