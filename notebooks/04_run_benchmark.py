# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 04 The simulation benchmark (paper §5.1, Figure 10's data)
#
# The paper's simulation study (§5.1) runs every policy on the same 100 poses of each of 12 YCB objects and
# records how many camera moves each needed to reach a view set with a grasp (at most 5; "for cases where no grasp
# was found, the step count was considered to be 6"). The policies (§4): the baselines random, brick (always NE)
# and breadth-first search (BFS, the optimum), the 2D and 3D heuristics, the information-gain heuristic after
# Arruda et al. (2016), PCA + LDA, PCA + logistic regression and deep Q-learning.
#
# This notebook runs that benchmark with `avlib.study.run_benchmark` (resumable: one parquet row per episode;
# re-running skips the stored ones) and shows each policy's average steps. Notebooks 05 and 06 compute the
# paper's classes, Figures 10–11 and Table 1 from the same table. Full size: the paper's 12 objects × 100 poses ×
# 9 policies (hours; into results/paper12); smoke size (`AVLIB_SMOKE=1`): 1 procedural object × 2 poses × BFS,
# random, 3D heuristic and information gain.

# %% tags=["parameters"]
from avlib.study import presets

SMOKE = presets.smoke_requested()  # AVLIB_SMOKE=1: smoke size (what the tests run)
RESULTS, FIGURES = presets.notebook_dirs()  # under $AVLIB_NB_OUT when set, else the repository
STUDY = presets.benchmark(SMOKE)  # objects x poses x policies, workers
BENCH_DIR = presets.benchmark_dir(SMOKE)  # the resumable result store
STUDY

# %%
import matplotlib.pyplot as plt
import pandas as pd
from IPython.display import Image, display

from avlib.config import FAILED_STEPS, MAX_MOVES
from avlib.metrics import tables
from avlib.study.runner import progress_summary, run_benchmark
from avlib.study.tasks import make_tasks

FIGURES.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## Step 1: the poses and the task grid
#
# "We applied each algorithm to the exact same 100 poses for each object": the $n$ poses of an object are split
# evenly over its stable poses; in each, first the yaw grid $\psi_{\min}, \psi_{\min} + 45^\circ, \dots$, then
# seeded random integer yaws in the pose's yaw range (docs/method.md M6.1). The poses do not depend on the
# policy, so every policy sees exactly the same scenes. A task is one (object, pose, policy).

# %%
tasks = make_tasks(STUDY.objects, STUDY.poses, STUDY.policies, seed=STUDY.seed)
print(f"{len(tasks)} tasks = {len(STUDY.objects)} objects x {STUDY.poses} poses x {len(STUDY.policies)} policies "
      f"-> {BENCH_DIR}")
pd.DataFrame([{"object": t.object, "pose_number": t.pose_number, "stable_pose": t.pose_index, "yaw_deg": t.yaw_deg}
              for t in tasks if t.policy == STUDY.policies[0]]).head(12)

# %% [markdown]
# ## Step 2: run every episode
#
# One episode (paper Figure 2; docs/method.md M4.0): render and perceive the start view, try grasp synthesis;
# while there is no grasp and fewer than 5 moves were made, ask the policy for a direction (or, for information
# gain, a viewpoint), move, fuse the new view, try again. BFS instead searches all paths level by level and
# returns the shortest. Each row records success, steps (moves made), the path and the timings.

# %%
df = run_benchmark(tasks, BENCH_DIR, executor=STUDY.executor, workers=STUDY.workers, progress=not SMOKE)
progress_summary(df, tasks)

# %% [markdown]
# ## Step 3: average steps per object and policy
#
# With $E_{o,p}$ the episodes of object $o$ and policy $p$ and a failure counted as 6 steps (paper Figure 10),
#
# $$\bar s_{o,p} = \frac{1}{|E_{o,p}|} \sum_{e \in E_{o,p}} \begin{cases} s_e & \text{if } e \text{ found a grasp}
# \\ 6 & \text{otherwise,} \end{cases}$$
#
# the number in parentheses in the legend of the paper's Figure 10 (docs/method.md M7.1).

# %%
avg = tables.average_steps(df)
piv = avg.pivot(index="object", columns="policy", values="average_steps")
piv = piv[tables.ordered_policies(piv.columns)]
ax = piv.plot.bar(figsize=(8, 4))
ax.set_ylabel(f"average steps (failure = {FAILED_STEPS})")
ax.set_title(f"benchmark: average steps per object and policy (at most {MAX_MOVES} moves)")
ax.figure.savefig(FIGURES / "04_average_steps.png", dpi=100, bbox_inches="tight")
plt.close(ax.figure)
display(Image(filename=str(FIGURES / "04_average_steps.png")))
piv.round(2)

# %% [markdown]
# ## Result
#
# The paper (§5.1) states, from its Figures 10 and 11: "overall in simulation, the 3D Heuristic performed the
# best, followed by the self-supervised learning approaches, Q-Learning and the 2D Heuristic. For half of the
# objects we tested, the 3D Heuristic performed best", and "all methods consistently outperformed random". The
# sentence below computes the same three statements from our table (mean of $\bar s_{o,p}$ over the objects;
# best = lowest average steps among the compass-move policies, ties included). Information gain is left out of
# the ranking, as in the paper's statement: it jumps between 34 fixed viewpoints, so its step count is not
# bounded by BFS and is not comparable with one 20° move; notebook 06 compares it with the 3D heuristic by
# travelled distance (Table 1).

# %%
PAPER_ORDER = ("heuristic3d", "pca_lda/pca_lr", "dqn", "heuristic2d")  # paper §5.1, best first
PAPER_H3D_BEST = (6, 12)  # "for half of the objects" (6 of the 12)
mean_steps = piv.mean().drop(["bfs", "infogain"], errors="ignore").sort_values()
others = piv.drop(columns=["bfs", "infogain"], errors="ignore")
h3d_best = int((others["heuristic3d"] <= others.min(axis=1) + 1e-9).sum()) if "heuristic3d" in others else 0
beat = [p for p in mean_steps.index if p != "random" and "random" in mean_steps and mean_steps[p] < mean_steps["random"]]
n_pol = len(mean_steps) - ("random" in mean_steps)
size = (f"smoke-size run (AVLIB_SMOKE=1: {len(STUDY.objects)} object x {STUDY.poses} poses, policies "
        f"{', '.join(STUDY.policies)})" if SMOKE else "full-size run")
print(f"Result ({size}): mean average steps, best first: "
      + ", ".join(f"{p} {v:.2f}" for p, v in mean_steps.items())
      + (f" (BFS, the optimum: {piv['bfs'].mean():.2f})" if "bfs" in piv else "")
      + f"; the paper's order is {' > '.join(PAPER_ORDER)}. The 3D heuristic is best on {h3d_best} of "
      f"{len(piv)} objects (paper: {PAPER_H3D_BEST[0]} of {PAPER_H3D_BEST[1]}); {len(beat)} of {n_pol} policies "
      "beat random on average (paper: all).")
