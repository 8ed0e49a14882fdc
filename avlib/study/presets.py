"""Named study sizes shared by the notebooks, `make demo`, the tests and the README: the objects, poses, policies
and workers of each stage at smoke size (minutes, what `make test` runs) and at full size (the paper's).

`smoke_requested()` reads AVLIB_SMOKE=1 (the notebooks' switch); `notebook_dirs()` gives the notebooks' output
folders (under $AVLIB_NB_OUT when set, else the repository).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from avlib.paths import REPO_ROOT, RESULTS_DIR
from avlib.policies import POLICY_NAMES
from avlib.sim.objects import PAPER12, ycb_ids

SMOKE_ENV = "AVLIB_SMOKE"
NB_OUT_ENV = "AVLIB_NB_OUT"
TRAIN_PRISMS: tuple[str, ...] = ("prism_10x8x4", "prism_20x6x5")  # the paper's self-supervised training prisms
ALL_POLICIES: tuple[str, ...] = tuple(POLICY_NAMES)  # bfs, random, brick, 2D/3D heuristics, infogain, PCA, DQN
DEMO_YCB: tuple[str, ...] = ("003_cracker_box", "025_mug", "035_power_drill")  # one per difficulty class
DEMO_PROCEDURAL: tuple[str, ...] = ("prism_6x6x6", "prism_20x6x5", "lego_l_assembly")  # without a YCB root


@dataclass(frozen=True)
class Study:
    """One benchmark grid: objects x poses x policies (avlib.study.tasks.make_tasks), run with `workers`."""

    objects: tuple[str, ...]
    poses: int
    policies: tuple[str, ...]
    workers: int = 2
    seed: int = 0

    @property
    def executor(self) -> str:
        return "serial" if self.workers <= 1 else "process"


@dataclass(frozen=True)
class Training:
    """Self-supervised data generation (poses per object) and DQN training (episodes)."""

    objects: tuple[str, ...]
    poses: int
    dqn_episodes: int
    workers: int = 2


@dataclass(frozen=True)
class Table2:
    """Table 2 in simulation: trials per (object pose, policy); objects None = avlib.study.table2.TABLE2_OBJECTS."""

    objects: tuple[str, ...] | None
    policies: tuple[str, ...]
    trials: int


def smoke_requested() -> bool:
    """True when AVLIB_SMOKE=1 (the notebooks and the tests run the smoke sizes)."""
    return os.environ.get(SMOKE_ENV, "0") == "1"


def benchmark(smoke: bool) -> Study:
    """The paper's benchmark: 12 YCB objects x 100 poses x the nine policies (smoke: 1 object x 2 poses)."""
    if smoke:
        return Study(("lego_2x4_stack",), 2, ("bfs", "random", "heuristic3d", "infogain"), workers=1)
    return Study(tuple(PAPER12), 100, ALL_POLICIES, workers=2)


def training(smoke: bool) -> Training:
    """Training data for the learned policies: 1000 poses per training prism and 1300 DQN episodes (paper)."""
    if smoke:
        return Training(("prism_10x8x4",), 1, 3, workers=1)
    return Training(TRAIN_PRISMS, 1000, 1300, workers=2)


def table2(smoke: bool) -> Table2:
    """Table 2 in simulation: 3 seeded trials per object pose for the 3D heuristic and the DQN."""
    if smoke:
        return Table2(("lego_2x4_stack",), ("heuristic3d",), 1)
    return Table2(None, ("heuristic3d", "dqn"), 3)


def demo(poses: int = 5, workers: int = 2) -> Study:
    """`make demo`'s study: one easy, one medium and one hard YCB object (or three procedural objects without
    a YCB root) x `poses` poses x the nine policies."""
    ycb = set(ycb_ids())
    objects = DEMO_YCB if set(DEMO_YCB) <= ycb else DEMO_PROCEDURAL
    return Study(objects, poses, ALL_POLICIES, workers=workers)


def notebook_dirs() -> tuple[Path, Path]:
    """(results, figures) folders of the notebooks: <out>/results/notebooks and <out>/figures/notebooks, where
    <out> is $AVLIB_NB_OUT when set, else the repository."""
    out = Path(os.environ[NB_OUT_ENV]) if os.environ.get(NB_OUT_ENV) else REPO_ROOT
    return out / "results" / "notebooks", out / "figures" / "notebooks"


def committed(name: str) -> Path:
    """A committed full-size result folder: results/<name> (paper12, table2, models/ssl, ...)."""
    return RESULTS_DIR / name
