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
# # 05 Difficulty classes, Figure 10 and Figure 11 (paper §5.1)
#
# From the benchmark table (notebook 04) the paper draws three results (§5.1):
#
# * **Figure 10**: for each object, the fraction of poses in which each policy has found a grasp after
#   0, 1, …, 5 moves;
# * the **difficulty classes**: an object is easy, medium or hard according to how often a random walk does as
#   well as the optimum (BFS) after two moves; the paper's 12 objects come out as easy 005, 024, 025; medium
#   013, 021, 035, 055; hard 003, 006, 008, 010, 072-a;
# * **Figure 11**: per class, each policy's success fraction relative to BFS after 1 and 3 moves.
#
# This notebook needs no earlier notebook: it runs the same benchmark as notebook 04 into the same folder
# (`presets.benchmark_dir`), which is resumable, so it returns at once when notebook 04 already ran it and
# otherwise runs the episodes itself (smoke size: seconds; full size: hours). Full size: 12 YCB objects × 100
# poses × 9 policies; smoke size (`AVLIB_SMOKE=1`): 1 procedural object × 2 poses × 4 policies.

# %% tags=["parameters"]
from avlib.study import presets

SMOKE = presets.smoke_requested()  # AVLIB_SMOKE=1: smoke size (what the tests run)
RESULTS, FIGURES = presets.notebook_dirs()  # under $AVLIB_NB_OUT when set, else the repository
STUDY = presets.benchmark(SMOKE)  # objects x poses x policies, workers (the study of notebook 04)
BENCH_DIR = presets.benchmark_dir(SMOKE)  # the resumable result store shared with notebooks 04 and 06
STUDY

# %%
from IPython.display import Image, display

from avlib.metrics import figures, tables
from avlib.study.runner import run_benchmark
from avlib.study.tasks import make_tasks

FIGURES.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## Step 1: the benchmark table
#
# One row per episode (object, pose, policy, success, steps, path, timings). Resumable: only the episodes not
# yet stored in `BENCH_DIR` are run.

# %%
tasks = make_tasks(STUDY.objects, STUDY.poses, STUDY.policies, seed=STUDY.seed)
df = run_benchmark(tasks, BENCH_DIR, executor=STUDY.executor, workers=STUDY.workers, progress=not SMOKE)
print(f"{len(df)} episodes in {BENCH_DIR}: objects {sorted(df['object'].unique())}, "
      f"policies {tables.ordered_policies(df['policy'].unique())}")

# %% [markdown]
# ## Step 2: Figure 10, success after each step
#
# For object $o$, policy $p$ and step $k$, with $E_{o,p}$ the episodes of $(o, p)$ and $s_e$ the moves episode
# $e$ made,
#
# $$F_{o,p}(k) = \frac{|\{e \in E_{o,p} : e \text{ found a grasp and } s_e \le k\}|}{|E_{o,p}|},
# \qquad k = 0, \dots, 5.$$
#
# One panel per object; the legend gives each policy's average steps with failures counted as 6.

# %%
figures.figure10(df, FIGURES / "05_fig10.png")
display(Image(filename=str(FIGURES / "05_fig10.png")))

# %% [markdown]
# ## Step 3: the difficulty classes
#
# "Objects with random to BFS ratio at Step 2 ≤ 0.40 are considered hard, objects between 0.41 and 0.80 as
# medium, and objects with a ratio > 0.80 as easy" (§5.1):
#
# $$\rho_o = \frac{F_{o,\mathrm{random}}(2)}{F_{o,\mathrm{BFS}}(2)}, \qquad
# \text{class}(o) = \begin{cases} \text{hard} & \rho_o \le 0.40 \\ \text{medium} & 0.40 < \rho_o \le 0.80 \\
# \text{easy} & \rho_o > 0.80 \end{cases}$$
#
# (the paper's gap between 0.40 and 0.41 is read as medium; $\rho_o$ is undefined when BFS solved no pose by
# step 2). The table puts the paper's class next to ours.

# %%
classes = tables.difficulty_classes(df)
figures.table_figure(classes, "Difficulty classes (computed vs paper)", FIGURES / "05_classes.png")
display(Image(filename=str(FIGURES / "05_classes.png")))
classes

# %% [markdown]
# ## Step 4: Figure 11, policy / BFS ratios per class
#
# For each object the ratio of a policy's success fraction to the optimum's at step $k$, averaged over the
# objects $o$ of a class $c$ ("if … BFS … 40 poses … and a policy … 10 poses … the ratio would be 0.25"):
#
# $$r_{o,p,k} = \frac{F_{o,p}(k)}{F_{o,\mathrm{BFS}}(k)}, \qquad R_{c,p,k} = \operatorname{mean}_{o \in c}\, r_{o,p,k},
# \qquad k \in \{1, 3\}.$$
#
# The classes are the computed ones of step 3 (docs/method.md M7.2).

# %%
ratios = tables.policy_bfs_ratios(df)
if ratios.empty:  # no object with a computed class: fall back to the paper's classes
    ratios = tables.policy_bfs_ratios(df, classes="paper")
figures.figure11(ratios, FIGURES / "05_fig11.png")
display(Image(filename=str(FIGURES / "05_fig11.png")))
ratios

# %% [markdown]
# ## Result
#
# The paper's classes are the list above (`avlib.metrics.tables.PAPER_CLASSES`), and from Figure 11 it concludes
# that "Easy and Medium category objects come very close to optimal performance around step 3" and that the toy
# airplane (072-a) has "the lowest random to BFS ratio at step 5". The sentence below checks these against our
# table.

# %%
with_paper = classes[classes["paper_class"].notna()]
agree = int((with_paper["class"] == with_paper["paper_class"]).sum())
size = (f"smoke-size run (AVLIB_SMOKE=1: {len(STUDY.objects)} object x {STUDY.poses} poses)" if SMOKE
        else "full-size run")
cls_msg = ", ".join(f"{o} {c}" for o, c in zip(classes["object"], classes["class"]))
if len(with_paper):
    cls_msg += f"; this agrees with the paper's class for {agree} of {len(with_paper)} objects"
else:
    cls_msg += "; none of these objects is one of the paper's 12, so there is no paper class to compare"
r3 = ratios[(ratios["step"] == 3) & ratios["class"].isin(["easy", "medium"]) & (ratios["policy"] != "random")]
r3 = r3.dropna(subset=["ratio"])
near = (f"at step 3 the mean policy/BFS ratio of the non-random policies over the easy and medium objects is "
        f"{r3['ratio'].mean():.2f} (lowest: {r3.loc[r3['ratio'].idxmin(), 'policy']} {r3['ratio'].min():.2f}; "
        "paper: 'very close to optimal')" if len(r3)
        else "there is no easy or medium object, so the paper's step-3 statement cannot be checked")
r5 = tables.fraction_at(df, 5).unstack("policy")
lowest = ""
if {"random", "bfs"} <= set(r5.columns) and (r5["bfs"] > 0).any():
    rho5 = (r5["random"] / r5["bfs"]).dropna()
    lowest = (f"; the lowest random/BFS ratio at step 5 is {rho5.idxmin()}'s ({rho5.min():.2f}; paper: "
              "072-a_toy_airplane)")
print(f"Result ({size}): classes {cls_msg}; {near}{lowest}.")
