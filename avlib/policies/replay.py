"""A policy that replays a given path (used to record BFS's optimal path, and in tests)."""
from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

from avlib.geometry import Viewpoint

if TYPE_CHECKING:
    from avlib.perception.state import EnvironmentState


class ReplayPolicy:
    """Returns the next viewpoint of a fixed path (start first) as a jump target."""

    name = "replay"

    def __init__(self, path: Sequence[Viewpoint]):
        self.path = list(path)

    def reset(self, seed: int) -> None:
        pass

    def choose(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> Viewpoint:
        k = len(path)
        if k >= len(self.path):
            raise IndexError(f"replay path has {len(self.path)} viewpoints; asked for move {k}")
        return self.path[k]
