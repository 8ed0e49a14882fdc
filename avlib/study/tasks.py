"""Benchmark pose sets, the task grid and episode seeds (docs/method.md M6.1-M6.2).

Pose sets: the original ran 100 yaws per *stable pose*; we run ``n`` per *object*, split evenly over its stable
poses, the remainder to the first ones (prism_20x6x5, n = 100: 34, 33, 33). Per stable pose: the grid yawMin,
yawMin + 45, ... while < yawMax, then seeded random integer yaws in [yawMin, yawMax] (numpy Generator seeded from
(seed, crc32(object id), pose index)) up to the pose's share. Pose sets do not depend on the policy. A Task is one
(object, pose number, policy); its episode seed derives from (seed, object, pose number, policy) and ``task.key`` =
"object|pose_number|policy" identifies its row.
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Iterable

import numpy as np

if TYPE_CHECKING:  # pandas/pyarrow are imported lazily: worker processes never need pandas

    pass
YAW_GRID_STEP = 45  # deg, the yaw grid of a stable pose before the seeded random yaws


# ----------------------------------------------------------------------------------------------- pose sets, tasks
@dataclass(frozen=True)
class PoseSpec:
    """One scene: stable pose ``pose_index`` of ``object`` turned by ``yaw_deg``; pose_number 0..n-1."""

    object: str
    pose_index: int
    pose_number: int
    yaw_deg: float


def name_crc(name: str) -> int:
    """CRC-32 of a name (UTF-8): how object and policy names enter seeds."""
    return zlib.crc32(name.encode("utf-8"))


def derive_seed(*parts: int | str, bits: int = 63) -> int:
    """A seed derived from integers and names (names through name_crc) with numpy's SeedSequence: 63 bits (fits in
    int64), or `bits=32` (one uint32 word). Equal parts give equal seeds on every machine."""
    ss = np.random.SeedSequence([p if isinstance(p, int) else name_crc(p) for p in parts])
    if bits == 32:
        return int(ss.generate_state(1, np.uint32)[0])
    if bits == 63:
        return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))
    raise ValueError(f"bits must be 32 or 63, got {bits}")


def pose_shares(n_stable: int, n: int) -> list[int]:
    """n split evenly over n_stable stable poses, the remainder to the first ones."""
    return [n // n_stable + (1 if i < n % n_stable else 0) for i in range(n_stable)]


def pose_set(object_id: str, n: int = 100, seed: int = 0) -> list[PoseSpec]:
    """The n benchmark poses of an object (module docstring); identical for every policy."""
    from avlib.sim.objects import get_object
    if n < 0 or seed < 0:
        raise ValueError(f"the number of poses per object must be >= 0 and the seed >= 0 (got {n} poses, seed "
                         f"{seed})")
    poses = get_object(object_id).poses
    out: list[PoseSpec] = []
    for p, (sp, share) in enumerate(zip(poses, pose_shares(len(poses), n))):
        lo, hi = int(sp.yaw_min), int(sp.yaw_max)
        yaws = [float(y) for y in range(lo, hi, YAW_GRID_STEP)][:share]
        if len(yaws) < share:
            rng = np.random.default_rng([seed, name_crc(object_id), p])
            yaws += [float(y) for y in rng.integers(lo, hi, size=share - len(yaws), endpoint=True)]
        out += [PoseSpec(object_id, p, len(out) + i, y) for i, y in enumerate(yaws)]
    return out


@dataclass(frozen=True)
class Task:
    """One episode. ``seed`` is the episode's seed; grid_seed and n_poses record the grid it belongs to."""

    object: str
    pose_index: int
    pose_number: int
    yaw_deg: float
    policy: str
    seed: int
    grid_seed: int = 0
    n_poses: int = 100

    @property
    def key(self) -> str:
        """Stable identifier of the task's row."""
        return f"{self.object}|{self.pose_number}|{self.policy}"

    def fields(self) -> dict:
        """The task columns of its row."""
        return {"key": self.key, "object": self.object, "pose_index": int(self.pose_index),
                "pose_number": int(self.pose_number), "yaw_deg": float(self.yaw_deg), "policy": self.policy,
                "seed": int(self.seed)}


def episode_seed(seed: int, object_id: str, pose_number: int, policy: str) -> int:
    """Seed of one episode, derived from (seed, object, pose number, policy); fits in int64."""
    return derive_seed(int(seed), object_id, int(pose_number), policy)


def _names(x: str | Iterable[str], what: str) -> list[str]:
    items = [t.strip() for t in x.split(",")] if isinstance(x, str) else [str(t).strip() for t in x]
    out = list(dict.fromkeys(t for t in items if t))  # de-duplicated, order kept
    if not out or any("|" in t for t in out):
        raise ValueError(f"bad {what} list {x!r}: need at least one name, and no '|' in names")
    return out


def make_tasks(objects: str | Iterable[str], n_poses: int, policies: str | Iterable[str], seed: int = 0) -> list[Task]:
    """Every (object, pose number, policy), object-major. ``objects`` may be a spec ("paper12", "train", "a,b")."""
    if isinstance(objects, str):
        from avlib.sim.objects import resolve_objects
        objects = resolve_objects(objects)
    pols = _names(policies, "policy")
    return [Task(o, ps.pose_index, ps.pose_number, ps.yaw_deg, p, episode_seed(seed, o, ps.pose_number, p), seed,
                 n_poses) for o in _names(objects, "object") for ps in pose_set(o, n_poses, seed) for p in pols]


