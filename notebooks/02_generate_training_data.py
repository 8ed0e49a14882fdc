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
# # 02 Self-supervised training data (paper §4.3.1, Figure 6)
#
# The two self-supervised policies (PCA + LDA and PCA + logistic regression, notebook 03) learn to map a state
# vector to the compass direction that leads to a grasp soonest. The paper collects that data in simulation
# (§4.3.1): "For a given start pose, each compass direction (North, North-East, East, etc ...) was explored for a
# grasp. If none were found, a further exploration of four random steps from each compass direction was
# performed three times. The shortest working path was saved, along with the state vector of each camera view
# in the path. This was repeated for 1,000 random initial poses each for the 10 × 8 × 4 and 20 × 6 × 5 prisms".
#
# This notebook runs avlib's version of that procedure, `avlib.learning.selfsup.generate` (docs/method.md M5),
# on the paper's two training prisms. Full size: 1000 poses per prism (hours; resumable: it continues the
# committed store in results/models/ssl); smoke size (`AVLIB_SMOKE=1`): one pose of the 6 × 6 × 6 prism (a
# training object of Figure 6, used at smoke size because it is the fastest).

# %% tags=["parameters"]
from avlib.study import presets

SMOKE = presets.smoke_requested()  # AVLIB_SMOKE=1: smoke size (what the tests run)
RESULTS, FIGURES = presets.notebook_dirs()  # under $AVLIB_NB_OUT when set, else the repository
TRAIN = presets.training(SMOKE)  # objects and poses of the data generation
SSL_DIR = presets.ssl_dir(SMOKE)  # smoke: a notebook folder; full: the models folder the policies read
TRAIN

# %%
import matplotlib.pyplot as plt
import pandas as pd
from IPython.display import Image, display

from avlib.config import paper
from avlib.geometry import DIRECTIONS, Viewpoint, is_valid, move
from avlib.learning import selfsup as ssl

FIGURES.mkdir(parents=True, exist_ok=True)
CFG = paper()
print(f"objects {TRAIN.objects}, {TRAIN.poses} pose(s) each -> {SSL_DIR}")

# %% [markdown]
# ## Step 1: the random initial poses
#
# Pose number $i$ of object $o$ is a stable pose of $o$ and an integer yaw in that pose's range, drawn from a
# random generator seeded with $(\text{seed}, \mathrm{crc32}(o), i)$, so pose $i$ is the same however many poses
# are generated (which is what makes the generation resumable and extendable).

# %%
poses = pd.DataFrame([{"object": o, "pose_number": i, "stable_pose": p, "yaw_deg": y}
                      for o in TRAIN.objects for i in range(min(TRAIN.poses, 5))
                      for p, y in [ssl.random_pose(o, i)]])
poses

# %% [markdown]
# ## Step 2: the home poses (the "D2" tree)
#
# The paper explores from "a given start pose". avlib, like the original code, explores from 17 **home poses**
# around the common start viewpoint $v_0$ (azimuth 180°, polar 180/7°): node 0 is $v_0$, nodes 1–8 are one step
# in direction $d = 0..7$ (N … NW), nodes 9–16 a second step in the same direction,
#
# $$h_0 = v_0, \qquad h_{1+d} = \mathrm{move}(v_0, d), \qquad h_{9+d} = \mathrm{move}(h_{1+d}, d).$$
#
# The state at a home pose is the fusion of the views along its path from $v_0$. A home pose whose state already
# has a grasp is dropped, with its descendants (there is nothing to learn there), and so is one behind an
# invalid move. The cell lists the 17 viewpoints.

# %%
vs = CFG.viewsphere
v0 = Viewpoint(*vs.start)
home = [("0", "start", v0)]
for d, name in enumerate(DIRECTIONS):
    home.append((str(1 + d), name, move(v0, d, vs.step_deg)))
for d, name in enumerate(DIRECTIONS):
    home.append((str(9 + d), f"{name}, {name}", move(home[1 + d][2], d, vs.step_deg)))
pd.DataFrame([{"node": n, "path": p, "viewpoint": str(v), "valid": is_valid(v, vs)} for n, p, v in home])

# %% [markdown]
# ## Step 3: the shortest path to a grasp from each home pose, and the training rows
#
# For each home pose $h$ (deepest first), `generate_pose` looks for a short path to a view set with a grasp:
#
# 1. **one step in each of the 8 directions**, in a seeded random order, stopping at the first direction whose
#    view gives a grasp;
# 2. if none does, **random walks**: 3 rounds, from each one-step child, of up to 4 moves each chosen uniformly
#    among the valid directions, stopping at a grasp; once a path is found the walk budget shrinks so that a walk
#    can only beat the best path so far;
# 3. a child home pose's own solution, one step longer, is a candidate too.
#
# The **shortest path wins** (ties: the higher grasp quality). This is a randomised search, not an exhaustive
# breadth-first search: the path is the shortest *found*, which may be longer than the optimum. If its length is
# 1–5 moves, the home pose gives one training row:
#
# $$x_h = \mathrm{HAF}(\text{state at } h \text{, seen from } h) \in \mathbb{R}^{2n^2+2} = \mathbb{R}^{52}\ (n = 5),
# \qquad y_h = \text{first direction of the path} \in \{0, \dots, 7\},$$
#
# with the path length and grasp quality kept alongside (the HAF vector, paper §4.3: the object and unexplored
# height maps on a 5 × 5 grid plus the camera's azimuth and polar angle). Every viewpoint is rendered once per
# pose and grasp synthesis is memoised by the set of views. The generation is a resumable benchmark run of the
# pseudo-policy "ssl" into `SSL_DIR/gen`; `SSL_DIR/data.parquet` is the flat table.

# %%
df = ssl.generate(TRAIN.poses, SSL_DIR, objects=TRAIN.objects, workers=TRAIN.workers, progress=not SMOKE)
stats = ssl.generation_stats(SSL_DIR / ssl.GEN_DIR)
print(f"{len(df)} training rows from {df[['object', 'pose_number']].drop_duplicates().shape[0]} pose(s) "
      f"-> {SSL_DIR / ssl.DATA_FILE}")
print(stats)
df[["object", "pose_number", "home_node", "home_depth", "label", "steps", "quality", "path_dirs"]].head(10)

# %% [markdown]
# ## Step 4: labels and path lengths
#
# Left: how often each direction is the first move of the shortest path found (the classes the policies learn);
# right: the path lengths. With the committed data (below) the labels are far from uniform, which is why
# notebook 03 reports the majority-class accuracy next to the models' accuracy.

# %%
counts = df["label"].value_counts().reindex(range(len(DIRECTIONS)), fill_value=0)
counts.index = list(DIRECTIONS)
steps = df["steps"].value_counts().reindex(range(1, 6), fill_value=0)
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.5))
counts.plot.bar(ax=ax1, color="tab:blue")
ax1.set_ylabel("rows")
ax1.set_title("label: first direction of the shortest path found")
steps.plot.bar(ax=ax2, color="tab:green")
ax2.set_xlabel("moves")
ax2.set_title("length of the shortest path found")
fig.suptitle(f"{len(df)} rows from {', '.join(TRAIN.objects)} ({'smoke' if SMOKE else 'full'} size)", y=1.03)
fig.savefig(FIGURES / "02_labels.png", dpi=100, bbox_inches="tight")
plt.close(fig)
display(Image(filename=str(FIGURES / "02_labels.png")))

# %% [markdown]
# ## Step 5: the committed training table
#
# The committed models in results/models/ssl were fitted on the table generated there (read-only here).

# %%
committed_data = presets.committed("models/ssl") / ssl.DATA_FILE
committed = ssl.load_data(committed_data) if committed_data.is_file() else None
if committed is None:
    print(f"no committed table at {committed_data}")
else:
    per_object = committed.groupby("object")["pose_number"].nunique()
    print(f"{committed_data}: {len(committed)} rows from poses per object {per_object.to_dict()}")
    print("labels:", dict(zip(DIRECTIONS, committed["label"].value_counts().reindex(range(8), fill_value=0))))

# %% [markdown]
# ## Result
#
# The paper generated data from 1000 random initial poses for each of its two training prisms (10 × 8 × 4 and
# 20 × 6 × 5 cm) and does not report how many rows that gave; the sentence below states ours.

# %%
PAPER_POSES_PER_PRISM = 1000  # paper §4.3.1
PAPER_PRISMS = ("prism_10x8x4", "prism_20x6x5")  # paper §4.3.1 and Figure 6
n_poses = df[["object", "pose_number"]].drop_duplicates().shape[0]
size = "smoke-size run (AVLIB_SMOKE=1)" if SMOKE else "full-size run"
msg = (f"Result ({size}): {len(df)} training rows from {n_poses} pose(s) of {', '.join(TRAIN.objects)} "
       f"({len(df) / max(n_poses, 1):.1f} rows per pose, {stats['errors']} failed poses); the paper used "
       f"{PAPER_POSES_PER_PRISM} poses of each of {', '.join(PAPER_PRISMS)}")
if committed is not None:
    per_object = committed.groupby("object")["pose_number"].nunique()
    msg += (f"; the committed table has {len(committed)} rows from "
            + ", ".join(f"{n} poses of {o}" for o, n in per_object.items())
            + f" ({100 * per_object.sum() / (PAPER_POSES_PER_PRISM * len(PAPER_PRISMS)):.0f} % of the paper's "
            "pose count)")
print(msg + ".")
