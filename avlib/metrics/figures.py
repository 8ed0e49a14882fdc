"""Matplotlib figures of the paper's results (Figure 10, Figure 11, tables as images).

Every function builds a stand-alone `matplotlib.figure.Figure` on an Agg canvas (no pyplot, no global state, no
display needed), saves it as PNG when `path` is given and returns it. Colours are fixed per policy
(`POLICY_COLOURS`) so that a policy looks the same in every panel and every figure.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from avlib.config import MAX_MOVES
from avlib.metrics.tables import (
    CLASS_ORDER,
    average_steps,
    is_stepwise,
    lane_label,
    ordered_policies,
    success_curves,
)

POLICY_COLOURS = {
    "bfs": "#000000", "random": "#7f7f7f", "brick": "#8c564b", "heuristic2d": "#1f77b4", "heuristic3d": "#d62728",
    "infogain": "#ff7f0e", "pca_lda": "#2ca02c", "pca_lr": "#17becf", "dqn": "#9467bd",
}
POLICY_MARKERS = {"bfs": "s", "random": "x", "brick": "v", "heuristic2d": "^", "heuristic3d": "o", "infogain": "D",
                  "pca_lda": "<", "pca_lr": ">", "dqn": "P"}
_EXTRA = ("#bcbd22", "#e377c2", "#aec7e8", "#98df8a", "#ffbb78", "#c5b0d5")


def policy_colour(name: str) -> str:
    """The policy's fixed colour; unknown names get a stable colour from a spare palette."""
    if name in POLICY_COLOURS:
        return POLICY_COLOURS[name]
    return _EXTRA[sum(map(ord, str(name))) % len(_EXTRA)]


def _new_figure(w: float, h: float) -> Figure:
    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path | None) -> Figure:
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, format="png", dpi=fig.dpi, bbox_inches="tight")
    return fig


def figure10(df: pd.DataFrame, path: str | Path | None = None, ncols: int = 4,
             objects: list[str] | None = None) -> Figure:
    """Figure 10: one panel per object, cumulative fraction of poses with a grasp after 0..5 moves, one line per
    policy present, legend "policy (average steps)" with failures counted as 6 steps. BFS is the thick black line;
    information gain (`JUMP_POLICIES`) is a separate dashed curve over effective steps, legend
    "infogain (effective steps) (average)" (docs/method.md M7.1)."""
    curves = success_curves(df)
    avg = average_steps(df).set_index(["object", "policy"])
    objects = list(objects) if objects is not None else sorted(curves["object"].unique())
    if not objects:
        raise ValueError("Figure 10 needs at least one object")
    policies = ordered_policies(curves["policy"])
    jumps = [p for p in policies if not is_stepwise(p)]
    ncols = max(1, min(ncols, len(objects)))
    nrows = math.ceil(len(objects) / ncols)
    fig = _new_figure(3.6 * ncols, 3.0 * nrows + 0.6)
    axes = fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True)
    steps = np.arange(MAX_MOVES + 1)
    # identical curves would hide each other: offset each policy slightly in x (at most +-0.16 step)
    dodge = {p: (j - (len(policies) - 1) / 2) * min(0.04, 0.32 / max(1, len(policies) - 1))
             for j, p in enumerate(policies)}
    for i, obj in enumerate(objects):
        ax = axes[i // ncols][i % ncols]
        c = curves[curves["object"] == obj]
        n = int(c["n"].max()) if len(c) else 0
        for pol in policies:
            cp = c[c["policy"] == pol].sort_values("step")
            if cp.empty:
                continue
            a = avg.loc[(obj, pol), "average_steps"]
            ax.plot(cp["step"] + dodge[pol], cp["fraction"], color=policy_colour(pol), marker=POLICY_MARKERS.get(pol, "."),
                    ms=4, lw=2.4 if pol == "bfs" else 1.4, ls="-" if is_stepwise(pol) else "--",
                    label=f"{lane_label(pol)} ({a:.1f})")
        ax.set_title(f"{obj}  (n={n})", fontsize=9)
        ax.set_xticks(steps)
        ax.set_ylim(-0.03, 1.05)
        ax.set_xlim(-0.2, MAX_MOVES + 0.2)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5, loc="best", framealpha=0.85)
    for j in range(len(objects), nrows * ncols):
        fig.delaxes(axes[j // ncols][j % ncols])
    for i in range(len(objects)):
        ax = axes[i // ncols][i % ncols]
        if i % ncols == 0:
            ax.set_ylabel("fraction of poses with a grasp")
        if i + ncols >= len(objects):
            ax.set_xlabel("step (moves)" if not jumps else "step (moves; dashed: effective steps)")
            ax.tick_params(labelbottom=True)
    fig.suptitle("Figure 10: fraction of poses with a grasp after each step (legend: average steps, failures = 6;"
                 " curves offset slightly in x)" + (f"\n{', '.join(jumps)} (dashed) jumps between fixed views: "
                 "x = effective steps (distance / one 20-degree step), not bounded by BFS" if jumps else ""),
                 fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def figure11(ratios: pd.DataFrame, path: str | Path | None = None, value: str = "ratio") -> Figure:
    """Figure 11: grouped bars of the policy/BFS ratio per difficulty class, one panel per step (step-wise
    policies only: rows of `JUMP_POLICIES` are not drawn).

    ratios: the output of `avlib.metrics.policy_bfs_ratios` (class, policy, step, ratio, n_objects, ...);
    value: the column to plot ("ratio" = mean of per-object ratios, or "ratio_of_means")."""
    need = ["class", "policy", "step", value, "n_objects"]
    missing = [c for c in need if c not in ratios.columns]
    if missing:
        raise ValueError(f"Figure 11 needs a policy_bfs_ratios table; missing column(s) {missing}")
    r = ratios[(ratios["policy"] != "bfs") & ratios["policy"].map(is_stepwise).astype(bool)]
    if r.empty:
        raise ValueError("Figure 11: no policy/BFS ratios to plot (no classified object with BFS successes)")
    steps = sorted(r["step"].unique())
    classes = [c for c in CLASS_ORDER if c in set(r["class"])]
    policies = ordered_policies(r["policy"])
    fig = _new_figure(max(5.0, 1.2 + 0.45 * len(policies) * len(classes)) * len(steps) / 1.6 + 1, 4.2)
    axes = fig.subplots(1, len(steps), squeeze=False, sharey=True)[0]
    width = 0.8 / max(1, len(policies))
    ymax = max(1.1, float(np.nanmax(r[value].to_numpy(dtype=float))) + 0.15) if r[value].notna().any() else 1.1
    for ax, k in zip(axes, steps):
        rk = r[r["step"] == k]
        for j, pol in enumerate(policies):
            vals = []
            for cls in classes:
                row = rk[(rk["class"] == cls) & (rk["policy"] == pol)]
                vals.append(float(row[value].iloc[0]) if len(row) and pd.notna(row[value].iloc[0]) else np.nan)
            x = np.arange(len(classes)) - 0.4 + width * (j + 0.5)
            ax.bar(x, np.nan_to_num(vals, nan=0.0), width * 0.92, color=policy_colour(pol), label=pol,
                   edgecolor="white", lw=0.5)
            for xi, v in zip(x, vals):  # a zero bar is invisible: say so, and mark missing values
                if np.isnan(v) or v == 0:
                    ax.text(xi, 0.01, "n/a" if np.isnan(v) else "0", ha="center", va="bottom", fontsize=6.5,
                            color=policy_colour(pol))
        labels = []
        for cls in classes:
            n = rk.loc[rk["class"] == cls, "n_objects"]
            labels.append(f"{cls}\n({int(n.max()) if len(n) else 0} obj.)")
        ax.set_xticks(np.arange(len(classes)))
        ax.set_xticklabels(labels)
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.set_ylim(0, ymax)
        ax.set_title(f"Step {k}")
        ax.grid(axis="y", alpha=0.3)
    if (r[value] > 1 + 1e-9).any():
        above = ", ".join(ordered_policies(r.loc[r[value] > 1 + 1e-9, "policy"]))
        fig.text(0.01, 0.005, f"ratio > 1 ({above}): more poses solved than BFS's compass-move optimum "
                 "(BFS bounds only 20-degree-move policies; see bfs_budget_exhausted)",
                 fontsize=7, ha="left", va="bottom")
    axes[0].set_ylabel("policy / BFS success fraction" + (" (pooled)" if value == "ratio_of_means" else ""))
    axes[-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle("Figure 11: performance relative to BFS by difficulty class (mean of per-object ratios)"
                 if value == "ratio" else "Figure 11: pooled policy/BFS ratio by difficulty class", fontsize=10)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return _save(fig, path)


def _fmt(v, digits: int) -> str:
    if v is None or v is pd.NA or v is pd.NaT or (isinstance(v, (float, np.floating)) and np.isnan(v)):
        return "–"
    if isinstance(v, (float, np.floating)):
        return f"{v:.{digits}f}"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    return str(v)


def table_figure(df: pd.DataFrame, title: str = "", path: str | Path | None = None, digits: int = 2,
                 max_rows: int = 60) -> Figure:
    """Render a DataFrame as a table image (floats with `digits` decimals, NaN/None as "–")."""
    d = df.head(max_rows)
    cells = [[_fmt(v, digits) for v in row] for row in d.itertuples(index=False)]
    cols = [str(c) for c in d.columns]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) + 2 for i, c in enumerate(cols)]
    w = min(36.0, max(4.0, 0.095 * sum(widths) + 0.6))
    fig = _new_figure(w, 0.28 * (len(cells) + 1) + (0.6 if title else 0.2))
    ax = fig.add_subplot(111)
    ax.axis("off")
    if cells:
        tab = ax.table(cellText=cells, colLabels=cols, loc="center", cellLoc="center",
                       colWidths=[x / sum(widths) for x in widths])
        tab.auto_set_font_size(False)
        tab.set_fontsize(8)
        tab.scale(1.0, 1.25)
        for (r, _), cell in tab.get_celld().items():
            if r == 0:
                cell.set_facecolor("#dddddd")
                cell.set_text_props(weight="bold")
    else:
        ax.text(0.5, 0.5, "(empty table)", ha="center", va="center")
    if len(df) > max_rows:
        title = f"{title} (first {max_rows} of {len(df)} rows)"
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, path)
