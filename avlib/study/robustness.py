"""Robustness under depth noise (beyond the paper, whose simulation is noise-free; docs/method.md M7.6).

One benchmark grid (objects x poses x policies) is run once per noise level, each level into its own resumable
result store under `out` (`level_dir`). A level is a Gaussian depth noise of `sigma_mm` millimetres on top of the
Dex-Net-style and grazing-angle models at their defaults (`BASE_MODELS`, avlib.sim.noise), plus one noise-free
reference level ("none", the paper's setting). The Gaussian model is the original's: its standard deviation is
proportional to depth (`gaussian_percent` of z, clipped to +-1 sigma); a level of s mm sets it to s mm at the
viewsphere radius (0.40 m by default), i.e. gaussian_percent = s / radius[mm] * 100.

The noise is seeded by (noise seed, object yaw, viewpoint), so every level is reproducible and a view rendered
twice in one episode (BFS) is the same image.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from avlib.config import AvConfig, paper

if TYPE_CHECKING:
    import pandas as pd

NOISE_LEVELS_MM: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 5.0)
"""Gaussian depth noise at the viewsphere radius (mm), with `BASE_MODELS` on at every level."""
BASE_MODELS: tuple[str, ...] = ("dexnet", "grazing")
"""Noise models on at every level (their NoiseConfig defaults); "gaussian" is added when sigma > 0."""
CLEAN = "none"
"""Label of the noise-free reference level (no model at all: the paper's simulation)."""


def level_label(sigma_mm: float | None) -> str:
    """'none' for the noise-free reference (None), else e.g. '2 mm'."""
    return CLEAN if sigma_mm is None else f"{float(sigma_mm) + 0.0:g} mm"  # + 0.0: -0.0 is 0


def level_config(sigma_mm: float | None, base: AvConfig | None = None,
                 models: Sequence[str] = BASE_MODELS) -> AvConfig:
    """`base` (default: the paper preset) with the noise of one level: None -> no noise model; s >= 0 mm ->
    `models` plus, for s > 0, the Gaussian model with sigma = s mm at the viewsphere radius."""
    base = paper() if base is None else base
    if sigma_mm is None:
        return base.with_(noise=replace(base.noise, models=()))
    s = float(sigma_mm)
    if not (s >= 0 and s < 1000 * base.viewsphere.radius):
        raise ValueError(f"sigma_mm must be >= 0 mm and below the viewsphere radius, got {sigma_mm!r}")
    names = tuple(models) + (("gaussian",) if s > 0 else ())
    percent = s / (1000.0 * base.viewsphere.radius) * 100.0 if s > 0 else base.noise.gaussian_percent
    return base.with_(noise=replace(base.noise, models=names, gaussian_percent=percent))


def level_dir(out: str | Path, sigma_mm: float | None) -> Path:
    """The result store of one level: out/none or out/sigma_<s>mm (a '.' in s becomes 'p')."""
    name = CLEAN if sigma_mm is None else f"sigma_{float(sigma_mm) + 0.0:g}mm".replace(".", "p")
    return Path(out) / name


def run_robustness(objects: Sequence[str], poses: int, policies: Sequence[str], out: str | Path,
                   levels: Sequence[float] = NOISE_LEVELS_MM, clean: bool = True, seed: int = 0, workers: int = 1,
                   progress: bool = True, base: AvConfig | None = None) -> "pd.DataFrame":
    """Run the grid at every level (and the noise-free reference when `clean`), resumably; returns all rows with
    the columns `noise` (level_label) and `noise_mm` (NaN for the reference). The same poses and episode seeds at
    every level (avlib.study.tasks.make_tasks with `seed`)."""
    import numpy as np
    import pandas as pd

    from avlib.study.runner import run_benchmark
    from avlib.study.tasks import make_tasks

    todo: list[float | None] = ([None] if clean else []) + [float(s) for s in levels]
    if not todo:
        raise ValueError("no noise level to run: give levels or clean=True")
    cfgs = [level_config(s, base) for s in todo]  # every level checked before any is run
    names = [level_dir(out, s).name for s in todo]
    if len(set(names)) < len(names) or len({level_label(s) for s in todo}) < len(todo):
        raise ValueError(f"noise levels {list(levels)} repeat or share a label/folder ({names}); give distinct "
                         "levels (labels and folder names keep 6 significant digits)")
    tasks = make_tasks(list(objects), poses, list(policies), seed=seed)
    keys = {t.key for t in tasks}
    frames = []
    for s, cfg in zip(todo, cfgs):
        if progress:
            print(f"noise level {level_label(s)}: {len(tasks)} episodes -> {level_dir(out, s)}", flush=True)
        df = run_benchmark(tasks, level_dir(out, s), config=cfg, executor="serial" if workers <= 1 else "process",
                           workers=workers, progress=progress)
        df = df[df["key"].isin(keys)]  # a store may hold more than this grid (another run into the same folder)
        frames.append(df.assign(noise=level_label(s), noise_mm=np.nan if s is None else s))
    return pd.concat(frames, ignore_index=True)


def check_against_truth(df: "pd.DataFrame", n_samples: int = 20000, tol: float | None = None,
                        progress: bool = True, config: AvConfig | None = None) -> "pd.DataFrame":
    """`df` plus `grasp_collides` (nullable boolean): True when the episode's grasp has a gripper box holding
    true-surface samples (world frame) deeper than `tol` (m; default half a voxel's diagonal, 6.5 mm;
    avlib.grasp.truth.collides_with_truth, `n_samples` surface samples per scene), False when it holds none, <NA>
    for episodes without a grasp. One scene per (object, pose_index, yaw_deg), built with `config` (default: the
    paper preset; give the `base` of run_robustness if it was another: the settled object pose depends on it).
    Only the surface is sampled: a box wholly inside the object is not seen."""
    import numpy as np
    import pandas as pd
    from tqdm.auto import tqdm

    from avlib.grasp.truth import collides_with_truth, grasp_from_json, surface_samples
    from avlib.sim.scene import Scene

    missing = [c for c in ("object", "pose_index", "yaw_deg", "success", "grasp") if c not in df.columns]
    if missing:
        raise ValueError(f"check_against_truth needs episode rows (run_robustness, load_results); missing {missing}")
    flags = np.full(len(df), None, dtype=object)  # by position: the index of `df` may repeat labels
    has = (df["success"].fillna(False).astype(bool) & df["grasp"].notna()).to_numpy()
    sub = df[has].reset_index(drop=True)
    rows = np.flatnonzero(has)
    groups = sub.groupby(["object", "pose_index", "yaw_deg"]).indices
    for (obj, pose_index, yaw), pos in tqdm(groups.items(), desc="truth check", disable=not progress):
        with Scene(obj, yaw_deg=float(yaw), pose_index=int(pose_index), config=config) as scene:
            samples = surface_samples(scene.mesh.vertices, scene.mesh.faces, scene.object_pose, n_samples)
        for j in pos:
            flags[rows[j]] = collides_with_truth(grasp_from_json(sub.at[j, "grasp"]), samples, tol)
    return df.assign(grasp_collides=pd.Series(pd.array(flags, dtype="boolean"), index=df.index))
