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
# # 03 Fitting the learned policies (paper §4.3, Figure 7)
#
# The paper's three data-driven policies all read the same 52-long HAF state vector (paper §4.3;
# docs/method.md M4.7) and output one of the eight compass directions:
#
# * **PCA + LDA** and **PCA + logistic regression** (§4.3.1, Figure 7A), fitted on the self-supervised table of
#   notebook 02: "we first applied PCA to each state vector to further compress it to 26 components";
# * **deep Q-learning** (§4.3.2, Figure 7B), trained in simulation on the six objects of Figure 6, "taking
#   roughly 1,300 simulated episodes to reach convergence".
#
# This notebook fits the two PCA pipelines (at 26 components, as in the paper, and at 85 % explained variance,
# the original code's setting) and reports their held-out accuracy, then shows the DQN learning curve. It reads
# the committed training table in results/models/ssl (read-only); only if that is missing does it generate a
# smoke-size table of its own, so it never depends on notebook 02 having run. Full size writes the fitted
# models to the models folder that the pca_lda / pca_lr policies load; smoke size (`AVLIB_SMOKE=1`) writes them to
# a notebook folder and also trains a DQN for three short episodes to show the training loop runs.

# %% tags=["parameters"]
from avlib.study import presets

SMOKE = presets.smoke_requested()  # AVLIB_SMOKE=1: smoke size (what the tests run)
RESULTS, FIGURES = presets.notebook_dirs()  # under $AVLIB_NB_OUT when set, else the repository
TRAIN = presets.training(SMOKE)  # smoke: the data to generate if there is no committed table; DQN episodes
MODEL_DIR = presets.ssl_dir(SMOKE)  # where the fitted models go (full: the folder the policies read)
COMMITTED_SSL = presets.committed("models/ssl")  # the committed training table and models
COMMITTED_DQN = presets.committed("models/dqn")  # the committed DQN and its learning curve
TRAIN

# %%
import json

import pandas as pd
from IPython.display import Image, display

from avlib.learning import dqn, fitting
from avlib.learning import selfsup as ssl

RESULTS.mkdir(parents=True, exist_ok=True)
FIGURES.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## Step 1: the training table
#
# One row per home pose: the HAF vector $x \in \mathbb{R}^{52}$ (columns s00–s51) and the label
# $y \in \{0, \dots, 7\}$, the first direction of the shortest path to a grasp found (notebook 02).

# %%
DATA = COMMITTED_SSL / ssl.DATA_FILE
if not DATA.is_file():
    if not SMOKE:
        raise FileNotFoundError(f"no training table at {DATA}: run notebook 02 (or `python -m avlib train ssl`)")
    print(f"no committed table at {DATA}: generating a smoke-size one")
    ssl.generate(TRAIN.poses, MODEL_DIR, objects=TRAIN.objects, workers=TRAIN.workers, progress=False)
    DATA = MODEL_DIR / ssl.DATA_FILE
df = ssl.load_data(DATA)
print(f"{len(df)} rows from {df[['object', 'pose_number']].drop_duplicates().shape[0]} poses of "
      f"{sorted(df['object'].unique())} ({DATA})")

# %% [markdown]
# ## Step 2: PCA + LDA and PCA + logistic regression
#
# Both pipelines standardise the vector, project it on its first $k$ principal components, and classify:
#
# $$z = \frac{x - \mu}{\sigma}, \qquad u = W_k^\top z \in \mathbb{R}^k, \qquad
# \hat y_{\mathrm{LDA}} = \arg\max_c \big(u^\top \Sigma^{-1} m_c - \tfrac12 m_c^\top \Sigma^{-1} m_c
# + \log \pi_c\big), \qquad \hat y_{\mathrm{LR}} = \arg\max_c\ w_c^\top u + b_c,$$
#
# with $m_c$ the class means and $\Sigma$ the shared covariance in PCA space (LDA), and one one-vs-rest logistic
# regression per direction (LR). $k = 26$ is the paper's choice; $k_{85}$ is the smallest $k$ keeping 85 % of
# the variance. Accuracy is measured on a held-out 20 % of the **poses** (all rows of a pose on the same side),
# next to the accuracy of always predicting the most frequent training label ("majority").

# %%
rows = []
for n in (26, 0.85):
    for kind in ("pca_lda", "pca_lr"):
        _, m = fitting.train(df, kind, n_components=n)
        rows.append({"kind": kind, "n_components": n,
                     **{k: v for k, v in m.items() if not isinstance(v, (dict, list))}})
acc = pd.DataFrame(rows)
acc.to_csv(RESULTS / "03_ssl_accuracy.csv", index=False)
acc

# %% [markdown]
# ## Step 3: save the models the policies use
#
# The saved models are fitted on all rows with 26 components, as in the paper (`fitting.train_all`:
# pca_lda.joblib and pca_lr.joblib with their .json metadata). At smoke size they go to a notebook folder, so
# the committed models are not touched.

# %%
if len(df) >= 30:  # a smoke-size table of its own (one pose) is too small to fit eight classes
    meta = fitting.train_all(MODEL_DIR, n_components=26, data=DATA)
    print({k: v["model_file"] for k, v in meta.items()}, "->", MODEL_DIR)
else:
    print(f"only {len(df)} rows: models not saved")

# %% [markdown]
# ## Step 4: the deep Q-network
#
# The Q-network maps the HAF vector to eight action values, $52 \to 128 \to 128 \to 128 \to 128 \to 8$ with ReLU.
# Each environment step (reward $+5$ when the move yields a grasp, $-1$ otherwise; at most 5 moves) is stored in a
# replay buffer, and each learning step fits a batch of 64 stored transitions to
#
# $$y = r + \gamma\, \max_{a'} Q(s', a')\,(1 - \mathrm{done}), \qquad \gamma = 0.9,$$
#
# while actions are $\varepsilon$-greedy with $\varepsilon$ decaying from 1 by a factor 0.996 per learning step
# (docs/method.md M4.9). Below: the committed learning curve (1300 episodes on the six training objects;
# retrain it with `python -m avlib train dqn --episodes 1300`, about 12 minutes).

# %%
curve_csv = COMMITTED_DQN / "learning_curve.csv"
curve = pd.read_csv(curve_csv) if curve_csv.is_file() else None
if curve is None:
    print(f"no committed curve at {curve_csv}")
else:
    dqn.plot_curve(dqn.read_curve(curve_csv), FIGURES / "03_dqn_curve.png")
    print(f"committed DQN curve: {len(curve)} episodes, objects {sorted(curve['object'].unique())}")
    display(Image(filename=str(FIGURES / "03_dqn_curve.png")))

# %% [markdown]
# ## Step 5 (smoke size only): a few DQN episodes
#
# At smoke size the training loop itself runs for `TRAIN.dqn_episodes` episodes of at most
# `TRAIN.dqn_max_moves` moves on `TRAIN.dqn_objects`, written to a notebook folder (the committed model is not
# touched). At full size this step is skipped: the committed model above is the 1300-episode training.

# %%
if SMOKE:
    from avlib.learning.gym_env import ActiveVisionEnv

    env = ActiveVisionEnv(objects=list(TRAIN.dqn_objects), max_moves=TRAIN.dqn_max_moves)
    agent, smoke_rows = dqn.train_dqn(env, episodes=TRAIN.dqn_episodes, out_dir=RESULTS / "dqn_smoke", plot=False,
                                      log=None)
    dqn.plot_curve(smoke_rows, FIGURES / "03_dqn_smoke_curve.png", window=1)
    display(Image(filename=str(FIGURES / "03_dqn_smoke_curve.png")))
    display(pd.DataFrame(smoke_rows)[["episode", "return", "steps", "epsilon", "success"]])

# %% [markdown]
# ## Result
#
# The paper compresses the state to 26 PCA components and reports that the DQN took about 1300 episodes to
# converge; it reports no classification accuracy. The sentence below states ours.

# %%
PAPER_COMPONENTS = 26  # paper §4.3.1
PAPER_DQN_EPISODES = 1300  # paper §4.3.2, "roughly 1,300 simulated episodes to reach convergence"
a26 = acc[acc["n_components"] == 26].set_index("kind")
k85 = acc.loc[acc["n_components"] == 0.85, "n_components_fitted"].max()
size = "smoke-size run (AVLIB_SMOKE=1)" if SMOKE else "full-size run"
if "held_out_accuracy" in a26:
    fit_msg = (f"held-out accuracy at {PAPER_COMPONENTS} components (the paper's) is "
               f"{a26.loc['pca_lda', 'held_out_accuracy']:.2f} for PCA+LDA and "
               f"{a26.loc['pca_lr', 'held_out_accuracy']:.2f} for PCA+LR, against "
               f"{a26.loc['pca_lda', 'held_out_majority_accuracy']:.2f} for always predicting the majority label")
else:
    fit_msg = f"too few poses ({len(df)} rows) for a held-out accuracy"
dqn_msg = ""
if curve is not None:
    last = curve.tail(100)
    dqn_msg = (f"; the committed DQN was trained for {len(curve)} episodes (paper: about {PAPER_DQN_EPISODES}) "
               f"and found a grasp in {100 * last['success'].mean():.0f} % of its last {len(last)} training episodes")
    meta_file = COMMITTED_DQN / "dqn.json"
    if meta_file.is_file():
        dqn_msg += f" ({json.loads(meta_file.read_text()).get('wall_time_s', float('nan')):.0f} s of training)"
print(f"Result ({size}): on {len(df)} rows, {fit_msg}; keeping 85 % of the variance needs {int(k85)} components"
      f"{dqn_msg}.")
