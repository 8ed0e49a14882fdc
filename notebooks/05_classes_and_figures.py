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
# # 05 Difficulty classes, Figure 10 and Figure 11
#
# From the benchmark table of notebook 04 (smoke: its small run, re-run here if missing; full: results/paper12):
# the easy / medium / hard class of each object (random policy vs BFS at step 2) next to the paper's class,
# Figure 10 (fraction of poses solved after each move) and Figure 11 (policy / BFS ratio per class at steps 1, 3).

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
from IPython.display import Image, display

from avlib.metrics import figures, tables
from avlib.study.runner import run_benchmark
from avlib.study.store import load_results
from avlib.study.tasks import make_tasks

FIGURES.mkdir(parents=True, exist_ok=True)
if SMOKE:  # resumable: returns at once when notebook 04 already ran these tasks
    df = run_benchmark(make_tasks(BENCH_OBJECTS, BENCH_POSES, BENCH_POLICIES, seed=0), BENCH_DIR, progress=False)
else:
    df = load_results(BENCH_DIR)
print(f"{len(df)} episodes, objects {sorted(df['object'].unique())}, policies {tables.ordered_policies(df['policy'].unique())}")

# %%
classes = tables.difficulty_classes(df)
figures.table_figure(classes, "Difficulty classes (computed vs paper)", FIGURES / "05_classes.png")
classes

# %%
figures.figure10(df, FIGURES / "05_fig10.png")
display(Image(filename=str(FIGURES / "05_fig10.png")))

# %%
ratios = tables.policy_bfs_ratios(df)
if ratios.empty:  # no object with a computed class: fall back to the paper's classes
    ratios = tables.policy_bfs_ratios(df, classes="paper")
figures.figure11(ratios, FIGURES / "05_fig11.png")
display(Image(filename=str(FIGURES / "05_fig11.png")))
ratios
