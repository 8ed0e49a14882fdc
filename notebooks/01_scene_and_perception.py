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
# # 01 Scene and perception
#
# Builds one simulated scene (an object on the table), captures a few viewpoints on the viewsphere, and shows
# the depth image of the first view and the fused object cloud with the unexplored (occluded) lattice.
# The capture is saved as a rerun `.rrd` recording (open it with `rerun FILE.rrd`).

# %% tags=["parameters"]
import os
from pathlib import Path

from avlib.paths import REPO_ROOT

SMOKE = os.environ.get("AVLIB_SMOKE", "0") == "1"
OUT = Path(os.environ["AVLIB_NB_OUT"]) if os.environ.get("AVLIB_NB_OUT") else REPO_ROOT
RESULTS = OUT / "results" / "notebooks"
FIGURES = OUT / "figures" / "notebooks"
OBJECT = "lego_2x4_stack" if SMOKE else "006_mustard_bottle"
YAW_DEG = 30.0
VIEWS = [(180.0, 25.7), (225.0, 25.7)] if SMOKE else [(180.0, 25.7), (225.0, 25.7), (135.0, 51.4), (90.0, 51.4)]

# %%
import matplotlib.pyplot as plt
import numpy as np

from avlib.geometry import Viewpoint
from avlib.perception.capture import capture, save_rrd
from avlib.sim.objects import available_objects
from avlib.sim.scene import Scene
from avlib.viz import rrd_summary

RESULTS.mkdir(parents=True, exist_ok=True)
FIGURES.mkdir(parents=True, exist_ok=True)
if OBJECT not in available_objects():
    print(f"{OBJECT} is not available (no YCB root?); using lego_2x4_stack")
    OBJECT = "lego_2x4_stack"

# %%
with Scene(OBJECT, yaw_deg=YAW_DEG) as scene:
    cap = capture(scene, [Viewpoint(a, p) for a, p in VIEWS])
for k, st in enumerate(cap.states):
    print(f"after view {k} {cap.views[k].viewpoint}: {len(st.object_points)} object points, "
          f"{len(st.unexplored_points)} unexplored points ({cap.view_times_s[k]:.2f} s)")

# %%
fig, ax = plt.subplots(figsize=(6, 4.5))
im = ax.imshow(cap.views[0].depth, cmap="viridis")
fig.colorbar(im, ax=ax, label="depth (m)")
ax.set_title(f"{OBJECT}: depth at {cap.views[0].viewpoint}")
fig.savefig(FIGURES / "01_depth.png", dpi=100, bbox_inches="tight")
plt.show()

# %%
st = cap.state
obj = st.object_points
une = st.unexplored_points
une = une[np.random.default_rng(0).permutation(len(une))[:3000]]
fig = plt.figure(figsize=(7, 6))
ax = fig.add_subplot(projection="3d")
ax.scatter(*une.T, s=1, c="tab:gray", alpha=0.2, label=f"unexplored (sample of {len(st.unexplored_points)})")
ax.scatter(*obj.T, s=2, c="tab:red", label=f"object ({len(obj)})")
ax.set_xlabel("x (m)"); ax.set_ylabel("y (m)"); ax.set_zlabel("z (m)")
ax.legend(loc="upper left")
ax.set_title(f"fused cloud after {len(cap.views)} views")
fig.savefig(FIGURES / "01_cloud.png", dpi=100, bbox_inches="tight")
plt.show()

# %%
rrd = save_rrd(cap, RESULTS / "01_capture.rrd")
print(rrd, rrd_summary(rrd))
