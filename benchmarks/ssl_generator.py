"""Seconds per pose of the self-supervised data generator (avlib.learning.selfsup), and its labels.

For each object (default: the paper's two training prisms) and pose number 0..n-1 of the seeded training poses
(`make_ssl_tasks`), or with `--scenes N` every pose of the first N scenes per object that hold two or more of the
paper-size set's 1000 poses, runs `generate_task` in pose groups as the generator does (scene build included, one
core) and records its wall time, the views and syntheses it added and every training row's (home node, label,
steps, path, quality). Prints the median, mean and maximum seconds per pose per object and over all poses.

Poses of one scene (object, stable pose, yaw) share its views and view-set grasps (`generate_task`); the 2000
paper-size poses hold 792 scenes. Measured with `--scenes 2` (10 poses of 4 scenes, 120 rows; old code = 6f5eb0b,
each run alone on an otherwise idle machine): the same rows on 10 of 10 poses (labels, steps, paths, qualities,
known steps and state vectors); 181.8 -> 126.3 s in all; a scene's later poses 11.4-26.4 -> 4.3-18.7 s (0.43 of
their cost alone in all, median 0.37), its first pose 3-13 % slower. Over the 2000 poses that is about 1.4x
(792 first poses at about 1.08 + 1208 later ones at about 0.43).

`--alone` builds a fresh scene for every pose, so `--alone --json A` and then `--against A` on the same poses
measure what the sharing saves. At 51e8860 with `--scenes 5` (27 poses of 10 scenes, 335 rows): the same rows on
27 of 27 poses, 293.2 -> 204.1 s in all (1.44x). A scene's 17 later poses take 0.52 of their time alone (in all),
its 10 first poses 0.99. The later poses still render about half the new views and synthesise about half the new
view sets (2405 of 4612 views, 2491 of 4683 syntheses): their walks reach viewpoints and view sets that no earlier
pose of the scene reached. Over the 2000 poses (792 first, at about 1), a pose costs about
(792 + 1208 x 0.52) / 2000 = 0.71 of its time alone. `--sample-scenes N` draws N such scenes per object at random
(seeded, `--sample-seed`) instead of the first ones. With the avlib of f302d29 and `--sample-scenes 6` (39 poses of
12 scenes, 516 rows; the `--alone` run and the shared one side by side, one core each): the same rows on 39 of 39
poses; the 27 later poses 305.6 -> 162.2 s (0.53 of their time alone; views 0.52, syntheses 0.53), the 12 first
poses 0.99. That projects (792 + 1208 x 0.53) / 2000 = 0.716.

A run's length follows the mean time per pose, not the median. The default 20 poses took 8.86 s median and 9.47 s
mean (at 51e8860), which would project 6.7 core-seconds per pose in a full run; the 27 poses above took 10.86 s mean
alone, which would project 7.7. The full reproduce measured 8.3 (4.2 s per pose with 2 workers, light jobs beside
it). Two copies run at once showed no slowdown (`--poses 4`: medians 8.79 and 8.84 s, against 9.32 s for one copy
alone). The gap lies in the samples, not in the run (below).

Over the whole set, by views (at f302d29): results/models/ssl/gen holds every pose's count of new views. Part of it
was generated with scene sharing (the 1035 poses from bde8cbe and ef9c59a, README), but the first pose of a scene (by
pose number; 792 of them) always ran alone: they add 288.2 views on average (289.9 weighted by stable pose over the
2000 poses; benchmarks/ssl_projection.py). The 20 default poses add 256 (5119 in all) and poses 0..39 of both prisms
280: both samples are cheaper than the whole set. At the 37.7-38.3 ms per view of the per-pose times of the 2-worker
run below (192.9 s for the 20 default poses, 854.8 s for its 80 poses and 22 323 views), a pose alone takes 10.9-11.1
s on average; times 0.716 that projects 7.8-8.0 core-seconds per pose. Outside the poses: `python -m avlib train ssl
--poses 40 --workers 2 --out DIR` (80 poses) took 433.4 s of generation, 866.8 core-seconds, against 854.8 s inside
the poses (time_s), 1.4 % more; its 20 default poses took 192.9 s, against 185.4-189.5 s in one-core runs of this
script. With that, 7.9-8.1 core-seconds per pose: the full run's 8.3 is within 3-5 %. A worker does not slow down as
it works through poses (benchmarks/ssl_drift.py --filler 100, before the memoised move: 6 probe poses 56.0 s before
100 other poses in the same process, 54.6 s after, the same rows; peak memory 395 MB).

At 3643573 (before the speed-ups below), against the code the issue was filed against (8c72dcf, package layout
avlib.ssl, no scene sharing; run with `PYTHONPATH=/path/to/8c72dcf python benchmarks/ssl_generator.py --json
filed.json`), on the same machine one run after the other, twice: 8.39 -> 8.78 and 8.55 -> 9.25 s median, 177.7 ->
185.4 and 178.9 -> 187.3 s in all for the 20 default poses (0.96x and 0.95x in all); the same labels, steps and
paths on 20 of 20 poses, the same grasp qualities on 15 (they differ at some states of 5 poses of prism_20x6x5, by
up to 21 deg), the same state vectors on 1 (the perception has changed since); 224 -> 238 new views per pose
(median; every one-step direction is now tried, for the known directions). The issue's 17.5 s per pose was measured
while the machine was loaded (README of 8c72dcf: "measured at load").

At 786323f (exact speed-ups in 1a09b0d and 786323f: the same rows, qualities, known steps and state vectors on 20 of
20 poses), side by side with f302d29's avlib, one core each, five pairs as the changes landed: 197.6 -> 181.9, 204.4
-> 191.5, 218.9 -> 203.5, 210.5 -> 192.6 and, with all of them, 223.1 -> 191.4 s for the 20 default poses
(1.07-1.17x; at 2bd8695 a sixth pair: 214.5 -> 188.9 s, 1.14x, the same rows on 20 of 20); side by side with the filing code 8c72dcf: 201.7 -> 181.3 s (1.11x), medians 9.52 -> 8.56 s, the same
labels, steps and paths on 20 of 20 poses and qualities on 15.

At b744916 (grasp synthesis proves most "no grasp" answers before the contact-patch test, 5c71914), on 2026-12-24,
a day the machine ran about 1.5x slower than before: the 20 default poses each run alone, old (7866c1e) / new / new /
old, 136.5 / 118.6 / 107.7 / 130.6 s (1.18x in all), the same rows on 20 of 20; side by side with the filing code
8c72dcf, 137.8 -> 98.5 s (1.40x), medians 6.57 -> 4.80 s, the same labels, steps and paths on 20 of 20. With
`--poses 3 --stages`: 27.7 s for the 6 poses (35.1 s at 7866c1e), render 5.86 ms, perception 6.53 ms, keep mask
0.34 ms per view, synthesis 6.20 ms per call (was 10.79), 29.8 / 33.2 / 1.7 / 32.1 % of the time. The views alone
(about 12.7 ms each, ~240 per pose) now cost more than the 1.8 s target.

With the kernels of f44dd83-a395076 (a grid for the synthesis's near-point counts, a branch-free table depth,
compiled keep mask, heights, rectangle shortcut and voxel-sum merge), on the evening of 2026-12-24 (a slower spell:
the filing code took 147.5-151.4 s against 114.3 s in the afternoon): against 8cbdd19, new / old / old / new, 60.2 /
75.2 / 75.4 / 59.5 s, medians 3.04 / 3.52 / 3.56 / 2.92 s (1.25-1.27x in all), the same rows on 20 of 20; against
the filing code 8c72dcf, new / filed / filed / new, 64.9 / 147.5 / 151.4 / 51.3 s, medians 3.03 / 7.06 / 7.24 /
2.38 s (2.3-3.0x), the same labels, steps and paths on 20 of 20. `--poses 5 --stages`: render 3.65 ms, perception
3.50 ms, keep mask 0.23 ms per view, synthesis 4.44 ms per call (29 / 28 / 2 / 36 %).

Since d347598 the generator renders with `selfsup.training_config()`, the renderer `convex` (the prisms hit by their
face planes instead of Embree, docs/choices.md C32), and so does this script; `--renderer open3d` runs it with
Embree, as the generator was before (other bits: compare labels, steps and paths only). Measured before the switch,
as `--renderer convex` on 2026-12-25 (a slow spell), against 117ba05's avlib in the order Embree / convex / convex /
Embree: the 20 default poses 59.2 / 44.3 / 41.0 / 59.8 s (medians 2.91 / 1.91 / 1.89 / 2.90 s); `--scenes 5` 55.3 /
36.5 / 39.0 / 50.5 s (medians 1.76 / 1.10 / 1.39 / 1.67 s); `--sample-scenes 6` 71.0 / 52.7 / 55.4 / 72.8 s (medians
1.59 / 1.11 / 1.17 / 1.66 s); the same labels, steps and paths on 20 of 20, 27 of 27 and 39 of 39 poses. After it:
README, "The generator's speed".

Since 2026-12-24 the script runs with one BLAS/OpenMP thread (unless the environment sets another number), as the
generator's worker processes do; the measurements above ran with the library defaults (two threads on two cores).

Before/after: `--json FILE` saves every pose; run the script on other code (e.g. `PYTHONPATH=/path/to/other/checkout
python benchmarks/ssl_generator.py --json before.json`) and `--against before.json` prints both medians and totals
and checks that every pose gives the same rows (labels, steps, paths, qualities to 1e-9, known steps, state vectors).
The machine may be shared, so times are indicative; labels are deterministic. On a machine whose speed drifts, run
the two side by side, one core each (two copies do not slow each other, above): `PYTHONPATH=/path/to/other python
benchmarks/ssl_generator.py --json before.json & python benchmarks/ssl_generator.py --json now.json; wait`, then
`python benchmarks/ssl_generator.py --rows now.json --against before.json` compares the two files without running.

`--stages` also prints the time per call and share of rendering, perception, the occlusion keep mask and grasp
synthesis (measured at d95ac4d with `--poses 3`: 6 poses, median 8.65 s each with the timers on, 1410 new views
and 1437 syntheses in all, 235 views per pose on average; render 8.9 ms, perception 11.1 ms, keep mask 0.5 ms,
synthesis 15.7 ms per call, 24 / 29 / 1 / 42 % of the time). At 235 views per pose the 1.8 s target leaves
7.7 ms for a view and its synthesis together.

Usage: python benchmarks/ssl_generator.py [--objects prism_10x8x4,prism_20x6x5]
       [--poses 10 | --scenes N | --sample-scenes N [--sample-seed S]] [--alone] [--json FILE] [--against FILE]
       [--stages]
       python benchmarks/ssl_generator.py --rows NOW.json --against BEFORE.json
"""
from __future__ import annotations

import os

# one BLAS/OpenMP thread, as in the generator's worker processes (avlib.study.executors): a pose per core
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402


def generator() -> tuple:
    """(make_ssl_tasks, generate_task, layout) of the avlib on the import path: "current" (avlib.learning.selfsup),
    or "flat" (avlib.ssl: the layout of the code the issue was filed against, e.g. 8c72dcf, which has no pose
    groups and no scene sharing: --scenes and --stages need the current layout)."""
    from pathlib import Path

    import avlib

    # decided by the files of the avlib package found first, not by trying imports: an editable install of another
    # checkout would otherwise supply avlib.learning to an older avlib
    root = Path(avlib.__file__).parent
    if (root / "learning" / "selfsup.py").is_file():
        from avlib.learning.selfsup import generate_task, make_ssl_tasks
        return make_ssl_tasks, generate_task, "current"
    if (root / "ssl.py").is_file():
        from avlib.ssl import generate_task, make_ssl_tasks
        return make_ssl_tasks, generate_task, "flat"
    raise SystemExit(f"{root} holds neither avlib/learning/selfsup.py nor avlib/ssl.py: not an avlib checkout this "
                     "benchmark knows")


def select(objects: list[str], n_poses: int, scenes: int, sample: int = 0, sample_seed: int = 0) -> list:
    """The tasks of pose numbers 0..n_poses-1, or (scenes > 0) every pose of the first `scenes` scenes per object
    that hold two or more of the paper-size set's 1000 poses, or (sample > 0) every pose of `sample` such scenes per
    object drawn uniformly at random (seeded by sample_seed); in pose groups, as the generator runs them."""
    make_ssl_tasks, _, layout = generator()
    if layout == "flat":
        if scenes > 0 or sample > 0:
            raise SystemExit("--scenes and --sample-scenes need the current package layout (avlib.learning.selfsup)")
        return make_ssl_tasks(objects, n_poses)
    from avlib.study.schedule import group_key, pose_groups

    if scenes <= 0 and sample <= 0:
        tasks = make_ssl_tasks(objects, n_poses)
    else:
        full = make_ssl_tasks(objects, 1000)
        groups: dict = {}
        for t in full:  # pose-number order
            groups.setdefault(group_key(t), []).append(t)
        repeat = [k for k, g in groups.items() if len(g) >= 2]
        if sample > 0:
            import numpy as np

            rng = np.random.default_rng(sample_seed)
            keys = []
            for o in objects:
                ko = [k for k in repeat if k[0] == o]
                if sample > len(ko):
                    raise SystemExit(f"--sample-scenes {sample}: {o} has only {len(ko)} scenes holding two or more "
                                     "poses")
                keys += [ko[i] for i in sorted(rng.choice(len(ko), sample, replace=False))]
        else:  # the first scenes that repeat, by the pose number of their first pose
            keys = [k for o in objects for k in [k for k in repeat if k[0] == o][:scenes]]
        chosen = set(keys)
        tasks = [t for k in groups if k in chosen for t in groups[k]]  # scenes by their first pose number
    return [t for g in pose_groups(tasks) for t in g]


def stage_timers() -> dict:
    """Wrap rendering (Scene.render), perception (observe), the occlusion keep mask and grasp synthesis so that
    each call adds its wall time to the returned {stage: [seconds, calls]} (for --stages; rows are unchanged)."""
    import avlib.episode.engine as engine
    import avlib.grasp.synthesis as synthesis
    import avlib.perception.state as state
    import avlib.sim.scene as scene

    out: dict = {}

    def timed(fn, label):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                acc = out.setdefault(label, [0.0, 0])
                acc[0] += time.perf_counter() - t0
                acc[1] += 1
        return wrapper

    scene.Scene.render = timed(scene.Scene.render, "render")
    engine.observe = timed(engine.observe, "perception (observe)")
    state.keep_mask = timed(state.keep_mask, "occlusion keep mask")
    synthesis.synthesize = timed(synthesis.synthesize, "grasp synthesis")
    engine.default_synthesizer = lambda grasp_config=None: synthesis.synthesize  # the generator's default
    return out


def run(tasks: list, alone: bool = False, desc: str = "ssl poses", config=None) -> list[dict]:
    """Every task's wall time, counts and rows; `alone` drops the worker's scene before each task, so that no pose
    shares the views and view-set grasps of an earlier pose of its scene (rows are the same either way). config:
    one AvConfig for every task (None: the generator's default)."""
    from tqdm import tqdm

    _, generate_task, layout = generator()
    current = layout == "current"  # the flat layout builds a fresh scene for every pose and shares nothing
    if current:
        from avlib.study.dispatch import drop_pose_scene
        from avlib.study.schedule import group_key

    out = []
    previous = None
    for t in tqdm(tasks, desc=desc, unit="pose"):
        if alone and current:
            drop_pose_scene()
        # the worker keeps one scene, so a pose shares only with the pose just before it, when of the same scene
        scene = group_key(t) if current else None
        shared = current and not alone and scene == previous
        previous = scene
        t0 = time.perf_counter()
        res = generate_task(t) if config is None else generate_task(t, config=config)
        out.append({"object": t.object, "pose_number": t.pose_number, "wall_s": time.perf_counter() - t0,
                    "views": res["n_views"], "syntheses": res["n_syntheses"],
                    "shared": shared, "layout": layout,
                    "rows": [{k: r[k] for k in ("home_node", "label", "steps", "path_dirs", "quality", "known_steps",
                                                "state") if k in r} for r in res["rows"]]})
    return out


def summary(rows: list[dict]) -> None:
    objs = sorted({r["object"] for r in rows})
    print(f"{'object':16s} {'poses':>5s} {'median s':>9s} {'mean s':>7s} {'max s':>7s} {'views':>6s} {'synth':>6s} "
          f"{'rows':>5s}")
    for o in objs + ["all"]:
        rs = [r for r in rows if o in ("all", r["object"])]
        t = [r["wall_s"] for r in rs]
        print(f"{o:16s} {len(rs):5d} {statistics.median(t):9.2f} {statistics.mean(t):7.2f} {max(t):7.2f} "
              f"{statistics.median(r['views'] for r in rs):6.0f} {statistics.median(r['syntheses'] for r in rs):6.0f} "
              f"{sum(len(r['rows']) for r in rs):5d}")


def same_labels_rows(a: list[dict], b: list[dict]) -> bool:
    """The same home poses with the same labels, steps and paths (qualities, known steps and states not compared)."""
    key = ("home_node", "label", "steps", "path_dirs")
    return [tuple(x[k] for k in key) for x in a] == [tuple(y[k] for k in key) for y in b]


def same_rows(a: list[dict], b: list[dict]) -> bool:
    if not same_labels_rows(a, b):
        return False
    for x, y in zip(a, b):
        if abs(x["quality"] - y["quality"]) > 1e-9:
            return False
        for k in ("known_steps", "state"):  # files written before they were recorded lack them
            if k in x and k in y and x[k] != y[k]:
                return False
    return True


def load_run(path: str) -> list[dict]:
    """The poses of a --json file (a clear exit when it is missing or not one)."""
    try:
        with open(path) as fh:
            rows = json.load(fh)
    except (OSError, json.JSONDecodeError) as exc:
        raise SystemExit(f"cannot read the run {path}: {exc}; give a file written by --json") from None
    if not isinstance(rows, list) or not all(isinstance(r, dict) and {"object", "pose_number", "wall_s", "rows"}
                                             <= r.keys() for r in rows) or not rows:
        raise SystemExit(f"{path} is not a run written by --json (a list of poses with object, pose_number, "
                         "wall_s and rows)")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", default="prism_10x8x4,prism_20x6x5")
    ap.add_argument("--poses", type=int, default=10,
                    help="pose numbers 0..n-1 per object (default 10: 20 poses; ignored with --scenes and "
                         "--sample-scenes)")
    ap.add_argument("--scenes", type=int, default=0,
                    help="instead: every pose of the first N scenes per object holding >= 2 of the 1000 poses")
    ap.add_argument("--sample-scenes", type=int, default=0,
                    help="instead: every pose of N scenes per object drawn at random among those holding >= 2 poses")
    ap.add_argument("--sample-seed", type=int, default=0, help="seed of --sample-scenes (default 0)")
    ap.add_argument("--json", default=None, help="write every pose's numbers here")
    ap.add_argument("--against", default=None, help="a --json file of another run: compare times and rows")
    ap.add_argument("--rows", default=None,
                    help="take this run from a --json file instead of running (e.g. two runs made side by side)")
    ap.add_argument("--alone", action="store_true",
                    help="run every pose on a fresh scene (no sharing with the poses of its scene run before it)")
    ap.add_argument("--stages", action="store_true",
                    help="also time rendering, perception, the keep mask and grasp synthesis per call")
    ap.add_argument("--renderer", default=None, choices=("open3d", "convex", "pybullet"),
                    help="the scenes' renderer (default: the generator's, selfsup.training_config(): convex, the "
                         "prisms hit by their face planes; open3d: Embree, other rows' bits)")
    a = ap.parse_args()
    import avlib

    layout = generator()[2]
    if a.rows:
        print(f"run read from {a.rows} (nothing run)")
    else:
        print(f"avlib from {avlib.__file__} ({layout} layout)")
    if a.stages and layout != "current":
        raise SystemExit("--stages needs the current package layout (avlib.learning.selfsup)")
    if a.renderer and layout != "current":
        raise SystemExit("--renderer needs the current package layout (avlib.learning.selfsup)")
    config = None
    if a.renderer:
        from dataclasses import replace

        from avlib.learning.selfsup import training_config

        config = training_config()
        config = config.with_(sim=replace(config.sim, renderer=a.renderer))
    if a.rows and (a.stages or a.json or a.alone or a.scenes or a.sample_scenes or a.renderer):
        raise SystemExit("--rows reads a finished run: --stages, --json, --alone, --scenes, --sample-scenes and "
                         "--renderer need a run")
    if a.scenes < 0 or a.sample_scenes < 0 or a.sample_seed < 0 or a.poses < 1:
        raise SystemExit("need --poses >= 1 and --scenes, --sample-scenes, --sample-seed >= 0")
    if a.scenes and a.sample_scenes:
        raise SystemExit("--scenes takes the first scenes, --sample-scenes random ones: give one of them")
    timers = stage_timers() if a.stages else None
    t0 = time.perf_counter()
    if a.rows:
        rows = load_run(a.rows)
    else:
        rows = run(select([o.strip() for o in a.objects.split(",") if o.strip()], a.poses, a.scenes,
                          a.sample_scenes, a.sample_seed), a.alone, config=config)
    total = time.perf_counter() - t0
    summary(rows)
    if timers is not None:
        print(f"stages over {len(rows)} poses ({total:.1f} s in all):")
        for k, (sec, n) in timers.items():
            print(f"  {k:22s} {n:6d} calls  {sec / n * 1e3:6.2f} ms per call  {100 * sec / total:5.1f} % of the time")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh)
    if a.against:
        before = {(r["object"], r["pose_number"]): r for r in load_run(a.against)}
        both = [(before[(r["object"], r["pose_number"])], r) for r in rows if (r["object"], r["pose_number"]) in before]
        tb, tn = [b["wall_s"] for b, _ in both], [n["wall_s"] for _, n in both]
        if any(bool(b.get("shared")) != bool(n.get("shared")) for b, n in both):
            print("note: some poses shared an earlier pose's scene in one run and not in the other (--alone, or code "
                  "without scene sharing), so the ratio includes what the sharing saves")
        same = sum(same_rows(b["rows"], n["rows"]) for b, n in both)
        same_labels = sum(same_labels_rows(b["rows"], n["rows"]) for b, n in both)
        n_rows = sum(len(n["rows"]) for _, n in both)
        print(f"before ({a.against}) -> now, {len(both)} poses run by both: median {statistics.median(tb):.2f} -> "
              f"{statistics.median(tn):.2f} s per pose ({statistics.median(tb) / statistics.median(tn):.2f}x), "
              f"{sum(tb):.1f} -> {sum(tn):.1f} s in all ({sum(tb) / sum(tn):.2f}x); "
              f"mean {statistics.mean(tb):.2f} -> {statistics.mean(tn):.2f} s")
        print(f"same labels, steps and paths on {same_labels} of {len(both)} poses; same rows (also qualities to 1e-9, "
              f"and known steps and states where both runs recorded them) on {same} ({n_rows} rows)")


if __name__ == "__main__":
    main()
