"""Fitting the self-supervised PCA+LDA / PCA+LR policies (docs/method.md M4.8) on the table that
avlib.learning.selfsup generates: StandardScaler -> PCA(n_components) -> LinearDiscriminantAnalysis() / one-vs-rest
LogisticRegression(solver='liblinear'). n_components 26 (paper) or a float in (0, 1) = variance kept (the
original code: 0.85). Held-out accuracy is measured on poses held out by pose (GroupShuffleSplit).
Models are written to the ssl model folder (avlib.policies.models) as <kind>.joblib + <kind>.json.
"""
from __future__ import annotations

import datetime as _dt
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from avlib.files import atomic_write, file_sha256
from avlib.learning.selfsup import (
    DATA_FILE,
    GEN_DIR,
    PARAMS_FILE,
    STATE_COLUMNS,
    SSLError,
    load_data,
)
from avlib.paths import REPO_ROOT
from avlib.policies.models import SSL_KINDS, SSL_TRAIN_HINT, ssl_model_dir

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

    if kind == "pca_lda":
        clf = LinearDiscriminantAnalysis()
    elif kind == "pca_lr":  # liblinear is binary only in sklearn >= 1.7: one-vs-rest made explicit
        clf = OneVsRestClassifier(LogisticRegression(solver="liblinear"))
    else:
        raise ValueError(f"unknown model kind {kind!r}: {', '.join(SSL_KINDS)}")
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


def _groups(df) -> np.ndarray:
    return (df["object"].astype(str) + "|" + df["pose_number"].astype(str)).to_numpy()


def train(df: pd.DataFrame, kind: str, n_components: int | float = 26, seed: int = 0, held_out: float = 0.2
          ) -> tuple[Pipeline, dict]:
    """Fit `kind` on the whole table; metrics: accuracy on a pose-grouped held-out split (model fitted on the
    rest) and training accuracy of the final model. Returns (pipeline, metrics)."""
    from sklearn.model_selection import GroupShuffleSplit

    X, y = _xy(df)
    groups = _groups(df)
    m: dict[str, Any] = {}
    if held_out > 0 and len(np.unique(groups)) >= 5:
        tr, te = next(GroupShuffleSplit(n_splits=1, test_size=held_out, random_state=seed).split(X, y, groups))
        if len(np.unique(y[tr])) >= 2:
            part = fit(kind, X[tr], y[tr], n_components, seed)
            m.update(held_out_accuracy=float((part.predict(X[te]) == y[te]).mean()),
                     held_out_train_accuracy=float((part.predict(X[tr]) == y[tr]).mean()),
                     held_out_rows=int(len(te)), held_out_poses=int(len(np.unique(groups[te]))),
                     held_out_majority_accuracy=float((y[te] == np.bincount(y[tr]).argmax()).mean()))
    model = fit(kind, X, y, n_components, seed)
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
              kinds: Sequence[str] = SSL_KINDS, data: str | Path | None = None) -> dict[str, dict]:
    """Train each kind on <out>/data.parquet (or `data`); save <out>/<kind>.joblib + <kind>.json."""
    import joblib
    import sklearn

    from avlib.geometry import DIRECTIONS

    out = ssl_model_dir(out)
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
                "python": sys.version.split()[0],
                "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
        (out / f"{kind}.json").write_text(json.dumps(meta, indent=2))
        res[kind] = meta
    return res
