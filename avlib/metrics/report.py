"""The paper's tables and figures from a result folder (`python -m avlib report DIR --figures FIGDIR`).

Writes into DIR (CSV for machines, markdown for people):
  success_curves.csv   object, policy, step, fraction, unit   (Figure 10's data; unit "effective steps" for
                       information gain, "moves" otherwise; .md: one row per object/policy with the average steps
                       and the fractions at steps 0..5)
  average_steps.csv    object, policy, average_steps (failures = 6), success_rate, n, unit
  classes.csv          object, random_step2, bfs_step2, ratio, class, paper_class, agrees   (needs random and bfs)
  fig11_ratios.csv     class, policy, step, ratio, ratio_of_means, n_objects, n_undefined, objects   (needs bfs;
                       step-wise policies only)
  table1.csv           Table 1 (needs infogain and heuristic3d episodes)
  table2.csv           Table 2 in simulation (needs DIR/trials.parquet)
  comparison.md        ours vs the paper (avlib.metrics.comparison), also written into a README between the
                       markers `<!-- comparison:begin -->` and `<!-- comparison:end -->` with --readme
and into FIGDIR: fig10.png, fig11.png, and classes/table1/table2 as table images. `--tables TDIR` writes the tables
(and comparison.md) into TDIR instead of DIR, so a read-only results folder can be reported on.
A run that is incomplete (killed, interrupted or still running) is reported with a warning saying how many of its
episodes are missing (from the grid and runs recorded in DIR/manifest.json).
Errors (missing folder, no episodes, bad tables, README without markers) print one line and return 2; no
traceback (AVLIB_DEBUG=1 re-raises).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from avlib.files import atomic_write
from avlib.metrics import comparison, figures, tables
from avlib.metrics.markdown import to_markdown

TRIALS_FILE = "trials.parquet"
COMPARISON_FILE = "comparison.md"
BEGIN, END = "<!-- comparison:begin -->", "<!-- comparison:end -->"


class ReportError(Exception):
    """A user-facing error: printed as one line, exit code 2."""


def curves_wide(df: pd.DataFrame) -> pd.DataFrame:
    """object, policy, unit, average_steps, n, step0..step5 (the markdown form of the success curves; unit
    "effective steps" for information gain, "moves" otherwise)."""
    c = tables.success_curves(df)
    w = c.pivot_table(index=["object", "policy"], columns="step", values="fraction").reset_index()
    w.columns = [f"step{k}" if isinstance(k, (int, np.integer)) else k for k in w.columns]
    a = tables.average_steps(df)[["object", "policy", "unit", "average_steps", "n"]]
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


def _marked(text: str, where: str) -> tuple[int, int]:
    """(end of the begin marker, start of the end marker) in `text`; ReportError unless each occurs once, in order."""
    nb, ne = text.count(BEGIN), text.count(END)
    if nb != 1 or ne != 1 or text.index(BEGIN) > text.index(END):
        found = "are missing" if nb == ne == 0 else f"occur {nb} and {ne} times" if (nb, ne) != (1, 1) else "are reversed"
        raise ReportError(f"{where}: the markers {BEGIN} and {END} {found}; put each once on its own line around "
                          "the place for the comparison tables, then re-run")
    return text.index(BEGIN) + len(BEGIN), text.index(END)


def replace_marked(text: str, block: str, where: str = "README") -> str:
    """`text` with everything between the comparison markers replaced by `block` (markers kept, one blank line
    either side); the rest is unchanged byte for byte. ReportError when the markers are missing."""
    a, b = _marked(text, where)
    return text[:a] + "\n" + block.strip("\n") + "\n" + text[b:]


def check_readme(readme: str | Path) -> Path:
    """The README path if it exists and holds the comparison markers once each; else ReportError."""
    readme = Path(readme)
    if not readme.is_file():
        raise ReportError(f"README {readme} does not exist; pass the file that holds the {BEGIN} markers")
    _marked(readme.read_text(encoding="utf-8"), str(readme))
    return readme


def update_readme(readme: str | Path, block: str) -> bool:
    """Replace the marked region of `readme` by `block` (atomic write, only when it changes); True if changed."""
    readme = check_readme(readme)
    old = readme.read_text(encoding="utf-8")
    new = replace_marked(old, block, str(readme))
    if new != old:
        atomic_write(readme, lambda fh: fh.write(new.encode("utf-8")))
    return new != old


def _shown_path(path: Path, base: Path) -> str:
    """`path` relative to `base` when inside it (how a README names a results folder), else as given."""
    try:
        return path.resolve().relative_to(base.resolve()).as_posix()
    except ValueError:
        return str(path)


def write_comparison(df: pd.DataFrame, out_dir: Path, time: str = "policy", readme: Path | None = None,
                     tables_dir: Path | None = None) -> Path:
    """Write DIR/comparison.md (or tables_dir/comparison.md) and, with `readme`, the same tables into the README's
    marked region."""
    from avlib.study.store import read_manifest

    man = read_manifest(out_dir)
    commits = comparison.manifest_commits(man)
    if len(commits) > 1:
        print(f"warning: the rows of {out_dir} come from {len(commits)} commits ({', '.join(commits)})")
    body = comparison.comparison_markdown(df, time=time)
    path = (tables_dir or out_dir) / COMPARISON_FILE
    path.write_text("# Results vs the paper\n\n" + comparison.provenance(df, out_dir, man) + "\n\n" + body)
    if readme is not None:
        shown = _shown_path(out_dir, readme.parent)
        cmd = f"python -m avlib report {shown} --readme {_shown_path(readme, readme.parent)}"
        changed = update_readme(readme, comparison.provenance(df, shown, man, cmd) + "\n\n" + body)
        print(f"{readme}: comparison tables {'updated' if changed else 'unchanged'} (from {shown})")
    return path


def missing_episodes(out_dir: Path, df: pd.DataFrame) -> tuple[int, int, str] | None:
    """(stored, expected, state) when the runs recorded in DIR/manifest.json asked for more rows than are stored
    (n_poses x the objects x policies of each run of a whole grid; the grid's, for a manifest without run lists);
    state is "still running" (another process holds the folder's lock) or the last run's status. None when
    complete or unknown (no manifest, or only runs of some tasks)."""
    from avlib.study.store import read_manifest

    try:
        man = read_manifest(out_dir)
    except (OSError, ValueError):
        return None
    grid = (man or {}).get("grid") or {}
    n = grid.get("n_poses")
    if not isinstance(n, int) or n < 1:
        return None
    listed = [r for r in man.get("runs", []) if r.get("objects") and r.get("policies")]
    # runs of a whole grid (every command-line run): all their (object, policy) pairs have n_poses rows; a run of
    # some tasks only (Python API) says nothing about the rest
    runs = [r for r in listed if r.get("n_tasks") == n * len(r["objects"]) * len(r["policies"])]
    if listed and not runs:
        return None
    pairs = ({(o, p) for r in runs for o in r["objects"] for p in r["policies"]} if runs else
             {(o, p) for o in grid.get("objects", []) for p in grid.get("policies", [])})
    expected = n * len(pairs)
    stored = int(sum((o, p) in pairs for o, p in zip(df["object"], df["policy"])))
    if stored >= expected:
        return None
    state = "still running" if _locked_by_other(out_dir) else (man.get("runs") or [{}])[-1].get("status", "unknown")
    return stored, expected, state


def _locked_by_other(out_dir: Path) -> bool:
    """True when a bench run holds DIR/.lock now."""
    import fcntl
    import os

    try:
        fd = os.open(out_dir / ".lock", os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except OSError:
        return True
    finally:
        os.close(fd)


def write_report(results_dir: str | Path, figures_dir: str | Path | None = None, classes: str = "computed",
                 time: str = "policy", readme: str | Path | None = None,
                 tables_dir: str | Path | None = None) -> list[Path]:
    """Write the tables into `tables_dir` (default: results_dir) and the figures into `figures_dir` (default:
    results_dir/figures); print one line per table and note what was skipped and why, and warn when the run is
    incomplete. `readme`: also write the comparison tables between its markers (checked first). Returns the files
    written; raises ReportError."""
    out_dir = Path(results_dir)
    readme = check_readme(readme) if readme is not None else None
    df = _load(out_dir)
    fig_dir = Path(figures_dir) if figures_dir else out_dir / "figures"
    tab_dir = Path(tables_dir) if tables_dir else out_dir
    for d, flag in ((fig_dir, "--figures"), (tab_dir, "--tables")):
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ReportError(f"cannot make the folder {d} ({exc.strerror}; give a writable {flag} DIR)") from None
    out = _Out(tab_dir, fig_dir)
    pols = set(df["policy"])
    print(f"{len(df)} episodes: {df['object'].nunique()} object(s) x policies {tables.ordered_policies(pols)}")
    gap = missing_episodes(out_dir, df)
    if gap is not None:
        stored, expected, state = gap
        print(f"warning: the run in {out_dir} is incomplete ({state}): {stored} of {expected} episodes stored, "
              f"{expected - stored} missing; the tables and figures below use only the stored ones (rerun the same "
              "bench command to finish it)")
    _notes(df)
    jumps = tables.ordered_policies(p for p in pols if not tables.is_stepwise(p))
    if jumps:
        print(f"note: {', '.join(jumps)} jumps between fixed viewpoints: Figure 10 and the average steps measure it "
              "in effective steps (distance / one 20-degree step); Figure 11 and the ranking leave it out")

    curves = tables.success_curves(df)[["object", "policy", "step", "fraction", "unit"]]
    out.table("success_curves", curves, md=curves_wide(df),
              title="Success fraction after each step (cumulative), average steps with failures = 6")
    out.table("average_steps", tables.average_steps(df),
              title="Average steps (failures = 6; unit: moves, or effective steps for information gain)")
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

    out.written.append(write_comparison(df, out_dir, time, readme, tab_dir))
    print(f"tables -> {tab_dir}: " + ", ".join(p.name for p in out.written if p.parent == tab_dir))
    print(f"figures -> {fig_dir}: " + ", ".join(p.name for p in out.written if p.parent == fig_dir))
    return out.written
