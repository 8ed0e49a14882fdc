"""Command line: `python -m avlib <command>` (the contract of design.md)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from .geometry import InvalidViewpointError, Viewpoint, move, parse_views
from .objects import ObjectError


def _cmd_objects(args: argparse.Namespace) -> int:
    from .objects import available_objects

    for oid in available_objects():
        print(oid)
    return 0


def _cmd_capture(args: argparse.Namespace) -> int:
    from .capture import capture, save_npz, save_rrd
    from .sim import Scene

    views = parse_views(args.views)
    for vp in views:  # fail before building the scene
        from .geometry import check_valid

        check_valid(vp)
    with Scene(args.object, yaw_deg=args.yaw, pose_index=args.pose) as scene:
        cap = capture(scene, views, renderer=args.renderer)
    out = save_npz(cap, args.out)
    msg = {"out": str(out), "object_points": int(len(cap.state.object_points)),
           "unexplored_points": int(len(cap.state.unexplored_points)),
           "view_times_s": [round(t, 4) for t in cap.view_times_s]}
    if args.rrd:
        msg["rrd"] = str(save_rrd(cap, args.rrd))
    print(json.dumps(msg))
    return 0


def _cmd_episode(args: argparse.Namespace) -> int:
    from .episode import save_episode_rrd
    from .sim import Scene

    with Scene(args.object, yaw_deg=args.yaw, pose_index=args.pose) as scene:
        if args.policy == "bfs":
            from .bfs import run_bfs_episode

            rec = run_bfs_episode(scene, seed=args.seed)
            if args.rrd:  # replay the optimal path for the recording
                from .episode import run_episode
                from .policies.replay import ReplayPolicy

                replay = run_episode(scene, ReplayPolicy(rec.path), seed=args.seed)
                save_episode_rrd(replay, args.rrd)
        else:
            from .episode import run_episode
            from .policies import make_policy

            rec = run_episode(scene, make_policy(args.policy, scene.config), seed=args.seed)
            if args.rrd:
                save_episode_rrd(rec, args.rrd)
    print(json.dumps(rec.to_json()))
    return 0


def _cmd_grasp(args: argparse.Namespace) -> int:
    import time

    from .capture import capture
    from .grasp import synthesize
    from .sim import Scene

    views = parse_views(args.views)
    with Scene(args.object, yaw_deg=args.yaw, pose_index=args.pose) as scene:
        cap = capture(scene, views)
        t0 = time.perf_counter()
        g = synthesize(cap.state)
        out = {"grasp": None if g is None else g.to_json(), "object_pose": scene.object_pose.tolist(),
               "mesh_path": str(scene.spec.mesh_path), "grasp_s": time.perf_counter() - t0}
        if args.trial:
            from .trial import try_grasp

            if g is None:
                out["trial"] = {"lift": False, "rotate": False, "shake": False, "reason": "no grasp found"}
            else:
                out["trial"] = try_grasp(scene, g, seed=args.seed).to_json()
    print(json.dumps(out))
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from .benchmark import make_tasks, progress_summary, run_benchmark
    from .objects import resolve_objects

    objects = resolve_objects(args.objects)
    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    from .policies import make_policy

    for p in policies:  # fail early, with the clear error, on unknown or unavailable policies
        if p != "bfs":
            make_policy(p)
    tasks = make_tasks(objects, args.poses, policies, seed=args.seed)
    df = run_benchmark(tasks, args.out, executor=args.executor, workers=args.workers, force=args.force)
    print(progress_summary(df, tasks).to_string())
    print(f"results: {args.out} ({len(df)} rows)")
    return 0


def _cmd_fetch_ycb(args: argparse.Namespace) -> int:
    from .objects import YCB_ENV, assets_dir
    from .ycb_fetch import PAPER_OBJECTS, fetch_ycb

    root = Path(args.root) if args.root else assets_dir() / "ycb"
    objs = args.objects.split(",") if args.objects else list(PAPER_OBJECTS)
    folders = fetch_ycb(objs, root, **({"base_url": args.base_url} if args.base_url else {}))
    print(f"{len(folders)} object(s) under {root}; use them with {YCB_ENV}={root} (or leave them in assets/ycb/)")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from .capture import capture, save_npz, save_rrd
    from .objects import ycb_ids
    from .sim import Scene

    obj = args.object or ("003_cracker_box" if "003_cracker_box" in ycb_ids() else "prism_10x8x4")
    out_dir = Path(args.out)
    start = Viewpoint(180.0, 180.0 / 7.0)
    views = [start] + [move(start, d) for d in ("NE", "E", "SE")] + [Viewpoint(0.0, 45.0)]
    print(f"avlib demo: object {obj}, yaw {args.yaw} deg, {len(views)} views, renderer {args.renderer}")
    with Scene(obj, yaw_deg=args.yaw) as scene:
        cap = capture(scene, views, renderer=args.renderer)
        truth = scene.object_vertices_world()
    npz = save_npz(cap, out_dir / f"demo_{obj}.npz")
    rrd = save_rrd(cap, out_dir / f"demo_{obj}.rrd")
    for k, (v, s, t) in enumerate(zip(cap.views, cap.states, cap.view_times_s)):
        print(f"  view {k} {v.viewpoint}: {t * 1000:6.1f} ms, object points {len(s.object_points):5d}, "
              f"unexplored {len(s.unexplored_points):6d}")
    o = cap.state.object_points
    print(f"  fused cloud extent (cm): {np.round((o.max(0) - o.min(0)) * 100, 1).tolist()}  "
          f"mesh extent (cm): {np.round((truth.max(0) - truth.min(0)) * 100, 1).tolist()}")
    print(f"  median view time {np.median(cap.view_times_s) * 1000:.1f} ms")
    print(f"wrote {npz} and {rrd} (open it with `rerun {rrd}`)")
    if args.poses <= 0:
        return 0
    # the main job at a small size: a study across all policies, then the report
    from .benchmark import make_tasks, progress_summary, run_benchmark
    from .policies import POLICY_NAMES
    from .report import report_main

    ycb = ycb_ids()
    study_objs = ([o for o in ("003_cracker_box", "025_mug", "035_power_drill") if o in ycb]
                  if len(set(ycb) & {"003_cracker_box", "025_mug", "035_power_drill"}) == 3
                  else ["prism_6x6x6", "prism_20x6x5", "lego_l_assembly"])
    study_dir = out_dir / "demo_study"
    fig_dir = Path(args.figures)
    print(f"study: {', '.join(study_objs)} x {args.poses} poses x {len(POLICY_NAMES)} policies "
          f"({args.workers} workers) -> {study_dir}")
    tasks = make_tasks(study_objs, args.poses, list(POLICY_NAMES), seed=0)
    df = run_benchmark(tasks, study_dir, executor="serial" if args.workers <= 1 else "process",
                       workers=args.workers)
    print(progress_summary(df, tasks).to_string())
    rc = report_main([str(study_dir), "--figures", str(fig_dir)])
    print(f"figures: {fig_dir}/fig10.png (success vs step per object), {fig_dir}/fig11.png (policy/BFS by class); "
          f"tables: {study_dir}/*.csv")
    return rc


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m avlib", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("objects", help="list available object ids (YCB under the YCB root, then procedural)")
    s.set_defaults(func=_cmd_objects)

    s = sub.add_parser("capture", help="fuse depth views of an object and save the state (.npz)")
    s.add_argument("--object", required=True)
    s.add_argument("--yaw", type=float, default=0.0, help="yaw about z, degrees")
    s.add_argument("--pose", type=int, default=0, help="stable pose index")
    s.add_argument("--views", required=True, help='"AZIMUTH,POLAR;AZIMUTH,POLAR" in degrees')
    s.add_argument("--out", required=True, help="output .npz")
    s.add_argument("--rrd", help="also write a rerun recording to this file")
    s.add_argument("--renderer", choices=("open3d", "pybullet"), default=None)
    s.set_defaults(func=_cmd_capture)

    s = sub.add_parser("grasp", help="fuse views, synthesise a grasp, optionally try it in physics")
    s.add_argument("--object", required=True)
    s.add_argument("--yaw", type=float, default=0.0)
    s.add_argument("--pose", type=int, default=0)
    s.add_argument("--views", required=True, help='"AZIMUTH,POLAR;AZIMUTH,POLAR" in degrees')
    s.add_argument("--trial", action="store_true", help="run the physics grasp trial (lift, rotate, shake)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    s.set_defaults(func=_cmd_grasp)

    s = sub.add_parser("episode", help="run one active-vision episode and print its record")
    s.add_argument("--object", required=True)
    s.add_argument("--yaw", type=float, default=0.0)
    s.add_argument("--pose", type=int, default=0)
    s.add_argument("--policy", required=True)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--rrd", help="write a rerun recording of the episode")
    s.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    s.set_defaults(func=_cmd_episode)

    s = sub.add_parser("bench", help="run the benchmark grid (objects x poses x policies), resumable")
    s.add_argument("--objects", required=True, help="comma-separated ids, or paper12 / train / all")
    s.add_argument("--poses", type=int, required=True, help="poses per object")
    s.add_argument("--policies", required=True, help="comma-separated policy names")
    s.add_argument("--workers", type=int, default=1)
    s.add_argument("--executor", choices=("serial", "process", "ray"), default=None,
                   help="default: serial for 1 worker, process otherwise")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", required=True, help="results folder (parquet chunks + manifest.json)")
    s.add_argument("--force", action="store_true", help="allow mixing with results of another configuration")
    s.set_defaults(func=_cmd_bench)

    sub.add_parser("report", help="figures and tables from a results folder: report DIR --figures DIR")
    sub.add_parser("train", help="train the learned policies: train ssl [--poses N] | train dqn [--episodes N]")

    s = sub.add_parser("assets", help="asset management")
    asub = s.add_subparsers(dest="assets_command", required=True)
    f = asub.add_parser("fetch-ycb", help="download YCB google_16k meshes from the official YCB site (online)")
    f.add_argument("--objects", help="comma-separated ids (default: the 12 benchmark objects + 057)")
    f.add_argument("--root", help="destination YCB root (default: assets/ycb)")
    f.add_argument("--base-url", help="a mirror of the YCB site's data/ folder (default: the official site)")
    f.set_defaults(func=_cmd_fetch_ycb)

    s = sub.add_parser("demo", help="the `make demo` job")
    s.add_argument("--object", default=None)
    s.add_argument("--yaw", type=float, default=30.0)
    s.add_argument("--out", default="results")
    s.add_argument("--renderer", choices=("open3d", "pybullet"), default=None)
    s.add_argument("--poses", type=int, default=5, help="poses per object in the demo study (0: capture only)")
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--figures", default="figures/demo")
    s.set_defaults(func=_cmd_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "report":  # its own parser (avlib.report)
        from .report import report_main

        return report_main(argv[1:])
    if argv and argv[0] == "train":  # train ssl ... / train dqn ... (their own parsers)
        what = argv[1] if len(argv) > 1 else ""
        if what == "dqn":
            from .dqn import train_dqn_main

            return train_dqn_main(argv[2:])
        if what == "ssl":
            from .ssl import train_ssl_main

            return train_ssl_main(argv[2:])
        print("usage: python -m avlib train {ssl,dqn} [options]  (see --help of each)", file=sys.stderr)
        return 2
    args = build_parser().parse_args(argv)
    if getattr(args, "command", None) == "bench" and args.executor is None:
        args.executor = "serial" if args.workers <= 1 else "process"
    from .perception import PerceptionError
    from .sim import SettleError

    try:
        return int(args.func(args) or 0)
    except (ObjectError, InvalidViewpointError, PerceptionError, SettleError, ValueError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
