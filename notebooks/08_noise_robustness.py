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
# # 08 Robustness under depth noise (beyond the paper)
#
# The paper's simulation study is noise-free (§4.2); its real-robot trials (Table 2) are not. This notebook asks
# what breaks first when the depth camera is imperfect: it runs BFS, brick, the 3D heuristic and the best learned
# policy on the same poses at growing Gaussian depth noise, each level on top of the Dex-Net-style
# (multiplicative gamma + correlated Gaussian field) and grazing-angle (dropped pixels at oblique surfaces)
# models at their defaults, plus a noise-free reference (docs/method.md M7.6).
#
# A level of s mm is a Gaussian of s mm at the viewsphere radius (0.40 m); as in the original code its size is
# proportional to depth and it is clipped at one standard deviation. Full size: 4 benchmark objects (two hard,
# two medium) x 25 poses x 4 policies x 6 levels; smoke size (`AVLIB_SMOKE=1`): the procedural Lego stack x 1
# pose x 3 policies at 0 and 3 mm. Every level is its own resumable result store.

# %% tags=["parameters"]
from avlib.study import presets

SMOKE = presets.smoke_requested()  # AVLIB_SMOKE=1: smoke size (what the tests run)
RESULTS, FIGURES = presets.notebook_dirs()  # under $AVLIB_NB_OUT when set, else the repository
NOISE = presets.noise_study(SMOKE)  # the grid (objects x poses x policies) and the Gaussian levels in mm
NOISE_DIR = presets.noise_dir(SMOKE)  # one result store per level: NOISE_DIR/none, NOISE_DIR/sigma_2mm, ...
NOISE

# %%
from IPython.display import Image, Markdown, display

from avlib.metrics.robustness import breaking_points, noise_markdown, noise_summary, robustness_figure
from avlib.study.robustness import check_against_truth, run_robustness

FIGURES.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## Step 1: the episodes at every noise level
#
# The same poses and episode seeds at every level; the noise of a view is seeded by (noise seed, object yaw,
# viewpoint), so a rerun reproduces every image and only the episodes not yet stored are run.

# %%
S = NOISE.study
df = run_robustness(S.objects, S.poses, S.policies, NOISE_DIR, levels=NOISE.levels_mm, seed=S.seed,
                    workers=S.workers, progress=not SMOKE)
print(f"{len(df)} episodes: {df['noise'].nunique()} levels x {df['policy'].nunique()} policies x "
      f"{df['object'].nunique()} object(s) x {S.poses} pose(s)")

# %% [markdown]
# ## Step 2: are the grasps real?
#
# Under noise the synthesiser may accept a grasp whose finger or palm box cuts through the real object. The
# simulation knows the true mesh: each found grasp is checked against 20 000 samples of its surface (tolerance:
# half a voxel's diagonal, 6.5 mm; avlib.grasp.truth).

# %%
df = check_against_truth(df, progress=not SMOKE)
df[["noise", "key", "success", "steps", "grasp_collides"]].to_parquet(NOISE_DIR / "truth.parquet", index=False)
print(f"{int(df['grasp_collides'].sum())} of {int(df['grasp_collides'].notna().sum())} found grasps cut the true "
      "surface")

# %% [markdown]
# ## Step 3: average steps and success per level
#
# Average steps count a failure (no grasp within 5 moves) as 6, as in Figure 10; the cell is
# "average steps (success %, share of the found grasps that cut the true surface)"; also written to
# `NOISE_DIR/summary.csv` and `summary.md` (the per-episode truth check: `NOISE_DIR/truth.parquet`).

# %%
summary = noise_summary(df)
summary.to_csv(NOISE_DIR / "summary.csv", index=False)
(NOISE_DIR / "summary.md").write_text(noise_markdown(summary))
display(Markdown(noise_markdown(summary)))

# %% [markdown]
# ## Step 4: the figure
#
# One panel per policy with its success curves at every level (dashed black: noise-free), and the average
# steps of every policy against the Gaussian level.

# %%
robustness_figure(df, FIGURES / "08_noise.png")
display(Image(filename=str(FIGURES / "08_noise.png")))

# %% [markdown]
# ## Step 5: what breaks first
#
# For each policy, the lowest level at which its average steps rise by more than 0.25 over the noise-free
# reference, or its success rate drops by more than 5 points.

# %%
bp = breaking_points(summary)
bp

# %% [markdown]
# ## Result

# %%
size = (f"smoke-size run (AVLIB_SMOKE=1: {len(S.objects)} object x {S.poses} pose(s), levels "
        f"{', '.join(f'{s:g}' for s in NOISE.levels_mm)} mm)" if SMOKE else "full-size run")
parts = []
for r in bp.itertuples():
    if r.breaks_at_mm == r.breaks_at_mm:  # not NaN
        parts.append(f"{r.policy} from {r.clean_steps:.2f} steps noise-free to {r.steps_there:.2f} at "
                     f"{r.breaks_at_mm:g} mm")
    else:
        parts.append(f"{r.policy} holds ({r.clean_steps:.2f} steps noise-free)")
print(f"Result ({size}): " + "; ".join(parts) + ". The paper's simulation is noise-free, so it has no number "
      "to compare with.")
