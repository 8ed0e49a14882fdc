"""The paper's tables and figures from a result folder (`python -m avlib report DIR --figures FIGDIR`).

Writes into DIR (CSV for machines, markdown for people):
  success_curves.csv   object, policy, step, fraction   (Figure 10's data; .md: one row per object/policy with
                       the average steps and the fractions at steps 0..5)
  average_steps.csv    object, policy, average_steps (failures = 6), success_rate, n
  classes.csv          object, random_step2, bfs_step2, ratio, class, paper_class   (needs random and bfs)
  fig11_ratios.csv     class, policy, step, ratio, ratio_of_means, n_objects, n_undefined, objects   (needs bfs)
  table1.csv           Table 1 (needs infogain and heuristic3d episodes)
  table2.csv           Table 2 in simulation (needs DIR/trials.parquet)
and into FIGDIR: fig10.png, fig11.png, and classes/table1/table2 as table images.
Errors (missing folder, no episodes, bad tables) print one line and return 2; no traceback (AVLIB_DEBUG=1
re-raises).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from avlib.metrics import figures, tables

TRIALS_FILE = "trials.parquet"


class ReportError(Exception):
    """A user-facing error: printed as one line, exit code 2."""


def _cell(v, digits: int) -> str:
    if v is None or v is pd.NA or v is pd.NaT or (isinstance(v, (float, np.floating)) and np.isnan(v)):
        return "–"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        return f"{v:.{digits}f}"
    return str(v).replace("|", "\\|")


def to_markdown(df: pd.DataFrame, digits: int = 2) -> str:
    """A GitHub markdown table (no tabulate dependency); NaN/None as "–"."""
    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in df.itertuples(index=False):
        lines.append("| " + " | ".join(_cell(v, digits) for v in row) + " |")
    return "\n".join(lines) + "\n"


def curves_wide(df: pd.DataFrame) -> pd.DataFrame:
    """object, policy, average_steps, n, step0..step5 (the markdown form of the success curves)."""
    c = tables.success_curves(df)
    w = c.pivot_table(index=["object", "policy"], columns="step", values="fraction").reset_index()
    w.columns = [f"step{k}" if isinstance(k, (int, np.integer)) else k for k in w.columns]
    a = tables.average_steps(df)[["object", "policy", "average_steps", "n"]]
    w = a.merge(w, on=["object", "policy"])
    order = sorted(range(len(w)), key=lambda i: (w["object"].iat[i], tables.policy_sort_key(w["policy"].iat[i])))
    return w.iloc[order].reset_index(drop=True)


class _Out:
    def __init__(self, out_dir: Path, fig_dir: Path):
        self.out_dir, self.fig_dir = out_dir, fig_dir
        self.written: list[Path] = []

    def table(self, name: str, df: pd.DataFrame, md: pd.DataFrame | None = None, title: str = "",
              digits: int = 2) -> None:
        csv = self.out_dir / f"{name}.csv"
        df.to_csv(csv, index=False)
        mdp = self.out_dir / f"{name}.md"
        mdp.write_text((f"# {title}\n\n" if title else "") + to_markdown(df if md is None else md, digits))
        self.written += [csv, mdp]

    def figure(self, name: str, make) -> None:
        p = self.fig_dir / f"{name}.png"
        make(p)
        self.written.append(p)


def _load(out_dir: Path) -> pd.DataFrame:
    from avlib.study.store import load_results

    if not out_dir.exists():
        raise ReportError(f"results folder {out_dir} does not exist")
    if not out_dir.is_dir():
        raise ReportError(f"{out_dir} is not a folder")
    try:
        df = load_results(out_dir)
    except Exception as exc:
        raise ReportError(f"cannot read the results in {out_dir}: {type(exc).__name__}: {exc}") from exc
    if len(df) == 0:
        raise ReportError(f"no episode results in {out_dir} (run `python -m avlib bench ... --out {out_dir}` first)")
    try:
        tables.check_episode_table(df)
    except ValueError as exc:
        raise ReportError(str(exc)) from exc
    return df


def _notes(df: pd.DataFrame) -> None:
    if "error" in df.columns:
        err = df[df["error"].fillna("").astype(str) != ""]
        if len(err):
            per = ", ".join(f"{p}: {n}" for p, n in err["policy"].value_counts().items())
            print(f"note: {len(err)} episode(s) raised an error and count as failures ({per})")
    if "bfs_budget_exhausted" in df.columns:
        ex = df["bfs_budget_exhausted"].map(lambda v: v is True or v == 1 or v == "true")
        if ex.any():
            print(f"note: {int(ex.sum())} BFS episode(s) exhausted the search budget (not a proven optimum)")


def write_report(results_dir: str | Path, figures_dir: str | Path | None = None, classes: str = "computed",
                 time: str = "policy") -> list[Path]:
    """Write the tables into `results_dir` and the figures into `figures_dir` (default: results_dir/figures); print
    one line per table and note what was skipped and why. Returns the files written; raises ReportError."""
    out_dir = Path(results_dir)
    df = _load(out_dir)
    fig_dir = Path(figures_dir) if figures_dir else out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    out = _Out(out_dir, fig_dir)
    pols = set(df["policy"])
    print(f"{len(df)} episodes: {df['object'].nunique()} object(s) x policies {tables.ordered_policies(pols)}")
    _notes(df)

    curves = tables.success_curves(df)[["object", "policy", "step", "fraction"]]
    out.table("success_curves", curves, md=curves_wide(df),
              title="Success fraction after each step (cumulative), average steps with failures = 6")
    out.table("average_steps", tables.average_steps(df), title="Average steps (failures = 6)")
    out.figure("fig10", lambda p: figures.figure10(df, p))

    if {"random", "bfs"} <= pols:
        class_table = tables.difficulty_classes(df)
        out.table("classes", class_table, title="Difficulty classes: ratio = Random / BFS success fraction at step 2 "
                                            "(<= 0.40 hard, <= 0.80 medium, > 0.80 easy)", digits=3)
        out.figure("classes", lambda p: figures.table_figure(class_table, "Difficulty classes (Random/BFS at step 2)", p, 3))
    else:
        print(f"note: classes.csv skipped: needs random and bfs episodes (missing {sorted({'random', 'bfs'} - pols)})")

    if "bfs" not in pols:
        print("note: fig11.png skipped: Figure 11 needs bfs episodes")
    elif classes == "computed" and "random" not in pols:
        print("note: fig11.png skipped: computed classes need random episodes (or use --classes paper)")
    else:
        ratios = tables.policy_bfs_ratios(df, (1, 3), classes=classes)
        if ratios.empty or ratios["ratio"].notna().sum() == 0:
            print(f"note: fig11.png skipped: no object has an easy/medium/hard class ({classes}) "
                  "and BFS successes at steps 1/3")
        else:
            out.table("fig11_ratios", ratios, title=f"Policy/BFS ratio by class ({classes} classes): mean of "
                                                    "per-object ratios; ratio_of_means = pooled", digits=3)
            out.figure("fig11", lambda p: figures.figure11(ratios, p))

    if {"infogain", "heuristic3d"} <= pols:
        t1 = tables.table1(df, time=time)
        if len(t1):
            out.table("table1", t1, title=f"Table 1: information gain vs 3D heuristic (time: {time})")
            out.figure("table1", lambda p: figures.table_figure(t1, "Table 1: information gain vs 3D heuristic", p))
        else:
            print("note: table1 skipped: no object has both infogain and heuristic3d episodes")
    else:
        print("note: table1 skipped: needs infogain and heuristic3d episodes")

    trials_path = out_dir / TRIALS_FILE
    if trials_path.exists():
        try:
            trials = pd.read_parquet(trials_path)
        except Exception as exc:
            raise ReportError(f"cannot read {trials_path}: {type(exc).__name__}: {exc}") from exc
        try:
            t2 = tables.table2_sim(trials)
        except ValueError as exc:
            raise ReportError(f"{trials_path}: {exc}") from exc
        out.table("table2", t2, title="Table 2 (simulation): search success and physics trial stages")
        out.figure("table2", lambda p: figures.table_figure(t2, "Table 2 (simulation)", p))
    else:
        print(f"note: table2 skipped: no {TRIALS_FILE} in {out_dir}")

    print(f"tables -> {out_dir}: " + ", ".join(p.name for p in out.written if p.parent == out_dir))
    print(f"figures -> {fig_dir}: " + ", ".join(p.name for p in out.written if p.parent == fig_dir))
    return out.written
