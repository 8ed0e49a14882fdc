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
# # 07 Inspecting an episode with rerun
#
# Runs one episode of the 3D heuristic policy and records it to a rerun `.rrd` file: per step the camera pose,
# its depth image, the fused object cloud, the unexplored lattice and, at the end, the gripper boxes of the grasp.
# Open the recording with the rerun viewer: `rerun FILE.rrd` (install with `pip install rerun-sdk`; the
# viewer version must match the SDK that wrote the file). Inline display (`rr.notebook_show`) needs the
# rerun notebook extension and a browser, so it is attempted but not required.

# %% tags=["parameters"]
import os
from pathlib import Path

from avlib.paths import REPO_ROOT

SMOKE = os.environ.get("AVLIB_SMOKE", "0") == "1"
OUT = Path(os.environ["AVLIB_NB_OUT"]) if os.environ.get("AVLIB_NB_OUT") else REPO_ROOT
RESULTS = OUT / "results" / "notebooks"
FIGURES = OUT / "figures" / "notebooks"
OBJECT = "lego_2x4_stack" if SMOKE else "025_mug"
POLICY = "heuristic3d"
YAW_DEG = 45.0
SHOW_INLINE = not SMOKE

# %%
import matplotlib.pyplot as plt

from avlib.episode.engine import run_episode, save_episode_rrd
from avlib.policies import make_policy
from avlib.sim.objects import available_objects
from avlib.sim.scene import Scene
from avlib.viz import rrd_summary

RESULTS.mkdir(parents=True, exist_ok=True)
FIGURES.mkdir(parents=True, exist_ok=True)
if OBJECT not in available_objects():
    print(f"{OBJECT} is not available (no YCB root?); using lego_2x4_stack")
    OBJECT = "lego_2x4_stack"
with Scene(OBJECT, yaw_deg=YAW_DEG) as scene:
    rec = run_episode(scene, make_policy(POLICY, scene.config), seed=0)
print(f"{OBJECT} {POLICY}: success={rec.success} steps={rec.steps} path={[str(v) for v in rec.path]}")
RRD = Path(save_episode_rrd(rec, str(RESULTS / "07_episode.rrd")))
print(RRD, rrd_summary(RRD))
print(f"open it with:  rerun {RRD}")

# %%
fig, axes = plt.subplots(1, len(rec.views), figsize=(3.2 * len(rec.views), 3), squeeze=False)
for ax, v in zip(axes[0], rec.views):
    ax.imshow(v.depth, cmap="viridis"); ax.set_title(str(v.viewpoint), fontsize=8); ax.axis("off")
fig.suptitle(f"depth images along the episode ({'grasp found' if rec.success else 'no grasp'})")
fig.savefig(FIGURES / "07_episode_views.png", dpi=100, bbox_inches="tight")
plt.show()

# %%
if SHOW_INLINE:
    try:
        import rerun as rr

        rr.init("avlib_episode")
        rr.log_file_from_path(str(RRD))
        rr.notebook_show()
    except Exception as exc:  # headless / no notebook extension
        print(f"inline rerun viewer not available ({type(exc).__name__}: {exc}); run: rerun {RRD}")
else:
    print(f"inline viewer skipped (smoke); run: rerun {RRD}")
