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
# # 01 Scene and perception (paper §3.1–§3.3, Figure 3)
#
# This notebook walks through the part of the pipeline of Natarajan, Brown & Calli (2021) that every policy
# shares (paper Figure 2): the camera moves on a **viewsphere** around the object (§3.1, Figure 3A); each depth
# image is turned into a point cloud, the table is segmented away and the object points are **fused** with the
# earlier views; a lattice of points around the object holds the **unexplored (occluded) region** (§3.2,
# Figure 3B); and **grasp synthesis** (§3.3) looks for a collision-free parallel-jaw grasp in what has been seen
# so far.
#
# Full size: the mustard bottle (006, a "hard" object in the paper) from four viewpoints; smoke size
# (`AVLIB_SMOKE=1`): the procedural Lego stack from two. The exact rules are in `docs/method.md` M1–M3.

# %% tags=["parameters"]
from avlib.study import presets

SMOKE = presets.smoke_requested()  # AVLIB_SMOKE=1: smoke size (what the tests run)
RESULTS, FIGURES = presets.notebook_dirs()  # under $AVLIB_NB_OUT when set, else the repository
DEMO = presets.capture_demo(SMOKE)  # object, yaw and the viewpoints to capture
DEMO

# %%
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, display

from avlib.config import paper
from avlib.geometry import DIRECTIONS, Viewpoint, is_valid, move
from avlib.grasp.synthesis import synthesize
from avlib.perception.capture import capture, save_rrd
from avlib.sim.scene import Scene
from avlib.viz import rrd_summary

RESULTS.mkdir(parents=True, exist_ok=True)
FIGURES.mkdir(parents=True, exist_ok=True)
CFG = paper()
print(f"object {DEMO.object}, yaw {DEMO.yaw_deg} deg, {len(DEMO.views)} viewpoints; outputs in {RESULTS}")

# %% [markdown]
# ## Step 1: the viewsphere and the eight compass moves (§3.1)
#
# A viewpoint is an azimuth $\varphi$ and a polar angle $\theta$ on a sphere of radius $v_r$ centred on the
# table top $c$; the camera always looks at $c$:
#
# $$p(\varphi, \theta) = c + v_r\,(\sin\theta\cos\varphi,\ \sin\theta\sin\varphi,\ \cos\theta).$$
#
# A policy moves the camera one step of $v_s$ along one of $v_d = 8$ compass directions (N, NE, …, NW): a
# rotation of $p$ about $c$ by $v_s$ (docs/method.md M1.3). Viewpoints with $\theta > 85^\circ$ are invalid
# (below the table). The cell prints our settings and the eight neighbours of the common start viewpoint.

# %%
vs = CFG.viewsphere
start = Viewpoint(*vs.start)
print(f"v_r = {vs.radius} m, v_s = {vs.step_deg} deg, v_d = {len(DIRECTIONS)}, centre c = {vs.centre}, "
      f"start = {start}")
for d, name in enumerate(DIRECTIONS):
    nb = move(start, d, vs.step_deg)
    print(f"  {name:>2}: {nb}  valid={is_valid(nb, vs)}")

# %% [markdown]
# ## Step 2: capture, segment and fuse the views; update the unexplored region (§3.2)
#
# For each viewpoint the simulated depth camera (640×480, $f_x = f_y = 554.25$) renders a z-depth image $D$.
# It is back-projected to points, the table plane is fitted and removed (the points 5 mm to 30 cm above it are
# the object), and the object points are down-sampled on a 7.5 mm voxel grid and fused with the earlier views
# (each voxel's centroid, docs/method.md M2.4–M2.5).
#
# The first view also lays a regular 7.5 mm lattice of points around the object: the unexplored region. Each
# view removes the lattice points it can see. As in the paper (equations 1–2), a lattice point
# $X = (x_0, y_0, z_0)^T$ in camera coordinates is projected with the intrinsic matrix $K$,
#
# $$X_p = K X / z_0, \qquad K = \begin{pmatrix} f_x & 0 & pp_x \\ 0 & f_y & pp_y \\ 0 & 0 & 1 \end{pmatrix},$$
#
# and stays **unexplored** (occluded) iff the measured depth in front of it is smaller:
# $0.10 < D(X_p) \le 0.99\, z_0$ (docs/method.md M2.7). The unexplored set only shrinks as views are added.

# %%
with Scene(DEMO.object, yaw_deg=DEMO.yaw_deg) as scene:
    cap = capture(scene, [Viewpoint(a, p) for a, p in DEMO.views])
lattice_size = int(np.prod(cap.states[0].lattice.shape))
print(f"unexplored lattice: {lattice_size} points laid by the first view")
for k, st in enumerate(cap.states):
    print(f"after view {k} {cap.views[k].viewpoint}: {len(st.object_points)} object points, "
          f"{len(st.unexplored_points)} unexplored points ({cap.view_times_s[k]:.2f} s)")

# %% [markdown]
# ## Step 3: the depth image of the first view
#
# Metric z-depth (distance along the optical axis); pixels without a return are blank.

# %%
fig, ax = plt.subplots(figsize=(6, 4.5))
im = ax.imshow(cap.views[0].depth, cmap="viridis")
fig.colorbar(im, ax=ax, label="depth (m)")
ax.set_title(f"{DEMO.object}: depth at {cap.views[0].viewpoint}")
fig.savefig(FIGURES / "01_depth.png", dpi=100, bbox_inches="tight")
plt.close(fig)
display(Image(filename=str(FIGURES / "01_depth.png")))

# %% [markdown]
# ## Step 4: the fused object cloud and the unexplored region (cf. paper Figure 3B)
#
# Red: the fused object points after all views; grey: a sample of the lattice points that are still unexplored
# (the region behind and under the object that no view has seen yet).

# %%
st = cap.state
obj = st.object_points
une = st.unexplored_points
une = une[np.random.default_rng(0).permutation(len(une))[:3000]]
fig = plt.figure(figsize=(7, 6))
ax = fig.add_subplot(projection="3d")
ax.scatter(*une.T, s=1, c="tab:gray", alpha=0.2, label=f"unexplored (sample of {len(st.unexplored_points)})")
ax.scatter(*obj.T, s=2, c="tab:red", label=f"object ({len(obj)})")
ax.set_xlabel("x (m)")
ax.set_ylabel("y (m)")
ax.set_zlabel("z (m)")
ax.legend(loc="upper left")
ax.set_title(f"fused cloud after {len(cap.views)} views")
fig.savefig(FIGURES / "01_cloud.png", dpi=100, bbox_inches="tight")
plt.close(fig)
display(Image(filename=str(FIGURES / "01_cloud.png")))

# %% [markdown]
# ## Step 5: grasp synthesis on what has been seen (§3.3)
#
# Pairs of object points are grasp candidates when the gripper fits (width ≤ 8 cm), the surface around each
# contact is flat enough (contact-patch area and curvature tests) and the grasp quality of paper equation 3,
#
# $$GQ = 180^\circ - \Big(\min\big(\angle(\overrightarrow{C_1C_2}, \vec n_1), \angle(\overrightarrow{C_2C_1}, \vec n_1)\big)
#        + \min\big(\angle(\overrightarrow{C_1C_2}, \vec n_2), \angle(\overrightarrow{C_2C_1}, \vec n_2)\big)\Big),$$
#
# is at least $150^\circ$. Candidates are sorted by Algorithm 2 and the first one whose gripper (in one of eight
# orientations) collides neither with the table nor with the **unexplored** points is the grasp: unexplored
# space might hide part of the object. We try it after each number of views.

# %%
grasps = [synthesize(s) for s in cap.states]
for k, g in enumerate(grasps):
    print(f"after view {k}: " + ("no grasp" if g is None else
                                 f"grasp, quality {g.quality:.1f} deg, width {100 * g.width:.1f} cm"))

# %% [markdown]
# ## Step 6: a rerun recording of the capture
#
# One time step per view: camera pose, depth image, fused object cloud and unexplored points. Open it in the
# desktop viewer with `rerun FILE.rrd` (the `rerun` command comes with `rerun-sdk`); notebook 07 shows a
# recording inside the notebook.

# %%
rrd = save_rrd(cap, RESULTS / "01_capture.rrd")
summary = rrd_summary(rrd)
print(rrd, {k: summary[k] for k in ("num_steps", "entities")})
print(f"open it with:  rerun {rrd}")

# %% [markdown]
# ## Result
#
# The sentence below is computed from the capture above. The paper gives no point counts for this stage (its
# Figure 3B shows the unexplored region of the drill qualitatively); what can be compared is the workspace,
# $v_r = 0.4$ m, $v_s = 20^\circ$, $v_d = 8$.

# %%
PAPER_WORKSPACE = (0.4, 20.0, 8)  # paper §3.1: v_r (m), v_s (deg), v_d
ours = (vs.radius, vs.step_deg, len(DIRECTIONS))
n0, n1 = len(cap.states[0].unexplored_points), len(cap.state.unexplored_points)
first = next((k for k, g in enumerate(grasps) if g is not None), None)
size = "smoke-size run (AVLIB_SMOKE=1, procedural object)" if SMOKE else "full-size run"
found = (f"a grasp of quality {grasps[first].quality:.0f} deg (>= 150) was found after {first + 1} view(s)"
         if first is not None else "no grasp was found yet")
print(f"Result ({size}): after {len(cap.views)} views of {DEMO.object} the fused object cloud holds "
      f"{len(cap.state.object_points)} points; of the {lattice_size}-point lattice the first view left {n0} "
      f"unexplored and the later views explored {n0 - n1} more ({100 * (n0 - n1) / n0:.1f} %); {found}. "
      f"Workspace: v_r = {ours[0]} m, v_s = {ours[1]:g} deg, v_d = {ours[2]}, "
      f"{'the same as' if ours == PAPER_WORKSPACE else 'different from'} the paper's "
      f"(§3.1: {PAPER_WORKSPACE[0]} m, {PAPER_WORKSPACE[1]:g} deg, {PAPER_WORKSPACE[2]}).")
