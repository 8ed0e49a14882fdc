"""Metrics over episode tables (pure functions on pandas frames).

An episode table has one row per episode with at least: object, policy, success (bool), steps (moves made).
A failure counts as FAILED_STEPS = 6 steps in averages (docs/method.md M6.3, the paper's "failed = 6").

Definitions (paper = Natarajan, Brown & Calli 2021, section 5):

* success fraction at step k (Figure 10): fraction of an (object, policy)'s episodes that found a grasp after
  at most k moves (cumulative), k = 0..5. A failure never counts, whatever its `steps`.
* information gain's lane: it jumps between 34 fixed viewpoints instead of taking 20-degree compass moves
  (`JUMP_POLICIES`), so its moves are not steps and BFS does not bound it. Figure 10 and the average steps
  measure it in effective steps (travelled distance / one step's arc, the `effective_steps` column, Table 1's
  nEffSteps), with unit "effective steps" and the label "infogain (effective steps)"; Figure 11's ratios and
  the step-wise ranking leave it out (docs/method.md M7.1-M7.2).
* difficulty classes (section 5.1): ratio = Random fraction at step 2 / BFS fraction at step 2 of the same
  object; "ratio at Step 2 <= 0.40 are considered hard, objects between 0.41 and 0.80 as medium, and objects
  with a ratio > 0.80 as easy". We read the gap 0.40-0.41 as belonging to medium: hard iff ratio <= 0.40,
  medium iff 0.40 < ratio <= 0.80, easy iff ratio > 0.80 (compared with a 1e-9 tolerance, so 0.28 / 0.7 is
  exactly 0.40 and hard). BFS fraction 0 -> ratio NaN and class "undefined (BFS solved none by step 2)"
  (even when Random solved some: BFS is meant to be the optimum, so such an object cannot be placed).
* policy/BFS ratio (Figure 11): for every object, policy fraction at step k / BFS fraction at step k ("if BFS
  ... 40 poses ... and a policy ... 10 poses ... the ratio would be 0.25"); the value of a class is the MEAN OF
  THE PER-OBJECT RATIOS over the class's objects (objects with BFS fraction 0 at that step are left out and
  counted in n_undefined). The pooled alternative (mean policy fraction / mean BFS fraction) is given too, as
  `ratio_of_means`.
* Table 1 (section 5.2): see `table1`.
* Table 2 in simulation: see `table2_sim`.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from avlib.config import FAILED_STEPS, MAX_MOVES

#: the order and set of policy names used by tables and figures (unknown names follow, sorted)
POLICY_ORDER = ("bfs", "random", "brick", "heuristic2d", "heuristic3d", "infogain", "pca_lda", "pca_lr", "dqn")
CLASS_ORDER = ("easy", "medium", "hard")
CLASS_STEP = 2
HARD_MAX = 0.40
MEDIUM_MAX = 0.80
_TOL = 1e-9
#: the paper's classes (section 5.1; docs/method.md M6.4), keyed by YCB id prefix
PAPER_CLASSES = {"005": "easy", "024": "easy", "025": "easy",
                 "013": "medium", "021": "medium", "035": "medium", "055": "medium",
                 "003": "hard", "006": "hard", "008": "hard", "010": "hard", "072-a": "hard"}
#: policies that jump between fixed viewpoints rather than take 20-degree compass moves (information gain's 34
#: views, docs/method.md M4.6): measured in effective steps, never ranked with or divided by the step-wise ones
JUMP_POLICIES = ("infogain",)
UNIT_MOVES, UNIT_EFFECTIVE = "moves", "effective steps"
#: trial stages in script order (avlib.sim.trial.TrialResult.failed_stage)
TRIAL_STAGES = ("start", "approach", "close", "lift", "rotate", "shake", "sim")


def check_episode_table(df: pd.DataFrame, cols=("object", "policy", "success", "steps"), what: str = "episode table") -> None:
    missing = [c for c in cols if c not in df.columns]
    if missing:
        hint = (" (the output of `python -m avlib bench`)" if what == "episode table" else "")
        raise ValueError(f"{what} lacks column(s) {missing}; expected one row per "
                         f"{'episode' if what == 'episode table' else 'trial'} with {list(cols)}{hint}")


def policy_sort_key(name: str) -> tuple:
    """Sort key putting known policies in POLICY_ORDER, then the others alphabetically."""
    return (POLICY_ORDER.index(name), "") if name in POLICY_ORDER else (len(POLICY_ORDER), str(name))


def ordered_policies(names) -> list[str]:
    return sorted(set(names), key=policy_sort_key)


def is_stepwise(policy: str) -> bool:
    """True for compass-move policies (BFS bounds them); False for `JUMP_POLICIES` (information gain)."""
    return policy not in JUMP_POLICIES


def lane_label(policy: str) -> str:
    """The name shown in figures and tables: "infogain (effective steps)" for jump policies, else the name."""
    return policy if is_stepwise(policy) else f"{policy} ({UNIT_EFFECTIVE})"


def effective_step_count(df: pd.DataFrame) -> pd.Series:
    """Moves per episode with failures counted as 6 (whatever the policy; for Table 1's distance-based
    effective steps see `lane_steps`)."""
    check_episode_table(df)
    return pd.Series(np.where(df["success"].astype(bool), df["steps"].astype(int), FAILED_STEPS), index=df.index)


def lane_steps(df: pd.DataFrame, measure: str = "lane") -> pd.Series:
    """Steps per episode with failures counted as 6, in each policy's own unit: moves for the step-wise policies,
    `effective_steps` (20-degree steps of travelled distance) for `JUMP_POLICIES`. measure="moves" counts moves
    for every policy (the behaviour before issue 10)."""
    check_episode_table(df)
    if measure not in ("lane", "moves"):
        raise ValueError(f"measure must be 'lane' or 'moves', not {measure!r}")
    s = effective_step_count(df).astype(float)
    jump = ~df["policy"].map(is_stepwise).astype(bool)
    if measure == "lane" and jump.any():
        if "effective_steps" not in df.columns:
            raise ValueError(f"{sorted(set(df.loc[jump, 'policy']))} rows need an effective_steps column (written "
                             "by `python -m avlib bench`) to be measured in effective steps; or pass measure='moves'")
        ok = df["success"].astype(bool)
        s[jump & ok] = df.loc[jump & ok, "effective_steps"].astype(float)
    return s


def lane_unit(df: pd.DataFrame, measure: str = "lane") -> pd.Series:
    """Per episode the unit of `lane_steps`: "moves" or "effective steps"."""
    unit = [UNIT_MOVES if measure == "moves" or is_stepwise(p) else UNIT_EFFECTIVE for p in df["policy"]]
    return pd.Series(unit, index=df.index, dtype=object)


def _group_unit(units: pd.Series) -> str:
    return ", ".join(sorted(set(units)))


def success_curves(df: pd.DataFrame, by=("object", "policy"), measure: str = "lane") -> pd.DataFrame:
    """Fraction of episodes with a grasp after at most k steps, k = 0..5, per group: moves for the step-wise
    policies, effective steps for `JUMP_POLICIES` (`lane_steps`; measure="moves": moves for all).

    Returns columns [*by, step, fraction, n, unit]."""
    s, u = lane_steps(df, measure), lane_unit(df, measure)
    rows = []
    for key, idx in df.groupby(list(by)).groups.items():
        key = key if isinstance(key, tuple) else (key,)
        steps, unit = s.loc[idx].to_numpy(), _group_unit(u.loc[idx])
        for k in range(MAX_MOVES + 1):
            rows.append((*key, k, float(np.mean(steps <= k + _TOL)), len(steps), unit))
    return pd.DataFrame(rows, columns=[*by, "step", "fraction", "n", "unit"])


def average_steps(df: pd.DataFrame, by=("object", "policy"), measure: str = "lane") -> pd.DataFrame:
    """Mean steps per group with failures counted as 6, in effective steps for `JUMP_POLICIES` (`lane_steps`);
    columns [*by, average_steps, success_rate, n, unit]."""
    d = df.assign(_s=lane_steps(df, measure), _ok=df["success"].astype(bool), _u=lane_unit(df, measure))
    g = d.groupby(list(by))
    return pd.DataFrame({"average_steps": g["_s"].mean(), "success_rate": g["_ok"].mean(),
                         "n": g["_s"].size(), "unit": g["_u"].agg(_group_unit)}).reset_index()


def fraction_at(df: pd.DataFrame, step: int, measure: str = "lane") -> pd.Series:
    """Success fraction by `step` steps per (object, policy) (`success_curves`): a Series with a 2-level index."""
    c = success_curves(df, measure=measure)
    return c[c["step"] == step].set_index(["object", "policy"])["fraction"]


def paper_class(object_id: str) -> str | None:
    """The paper's class of a YCB object id ("003_cracker_box" -> "hard"); None for objects it did not test."""
    return PAPER_CLASSES.get(str(object_id).split("_", 1)[0])


def classify_ratio(ratio: float, step: int = CLASS_STEP) -> str:
    """hard iff ratio <= 0.40, medium iff <= 0.80, else easy (1e-9 tolerance); NaN -> undefined."""
    if ratio is None or not np.isfinite(ratio):
        return f"undefined (BFS solved none by step {step})"
    if ratio <= HARD_MAX + _TOL:
        return "hard"
    if ratio <= MEDIUM_MAX + _TOL:
        return "medium"
    return "easy"


def class_ratio_interval(df: pd.DataFrame, object_id: str, step: int = CLASS_STEP, n_boot: int = 2000,
                         level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Bootstrap interval (percentile, `level`) of an object's Random/BFS success fraction at `step`: poses
    (pose_number) resampled with replacement, each keeping its random and its BFS episode; (NaN, NaN) without
    both or without a pose_number column. Says whether a class boundary (0.40, 0.80) lies within the sampling noise of 100 poses."""
    if "pose_number" not in df.columns:
        return (float("nan"), float("nan"))
    d = df[(df["object"] == object_id) & df["policy"].isin(["random", "bfs"])]
    ok = (effective_step_count(d) <= step + _TOL).astype(float)
    w = d.assign(_ok=ok.to_numpy()).pivot_table(index="pose_number", columns="policy", values="_ok", aggfunc="mean")
    if not {"random", "bfs"} <= set(w.columns):
        return (float("nan"), float("nan"))
    w = w.dropna()
    r, b = w["random"].to_numpy(), w["bfs"].to_numpy()
    idx = np.random.default_rng(seed).integers(0, len(w), size=(n_boot, len(w)))
    rb, bb = r[idx].mean(1), b[idx].mean(1)
    ratios = np.where(bb > 0, rb / np.where(bb > 0, bb, 1.0), np.nan)
    lo, hi = np.nanpercentile(ratios, [50 * (1 - level), 50 * (1 + level)])
    return (float(lo), float(hi))


def steps_ratio_interval(df: pd.DataFrame, policy: str, reference: str = "heuristic3d", n_boot: int = 2000,
                         level: float = 0.95, seed: int = 0) -> tuple[float, float, float]:
    """(ratio, low, high): `policy`'s average steps over all objects (failures = 6, the mean of the per-object
    means, as `average_steps` by policy over a full grid) divided by `reference`'s, and a percentile bootstrap
    interval at `level`. Each object's poses (pose_number) are resampled with replacement, each keeping both
    policies' episodes, so the interval is the sampling noise of the poses; it says nothing about the spread
    between training seeds of a learned policy. Both policies must be step-wise and have rows on the same objects;
    poses that lack either policy are dropped."""
    if "pose_number" not in df.columns:
        raise ValueError("the table has no pose_number column (a benchmark table from avlib.study.load_results has)")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level is a probability in (0, 1), e.g. 0.95; got {level}")
    jumps = [p for p in (policy, reference) if not is_stepwise(p)]
    if jumps:
        raise ValueError(f"{', '.join(jumps)} jumps between fixed viewpoints: its steps are not comparable with a "
                         "step-wise policy's")
    d = df[df["policy"].isin([policy, reference])]
    objs = {p: set(d.loc[d["policy"] == p, "object"]) for p in (policy, reference)}
    if not objs[policy] or not objs[reference]:
        raise ValueError(f"the table needs rows of both {policy!r} and {reference!r}")
    if objs[policy] != objs[reference]:
        odd = sorted(objs[policy] ^ objs[reference])
        raise ValueError(f"{policy!r} and {reference!r} were run on different objects ({', '.join(odd)} only one of "
                         "them): select the common objects first")
    w = d.assign(_s=lane_steps(d).to_numpy()).pivot_table(index=["object", "pose_number"], columns="policy",
                                                         values="_s", aggfunc="mean").dropna()
    groups = [g[[policy, reference]].to_numpy() for _, g in w.groupby(level="object")]
    if len(groups) < len(objs[policy]):
        raise ValueError(f"{policy!r} and {reference!r} share no pose on some object: compare runs of the same grid")
    rng = np.random.default_rng(seed)
    point = np.mean([g.mean(0) for g in groups], axis=0)
    boot = np.mean([g[rng.integers(0, len(g), size=(n_boot, len(g)))].mean(1) for g in groups], axis=0)
    ratios = boot[:, 0] / boot[:, 1]
    lo, hi = np.percentile(ratios, [50 * (1 - level), 50 * (1 + level)])
    return (float(point[0] / point[1]), float(lo), float(hi))


def difficulty_classes(df: pd.DataFrame, step: int = CLASS_STEP) -> pd.DataFrame:
    """Per object: random_step2, bfs_step2, ratio = random/bfs, class (see module doc), paper_class, agrees
    (class == paper_class; None for objects the paper did not test).

    Needs random and bfs episodes (ValueError naming the missing policy otherwise). An object lacking one of
    them gets NaN fractions and class "undefined (no <policy> episodes)". Column names keep the "_step2" suffix
    whatever `step` is (the paper's criterion)."""
    check_episode_table(df)
    missing = [p for p in ("random", "bfs") if not (df["policy"] == p).any()]
    if missing:
        raise ValueError(f"difficulty classes need random and bfs episodes; the table has no {missing} rows")
    f = fraction_at(df[df["policy"].isin(["random", "bfs"])], step)
    rows = []
    for obj in sorted(df["object"].unique()):
        r, b = f.get((obj, "random"), np.nan), f.get((obj, "bfs"), np.nan)
        lack = [p for p, v in (("random", r), ("bfs", b)) if pd.isna(v)]
        if lack:
            ratio, cls = np.nan, f"undefined (no {' or '.join(lack)} episodes)"
        elif b == 0:
            ratio, cls = np.nan, classify_ratio(np.nan, step)
        else:
            ratio = r / b
            cls = classify_ratio(ratio, step)
        pc = paper_class(obj)
        rows.append((obj, r, b, ratio, cls, pc, None if pc is None else cls == pc))
    return pd.DataFrame(rows, columns=["object", "random_step2", "bfs_step2", "ratio", "class", "paper_class",
                                       "agrees"])


def object_classes(df: pd.DataFrame, source: str = "computed") -> dict[str, str]:
    """object -> easy/medium/hard, from our data ("computed") or the paper's list ("paper"); others left out."""
    if source == "paper":
        out = {o: paper_class(o) for o in df["object"].unique()}
    elif source == "computed":
        c = difficulty_classes(df)
        out = dict(zip(c["object"], c["class"]))
    else:
        raise ValueError(f"class source must be 'computed' or 'paper', not {source!r}")
    return {o: k for o, k in out.items() if k in CLASS_ORDER}


def per_object_bfs_ratios(df: pd.DataFrame, steps: Sequence[int] = (1, 3)) -> pd.DataFrame:
    """object, policy, step, fraction, bfs_fraction, ratio (NaN when BFS solved none by that step), for the
    step-wise policies only: BFS bounds compass moves, not `JUMP_POLICIES` (left out)."""
    check_episode_table(df)
    if not (df["policy"] == "bfs").any():
        raise ValueError("policy/BFS ratios need bfs episodes; the table has none")
    c = success_curves(df[df["policy"].map(is_stepwise).astype(bool)])
    rows = []
    for k in steps:
        ck = c[c["step"] == k]
        bfs = ck[ck["policy"] == "bfs"].set_index("object")["fraction"]
        for _, r in ck[ck["policy"] != "bfs"].iterrows():
            b = bfs.get(r["object"], np.nan)
            ratio = r["fraction"] / b if (pd.notna(b) and b > 0) else np.nan
            rows.append((r["object"], r["policy"], int(k), r["fraction"], b, ratio))
    out = pd.DataFrame(rows, columns=["object", "policy", "step", "fraction", "bfs_fraction", "ratio"])
    return out[out["bfs_fraction"].notna()].reset_index(drop=True)


def policy_bfs_ratios(df: pd.DataFrame, steps: Sequence[int] = (1, 3),
                      classes: Mapping[str, str] | str | None = None) -> pd.DataFrame:
    """Figure 11: per class, step-wise policy and step, the mean over the class's objects of the per-object
    ratio policy fraction / BFS fraction at that step (information gain is left out: BFS does not bound it).

    classes: object -> class mapping, or "computed" (default: `difficulty_classes` of df) or "paper". Objects
    without an easy/medium/hard class are left out. Columns: class, policy, step, ratio (mean of per-object
    ratios), ratio_of_means (mean policy fraction / mean BFS fraction over the same objects), n_objects (objects
    in the mean), n_undefined (objects of the class whose BFS fraction at that step is 0), objects."""
    if classes is None or isinstance(classes, str):
        classes = object_classes(df, classes or "computed")
    po = per_object_bfs_ratios(df, steps)
    po = po.assign(cls=po["object"].map(classes)).dropna(subset=["cls"])
    rows = []
    for (cls, pol, k), g in po.groupby(["cls", "policy", "step"]):
        ok = g[g["ratio"].notna()]
        rom = ok["fraction"].mean() / ok["bfs_fraction"].mean() if len(ok) else np.nan
        rows.append((cls, pol, k, ok["ratio"].mean() if len(ok) else np.nan, rom, len(ok),
                     int(g["ratio"].isna().sum()), ",".join(sorted(ok["object"]))))
    out = pd.DataFrame(rows, columns=["class", "policy", "step", "ratio", "ratio_of_means", "n_objects",
                                      "n_undefined", "objects"])
    if out.empty:
        return out
    order = sorted(range(len(out)), key=lambda i: (CLASS_ORDER.index(out["class"].iat[i]), out["step"].iat[i],
                                                    policy_sort_key(out["policy"].iat[i])))
    return out.iloc[order].reset_index(drop=True)


def _seconds(v) -> float:
    """Sum of a list of seconds; NaN when absent."""
    if isinstance(v, (list, tuple, np.ndarray)):
        return float(np.sum(np.asarray(v, dtype=float))) if len(v) else 0.0
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return np.nan
    return float(v)


def search_time(df: pd.DataFrame, time: str = "policy") -> pd.Series:
    """Seconds per episode: sum of policy_s ("policy") or of render_s + perception_s + grasp_s + policy_s
    ("total", like the original's column 6)."""
    cols = {"policy": ["policy_s"], "total": ["render_s", "perception_s", "grasp_s", "policy_s"]}.get(time)
    if cols is None:
        raise ValueError(f"time must be 'policy' or 'total', not {time!r}")
    check_episode_table(df, ("object", "policy", "success", "steps", *cols))
    return sum(df[c].map(_seconds) for c in cols)


def _viewpoints(df: pd.DataFrame) -> pd.Series:
    """Viewpoints visited apart from the start: len(path) - 1 (steps where the path is missing)."""
    if "path" not in df.columns:
        return df["steps"].astype(float)
    return pd.Series([len(p) - 1 if isinstance(p, (list, tuple, np.ndarray)) and len(p) else float(s)
                      for p, s in zip(df["path"], df["steps"])], index=df.index, dtype=float)


TABLE1_COLUMNS = ["object", "infogain_nVPs", "infogain_nEffSteps", "heuristic3d_nSteps", "steps_reduction_pct",
                  "infogain_time_s", "heuristic3d_time_s", "time_reduction_pct",
                  "infogain_success_rate", "heuristic3d_success_rate", "infogain_n", "heuristic3d_n"]


def table1(df: pd.DataFrame, time: str = "policy", average_row: bool = True) -> pd.DataFrame:
    """Table 1: information gain vs 3D heuristic, per object having both.

    Paper (section 5.2 and Table 1's footnote): "nVPs, Number of viewpoint visited apart from the starting
    viewpoint to find a grasp; nEffSteps, Distance traveled between viewpoints converted to number of "3D
    Heuristic" steps; nSteps, Number of steps taken by 3D Heuristic policy to find a grasp"; Reduction % =
    1 - nSteps / nEffSteps (005: 1 - 1/2.3 = 57 %), timing Reduction % = 1 - t_3D / t_IG (005: 1 - 3/22 = 86 %);
    the "Average" row is the mean of the per-object reductions (41 % and 73 % in the paper).

    Our columns: infogain_nVPs = mean(len(path) - 1) and infogain_nEffSteps = mean(effective_steps) over the
    SUCCESSFUL information-gain episodes (the original wrote only successful information-gain runs,
    docs/method.md M4.6); heuristic3d_nSteps = mean steps over ALL 3D-heuristic episodes with failures as 6
    (the tester writes failures as 6 steps, 6.2-6.3); steps_reduction_pct = 100 (1 - nSteps / nEffSteps).
    infogain_time_s / heuristic3d_time_s = mean seconds per search (`search_time`: summed policy_s, or the
    total of all timers with time="total") over the same episodes as the steps; time_reduction_pct =
    100 (1 - t_3D / t_IG). Success rates and episode counts are given so the asymmetry is visible.
    """
    check_episode_table(df, ("object", "policy", "success", "steps", "effective_steps"))
    missing = [p for p in ("infogain", "heuristic3d") if not (df["policy"] == p).any()]
    if missing:
        raise ValueError(f"Table 1 needs infogain and heuristic3d episodes; the table has no {missing} rows")
    d = df[df["policy"].isin(["infogain", "heuristic3d"])].copy()
    d["_t"] = search_time(d, time)
    d["_ok"] = d["success"].astype(bool)
    rows = []
    for obj in sorted(set(d.loc[d.policy == "infogain", "object"]) & set(d.loc[d.policy == "heuristic3d", "object"])):
        ig, h3 = d[(d.object == obj) & (d.policy == "infogain")], d[(d.object == obj) & (d.policy == "heuristic3d")]
        igs = ig[ig["_ok"]]
        nvp = _viewpoints(igs).mean() if len(igs) else np.nan
        eff = igs["effective_steps"].astype(float).mean() if len(igs) else np.nan
        t_ig = igs["_t"].mean() if len(igs) else np.nan
        n3 = effective_step_count(h3).mean()
        t3 = h3["_t"].mean()
        red = 100.0 * (1.0 - n3 / eff) if eff and np.isfinite(eff) and eff > 0 else np.nan
        tred = 100.0 * (1.0 - t3 / t_ig) if t_ig and np.isfinite(t_ig) and t_ig > 0 else np.nan
        rows.append((obj, nvp, eff, n3, red, t_ig, t3, tred, ig["_ok"].mean(), h3["_ok"].mean(), len(ig), len(h3)))
    out = pd.DataFrame(rows, columns=TABLE1_COLUMNS)
    if average_row and len(out):
        avg = {c: np.nan for c in TABLE1_COLUMNS}
        avg.update(object="Average", steps_reduction_pct=out["steps_reduction_pct"].mean(),
                   time_reduction_pct=out["time_reduction_pct"].mean())
        out = pd.concat([out, pd.DataFrame([avg])], ignore_index=True)
    return out.astype({"infogain_n": "Int64", "heuristic3d_n": "Int64"})


TRIAL_COLUMNS = ("object", "pose_label", "policy", "seed", "success", "steps", "grasp_quality", "lift", "rotate",
                 "shake", "failed_stage")
TABLE2_COLUMNS = ["object", "pose_label", "policy", "n_trials", "success_pct", "avg_steps", "avg_grasp_quality",
                  "lift_pct", "rotation_pct", "shaking_pct", "most_common_failure", "failures"]


def _passed(s: pd.Series) -> pd.Series:
    """True/1 -> passed; False/0/None/NaN (stage not attempted) -> not passed."""
    def one(v) -> bool:
        if isinstance(v, (bool, np.bool_, int, np.integer)):
            return bool(v)
        if isinstance(v, (float, np.floating)):
            return bool(np.isfinite(v) and v != 0)
        if isinstance(v, str):
            return v.strip().lower() in ("true", "1", "yes", "pass", "passed")
        return False
    return s.map(one).astype(bool)


def _stage_rank(stage: str) -> int:
    return TRIAL_STAGES.index(stage) if stage in TRIAL_STAGES else len(TRIAL_STAGES)


def table2_sim(trials: pd.DataFrame) -> pd.DataFrame:
    """Table 2 in simulation, per (object, pose_label, policy), from one row per trial (an active-vision search
    followed, when it found a grasp, by a physics lift/rotate/shake trial).

    success_pct = % of trials whose search found a grasp (the paper's "Policy success percentage");
    avg_steps and avg_grasp_quality = means over those successful searches (the paper prints "–" for a policy
    with 0 % success, so its averages are over successes); lift_pct, rotation_pct, shaking_pct = % of the
    successful searches whose grasp passed that stage (a stage is only attempted after the previous passed, so
    they are non-increasing); most_common_failure = the most frequent failed_stage among them (ties: earliest
    stage), None when none failed; failures = "stage:count" list. NaN where no search succeeded."""
    check_episode_table(trials, TRIAL_COLUMNS, what="trial table")
    d = trials.copy()
    d["_ok"] = d["success"].astype(bool)
    rows = []
    for (obj, pose, pol), g in d.groupby(["object", "pose_label", "policy"], sort=True):
        ok = g[g["_ok"]]
        n_ok = len(ok)
        pct = [100.0 * _passed(ok[c]).mean() if n_ok else np.nan for c in ("lift", "rotate", "shake")]
        stages = [s for s in ok["failed_stage"] if isinstance(s, str) and s]
        counts = pd.Series(stages, dtype=object).value_counts() if stages else pd.Series(dtype=int)
        ranked = sorted(counts.index, key=lambda s, c=counts: (-c[s], _stage_rank(s), s))
        rows.append((obj, pose, pol, len(g), 100.0 * g["_ok"].mean(),
                     ok["steps"].astype(float).mean() if n_ok else np.nan,
                     ok["grasp_quality"].astype(float).mean() if n_ok else np.nan,
                     *pct, ranked[0] if ranked else None,
                     ", ".join(f"{s}:{int(counts[s])}" for s in ranked)))
    out = pd.DataFrame(rows, columns=TABLE2_COLUMNS)
    if out.empty:
        return out
    order = sorted(range(len(out)), key=lambda i: (str(out["object"].iat[i]), str(out["pose_label"].iat[i]),
                                                    policy_sort_key(out["policy"].iat[i])))
    return out.iloc[order].reset_index(drop=True)
