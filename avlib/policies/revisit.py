"""The no-revisit rule for the learned policies (beyond the paper; docs/choices.md C30).

A viewpoint revisited exactly adds no view: the fused state, hence the grasp, depends only on the set of views
taken (avlib.perception.state); one within half a step of a visited viewpoint adds an almost identical view. Such
a move spends a step and learns (almost) nothing. The learned policies of the paper score the 8 directions from
the current state alone and so can cycle: near the pole two moves that nearly undo each other (NE from one
viewpoint, NW from the next, in the study's bowl episodes) send the camera back and forth until the episode
ends. The original code has the hook for a revisit check (`checkIfNewPose`) but it returns true
unconditionally (docs/choices.md C30).

`NoRevisit(inner)` takes the inner policy's direction scores (`inner.scores(state, path)`, 8 values, higher is
better) and returns the best-scoring direction whose move, after the engine's fallback for invalid moves
(avlib.geometry.move_with_fallback), lands at least `min_sep_deg` (default half a step, 10 deg of arc on the
viewsphere) from every viewpoint of the path. When every direction lands near a visited viewpoint it returns
the inner policy's own choice (the best score). Ties keep the lower direction index, as argmax does; directions
the model can never predict (a class absent from its training data, score -inf) come last, in index order. The
viewsphere is the state's (`state.config`, the one the episode engine moves on), else the constructor's.

Registered as `<name>_nr` for pca_lda, pca_lr, dqn, their multi-label variants, dqn_double and the Q-network
seed ensembles dqn_ens, dqn_double_ens (avlib.policies.NO_REVISIT); the paper's policies keep their names and behaviour.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol, Sequence

import numpy as np

from avlib.config import AvConfig, ViewsphereConfig
from avlib.geometry import Viewpoint, move_with_fallback, unit_vector_from_angles
from avlib.policies.base import PolicyError
from avlib.policies.models import NR_SUFFIX

if TYPE_CHECKING:
    from avlib.perception.state import EnvironmentState

HALF_STEP = 0.5  # the default separation, in steps of the viewsphere


class ScoringPolicy(Protocol):
    """A policy that can rank all 8 directions (the learned ones)."""

    name: str

    def reset(self, seed: int) -> None: ...

    def scores(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> np.ndarray:
        """(8,) direction scores, higher is better (-inf: never chosen by the model)."""


def arc_deg(a: Viewpoint, b: Viewpoint) -> float:
    """Angle between two viewpoints as seen from the sphere centre (deg)."""
    c = float(np.dot(unit_vector_from_angles(a.azimuth, a.polar), unit_vector_from_angles(b.azimuth, b.polar)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def ranked(scores: np.ndarray) -> list[int]:
    """Directions by decreasing score, ties by increasing index (the first is np.argmax's choice)."""
    s = np.asarray(scores, float).reshape(-1)
    if s.shape != (8,):
        raise PolicyError(f"a scoring policy must return 8 direction scores, got shape {np.shape(scores)}")
    if np.isnan(s).any():
        raise PolicyError(f"direction scores hold NaN ({s.tolist()}): the model gives no ranking for this state; "
                          "check the model file (retrain it) and the state vector")
    return [int(d) for d in sorted(range(8), key=lambda d: (-s[d], d))]


def first_new(order: Sequence[int], path: Sequence[Viewpoint], vcfg: ViewsphereConfig, min_sep_deg: float) -> int:
    """The first direction of `order` whose move from path[-1] (with the fallback for invalid moves) lands at
    least `min_sep_deg` from every viewpoint of `path`; order[0] when none does."""
    for d in order:
        try:
            target, _ = move_with_fallback(path[-1], d, vcfg)
        except ValueError:  # no valid move at all: the engine will report it
            return int(order[0])
        if all(arc_deg(target, v) >= min_sep_deg for v in path):
            return int(d)
    return int(order[0])


class NoRevisit:
    """`inner`'s best-scoring direction that does not return near a visited viewpoint (module doc)."""

    def __init__(self, inner: ScoringPolicy, config: AvConfig | None = None, min_sep_deg: float | None = None):
        if not callable(getattr(inner, "scores", None)):
            raise PolicyError(f"the no-revisit rule needs a policy that scores all 8 directions (scores(state, path));"
                              f" {getattr(inner, 'name', type(inner).__name__)} has none")
        self.inner = inner
        self.vcfg = config.viewsphere if config is not None else ViewsphereConfig()
        self._sep = None if min_sep_deg is None else float(min_sep_deg)
        if self._sep is not None and not 0.0 <= self._sep < self.vcfg.step_deg:
            raise PolicyError(f"min_sep_deg must be in [0, {self.vcfg.step_deg}) (one step), got {self._sep}")
        self.name = f"{inner.name}{NR_SUFFIX}"

    @property
    def min_sep_deg(self) -> float:
        """The separation on the constructor's viewsphere (deg of arc): half a step unless given."""
        return self._separation(self.vcfg)

    def _separation(self, vcfg: ViewsphereConfig) -> float:
        return HALF_STEP * vcfg.step_deg if self._sep is None else self._sep

    def reset(self, seed: int) -> None:
        self.inner.reset(seed)

    def scores(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> np.ndarray:
        return self.inner.scores(state, path)

    def choose(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> int:
        vcfg = getattr(getattr(state, "config", None), "viewsphere", None) or self.vcfg
        return first_new(ranked(self.inner.scores(state, path)), path, vcfg, self._separation(vcfg))
