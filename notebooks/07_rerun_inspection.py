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
# # 07 Inspecting one episode with rerun (paper Figures 1–2, §4.2.2)
#
# The paper's Figure 1 shows how an active-vision policy explores an object, and Figure 2 the loop every
# episode runs: capture, fuse, update the unexplored region, try grasp synthesis, ask the policy for the next
# viewpoint. This notebook runs one such episode of the **3D heuristic** (§4.2.2, Algorithm 4), records it to a
# rerun `.rrd` file (per step: the camera pose, its depth image, the fused object cloud, the unexplored points and
# the camera path; at the end the gripper boxes of the grasp), and shows the recording **inside the notebook**
# with rerun's notebook viewer.
#
# Full size: the mug (025, an "easy" object in the paper) at yaw 45°; smoke size (`AVLIB_SMOKE=1`): the
# procedural Lego stack.

# %% tags=["parameters"]
from avlib.study import presets

SMOKE = presets.smoke_requested()  # AVLIB_SMOKE=1: smoke size (what the tests run)
RESULTS, FIGURES = presets.notebook_dirs()  # under $AVLIB_NB_OUT when set, else the repository
DEMO = presets.episode_demo(SMOKE)  # object, yaw, policy
DEMO

# %%
from pathlib import Path

import matplotlib.pyplot as plt
from IPython.display import Image, display

from avlib.episode.engine import run_episode, save_episode_rrd
from avlib.policies import make_policy
from avlib.sim.scene import Scene
from avlib.viz import rrd_summary

RESULTS.mkdir(parents=True, exist_ok=True)
FIGURES.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## Step 1: one episode of the 3D heuristic
#
# At each step the 3D heuristic keeps only the unexplored points that could hide a grasp: those inside a box
# along an object point's normal, as long as twice the maximum gripper width, $2 \times 8$ cm (§4.2.2). For
# each compass direction $d$ it counts the samples $V_d$ of those points that would be visible from the next
# viewpoint $\mathrm{move}(v, d)$ and moves towards the largest count,
#
# $$d^\ast = \arg\max_d |V_d| \quad \text{(diagonals preferred unless a straight move leads by} \ge 20\,\%\text{)},$$
#
# looking one step further in each direction when every count is small (docs/method.md M4.5). The episode stops
# at the first view set with a grasp, or after 5 moves.

# %%
with Scene(DEMO.object, yaw_deg=DEMO.yaw_deg) as scene:
    rec = run_episode(scene, make_policy(DEMO.policy, scene.config), seed=0)
print(f"{DEMO.object} {DEMO.policy}: success={rec.success} steps={rec.steps}")
for k, (v, st) in enumerate(zip(rec.path, rec.states)):
    print(f"  step {k}: {v}  object points {len(st.object_points)}, unexplored {len(st.unexplored_points)}")
if rec.grasp is not None:
    print(f"grasp quality {rec.grasp.quality:.1f} deg, width {100 * rec.grasp.width:.1f} cm")

# %% [markdown]
# ## Step 2: the recording
#
# `save_episode_rrd` writes one step of the `view` timeline per captured view (entities `world/camera`,
# `world/camera/image/depth`, `world/object`, `world/unexplored`, `world/camera_path`, and `world/grasp/*` for the
# gripper boxes) and reads the file back to check it is complete.

# %%
RRD = Path(save_episode_rrd(rec, str(RESULTS / "07_episode.rrd")))
summary = rrd_summary(RRD)
print(RRD, f"({RRD.stat().st_size / 1e6:.1f} MB)")
print({k: summary[k] for k in ("num_steps", "entities", "point_counts")})

# %% [markdown]
# ## Step 3: the depth images along the episode

# %%
fig, axes = plt.subplots(1, len(rec.views), figsize=(3.2 * len(rec.views), 3), squeeze=False)
for ax, v in zip(axes[0], rec.views):
    ax.imshow(v.depth, cmap="viridis")
    ax.set_title(str(v.viewpoint), fontsize=8)
    ax.axis("off")
fig.suptitle(f"depth images along the episode ({'grasp found' if rec.success else 'no grasp'})")
fig.savefig(FIGURES / "07_episode_views.png", dpi=100, bbox_inches="tight")
plt.close(fig)
display(Image(filename=str(FIGURES / "07_episode_views.png")))

# %% [markdown]
# ## Step 4: the recording in the notebook (rerun's notebook viewer)
#
# `rerun.notebook.Viewer` (from the `rerun-notebook` package, the `notebook` extra of `rerun-sdk`) is a Jupyter
# widget running the rerun web viewer in the output cell. With `RERUN_NOTEBOOK_ASSET=inline` (set below unless
# you set it yourself) its JavaScript and WebAssembly come from the installed package and are embedded in the
# notebook, so no network is needed (the default would download them from rerun's site). The cell loads the
# `.rrd` written above into a recording stream connected to the widget; scrub the `view` timeline to step
# through the episode. (Saving the notebook together with its widget state stores the embedded viewer too, about
# 23 MB; JupyterLab does not save widget state unless asked to.)
#
# **Desktop viewer**: the `rerun` command is installed with `rerun-sdk` (same version, 0.41, as the SDK that
# wrote the file). From the repository, with the venv:
#
# ```
# .venv/bin/rerun results/notebooks/07_episode.rrd
# ```
#
# (or `python -m rerun FILE.rrd`; the path of this run's file is printed below). It needs a display; on a
# headless machine copy the file to one that has.

# %% tags=["rerun-viewer"]
import os

os.environ.setdefault("RERUN_NOTEBOOK_ASSET", "inline")  # read before rerun_notebook is first imported
import rerun as rr
from rerun.notebook import Viewer

live = rr.RecordingStream("avlib_episode", recording_id=summary["recording_id"])
viewer = Viewer(recording=live, width=900, height=600)
viewer.display()
live.log_file_from_path(RRD)
live.flush()
print(f"desktop viewer:  rerun {RRD}")

# %% [markdown]
# ## Result
#
# The paper (§5.1) on the mug: "the BFS found a working grasp on the first step for every starting pose … By the
# second step, every policy has found a working grasp for every tested pose of object 025". The sentence below
# states what this episode did.

# %%
PAPER_025_MAX_STEPS = 2  # paper §5.1: every policy finds a grasp on 025 within two moves
size = "smoke-size run (AVLIB_SMOKE=1, procedural object)" if SMOKE else "full-size run"
outcome = (f"found a grasp of quality {rec.grasp.quality:.0f} deg after {rec.steps} move(s)" if rec.success
           else f"found no grasp in {rec.steps} moves")
within = rec.success and rec.steps <= PAPER_025_MAX_STEPS
if DEMO.object.startswith("025"):
    note = (f"{'within' if within else 'more than'} the paper's {PAPER_025_MAX_STEPS} moves that every policy "
            "needed at most on every pose of 025")
else:
    note = (f"{'within' if within else 'more than'} {PAPER_025_MAX_STEPS} moves (the paper's bound is for the mug "
            f"025, not for {DEMO.object})")
print(f"Result ({size}): the {DEMO.policy} episode on {DEMO.object} at yaw {DEMO.yaw_deg:g} deg {outcome}, "
      f"{note}; the recording has {summary['num_steps']} steps and is shown in the viewer above.")
