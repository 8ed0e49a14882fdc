"""Self-supervised PCA+LDA / PCA+LR policies (docs/method.md M4.8): predict the next direction from the HAF
vector of the current state. Models come from `python -m avlib train ssl` (avlib.learning)."""
from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from avlib.config import AvConfig
from avlib.geometry import Viewpoint
from avlib.policies.base import PolicyError
from avlib.policies.haf import state_vector
from avlib.policies.models import SSL_ALL_KINDS, load_ssl_model

if TYPE_CHECKING:
    from avlib.perception.state import EnvironmentState


class PCAPolicy:
    """name "pca_lda" or "pca_lr" (or the multi-label variants "pca_lda_multi", "pca_lr_multi"); `model`: a fitted pipeline, a .joblib path or a model folder (default: the
    trained model in $AVLIB_MODELS/ssl or <repo>/results/models/ssl; missing -> PolicyError saying how to train)."""

    def __init__(self, kind: str, config: AvConfig | None = None, model: Any = None):
        if kind not in SSL_ALL_KINDS:
            raise PolicyError(f"unknown self-supervised policy {kind!r}: {', '.join(SSL_ALL_KINDS)}")
        self.name = kind
        self.config = config
        self.model = load_ssl_model(kind, model) if model is None or isinstance(model, (str, Path)) else model
        if not hasattr(self.model, "predict"):
            raise PolicyError(f"model for {kind} has no predict(): got {type(self.model).__name__}")

    def reset(self, seed: int) -> None:
        pass

    def vector(self, state: EnvironmentState, viewpoint: Viewpoint) -> np.ndarray:
        """HAF vector of the state (avlib.policies.haf.state_vector)."""
        return state_vector(state, viewpoint)

    def choose(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> int:
        return int(self.predict(self.vector(state, path[-1])[None, :])[0])

    def scores(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> np.ndarray:
        """(8,) decision-function values of the directions for the state seen from path[-1]; a direction the
        model never saw in training scores -inf. argmax is `choose`'s direction (avlib.policies.revisit)."""
        x = self.vector(state, path[-1])[None, :]
        if self._affine is not None:
            classes = self._affine[2]
            s = self._affine_scores(x)[0]
        else:
            classes = np.asarray(self.model.classes_)
            s = np.asarray(self.model.decision_function(x), float).reshape(-1)
            if len(classes) == 2:  # binary decision function: one value for classes[1]
                s = np.array([-s[0], s[0]])
        out = np.full(8, -np.inf)
        out[np.asarray(classes, int)] = s
        return out

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Directions of HAF vectors (rows): the folded affine map when available, else model.predict."""
        if self._affine is None:
            return np.asarray(self.model.predict(X))
        return self._affine[2][np.argmax(self._affine_scores(X), axis=1)]

    def _affine_scores(self, X: np.ndarray) -> np.ndarray:
        """(rows, classes) decision values of the folded affine map (self._affine must exist)."""
        W, b, _ = self._affine
        return np.asarray(X, float) @ W + b

    @cached_property
    def _affine(self):
        return affine_form(self.model)


def affine_form(model) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(W, b, classes) with predict(X) = classes[argmax(X W + b)] for a fitted StandardScaler -> PCA (no
    whitening) -> LDA / one-vs-rest LR pipeline with >= 3 classes (every step is affine and both classifiers
    predict the argmax of their decision function); None for anything else, and for a degenerate fit whose
    coefficients exceed 1e8 (rounding would change the argmax). Saves the per-step input checks:
    one decision costs a 52 x 8 product instead of ~1-2 ms."""
    from sklearn.decomposition import PCA
    from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
    from sklearn.multiclass import OneVsRestClassifier
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler

    if not isinstance(model, Pipeline) or len(model.steps) != 3:
        return None
    sc, pca, clf = (s for _, s in model.steps)
    if not (isinstance(sc, StandardScaler) and isinstance(pca, PCA) and not pca.whiten):
        return None
    mean = sc.mean_ if sc.with_mean and sc.mean_ is not None else 0.0
    scale = sc.scale_ if sc.with_std and sc.scale_ is not None else 1.0
    if isinstance(clf, LinearDiscriminantAnalysis):
        coef, icpt, classes = clf.coef_, clf.intercept_, clf.classes_
    elif isinstance(clf, OneVsRestClassifier) and all(hasattr(e, "coef_") for e in clf.estimators_):
        coef = np.vstack([e.coef_.reshape(1, -1) for e in clf.estimators_])
        icpt = np.concatenate([np.ravel(e.intercept_) for e in clf.estimators_])
        classes = clf.classes_
    else:
        return None
    if len(classes) < 3 or coef.shape[0] != len(classes):
        return None
    # a degenerate fit (collinear features, tiny data: |coef| ~ 1e31 seen): the folded sums would lose the argmax
    if not (np.all(np.isfinite(coef)) and np.all(np.isfinite(icpt))) or np.abs(coef).max() > 1e8:
        return None
    # z = ((x - mean) / scale - pca.mean_) @ C.T;  s = z @ coef.T + icpt
    A = (pca.components_ / scale).T @ coef.T  # (features, classes)
    b = icpt - ((mean / scale + pca.mean_) @ pca.components_.T) @ coef.T
    return A, b, np.asarray(classes)
