"""Metrics over episode tables (pure functions on pandas frames).

An episode table has one row per episode with at least: object, policy, success (bool), steps (moves made).
A failure counts as FAIL_STEPS = 6 steps in averages (original_system.md 6.3, the paper's "failed = 6").
"""
from __future__ import annotations

import numpy as np
import pandas as pd

FAIL_STEPS = 6
MAX_STEP = 5


def _check(df: pd.DataFrame, cols=("object", "policy", "success", "steps")) -> None:
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise ValueError(f"episode table lacks column(s) {missing}; expected one row per episode with "
                         f"{list(cols)} (the output of `python -m avlib bench`)")


def effective_step_count(df: pd.DataFrame) -> pd.Series:
    """Steps with failures counted as 6."""
    _check(df)
    return pd.Series(np.where(df["success"].astype(bool), df["steps"].astype(int), FAIL_STEPS), index=df.index)


def success_curves(df: pd.DataFrame, by=("object", "policy")) -> pd.DataFrame:
    """Fraction of episodes with a grasp after at most k moves, k = 0..5, per group.

    Returns columns [*by, step, fraction, n]."""
    _check(df)
    s = effective_step_count(df)
    rows = []
    for key, idx in df.groupby(list(by)).groups.items():
        key = key if isinstance(key, tuple) else (key,)
        steps = s.loc[idx].to_numpy()
        for k in range(MAX_STEP + 1):
            rows.append((*key, k, float(np.mean(steps <= k)), len(steps)))
    return pd.DataFrame(rows, columns=[*by, "step", "fraction", "n"])


def average_steps(df: pd.DataFrame, by=("object", "policy")) -> pd.DataFrame:
    """Mean steps per group with failures counted as 6; columns [*by, average_steps, success_rate, n]."""
    _check(df)
    d = df.assign(_s=effective_step_count(df), _ok=df["success"].astype(bool))
    g = d.groupby(list(by))
    return pd.DataFrame({"average_steps": g["_s"].mean(), "success_rate": g["_ok"].mean(),
                         "n": g["_s"].size()}).reset_index()
