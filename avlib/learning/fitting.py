"""Fitting the self-supervised PCA+LDA / PCA+LR policies (docs/method.md M4.8) on the table that
avlib.learning.selfsup generates: StandardScaler -> PCA(n_components) -> LinearDiscriminantAnalysis() / one-vs-rest
LogisticRegression(solver='liblinear'). n_components 26 (paper) or a float in (0, 1) = variance kept (the
original code: 0.85). Held-out accuracy is measured on poses held out by pose (GroupShuffleSplit).
Models are written to the ssl model folder (avlib.policies.models) as <kind>.joblib + <kind>.json.

Beyond the paper: the multi-label variants pca_lda_multi / pca_lr_multi are the same pipelines fitted on every
direction known to reach a grasp within the remaining moves (`expand_multilabel`), and every model is also scored
by `direction_metrics`: the share of held-out states whose predicted direction is one of those (good_rate), which
is what matters to an episode (several directions often work; the single label picks one of them).
"""
from __future__ import annotations

import datetime as _dt
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from avlib.config import MAX_MOVES
from avlib.files import atomic_write, file_sha256
from avlib.learning.selfsup import (
    DATA_FILE,
    GEN_DIR,
    KNOWN_COLUMNS,
    PARAMS_FILE,
    STATE_COLUMNS,
    SSLError,
    load_data,
)
from avlib.paths import REPO_ROOT
from avlib.policies.models import SSL_ALL_KINDS, SSL_MULTI_KINDS, SSL_TRAIN_HINT, ssl_model_dir
from avlib.study.store import code_commit

if TYPE_CHECKING:
    import pandas as pd
    from sklearn.pipeline import Pipeline


def parse_components(value: str | float | int) -> int | float:
    """26 -> 26 (components), 0.85 -> 0.85 (variance fraction)."""
    v = float(value)
    if v >= 1 and v == int(v):
        return int(v)
    if 0 < v < 1:
        return v
    raise ValueError(f"n_components must be an integer >= 1 or a variance fraction in (0, 1), got {value!r}")


def make_pipeline(kind: str, n_components: int | float = 26, seed: int = 0) -> Pipeline:
    """StandardScaler -> PCA(n_components) -> LDA() (pca_lda) or one-vs-rest liblinear LR (pca_lr)."""
    from sklearn.decomposition import PCA
    from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
    from sklearn.linear_model import LogisticRegression
    from sklearn.multiclass import OneVsRestClassifier
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler

    base = kind.removesuffix("_multi")  # a multi-label variant is the same pipeline fitted on expanded rows
    if kind not in SSL_ALL_KINDS:
        raise ValueError(f"unknown model kind {kind!r}: {', '.join(SSL_ALL_KINDS)}")
    if base == "pca_lda":
        clf = LinearDiscriminantAnalysis()
    else:  # liblinear is binary only in sklearn >= 1.7: one-vs-rest made explicit
        clf = OneVsRestClassifier(LogisticRegression(solver="liblinear"))
    return Pipeline([("scale", StandardScaler()), ("pca", PCA(n_components=n_components, random_state=seed)),
                     ("clf", clf)])


def _xy(df) -> tuple[np.ndarray, np.ndarray]:
    return df[list(STATE_COLUMNS)].to_numpy(float), df["label"].to_numpy(int)


def fit(kind: str, X: np.ndarray, y: np.ndarray, n_components: int | float = 26, seed: int = 0) -> Pipeline:
    """Fit a pipeline; an integer n_components is capped at min(rows, features) (small data sets)."""
    X, y = np.asarray(X, float), np.asarray(y, int)
    if len(np.unique(y)) < 2:
        raise SSLError(f"training needs at least two direction labels; the data has {np.unique(y).tolist()} "
                       f"({len(y)} rows): generate more poses (`{SSL_TRAIN_HINT}`)")
    nc = parse_components(n_components)
    if isinstance(nc, int):
        nc = min(nc, X.shape[0], X.shape[1])
    return make_pipeline(kind, nc, seed).fit(X, y)


def has_known(df) -> bool:
    """True when the table records the directions known to work (data generated with known_steps)."""
    return all(c in df.columns for c in KNOWN_COLUMNS) and bool((df[list(KNOWN_COLUMNS)].to_numpy() >= 0).all())


def good_directions(df, max_moves: int = MAX_MOVES) -> np.ndarray:
    """(rows, 8) bool: direction d is known to reach a grasp within the moves an episode has left at the home
    pose (0 < known_d <= max_moves - home_depth). Rows of data without known_steps: the label alone."""
    if not has_known(df):
        out = np.zeros((len(df), 8), bool)
        out[np.arange(len(df)), df["label"].to_numpy(int)] = True
        return out
    k = df[list(KNOWN_COLUMNS)].to_numpy(int)
    left = (max_moves - df["home_depth"].to_numpy(int))[:, None]
    return (k > 0) & (k <= left)


def expand_multilabel(df) -> "pd.DataFrame":
    """The training rows of the multi-label variants: one copy of a row per direction known to work within the
    remaining moves (good_directions), labelled with it; a row with none keeps its own label."""
    good = good_directions(df)
    good[np.arange(len(df)), df["label"].to_numpy(int)] |= ~good.any(axis=1)
    r, d = np.nonzero(good)
    out = df.iloc[r].copy()
    out["label"] = d
    return out.reset_index(drop=True)


def direction_metrics(pred: np.ndarray, df) -> dict[str, float]:
    """How often the predicted directions are ones known to work within the remaining moves (`good_rate`), next
    to the same share for the stored labels (`label_good_rate`) and for the best possible choice
    (`any_good_rate`: some direction is known to work). Empty without known_steps in the data."""
    if not has_known(df) or len(df) == 0:
        return {}
    good = good_directions(df)
    idx = np.arange(len(df))
    return {"good_rate": float(good[idx, np.asarray(pred, int)].mean()),
            "label_good_rate": float(good[idx, df["label"].to_numpy(int)].mean()),
            "any_good_rate": float(good.any(axis=1).mean())}


def _groups(df) -> np.ndarray:
    return (df["object"].astype(str) + "|" + df["pose_number"].astype(str)).to_numpy()


def train(df: pd.DataFrame, kind: str, n_components: int | float = 26, seed: int = 0, held_out: float = 0.2
          ) -> tuple[Pipeline, dict]:
    """Fit `kind` on the whole table; metrics: accuracy on a pose-grouped held-out split (model fitted on the
    rest) and training accuracy of the final model. Returns (pipeline, metrics)."""
    from sklearn.model_selection import GroupShuffleSplit

    X, y = _xy(df)
    groups = _groups(df)
    multi = kind in SSL_MULTI_KINDS

    def rows_for(part):  # the rows a kind is fitted on
        return expand_multilabel(part) if multi else part

    m: dict[str, Any] = {}
    if held_out > 0 and len(np.unique(groups)) >= 5:
        tr, te = next(GroupShuffleSplit(n_splits=1, test_size=held_out, random_state=seed).split(X, y, groups))
        if len(np.unique(y[tr])) >= 2:
            part = fit(kind, *_xy(rows_for(df.iloc[tr])), n_components, seed)
            pred = part.predict(X[te])
            m.update(held_out_accuracy=float((pred == y[te]).mean()),
                     held_out_train_accuracy=float((part.predict(X[tr]) == y[tr]).mean()),
                     held_out_rows=int(len(te)), held_out_poses=int(len(np.unique(groups[te]))),
                     held_out_majority_accuracy=float((y[te] == np.bincount(y[tr]).argmax()).mean()))
            m.update({f"held_out_{k}": v for k, v in direction_metrics(pred, df.iloc[te]).items()})
            maj = np.full(len(te), np.bincount(y[tr]).argmax())
            if "held_out_good_rate" in m:
                m["held_out_majority_good_rate"] = direction_metrics(maj, df.iloc[te])["good_rate"]
    full = rows_for(df)
    model = fit(kind, *_xy(full), n_components, seed)
    if multi:
        m["multi_label_rows"] = int(len(full))
    pca = model.named_steps["pca"]
    m.update(train_accuracy=float((model.predict(X) == y).mean()), n_components_fitted=int(pca.n_components_),
             explained_variance=float(pca.explained_variance_ratio_.sum()))
    return model, m


def _display(path: Path) -> str:
    """A path relative to the repository when inside it (portable metadata)."""
    try:
        return str(Path(path).resolve().relative_to(REPO_ROOT))
    except ValueError:
        return str(path)


def train_all(out: str | Path | None = None, n_components: int | float = 26, seed: int = 0,
              kinds: Sequence[str] = SSL_ALL_KINDS, data: str | Path | None = None) -> dict[str, dict]:
    """Train each kind on <out>/data.parquet (or `data`); save <out>/<kind>.joblib + <kind>.json."""
    import joblib
    import sklearn

    from avlib.geometry import DIRECTIONS

    out = ssl_model_dir(out)
    commit = code_commit()  # before the models are written into the tree
    data_path = Path(data) if data is not None else out / DATA_FILE
    df = load_data(data_path)
    if len(df) == 0:
        raise SSLError(f"{data_path} has no rows: generate more poses (`{SSL_TRAIN_HINT}`)")
    counts = np.bincount(df["label"].to_numpy(int), minlength=8)
    params_p = out / GEN_DIR / PARAMS_FILE
    gen = json.loads(params_p.read_text()) if params_p.is_file() else None
    res = {}
    for kind in kinds:
        model, m = train(df, kind, n_components, seed)
        mp = out / f"{kind}.joblib"
        atomic_write(mp, lambda fh, model=model: joblib.dump(model, fh, compress=3))
        meta = {"kind": kind, "model_file": mp.name, "data_file": _display(data_path),
                "data_sha256": file_sha256(data_path),
                "n_rows": int(len(df)), "n_poses": int(len(np.unique(_groups(df)))),
                "objects": sorted(df["object"].unique().tolist()),
                "label_counts": {DIRECTIONS[i]: int(c) for i, c in enumerate(counts)},
                "steps_counts": {str(k): int(v) for k, v in sorted(df["steps"].value_counts().items())},
                "n_components": parse_components(n_components), **m, "seed": seed,
                "generation": gen, "sklearn_version": sklearn.__version__, "numpy_version": np.__version__,
                "python": sys.version.split()[0], "git": commit,
                "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
        (out / f"{kind}.json").write_text(json.dumps(meta, indent=2))
        res[kind] = meta
    return res
