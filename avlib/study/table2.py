"""Table 2 of Natarajan, Brown & Calli (2021) in SIMULATION.

The paper's Table 2 comes from a real robot following the Bekiroglu et al. (2020) grasping protocol (search,
then lift, rotate and shake). Here each trial is: a scene at a seeded random yaw -> an active-vision episode
(`avlib.episode.run_episode`) with optional depth noise -> if the search found a grasp, a physics trial
(`avlib.sim.try_grasp`: lift, rotate, shake). This is a simulated analogue of that protocol, NOT the protocol.

`run_table2` returns one row per trial (columns `TRIAL_ROWS`), which `avlib.metrics.table2_sim` aggregates;
with `out` it is written atomically to `out/trials.parquet`, which `python -m avlib report DIR` picks up.

Object list (`TABLE2_OBJECTS`): the paper's real-robot objects. The original code lists one stable pose for
008_pudding_box (pose index 0, lying on a large face, roll/pitch as in objects.yaml); the paper tests it in two
poses, so the second one ("008 pose 2") is a `StablePose` constructed here with roll = pitch = 0 (the box
standing upright in its mesh frame), yaw range 0-179 deg, and a 0.06 m spawn offset (the scene drops the
object 2 mm above the table and lets physics settle it, so the offset is not critical).
"""
from __future__ import annotations

import dataclasses
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Iterable, Sequence

import numpy as np

from avlib.files import atomic_write
from avlib.sim.objects import ObjectError, ObjectSpec, StablePose, get_object

if TYPE_CHECKING:
    import pandas as pd

    from avlib.config import AvConfig

TRIALS_FILE = "trials.parquet"
TRIAL_ROWS = ("object", "pose_label", "policy", "seed", "yaw_deg", "success", "steps", "grasp_quality", "lift",
              "rotate", "shake", "failed_stage", "reason")

# the second stable pose of the pudding box (see the module docstring): upright, roll = pitch = 0
PUDDING_POSE_2 = StablePose(z_offset=0.06, roll=0.0, pitch=0.0, yaw_min=0, yaw_max=179)


@dataclass(frozen=True)
class Table2Object:
    """One row group of Table 2: an object id, the stable pose to use, and the label printed in the table.

    `extra_pose` (when set) replaces the object's catalogue poses by (catalogue poses..., extra_pose) and
    `pose_index` then indexes that tuple."""

    object_id: str
    pose_index: int
    label: str
    extra_pose: StablePose | None = None

    def spec(self) -> ObjectSpec:
        s = get_object(self.object_id)
        if self.extra_pose is not None:
            s = dataclasses.replace(s, poses=tuple(s.poses) + (self.extra_pose,))
        return s


TABLE2_OBJECTS: tuple[Table2Object, ...] = (
    Table2Object("008_pudding_box", 0, "008 pose 1"),
    Table2Object("008_pudding_box", 1, "008 pose 2", extra_pose=PUDDING_POSE_2),
    Table2Object("006_mustard_bottle", 0, "006"),
    Table2Object("025_mug", 0, "025"),
    Table2Object("005_tomato_soup_can", 0, "005"),
    Table2Object("057_racquetball", 0, "057"),
    Table2Object("035_power_drill", 0, "035"),
    Table2Object("lego_2x4_stack", 0, "lego 2x4 stack"),
    Table2Object("lego_l_assembly", 0, "lego L assembly"),
)


def _as_objects(objects) -> list[Table2Object]:
    if objects is None:
        return list(TABLE2_OBJECTS)
    if isinstance(objects, (str, Table2Object)):
        objects = [objects]
    out = []
    for o in objects:
        if isinstance(o, Table2Object):
            out.append(o)
        elif isinstance(o, str):
            found = [t for t in TABLE2_OBJECTS if t.object_id == o or t.label == o]
            out.extend(found or [Table2Object(o, 0, o)])
        else:
            raise TypeError(f"objects must be ids, labels or Table2Object, got {o!r}")
    return out


def trial_yaw(spec: ObjectSpec, pose_index: int, seed: int) -> float:
    """Seeded random yaw (deg) in the stable pose's yaw range."""
    p = spec.pose(pose_index)
    return float(np.random.default_rng(seed).uniform(p.yaw_min, p.yaw_max))


def _trial_seed(seed: int, k: int, label: str, policy: str) -> int:
    import zlib

    return int((seed * 1_000_003 + k * 7919 + zlib.crc32(f"{label}|{policy}".encode())) % (2**31 - 1))


def _noisy_config(cfg, noise: Sequence[str] | None, seed: int):
    if not noise:
        return cfg
    return cfg.with_(noise=dataclasses.replace(cfg.noise, models=tuple(noise), seed=seed))


def run_trial(spec: ObjectSpec, pose_index: int, label: str, policy: str, seed: int, config: AvConfig | None = None,
              noise: Sequence[str] | None = ("grazing",)) -> dict:
    """One search + physics trial -> one row (never raises: an error is a failed row with the reason)."""
    from avlib.config import FAILED_STEPS, paper
    from avlib.sim.scene import Scene
    from avlib.sim.trial import try_grasp
    from avlib.study.dispatch import run_named_episode

    row = {"object": spec.id, "pose_label": label, "policy": policy, "seed": int(seed), "yaw_deg": np.nan,
           "success": False, "steps": FAILED_STEPS, "grasp_quality": np.nan, "lift": False, "rotate": False,
           "shake": False, "failed_stage": "search", "reason": ""}
    try:
        yaw = trial_yaw(spec, pose_index, seed)
        row["yaw_deg"] = yaw
        cfg = _noisy_config(config or paper(), noise, seed)
        with Scene(spec, yaw_deg=yaw, pose_index=pose_index, config=cfg) as scene:
            rec = run_named_episode(scene, policy, seed, cfg)
            row["success"], row["steps"] = bool(rec.success), int(rec.steps)
            if rec.grasp is None:
                row["reason"] = rec.error or "no grasp found"
                return row
            row["grasp_quality"] = float(getattr(rec.grasp, "quality", np.nan))
            tr = try_grasp(scene, rec.grasp, seed=seed)
            row.update(lift=bool(tr.lift), rotate=bool(tr.rotate), shake=bool(tr.shake),
                       failed_stage=tr.failed_stage or "", reason=str(tr.reason))
    except Exception as exc:  # a failing trial is a row
        row["reason"] = f"error: {type(exc).__name__}: {exc}"
        if row["success"]:
            row["failed_stage"] = "sim"
        row["traceback"] = traceback.format_exc()[-1500:]
    return row


def run_table2(objects: Iterable | None = None, policies: Sequence[str] = ("heuristic3d", "dqn"), trials: int = 3,
               seed: int = 0, noise: Sequence[str] | None = ("grazing",), out: str | Path | None = None,
               progress: bool = True, config: AvConfig | None = None) -> pd.DataFrame:
    """Run `trials` search + physics trials per (Table 2 object, policy). Returns one row per trial
    (`TRIAL_ROWS`, plus `traceback` for trials that raised). Objects that cannot be loaded (e.g. YCB objects
    without a YCB root) are skipped with a printed note. With `out`: written atomically to out/trials.parquet."""
    import pandas as pd

    if isinstance(policies, str):
        policies = (policies,)
    rows = []
    for t in _as_objects(objects):
        try:
            spec = t.spec()
            spec.pose(t.pose_index)
        except ObjectError as exc:
            print(f"note: table2: skipping {t.label} ({t.object_id}): {exc}", file=sys.stderr)
            continue
        for pol in policies:
            for k in range(trials):
                s = _trial_seed(seed, k, t.label, pol)
                t0 = time.perf_counter()
                row = run_trial(spec, t.pose_index, t.label, pol, s, config=config, noise=noise)
                row["time_s"] = time.perf_counter() - t0
                rows.append(row)
                if progress:
                    print(f"table2: {t.label} {pol} trial {k + 1}/{trials}: search={'ok' if row['success'] else 'fail'}"
                          f" stage={row['failed_stage'] or 'passed'} ({row['time_s']:.1f} s)", flush=True)
    cols = list(TRIAL_ROWS) + ["time_s"] + (["traceback"] if any("traceback" in r for r in rows) else [])
    df = pd.DataFrame(rows, columns=cols)
    df = df.astype({"success": bool, "lift": bool, "rotate": bool, "shake": bool, "steps": int, "seed": int})
    if "traceback" in df:
        df["traceback"] = df["traceback"].fillna("")
    if out is not None:
        atomic_write(Path(out) / TRIALS_FILE, lambda fh: df.to_parquet(fh, index=False))
    return df
