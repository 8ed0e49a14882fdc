"""Tables and the figure of the depth-noise study (avlib.study.robustness; docs/method.md M7.6).

Input: the rows of `run_robustness` (episode rows plus `noise`, the level's label, and `noise_mm`, NaN for the
noise-free reference). Steps are moves with failures counted as 6, as in Figure 10.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from avlib.config import MAX_MOVES
from avlib.metrics.figures import POLICY_MARKERS, _new_figure, _save, policy_colour
from avlib.metrics.tables import average_steps, check_episode_table, ordered_policies, success_curves
from avlib.study.robustness import CLEAN  # the label of the noise-free level


def _check(df: pd.DataFrame) -> None:
    check_episode_table(df, ("object", "policy", "success", "steps", "noise", "noise_mm"), "noise-study table")
    if df.empty:
        raise ValueError("the noise-study table has no rows; expected the episode rows of run_robustness")


def _check_summary(summary: pd.DataFrame, what: str) -> None:
    if "object" in summary.columns:
        raise ValueError(f"{what} needs the pooled summary (noise_summary(df)), not the per-object one")


def _levels(df: pd.DataFrame) -> list[str]:
    """Level labels in order: the noise-free reference first, then by growing sigma."""
    lv = df[["noise", "noise_mm"]].drop_duplicates()
    lv = lv.assign(_k=lv["noise_mm"].fillna(-1.0)).sort_values("_k")
    return list(dict.fromkeys(lv["noise"]))


def noise_summary(df: pd.DataFrame, by_object: bool = False) -> pd.DataFrame:
    """Average steps (failures = 6), success rate and episode count per (noise level, policy), pooled over the
    objects (or per object). With a `grasp_collides` column (avlib.study.robustness.check_against_truth) also
    `colliding`: the share of the found grasps whose gripper cuts the true surface. Rows ordered by level then
    policy; columns [noise, noise_mm, (object,) policy, average_steps, success_rate, n(, colliding)]."""
    _check(df)
    by = ["noise", "object", "policy"] if by_object else ["noise", "policy"]
    s = average_steps(df, by=by, measure="moves").drop(columns="unit")
    if "grasp_collides" in df:
        c = df.assign(_c=pd.to_numeric(df["grasp_collides"]).astype(float)).groupby(by)["_c"].mean()  # NA -> NaN
        s["colliding"] = s.set_index(by).index.map(c).to_numpy(float)
    mm = df.groupby("noise")["noise_mm"].first()
    s.insert(1, "noise_mm", s["noise"].map(mm))
    s["_l"] = s["noise"].map({n: i for i, n in enumerate(_levels(df))})
    s["_p"] = s["policy"].map({p: i for i, p in enumerate(ordered_policies(s["policy"].unique()))})
    return s.sort_values(["_l", "_p"] + (["object"] if by_object else [])).drop(columns=["_l", "_p"]).reset_index(drop=True)


def breaking_points(summary: pd.DataFrame, steps_tol: float = 0.25, success_tol: float = 0.05) -> pd.DataFrame:
    """Per policy: the lowest noise level (mm) at which the average steps exceed the noise-free reference's by
    more than `steps_tol` or the success rate falls by more than `success_tol` (NaN: never, at the levels run).
    Columns [policy, clean_steps, clean_success, breaks_at_mm, steps_there, success_there]."""
    _check_summary(summary, "breaking_points")
    rows = []
    for pol in ordered_policies(summary["policy"].unique()):
        s = summary[summary["policy"] == pol]
        ref = s[s["noise"] == CLEAN]
        if ref.empty:
            raise ValueError("breaking_points needs the noise-free reference level ('none') in the summary")
        a0, r0 = float(ref["average_steps"].iloc[0]), float(ref["success_rate"].iloc[0])
        noisy = s[s["noise"] != CLEAN].sort_values("noise_mm")
        bad = noisy[(noisy["average_steps"] > a0 + steps_tol) | (noisy["success_rate"] < r0 - success_tol)]
        first = bad.iloc[0] if len(bad) else None
        rows.append((pol, a0, r0, np.nan if first is None else float(first["noise_mm"]),
                     np.nan if first is None else float(first["average_steps"]),
                     np.nan if first is None else float(first["success_rate"])))
    return pd.DataFrame(rows, columns=["policy", "clean_steps", "clean_success", "breaks_at_mm", "steps_there",
                                       "success_there"])


def noise_markdown(summary: pd.DataFrame) -> str:
    """A markdown table: one row per policy, one column per level, cells 'average steps (success %)', plus
    ', c % cut' (the share of found grasps that cut the true surface) when the summary has `colliding`."""
    _check_summary(summary, "noise_markdown")
    levels = list(dict.fromkeys(summary["noise"]))
    head = "| policy | " + " | ".join(levels) + " |\n|---|" + "---|" * len(levels) + "\n"
    body = ""
    for pol in ordered_policies(summary["policy"].unique()):
        s = summary[summary["policy"] == pol].set_index("noise")
        cells = [_cell(s.loc[lv]) if lv in s.index else "–" for lv in levels]
        body += f"| {pol} | " + " | ".join(cells) + " |\n"
    return head + body


def _cell(r: pd.Series) -> str:
    txt = f"{r['average_steps']:.2f} ({100 * r['success_rate']:.0f} %"
    if "colliding" in r and r["colliding"] == r["colliding"]:
        txt += f", {100 * r['colliding']:.0f} % cut"
    return txt + ")"


def robustness_figure(df: pd.DataFrame, path: str | Path | None = None, title: str = ""):
    """One panel per policy with its success curves (fraction of episodes with a grasp after 0..5 moves) at every
    noise level (dashed black: noise-free), and a last panel with each policy's average steps (failures = 6)
    against the Gaussian sigma (hollow markers left of 0: noise-free)."""
    _check(df)
    levels = _levels(df)
    policies = ordered_policies(df["policy"].unique())
    curves = success_curves(df, by=("noise", "policy"), measure="moves")
    summ = noise_summary(df)
    noisy = [lv for lv in levels if lv != CLEAN]
    import matplotlib

    colours = matplotlib.colormaps["viridis"](np.linspace(0.0, 0.9, max(1, len(noisy))))
    col = {lv: colours[i] for i, lv in enumerate(noisy)}
    n = len(policies) + 1
    ncols = min(n, 3)
    nrows = int(np.ceil(n / ncols))
    fig = _new_figure(3.8 * ncols, 3.1 * nrows + 0.6)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    steps = np.arange(MAX_MOVES + 1)
    for i, pol in enumerate(policies):
        ax = axes[i // ncols][i % ncols]
        for lv in levels:
            c = curves[(curves["policy"] == pol) & (curves["noise"] == lv)].sort_values("step")
            if c.empty:
                continue
            a = summ[(summ["policy"] == pol) & (summ["noise"] == lv)]["average_steps"].iloc[0]
            ax.plot(c["step"], c["fraction"], color="black" if lv == CLEAN else col[lv], ls="--" if lv == CLEAN else "-",
                    lw=1.4, marker=".", ms=4, label=f"{lv} ({a:.2f})")
        ax.set_title(f"{pol}  (n={int(curves[curves['policy'] == pol]['n'].max())} per level)", fontsize=9)
        ax.set_xticks(steps)
        ax.set_ylim(-0.03, 1.05)
        ax.set_xlabel("step (moves)")
        ax.set_ylabel("fraction with a grasp")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5, loc="lower right", title="noise (avg steps)", title_fontsize=6.5)
    ax = axes[(n - 1) // ncols][(n - 1) % ncols]
    xs = [float(v) for v in summ.loc[summ["noise"] != CLEAN, "noise_mm"].unique()]
    left = -0.12 * max(1.0, max(xs, default=1.0))
    for pol in policies:
        s = summ[summ["policy"] == pol]
        sn = s[s["noise"] != CLEAN].sort_values("noise_mm")
        m = POLICY_MARKERS.get(pol, ".")
        ax.plot(sn["noise_mm"], sn["average_steps"], color=policy_colour(pol), marker=m, lw=1.4, label=pol)
        ref = s[s["noise"] == CLEAN]
        if len(ref):
            ax.plot([left], ref["average_steps"], color=policy_colour(pol), marker=m, mfc="none", ls="none")
    ax.axvline(left / 2, color="0.6", lw=0.8)
    ax.set_xticks([left] + xs, ["none"] + [f"{x:g}" for x in xs])
    ax.set_xlabel("Gaussian depth noise at 0.4 m (mm); 'none' = no noise model")
    ax.set_ylabel("average steps (failures = 6)")
    ax.set_title("average steps as noise grows", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    for j in range(n, nrows * ncols):
        fig.delaxes(axes[j // ncols][j % ncols])
    objs = ", ".join(sorted(df["object"].unique()))
    fig.suptitle(title or f"Depth-noise robustness ({objs}); every level but 'none' adds Dex-Net-style and "
                 "grazing-angle noise at their defaults", fontsize=9.5)
    fig.tight_layout()
    return _save(fig, path)
