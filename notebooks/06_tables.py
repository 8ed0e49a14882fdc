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
# # 06 Table 1 and Table 2 (simulation)
#
# **Table 1**: information gain vs the 3D heuristic (viewpoints, effective steps, search time), from the
# benchmark of notebook 04.
#
# **Table 2 here is a SIMULATED analogue of the Bekiroglu et al. (2020) real-robot grasping protocol used in the
# paper, not that protocol.** Each trial is an active-vision search with grazing-angle depth noise at a seeded
# random yaw, followed (when a grasp was found) by a pybullet physics trial of a free-floating Panda hand: lift,
# rotate, shake. No real robot, camera or object is involved, so the numbers are not comparable one-to-one with
# the paper's Table 2. Full: the paper's real-robot objects (the 008 pudding box in two poses; see
# avlib.study.table2), 3D heuristic and DQN, 3 trials each; smoke: one procedural object, one trial.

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
TABLE2_DIR = (RESULTS / "table2_smoke") if SMOKE else (REPO_ROOT / "results" / "table2")
TABLE2_OBJECTS = ["lego_2x4_stack"] if SMOKE else None  # None = avlib.study.table2.TABLE2_OBJECTS
TABLE2_POLICIES = ("heuristic3d",) if SMOKE else ("heuristic3d", "dqn")
TABLE2_TRIALS = 1 if SMOKE else 3

# %%
from avlib.metrics import figures, tables
from avlib.study.runner import run_benchmark
from avlib.study.store import load_results
from avlib.study.table2 import run_table2
from avlib.study.tasks import make_tasks

FIGURES.mkdir(parents=True, exist_ok=True)
if SMOKE:  # resumable: returns at once when notebook 04 already ran these tasks
    df = run_benchmark(make_tasks(BENCH_OBJECTS, BENCH_POSES, BENCH_POLICIES, seed=0), BENCH_DIR, progress=False)
else:
    df = load_results(BENCH_DIR)
t1 = tables.table1(df)
figures.table_figure(t1, "Table 1 (simulation): information gain vs 3D heuristic", FIGURES / "06_table1.png")
t1

# %%
trials = run_table2(TABLE2_OBJECTS, policies=TABLE2_POLICIES, trials=TABLE2_TRIALS, seed=0, noise=("grazing",),
                    out=TABLE2_DIR)
trials

# %%
t2 = tables.table2_sim(trials)
figures.table_figure(t2, "Table 2 (SIMULATED analogue of the real-robot protocol)", FIGURES / "06_table2.png")
t2

# %% [markdown]
# The trial table is in TABLE2_DIR/trials.parquet; `python -m avlib report DIR` includes Table 2 for any
# results folder holding such a file.
