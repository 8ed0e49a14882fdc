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
# # 02 Generate the self-supervised training data
#
# Runs the SSL data generation of the paper (section 4.3): for each training-prism pose, a breadth-first search
# over viewpoints labels every visited state with the direction of the shortest path to a grasp. Full size: 1000
# poses per prism (hours; resumable); smoke size: one pose of one prism. Shows the label counts per direction.

# %% tags=["parameters"]
import os
from pathlib import Path

from avlib.paths import REPO_ROOT

SMOKE = os.environ.get("AVLIB_SMOKE", "0") == "1"
OUT = Path(os.environ["AVLIB_NB_OUT"]) if os.environ.get("AVLIB_NB_OUT") else REPO_ROOT
RESULTS = OUT / "results" / "notebooks"
FIGURES = OUT / "figures" / "notebooks"
SSL_DIR = (RESULTS / "ssl") if SMOKE else (REPO_ROOT / "results" / "models" / "ssl")
N_POSES = 1 if SMOKE else 1000
OBJECTS = ("prism_6x6x6",) if SMOKE else ("prism_6x6x6", "prism_10x8x4", "prism_20x6x5")
WORKERS = 1 if SMOKE else 2

# %%
import matplotlib.pyplot as plt

from avlib.geometry import DIRECTIONS
from avlib.learning import selfsup as ssl

FIGURES.mkdir(parents=True, exist_ok=True)
df = ssl.generate(N_POSES, SSL_DIR, objects=OBJECTS, workers=WORKERS, progress=not SMOKE)
print(f"{len(df)} labelled states from {df[['object', 'pose_number']].drop_duplicates().shape[0]} poses "
      f"-> {SSL_DIR / ssl.DATA_FILE}")
print(ssl.generation_stats(SSL_DIR / ssl.GEN_DIR))

# %%
counts = df["label"].value_counts().reindex(range(len(DIRECTIONS)), fill_value=0)
counts.index = [DIRECTIONS[i] for i in counts.index]
print(counts.to_string())
fig, ax = plt.subplots(figsize=(6, 3.5))
counts.plot.bar(ax=ax, color="tab:blue")
ax.set_ylabel("states"); ax.set_title("SSL labels (direction towards the nearest grasp)")
fig.savefig(FIGURES / "02_labels.png", dpi=100, bbox_inches="tight")
plt.show()
