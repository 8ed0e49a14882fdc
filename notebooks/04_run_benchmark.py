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
# # 04 Run the benchmark
#
# Runs the simulation benchmark of section 5.1: every policy on every (object, stable pose, yaw) task, up to 5
# moves per episode. Full size: the paper's 12 YCB objects x 100 poses x 9 policies (resumable, hours); smoke
# size: one procedural object x 2 poses x 4 policies (BFS, random, 3D heuristic, information gain; the minimum
# that notebooks 05 and 06 need for the classes, Figures 10/11 and Table 1). Shows success and average steps.

# %% tags=["parameters"]
import os
from pathlib import Path

from avlib.paths import REPO_ROOT

SMOKE = os.environ.get("AVLIB_SMOKE", "0") == "1"
OUT = Path(os.environ["AVLIB_NB_OUT"]) if os.environ.get("AVLIB_NB_OUT") else REPO_ROOT
RESULTS = OUT / "results" / "notebooks"
FIGURES = OUT / "figures" / "notebooks"
from avlib.sim.objects import PAPER12

BENCH_DIR = (RESULTS / "bench_smoke") if SMOKE else (REPO_ROOT / "results" / "paper12")
BENCH_OBJECTS = ["lego_2x4_stack"] if SMOKE else list(PAPER12)
BENCH_POSES = 2 if SMOKE else 100
BENCH_POLICIES = (["bfs", "random", "heuristic3d", "infogain"] if SMOKE else
                  ["bfs", "random", "brick", "heuristic2d", "heuristic3d", "infogain", "pca_lda", "pca_lr", "dqn"])
WORKERS = 1 if SMOKE else 2

# %%
import matplotlib.pyplot as plt

from avlib.metrics import tables
from avlib.study.runner import progress_summary, run_benchmark
from avlib.study.tasks import make_tasks

FIGURES.mkdir(parents=True, exist_ok=True)
tasks = make_tasks(BENCH_OBJECTS, BENCH_POSES, BENCH_POLICIES, seed=0)
print(f"{len(tasks)} tasks -> {BENCH_DIR}")
df = run_benchmark(tasks, BENCH_DIR, executor="serial" if WORKERS == 1 else "process", workers=WORKERS,
                   progress=not SMOKE)
progress_summary(df, tasks)

# %%
avg = tables.average_steps(df)
avg

# %%
piv = avg.pivot(index="object", columns="policy", values="average_steps")
piv = piv[tables.ordered_policies(piv.columns)]
ax = piv.plot.bar(figsize=(8, 4))
ax.set_ylabel("average steps (failure = 6)"); ax.set_title("benchmark: average steps per object and policy")
ax.figure.savefig(FIGURES / "04_average_steps.png", dpi=100, bbox_inches="tight")
plt.show()
