"""Named study sizes shared by the notebooks, `make demo`, the tests and the README: the objects, poses, policies
and workers of each stage at smoke size (minutes, what `make test` runs) and at full size (the paper's).

`smoke_requested()` reads AVLIB_SMOKE=1 (the notebooks' switch); `notebook_dirs()` gives the notebooks' output
folders (under $AVLIB_NB_OUT when set, else the repository); `benchmark_dir`, `ssl_dir` and `table2_dir` say where
each stage keeps its results (a notebook folder at smoke size, the repository's results/ at full size), so a
notebook that needs a stage's output re-runs that stage resumably into the same folder instead of assuming that
another notebook ran first. `capture_demo` and `episode_demo` are the single scenes of notebooks 01 and 07.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from avlib.config import MAX_MOVES
from avlib.paths import REPO_ROOT, RESULTS_DIR, models_dir
from avlib.policies import POLICY_NAMES
from avlib.policies.models import DQN_SEED
from avlib.sim.objects import PAPER12, TRAIN_OBJECTS, available_objects, ycb_ids

SMOKE_ENV = "AVLIB_SMOKE"
NB_OUT_ENV = "AVLIB_NB_OUT"
TRAIN_PRISMS: tuple[str, ...] = ("prism_10x8x4", "prism_20x6x5")  # the paper's self-supervised training prisms
ALL_POLICIES: tuple[str, ...] = tuple(POLICY_NAMES)  # bfs, random, brick, 2D/3D heuristics, infogain, PCA, DQN
DEMO_YCB: tuple[str, ...] = ("003_cracker_box", "025_mug", "035_power_drill")  # one per difficulty class
DEMO_PROCEDURAL: tuple[str, ...] = ("prism_6x6x6", "prism_20x6x5", "lego_l_assembly")  # without a YCB root
SMOKE_OBJECT = "lego_2x4_stack"  # procedural: the smoke studies and the stand-in when a YCB object is missing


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
    """Self-supervised data generation (`poses` per object of `objects`) and DQN training (`dqn_episodes`
    episodes on `dqn_objects`, at most `dqn_max_moves` moves each, training seed `dqn_seed`)."""

    objects: tuple[str, ...]
    poses: int
    dqn_episodes: int
    workers: int = 2
    dqn_objects: tuple[str, ...] = TRAIN_OBJECTS  # the six training objects of the paper's Figure 6
    dqn_max_moves: int = MAX_MOVES
    dqn_seed: int = 0  # training seed of the Q-network


@dataclass(frozen=True)
class SceneDemo:
    """One scene of a notebook: `object` at `yaw_deg` in its first stable pose, the viewpoints (azimuth, polar in
    degrees) that notebook 01 captures, and the policy whose episode notebook 07 records."""

    object: str
    yaw_deg: float
    views: tuple[tuple[float, float], ...] = ()
    policy: str = "heuristic3d"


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
        return Study((SMOKE_OBJECT,), 2, ("bfs", "random", "heuristic3d", "infogain"), workers=1)
    return Study(tuple(PAPER12), 100, ALL_POLICIES, workers=2)


def training(smoke: bool) -> Training:
    """Training data for the learned policies: 1000 poses of each of the paper's two training prisms and 1300 DQN
    episodes on the six training objects (paper §4.3) with the committed model's seed (DQN_SEED). Smoke: one pose
    of the 6 cm cube (the fastest training object: about 5 s, against 20 s for a pose of a paper prism) and 3 DQN
    episodes of at most 2 moves (seed 0)."""
    if smoke:
        return Training(("prism_6x6x6",), 1, 3, workers=1, dqn_objects=("prism_6x6x6",), dqn_max_moves=2)
    return Training(TRAIN_PRISMS, 1000, 1300, workers=2, dqn_seed=DQN_SEED)


def table2(smoke: bool) -> Table2:
    """Table 2 in simulation: 3 seeded trials per object pose for the 3D heuristic and the DQN."""
    if smoke:
        return Table2((SMOKE_OBJECT,), ("heuristic3d",), 1)
    return Table2(None, ("heuristic3d", "dqn"), 3)


@dataclass(frozen=True)
class NoiseStudy:
    """The depth-noise study (avlib.study.robustness): `study` run once per Gaussian level in `levels_mm` (with the
    Dex-Net-style and grazing-angle models on) and once noise-free."""

    study: Study
    levels_mm: tuple[float, ...]


NOISE_OBJECTS: tuple[str, ...] = ("003_cracker_box", "006_mustard_bottle", "021_bleach_cleanser", "035_power_drill")
"""Two hard and two medium benchmark objects (paper classes); the easy ones are solved in one move by every
policy, and the toy airplane's BFS alone would cost more than the other four together."""
NOISE_LEARNED = "dqn_double_ens_nr"
"""The learned policy of the noise study: the one (of avlib.reproduce.LEARNED) with the fewest average steps in the
committed results/paper12 (tested)."""


def noise_study(smoke: bool) -> NoiseStudy:
    """BFS, brick, the 3D heuristic and the best learned policy on `NOISE_OBJECTS` x 25 poses at 0, 1, 2, 3 and
    5 mm (smoke: the procedural Lego stack x 1 pose, three policies, 0 and 3 mm)."""
    from avlib.study.robustness import NOISE_LEVELS_MM
    if smoke:
        return NoiseStudy(Study((SMOKE_OBJECT,), 1, ("bfs", "brick", "heuristic3d"), workers=1), (0.0, 3.0))
    return NoiseStudy(Study(NOISE_OBJECTS, 25, ("bfs", "brick", "heuristic3d", NOISE_LEARNED), workers=2),
                      NOISE_LEVELS_MM)


def demo(poses: int = 5, workers: int = 2) -> Study:
    """`make demo`'s study: one easy, one medium and one hard YCB object (or three procedural objects without
    a YCB root) x `poses` poses x the nine policies."""
    ycb = set(ycb_ids())
    objects = DEMO_YCB if set(DEMO_YCB) <= ycb else DEMO_PROCEDURAL
    return Study(objects, poses, ALL_POLICIES, workers=workers)


def _available(object_id: str) -> str:
    """`object_id` if it can be loaded (a YCB object needs a YCB root), else SMOKE_OBJECT."""
    return object_id if object_id in available_objects() else SMOKE_OBJECT


def capture_demo(smoke: bool) -> SceneDemo:
    """Notebook 01's capture: the mustard bottle (006, a hard object in the paper) at yaw 30 from the start view
    and three more viewpoints (smoke: the procedural Lego stack from two viewpoints). Without a YCB root the
    procedural object stands in."""
    if smoke:
        return SceneDemo(SMOKE_OBJECT, 30.0, ((180.0, 25.7), (225.0, 25.7)))
    return SceneDemo(_available("006_mustard_bottle"), 30.0,
                     ((180.0, 25.7), (225.0, 25.7), (135.0, 51.4), (90.0, 51.4)))


def episode_demo(smoke: bool) -> SceneDemo:
    """Notebook 07's recorded episode: the 3D heuristic on the mug (025, an easy object in the paper) at yaw 45
    (smoke: the procedural Lego stack). Without a YCB root the procedural object stands in."""
    return SceneDemo(SMOKE_OBJECT if smoke else _available("025_mug"), 45.0, policy="heuristic3d")


def notebook_dirs() -> tuple[Path, Path]:
    """(results, figures) folders of the notebooks: <out>/results/notebooks and <out>/figures/notebooks, where
    <out> is $AVLIB_NB_OUT when set, else the repository."""
    out = Path(os.environ[NB_OUT_ENV]) if os.environ.get(NB_OUT_ENV) else REPO_ROOT
    return out / "results" / "notebooks", out / "figures" / "notebooks"


def committed(name: str) -> Path:
    """A committed full-size result folder: results/<name> (paper12, table2, models/ssl, ...)."""
    return RESULTS_DIR / name


def benchmark_dir(smoke: bool) -> Path:
    """The result store of `benchmark(smoke)`: <notebook results>/bench_smoke at smoke size, results/paper12 at
    full size. Notebooks 04, 05 and 06 all run the benchmark into it (resumable: a finished one returns at once)."""
    return notebook_dirs()[0] / "bench_smoke" if smoke else committed("paper12")


def ssl_dir(smoke: bool) -> Path:
    """The self-supervised data and models of `training(smoke)`: <notebook results>/ssl at smoke size, the
    models folder (results/models/ssl, or $AVLIB_MODELS/ssl) at full size, where the pca_lda/pca_lr policies
    read them."""
    return notebook_dirs()[0] / "ssl" if smoke else models_dir("ssl")


def noise_dir(smoke: bool) -> Path:
    """The result stores of `noise_study(smoke)` (one sub-folder per level): <notebook results>/noise_smoke at
    smoke size, results/noise at full size."""
    return notebook_dirs()[0] / "noise_smoke" if smoke else committed("noise")


def table2_dir(smoke: bool) -> Path:
    """The trial table of `table2(smoke)`: <notebook results>/table2_smoke at smoke size; at full size the
    study's folder results/paper12, whose report then holds Table 2 too (the committed trials.parquet)."""
    return notebook_dirs()[0] / "table2_smoke" if smoke else committed("paper12")
