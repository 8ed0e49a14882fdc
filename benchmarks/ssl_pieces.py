"""Milliseconds per view (render, perception) and per grasp synthesis of the self-supervised generator, on fixed
inputs, best of several repeats; and a digest of every output, to check a speed-up bit for bit.

The whole-pose timings of benchmarks/ssl_generator.py drift with the machine (up to 1.5x between days, about 10 %
within minutes on the sessions' virtual machine), which hides changes of a few percent. This script times the two
pieces that make up nearly all of a pose on inputs that do not depend on the run:
- views: the start viewpoint, its 8 one-step moves and their valid two-step moves (73 viewpoints) in one scene of
  each training prism (prism_10x8x4 at yaw 30, prism_20x6x5 at yaw 100): `Scene.render` then `observe` (the start
  view's table plane as the hint, as the generator passes it);
- syntheses: the fused states whose grasp the generator asks for while it generates `--poses` poses of each prism
  (default 1 each: 482 view sets at 7866c1e), then `synthesize` on each of them.
Each input is timed `--repeat` times (default 3) and its best time kept; the script prints the mean and median of
those per piece and their sum, and a digest (sha1) of each output: the depth image, table plane and voxel sums of
a view; the contacts, pitch and hand pose of a grasp, or None.
It also counts the syntheses that the no-grasp proof of 5c71914 answers before the patch test (418 of 482).

`--json FILE` saves the timings and digests; `--against FILE` (a run of other code, e.g. `PYTHONPATH=/tmp/old
python benchmarks/ssl_pieces.py --json old.json`) prints both and counts the outputs that are the same bit for bit.
Run the two one after the other, not side by side: each is best-of-N on one core.

Measured on 2026-12-24 (AMD EPYC, family 26, a slow day), 7866c1e -> 3632d62 (the no-grasp proof of 5c71914 and
the changes after it), two pairs of runs: synthesis 5.394 / 5.572 -> 3.212 / 3.144 s for the 482 view sets
(1.68-1.77x; one-off runs of the same measurement earlier that day: 6.06-6.29 -> 3.32-3.34 s, 1.85x), 482 of 482
grasps and 146 of 146 views the same bit for bit. The views' times moved by up to 9 % either way between runs
although the render code is the same; timing the views alone, three pairs: perception 1.023-1.050 -> 0.974-1.035 s
(about 3 % faster: the object crop's table-hull shortcut), render 0.787-0.799 -> 0.790-0.830 s (unchanged).

Compiled kernels (4f79e96: render and perception; 75962a9: the proof's pair test), later on 2026-12-24 when the
machine had sped up (the numpy views took 1.27 s against 2.24 s in the morning): `--views-only` with the kernels and
with AVLIB_NUMBA=0, in the order on, off, off, on: render 0.427 / 0.568 / 0.556 / 0.420 s, perception 0.338 / 0.697
/ 0.677 / 0.330 s (1.32x, 2.06x), 146 of 146 views bit for bit; synthesis 2.55 -> 2.05 s against 4f79e96 (1.24x),
482 of 482 grasps bit for bit.

f44dd83-a395076 (the near-point grid of synthesis, the branch-free table depth and the other compiled loops),
against 8cbdd19 on the evening of 2026-12-24, new / old / old / new: 146 of 146 views and 482 of 482 grasps bit for
bit; synthesis 2.12 / 2.72 / 2.90 / 2.99 s, render 0.455 / 0.504 / 0.645 / 0.455 s, perception 0.462 / 0.425 /
0.643 / 0.437 s: the machine drifted more than the code changed these sums (the whole-pose runs of
ssl_generator.py, 1.25-1.27x, are the measurement to quote). Earlier the same day, one pair on a steadier spell:
synthesis 3.033 -> 1.800 s with f44dd83's grid alone (1.69x; drift may have flattered it: timing both
versions in one process, alternately, gave 2.78-2.95 -> 2.25-2.30 s, about 1.25x).

c41ff3f-04bd223 (the proof before the orientation, the patch test's and frames' compiled loops, the voxel sums'
previous-voxel check; docs/generator_speed.md) against 2e0f5cf on 2026-12-25: 146 of 146 views and 482 of 482
grasps bit for bit after c41ff3f, fec2a38, 0e24160 and 04bd223; one pair of runs gave synthesis 2.245 -> 1.775 s
and perception 0.299 -> 0.223 s, but the whole-pose runs of ssl_generator.py side by side (1.11-1.21x) are again
the figure to quote.

Usage: python benchmarks/ssl_pieces.py [--poses 1] [--repeat 3] [--views-only] [--json FILE] [--against FILE]
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # one core, as a generator worker
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

SCENES = (("prism_10x8x4", 30.0), ("prism_20x6x5", 100.0))


def digest(*parts) -> str:
    h = hashlib.sha1()
    for p in parts:
        h.update(np.ascontiguousarray(p).tobytes() if isinstance(p, np.ndarray) else repr(p).encode())
    return h.hexdigest()[:16]


def viewpoints() -> list:
    """The start, its valid one-step moves and their valid two-step moves."""
    from avlib.config import paper
    from avlib.geometry import Viewpoint, is_valid, move

    vcfg = paper().viewsphere
    start = Viewpoint(*vcfg.start)
    out = [start]
    for a in range(8):
        v1 = move(start, a, vcfg.step_deg)
        if is_valid(v1, vcfg):
            out.append(v1)
        for b in range(8):
            v2 = move(v1, b, vcfg.step_deg)
            if is_valid(v1, vcfg) and is_valid(v2, vcfg):
                out.append(v2)
    return out


def time_views(repeat: int) -> tuple[list[float], list[float], list[str]]:
    """Best render and perception seconds per view, and each view's digest."""
    from avlib.config import paper
    from avlib.perception.cloud import observe
    from avlib.sim.scene import Scene

    cfg = paper()
    vps = viewpoints()
    render, perceive, dig = [], [], []
    for obj, yaw in SCENES:
        with Scene(obj, yaw_deg=yaw) as scene:
            d0, T0 = scene.render(vps[0])
            hint = observe(d0, T0, vps[0], cfg).plane
            br, bo = [np.inf] * len(vps), [np.inf] * len(vps)
            for rep in range(repeat):
                for i, vp in enumerate(vps):
                    t0 = time.perf_counter()
                    depth, T = scene.render(vp)
                    t1 = time.perf_counter()
                    v = observe(depth, T, vp, cfg, table_hint=hint)
                    t2 = time.perf_counter()
                    br[i], bo[i] = min(br[i], t1 - t0), min(bo[i], t2 - t1)
                    if rep == 0:
                        p, vs = v.plane, v.object_voxels
                        dig.append(digest(depth, (p.a, p.b, p.c, p.z0, p.n_inliers), vs.keys, vs.sums, vs.counts))
            render += br
            perceive += bo
    return render, perceive, dig


def generator_states(n_poses: int) -> list:
    """The (object points, unexplored points, table height) of every state the generator synthesises on while it
    generates poses 0..n_poses-1 of each training prism (in pose groups, one core)."""
    from types import SimpleNamespace

    import avlib.grasp.synthesis as synthesis

    sys.path.insert(0, str(Path(__file__).parent))
    import ssl_generator

    states = []
    real = synthesis.synthesize

    def recording(state, config=None, accept=None, info=None):
        states.append(SimpleNamespace(object_points=np.array(state.object_points),
                                      unexplored_points=np.array(state.unexplored_points),
                                      table_height=float(state.table_height)))
        return real(state, config, accept, info)

    synthesis.synthesize = recording
    try:
        ssl_generator.run(ssl_generator.select(["prism_10x8x4", "prism_20x6x5"], n_poses, 0), desc="states")
    finally:
        synthesis.synthesize = real
    return states


def time_syntheses(states: list, repeat: int) -> tuple[list[float], list[str]]:
    from avlib.grasp.synthesis import synthesize

    best, dig = [np.inf] * len(states), []
    for rep in range(repeat):
        for i, s in enumerate(states):
            t0 = time.perf_counter()
            g = synthesize(s)
            best[i] = min(best[i], time.perf_counter() - t0)
            if rep == 0:
                dig.append("none" if g is None else digest(g.contacts, g.approach_pitch_deg, g.hand_pose, g.quality))
    return best, dig


def count_proved(states: list) -> int | None:
    """How many of the states `synthesize` answers by the no-grasp proof before the patch test (5c71914); None
    for code without it."""
    import avlib.grasp.synthesis as S

    if not hasattr(S, "_axis_blocks_all"):
        return None
    cfg = S.GraspConfig()
    n = 0
    for s in states:
        P, U = s.object_points, s.unexplored_points
        if len(P) < max(3, cfg.k_normals // 2):  # synthesize answers these before the normals
            continue
        normals, curv, _ = S.contact_normals(s, cfg)
        n += bool(S._axis_blocks_all(P, U, normals, S._height_curvature_ok(P, normals, curv, cfg), cfg))
    return n


def summary(name: str, secs: list[float]) -> str:
    if not secs:
        return f"  {name:<22} not timed"
    ms = [1e3 * s for s in secs]
    return (f"  {name:<22} {len(ms):5d}  mean {statistics.fmean(ms):7.3f} ms  median {statistics.median(ms):7.3f} ms"
            f"  sum {sum(secs):8.3f} s")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--poses", type=int, default=1, help="generator poses per prism whose states are synthesised")
    ap.add_argument("--repeat", type=int, default=3, help="timings per input; the best is kept")
    ap.add_argument("--json", help="save timings and digests here")
    ap.add_argument("--against", help="a --json file of another run: compare")
    ap.add_argument("--views-only", action="store_true", help="time the views only (no syntheses)")
    a = ap.parse_args(argv)
    if a.poses < 1 or a.repeat < 1:
        ap.error("--poses and --repeat must be >= 1")
    import avlib

    print(f"avlib from {avlib.__file__}")
    render, perceive, vdig = time_views(a.repeat)
    states = [] if a.views_only else generator_states(a.poses)
    synth, sdig = time_syntheses(states, a.repeat)
    res = {"avlib": avlib.__file__, "render_s": render, "perceive_s": perceive, "view_digests": vdig,
           "synthesis_s": synth, "grasp_digests": sdig}
    print("best of %d per input:" % a.repeat)
    for name, key in (("render", "render_s"), ("perception", "perceive_s"), ("synthesis", "synthesis_s")):
        print(summary(name, res[key]))
    print(f"  syntheses with a grasp: {sum(d != 'none' for d in sdig)} of {len(sdig)}")
    proved = count_proved(states) if states else None
    if proved is not None:
        print(f"  answered None by the no-grasp proof before the patch test: {proved} of {len(sdig)}")
    if a.json:
        Path(a.json).write_text(json.dumps(res))
    if a.against:
        old = json.loads(Path(a.against).read_text())
        print(f"against {a.against} ({old['avlib']}):")
        for name, key in (("render", "render_s"), ("perception", "perceive_s"), ("synthesis", "synthesis_s")):
            o, n = sum(old[key]), sum(res[key])
            if not (o and n):
                continue  # not timed on one side (--views-only)
            print(f"  {name:<12} {o:8.3f} -> {n:8.3f} s ({o / n:.2f}x)")
        same_v = sum(x == y for x, y in zip(vdig, old["view_digests"]))
        print(f"  views the same bit for bit: {same_v} of {len(vdig)} (before: {len(old['view_digests'])})")
        if not sdig or not old["grasp_digests"]:
            pass  # --views-only on either side
        elif len(sdig) != len(old["grasp_digests"]):
            print(f"  the generator asked for {len(sdig)} syntheses, before {len(old['grasp_digests'])}: its states "
                  "differ, so the grasps are not compared")
        else:
            same_g = sum(x == y for x, y in zip(sdig, old["grasp_digests"]))
            print(f"  grasps the same bit for bit: {same_g} of {len(sdig)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
