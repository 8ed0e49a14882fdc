"""A stand-in fused state for the learned-policy tests: a box of object points on the table and a slab of
unexplored points around it (world m), enough for a HAF vector (avlib.policies.haf)."""
from __future__ import annotations

import numpy as np


def fake_state(seed: int = 0):
    """An object with `object_points` (300, 3) and `unexplored_points` (500, 3), seeded."""
    rng = np.random.default_rng(seed)

    class S:
        object_points = np.c_[rng.uniform(0.40, 0.50, (300, 2)), rng.uniform(0.125, 0.2, 300)]
        unexplored_points = np.c_[rng.uniform(0.3, 0.6, (500, 2)) - [0, 0.15], rng.uniform(0.12, 0.25, 500)]
    return S()
