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
# # 03 Fit the learned policies
#
# Fits the two self-supervised policies of the paper, PCA + LDA and PCA + logistic regression, with PCA kept at
# 26 components and at 85 % explained variance, and reports both (held-out accuracy is by pose). Then shows the
# DQN learning curve: the committed one from results/models/dqn/learning_curve.csv, and in smoke mode also a few
# DQN episodes on a short environment (one procedural object, 2 moves) to show the training loop runs.

# %% tags=["parameters"]
import os
from pathlib import Path

from avlib.paths import REPO_ROOT

SMOKE = os.environ.get("AVLIB_SMOKE", "0") == "1"
OUT = Path(os.environ["AVLIB_NB_OUT"]) if os.environ.get("AVLIB_NB_OUT") else REPO_ROOT
RESULTS = OUT / "results" / "notebooks"
FIGURES = OUT / "figures" / "notebooks"
COMMITTED_DATA = REPO_ROOT / "results" / "models" / "ssl" / "data.parquet"
SMOKE_DATA = RESULTS / "ssl" / "data.parquet"  # written by notebook 02 in smoke mode
# read-only in smoke mode: the committed table if present, else notebook 02's smoke table
DATA = COMMITTED_DATA if (COMMITTED_DATA.exists() or not SMOKE) else SMOKE_DATA
MODEL_DIR = (RESULTS / "models" / "ssl") if SMOKE else (REPO_ROOT / "results" / "models" / "ssl")
DQN_CURVE = REPO_ROOT / "results" / "models" / "dqn" / "learning_curve.csv"
DQN_SMOKE_EPISODES = 3 if SMOKE else 0

# %%
import pandas as pd

from avlib.learning import dqn, fitting
from avlib.learning import selfsup as ssl

FIGURES.mkdir(parents=True, exist_ok=True)
df = ssl.load_data(DATA)
print(f"{len(df)} states from {DATA}")
rows = []
for n in (26, 0.85):
    for kind in ("pca_lda", "pca_lr"):
        _, m = fitting.train(df, kind, n_components=n)
        rows.append({"kind": kind, "n_components": n, **{k: v for k, v in m.items() if not isinstance(v, (dict, list))}})
acc = pd.DataFrame(rows)
acc

# %%
# the saved models (used by the pca_lda / pca_lr policies) are fitted with 26 components, as in the paper
if not SMOKE or len(df) >= 30:
    MODEL_DIR.mkdir(parents=True, exist_ok=True)
    meta = fitting.train_all(MODEL_DIR, n_components=26, data=DATA)
    print({k: v["model_file"] for k, v in meta.items()}, "->", MODEL_DIR)
RESULTS.mkdir(parents=True, exist_ok=True)
acc.to_csv(RESULTS / "03_ssl_accuracy.csv", index=False)

# %%
if DQN_CURVE.exists():
    curve = dqn.read_curve(DQN_CURVE)
    print(f"committed DQN curve: {len(curve)} episodes")
    dqn.plot_curve(curve, FIGURES / "03_dqn_curve.png")
else:
    print(f"no committed curve at {DQN_CURVE}")

# %%
if DQN_SMOKE_EPISODES:
    from avlib.learning.gym_env import ActiveVisionEnv

    env = ActiveVisionEnv(objects=["prism_6x6x6"], max_moves=2)
    agent, rows = dqn.train_dqn(env, episodes=DQN_SMOKE_EPISODES, out_dir=RESULTS / "dqn_smoke", plot=False,
                                log=None)
    dqn.plot_curve(rows, FIGURES / "03_dqn_smoke_curve.png", window=1)
    print(pd.DataFrame(rows)[["episode", "return", "steps", "epsilon"]])

# %%
from IPython.display import Image, display

for p in ("03_dqn_curve.png", "03_dqn_smoke_curve.png"):
    if (FIGURES / p).exists():
        display(Image(filename=str(FIGURES / p)))
