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
# # 06 Table 1 and Table 2 (paper §5.2 and §5.3)
#
# **Table 1** (§5.2) compares the information-gain heuristic, our version of Arruda et al. (2016), with the 3D
# heuristic: how far the camera travels and how long the search takes. The paper finds "an average of 41 %
# reduction in camera movement" and "a 73 % reduction in processing time" with the 3D heuristic.
#
# **Table 2** (§5.3) comes from a real robot following the Bekiroglu et al. (2020) grasping protocol. **Table 2
# here is a SIMULATED analogue of that protocol, not the protocol.** Each trial is an active-vision search with
# grazing-angle depth noise (the sim-to-real effect the paper describes) at a seeded random yaw, followed, when a
# grasp was found, by a pybullet physics trial of a free-floating Panda hand: lift, rotate, shake. No real
# robot, camera or object is involved, so the numbers are not comparable one-to-one with the paper's.
#
# Table 1 uses the benchmark of notebook 04, which this notebook runs itself into the same resumable folder (it
# returns at once when notebook 04 already ran it). Full size: the paper's 12 objects × 100 poses, then the
# Table 2 objects (the 008 pudding box in two poses, 006, 025, 005, 057, 035 and two procedural Lego objects
# standing in for the paper's custom ones) × 3D heuristic and DQN × 3 trials; smoke size (`AVLIB_SMOKE=1`): one
# procedural object × 2 poses, and one Table 2 trial of the 3D heuristic.

# %% tags=["parameters"]
from avlib.study import presets

SMOKE = presets.smoke_requested()  # AVLIB_SMOKE=1: smoke size (what the tests run)
RESULTS, FIGURES = presets.notebook_dirs()  # under $AVLIB_NB_OUT when set, else the repository
STUDY = presets.benchmark(SMOKE)  # the benchmark of notebook 04 (Table 1 needs infogain and heuristic3d)
BENCH_DIR = presets.benchmark_dir(SMOKE)  # its resumable result store
TABLE2 = presets.table2(SMOKE)  # objects (None = all Table 2 objects), policies, trials
TABLE2_DIR = presets.table2_dir(SMOKE)  # where trials.parquet goes
STUDY, TABLE2

# %%
from IPython.display import Image, display

from avlib.metrics import figures, tables
from avlib.study.runner import run_benchmark
from avlib.study.table2 import TRIALS_FILE, run_table2
from avlib.study.tasks import make_tasks

FIGURES.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## Step 1: the benchmark table
#
# Resumable: only the episodes not yet stored in `BENCH_DIR` are run.

# %%
tasks = make_tasks(STUDY.objects, STUDY.poses, STUDY.policies, seed=STUDY.seed)
df = run_benchmark(tasks, BENCH_DIR, executor=STUDY.executor, workers=STUDY.workers, progress=not SMOKE)
print(f"{len(df)} episodes in {BENCH_DIR}")

# %% [markdown]
# ## Step 2: Table 1, information gain versus the 3D heuristic
#
# Information gain jumps between 34 fixed viewpoints, so its camera movement is converted into 3D-heuristic
# steps: the chord length travelled divided by one 20° step on the 0.40 m sphere,
#
# $$n_{\mathrm{EffSteps}} = \frac{1}{|S_{\mathrm{IG}}|}\sum_{e \in S_{\mathrm{IG}}} \sum_i
# \frac{\lVert C(v_{i+1}) - C(v_i)\rVert}{v_r \cdot 20^\circ} \quad (0.1396\ \text{m per step}),$$
#
# over the successful information-gain episodes $S_{\mathrm{IG}}$; $n_{\mathrm{VPs}}$ is their mean number of
# viewpoints after the start and $n_{\mathrm{Steps}}$ the 3D heuristic's average steps (failures = 6). The
# reductions, as in the paper's Table 1 (e.g. 005: $1 - 1/2.3 = 57\,\%$ and $1 - 3/22 = 86\,\%$), are
#
# $$\text{movement reduction} = 1 - \frac{n_{\mathrm{Steps}}}{n_{\mathrm{EffSteps}}}, \qquad
# \text{time reduction} = 1 - \frac{t_{\mathrm{3D}}}{t_{\mathrm{IG}}},$$
#
# with $t$ the mean policy time per search; the "Average" row is the mean of the per-object reductions
# (docs/method.md M7.3).

# %%
t1 = tables.table1(df)
figures.table_figure(t1, "Table 1 (simulation): information gain vs 3D heuristic", FIGURES / "06_table1.png")
display(Image(filename=str(FIGURES / "06_table1.png")))
t1

# %% [markdown]
# ## Step 3: Table 2 trials (simulated analogue)
#
# For each Table 2 object and policy, `TABLE2.trials` seeded trials: a yaw drawn from the stable pose's range,
# depth noise that drops pixels seen at grazing angles (70°–90°, docs/method.md M2.3), an active-vision episode,
# and, when it found a grasp, the physics trial of the Panda hand (close, lift, rotate, shake). One row per
# trial goes to `TABLE2_DIR/trials.parquet`.

# %%
trials = run_table2(TABLE2.objects, policies=TABLE2.policies, trials=TABLE2.trials, seed=0, noise=("grazing",),
                    out=TABLE2_DIR, progress=not SMOKE)
print(f"{len(trials)} trials -> {TABLE2_DIR / TRIALS_FILE}")
trials

# %% [markdown]
# ## Step 4: Table 2 (SIMULATED analogue of the real-robot protocol)
#
# Per (object, pose, policy): the search success percentage (the paper's "policy success percentage"), the
# average steps and grasp quality over the successful searches, and the percentage of those grasps that passed
# the lift, rotation and shaking stages (each stage runs only after the previous one passed). The
# Bekiroglu scores C1–C5 of the paper are not computed.

# %%
t2 = tables.table2_sim(trials)
figures.table_figure(t2, "Table 2 (SIMULATED analogue of the real-robot protocol)", FIGURES / "06_table2.png")
display(Image(filename=str(FIGURES / "06_table2.png")))
t2

# %% [markdown]
# ## Result
#
# The paper's numbers, from its Table 1 (reduction % in camera movement and in time, per object and on average)
# and Table 2 (real robot, policy success percentage per object and pose; our procedural Lego objects stand in
# for its two custom Lego objects). The sentence below computes ours.

# %%
PAPER_T1_AVERAGE = (41, 73)  # paper Table 1 "Average": movement and time reduction %
PAPER_T1 = {"005": (57, 86), "006": (33, 71), "008": (43, 81), "010": (39, 75), "013": (13, 56),
            "024": (66, 79), "025": (57, 82), "035": (24, 65), "072-a": (36, 63)}  # paper Table 1, per object
PAPER_T2_SUCCESS = {  # paper Table 2, policy success percentage: (3D heuristic, Q-learning)
    "008 pose 1": (100, 67), "008 pose 2": (100, 100), "006": (100, 100), "025": (100, 100), "005": (100, 0),
    "057": (100, 100), "035": (100, 100), "lego 2x4 stack": (100, 0), "lego L assembly": (100, 0)}
size = (f"smoke-size run (AVLIB_SMOKE=1: {len(STUDY.objects)} object x {STUDY.poses} poses, "
        f"{len(trials)} Table 2 trial(s))" if SMOKE else "full-size run")
avg_row = t1[t1["object"] == "Average"]
per_obj = t1[t1["object"] != "Average"]
if len(avg_row):
    mv, tm = float(avg_row["steps_reduction_pct"].iloc[0]), float(avg_row["time_reduction_pct"].iloc[0])
    def less(r: float) -> str:
        return f"{r:.0f} % less" if r >= 0 else f"{-r:.0f} % more"

    t1_msg = (f"Table 1: with the 3D heuristic the camera moves {less(mv)} and the search takes {less(tm)} time "
              f"than with information gain, on average over {len(per_obj)} object(s) (paper: "
              f"{PAPER_T1_AVERAGE[0]} % and {PAPER_T1_AVERAGE[1]} % less)")
    both = per_obj.assign(key=per_obj["object"].str.split("_", n=1).str[0])
    both = both[both["key"].isin(PAPER_T1)]
    if len(both):
        pm = sum(PAPER_T1[k][0] for k in both["key"]) / len(both)
        pt = sum(PAPER_T1[k][1] for k in both["key"]) / len(both)
        t1_msg += (f"; on the {len(both)} object(s) also in the paper's Table 1 the reductions are "
                   f"{both['steps_reduction_pct'].mean():.0f} % and {both['time_reduction_pct'].mean():.0f} % "
                   f"against the paper's {pm:.0f} % and {pt:.0f} % on the same objects")
    else:
        t1_msg += "; none of our objects is in the paper's Table 1"
else:
    t1_msg = "Table 1: no object has both information-gain and 3D-heuristic episodes"
col = {"heuristic3d": 0, "dqn": 1}
t2_parts = []
for pol, g in t2.groupby("policy", sort=False):
    paper = [PAPER_T2_SUCCESS[lab][col[pol]] for lab in g["pose_label"] if lab in PAPER_T2_SUCCESS and pol in col]
    part = f"{pol} found a grasp in {g['success_pct'].mean():.0f} % of the searches over {len(g)} object pose(s)"
    if paper:
        part += f" (paper, real robot, same object poses: {sum(paper) / len(paper):.0f} %)"
    ok = g["lift_pct"].notna()
    if ok.any():
        part += f", and {g.loc[ok, 'shaking_pct'].mean():.0f} % of its grasps survived lift, rotation and shaking"
    t2_parts.append(part)
print(f"Result ({size}): {t1_msg}. Table 2 (simulated analogue, not comparable one-to-one): "
      + "; ".join(t2_parts) + ".")
