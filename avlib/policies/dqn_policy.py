"""The deep Q-learning policy (paper 4.3.2; docs/method.md M4.9): greedy argmax of a trained Q-network on the
HAF state vector of the current state seen from the current viewpoint (path[-1]).

The model is `dqn.pt` written by avlib.learning.dqn.train_dqn. Where it is looked for: the `model=` keyword (a file, or
a folder holding dqn.pt), else $AVLIB_MODELS/dqn/dqn.pt, else <repo>/results/models/dqn/dqn.pt.
Test-time exploration: `epsilon=0.0` by default (pure greedy); the original deployed the agent with 0.01
(1 % random actions), available as `epsilon=0.01` (random draws come from the seed passed to reset).
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from avlib.config import AvConfig
from avlib.geometry import Viewpoint
from avlib.paths import models_hint
from avlib.policies.base import PolicyError
from avlib.policies.haf import haf_observation
from avlib.policies.models import DQN_TRAIN_HINT, dqn_model_path, load_dqn_model

if TYPE_CHECKING:
    from avlib.perception.state import EnvironmentState


class DQNPolicy:
    """Greedy (or epsilon-greedy) argmax of the trained Q-network; returns a direction index 0..7."""

    name = "dqn"

    def __init__(self, config: AvConfig | None = None, model: str | Path | None = None, epsilon: float = 0.0,
                 threads: int | None = None):
        self.config = config
        self.model_path = dqn_model_path(model)
        if not self.model_path.is_file():
            where = f"the model= argument ({model})" if model is not None else models_hint("dqn")
            raise PolicyError(
                f"no trained DQN model at {self.model_path} ({where}). Train it with `{DQN_TRAIN_HINT}` (writes "
                f"results/models/dqn/dqn.pt; about 12 min for 1300 episodes on one CPU core)")
        if not 0.0 <= float(epsilon) <= 1.0:
            raise PolicyError(f"epsilon must be in [0, 1], got {epsilon}")
        import torch

        if threads is not None:
            torch.set_num_threads(int(threads))
        self._torch = torch
        try:
            self.q, self.metadata = load_dqn_model(self.model_path)
        except Exception as exc:  # corrupt or foreign file
            raise PolicyError(f"could not load the DQN model {self.model_path}: {exc}. Re-train it with "
                              f"`{DQN_TRAIN_HINT}`") from exc
        if self.q.obs_dim != 52 or self.q.n_actions != 8:
            raise PolicyError(f"{self.model_path} maps {self.q.obs_dim} inputs to {self.q.n_actions} actions; the "
                              f"dqn policy needs 52 -> 8 (a model trained on avlib/ActiveVision-v0)")
        self.epsilon = float(epsilon)
        self.rng = np.random.default_rng(0)
        self.last_q: np.ndarray | None = None

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def q_values(self, state: EnvironmentState, viewpoint: Viewpoint) -> np.ndarray:
        """Q-values of the 8 directions for `state` seen from `viewpoint`."""
        x = self._torch.from_numpy(haf_observation(state, viewpoint)[None])
        with self._torch.inference_mode():
            return self.q(x)[0].numpy()

    def scores(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> np.ndarray:
        """The Q-values of the 8 directions from path[-1] (greedy scores; epsilon plays no part)."""
        return self.q_values(state, path[-1])

    def choose(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> int:
        if self.epsilon > 0.0 and self.rng.random() < self.epsilon:
            self.last_q = None
            return int(self.rng.integers(8))
        q = self.q_values(state, path[-1])
        self.last_q = q
        return int(np.argmax(q))
