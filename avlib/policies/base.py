"""The policy interface: every policy chooses the next move from a read-only state and the path so far.

A decision is a compass direction index 0..7 (N, NE, E, SE, S, SW, W, NW; see avlib.geometry.DIRECTIONS),
which the episode engine maps through the fallback order of invalid moves, or (information gain only) a
target `Viewpoint` to jump to. Policies never see the simulator.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, Sequence, Union, runtime_checkable

import numpy as np

from avlib.config import AvConfig
from avlib.geometry import Viewpoint

if TYPE_CHECKING:
    from avlib.perception.state import EnvironmentState

Decision = Union[int, Viewpoint]


class PolicyError(ValueError):
    """Unknown policy name, missing trained model, ...; the message says what to do."""


@runtime_checkable
class Policy(Protocol):
    """reset once per episode; choose once per move."""

    name: str

    def reset(self, seed: int) -> None:
        """Start a new episode; all randomness must come from `seed`."""

    def choose(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> Decision:
        """Next move from the fused state (object_points, unexplored_points, table_height, ...) and the
        viewpoints visited so far (start first, current last)."""


class RandomPolicy:
    """Uniform random direction each step (seeded numpy Generator)."""

    name = "random"

    def __init__(self, config: AvConfig | None = None):
        self.rng = np.random.default_rng(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def choose(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> int:
        return int(self.rng.integers(0, 8))


class BrickPolicy:
    """Always NE (direction 1), subject to the fallback of invalid moves."""

    name = "brick"

    def __init__(self, config: AvConfig | None = None):
        pass

    def reset(self, seed: int) -> None:
        pass

    def choose(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> int:
        return 1
