"""Self-supervised PCA+LDA / PCA+LR policies (original_system.md 4.8): predict the next direction from the HAF
vector of the current state. Models come from `python -m avlib train ssl` (avlib.ssl)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..config import AvConfig
from ..geometry import Viewpoint
from .base import PolicyError
from .haf import state_vector


class PCAPolicy:
    """name "pca_lda" or "pca_lr"; `model`: a fitted pipeline, a .joblib path or a model folder (default: the
    trained model in $AVLIB_SSL_DIR or <repo>/results/models/ssl; missing -> PolicyError saying how to train)."""

    def __init__(self, kind: str, config: AvConfig | None = None, model: Any = None):
        from ..ssl import KINDS, load_model

        if kind not in KINDS:
            raise PolicyError(f"unknown self-supervised policy {kind!r}: {', '.join(KINDS)}")
        self.name = kind
        self.config = config
        self.model = load_model(kind, model) if model is None or isinstance(model, (str, Path)) else model
        if not hasattr(self.model, "predict"):
            raise PolicyError(f"model for {kind} has no predict(): got {type(self.model).__name__}")

    def reset(self, seed: int) -> None:
        pass

    def vector(self, state, viewpoint: Viewpoint) -> np.ndarray:
        """HAF vector of the state; a state without object points gives zero height maps plus the angles."""
        if len(state.object_points) == 0:
            return np.concatenate([np.zeros(50), [math.radians(viewpoint.azimuth), math.radians(viewpoint.polar)]])
        return state_vector(state, viewpoint)

    def choose(self, state, path: Sequence[Viewpoint]) -> int:
        import sklearn

        x = self.vector(state, path[-1])[None, :]
        with sklearn.config_context(assume_finite=True):
            return int(self.model.predict(x)[0])
