"""Command line: `python -m avlib <command>` (the contract of docs/method.md M9.1)."""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from avlib.cli_errors import (
    UsageError,
    check_out_dir,
    check_out_file,
    fix_negative_values,
    print_error,
    print_interrupted,
)
from avlib.geometry import Viewpoint, move, parse_views


def _note_open_mesh(object_id: str) -> None:
    """A `note:` on stderr when the object's mesh has holes (avlib.sim.objects.open_mesh_note)."""
    from avlib.sim.objects import check_meshes, get_object, open_mesh_note

    n = check_meshes([object_id])[object_id]["open_edges"]
    if n:
        print(f"note: {open_mesh_note(get_object(object_id), n)}", file=sys.stderr)


def _cmd_objects(args: argparse.Namespace) -> int:
    from avlib.sim.objects import available_objects

    for oid in available_objects():
        print(oid)
    return 0


def _cmd_capture(args: argparse.Namespace) -> int:
    from avlib.perception.capture import capture, save_npz, save_rrd
    from avlib.sim.scene import Scene

    views = parse_views(args.views)
    for vp in views:  # fail before building the scene
        from avlib.geometry import check_valid

        check_valid(vp)
    check_out_file(args.out, "--out")
    if args.rrd:
        check_out_file(args.rrd, "--rrd")
    _note_open_mesh(args.object)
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
    from avlib.episode.engine import run_episode, save_episode_rrd
    from avlib.policies.replay import ReplayPolicy
    from avlib.sim.scene import Scene
    from avlib.study.dispatch import BFS, preset_synthesizer, run_named_episode

    if args.rrd:
        check_out_file(args.rrd, "--rrd")
    _note_open_mesh(args.object)
    with Scene(args.object, yaw_deg=args.yaw, pose_index=args.pose) as scene:
        rec = run_named_episode(scene, args.policy, seed=args.seed, grasp_preset=args.grasp_preset)
        print(json.dumps(rec.to_json()), flush=True)  # first: the record is not lost if the recording fails
        if args.rrd:
            if args.policy == BFS:  # BFS keeps no views: replay its optimal path for the recording
                rec_views = run_episode(scene, ReplayPolicy(rec.path), seed=args.seed,
                                        synthesizer=preset_synthesizer(args.grasp_preset))
                save_episode_rrd(rec_views, args.rrd)
            else:
                save_episode_rrd(rec, args.rrd)
    return 0


def _cmd_grasp(args: argparse.Namespace) -> int:
    import time

    from avlib.grasp.presets import grasp_preset
    from avlib.grasp.synthesis import synthesize
    from avlib.perception.capture import capture
    from avlib.sim.scene import Scene

    views = parse_views(args.views)
    gcfg = grasp_preset(args.grasp_preset)
    _note_open_mesh(args.object)
    with Scene(args.object, yaw_deg=args.yaw, pose_index=args.pose) as scene:
        cap = capture(scene, views)
        t0 = time.perf_counter()
        info: dict = {}
        g = synthesize(cap.state, gcfg, info=info)
        out = {"grasp": None if g is None else g.to_json(), "object_pose": scene.object_pose.tolist(),
               "mesh_path": str(scene.spec.mesh_path), "grasp_s": time.perf_counter() - t0,
               # the grasp funnel: counts after each stage, and where it ended ("chosen", or the stage that
               # removed the last candidate: avlib.grasp.synthesis.FUNNEL_STAGES)
               "funnel": {k: v for k, v in info.items() if k.startswith("n_") or k == "stage"}}
        if args.trial:
            from avlib.sim.trial import try_grasp

            if g is None:
                out["trial"] = {"lift": False, "rotate": False, "shake": False, "reason": "no grasp found"}
            else:
                out["trial"] = try_grasp(scene, g, seed=args.seed).to_json()
    print(json.dumps(out))
    return 0


def _check_count(n: int, flag: str, example: str) -> None:
    """UsageError unless n >= 1."""
    if n < 1:
        raise UsageError(f"{flag} must be >= 1, got {n} ({example})")


def _cap_workers(workers: int, flag: str = "--workers") -> int:
    """Workers >= 1 (else UsageError), capped at the machine's cores with a note on stderr."""
    _check_count(workers, flag, f"use 1 to {os.cpu_count() or 1} on this machine")
    cores = os.cpu_count() or 1
    if workers > cores:
        print(f"note: {flag} {workers} capped at {cores}, the number of cores of this machine", file=sys.stderr)
    return min(workers, cores)


def _cmd_bench(args: argparse.Namespace) -> int:
    from avlib.sim.objects import check_meshes, get_object, open_mesh_note, resolve_objects
    from avlib.study.dispatch import check_episode_names, episode_fn_for
    from avlib.study.runner import progress_summary, run_benchmark
    from avlib.study.tasks import make_tasks

    _check_count(args.poses, "--poses", "poses per object, e.g. --poses 5")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    args.workers = _cap_workers(args.workers)
    check_out_dir(args.out, "--out")
    objects = resolve_objects(args.objects)
    for oid, m in check_meshes(objects).items():  # a broken mesh is a setup error: stop before any episode runs
        if m["open_edges"]:
            print(f"note: {open_mesh_note(get_object(oid), m['open_edges'])}", file=sys.stderr)
    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    if not policies:
        raise UsageError("--policies is empty (give comma-separated names, e.g. --policies random,bfs)")
    check_episode_names(policies)  # fail early, with the clear error, on unknown or unavailable policies
    tasks = make_tasks(objects, args.poses, policies, seed=args.seed)
    df = run_benchmark(tasks, args.out, executor=args.executor, workers=args.workers, force=args.force,
                       retry_errors=not args.keep_errors, episode_fn=episode_fn_for(args.grasp_preset))
    print(progress_summary(df, tasks).to_string())
    print(f"results: {args.out} ({len(df)} rows)")
    return 0


def _cmd_fetch_ycb(args: argparse.Namespace) -> int:
    from avlib.paths import assets_dir
    from avlib.sim.objects import YCB_ENV
    from avlib.sim.ycb_fetch import PAPER_OBJECTS, fetch_ycb

    root = check_out_dir(Path(args.root) if args.root else assets_dir() / "ycb", "--root")
    objs = args.objects.split(",") if args.objects else list(PAPER_OBJECTS)
    folders = fetch_ycb(objs, root, **({"base_url": args.base_url} if args.base_url else {}))
    print(f"{len(folders)} object(s) under {root}; use them with {YCB_ENV}={root} (or leave them in assets/ycb/)")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from avlib.perception.capture import capture, save_npz, save_rrd
    from avlib.sim.objects import ycb_ids
    from avlib.sim.scene import Scene

    obj = args.object or ("003_cracker_box" if "003_cracker_box" in ycb_ids() else "prism_10x8x4")
    out_dir = check_out_dir(args.out, "--out")
    check_out_dir(args.figures, "--figures")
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
    from avlib.study import presets
    from avlib.study.runner import progress_summary, run_benchmark
    from avlib.study.tasks import make_tasks

    study = presets.demo(args.poses, args.workers)
    study_dir = out_dir / "demo_study"
    fig_dir = Path(args.figures)
    print(f"study: {', '.join(study.objects)} x {study.poses} poses x {len(study.policies)} policies "
          f"({study.workers} workers) -> {study_dir}")
    tasks = make_tasks(study.objects, study.poses, study.policies, seed=study.seed)
    df = run_benchmark(tasks, study_dir, executor=study.executor, workers=study.workers)
    print(progress_summary(df, tasks).to_string())
    rc = _report(study_dir, fig_dir)
    if rc:
        return rc
    print(f"figures: {fig_dir}/fig10.png (success vs step per object), {fig_dir}/fig11.png (policy/BFS by class); "
          f"tables: {study_dir}/*.csv")
    return 0


def _report(results_dir: str | Path, figures_dir: str | Path | None, classes: str = "computed",
            time: str = "policy", readme: str | Path | None = None, tables: str | Path | None = None) -> int:
    """Write the report (and the README's comparison tables); any error is one `error:` line and exit code 2
    (AVLIB_DEBUG=1 re-raises)."""
    from avlib.metrics.report import ReportError, write_report

    try:
        write_report(results_dir, figures_dir, classes=classes, time=time, readme=readme, tables_dir=tables)
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. a read-only results folder: the tables can go elsewhere
        if os.environ.get("AVLIB_DEBUG"):
            raise
        print(f"error: cannot write {exc.filename or 'a report file'}: {exc.strerror or exc} (give writable "
              "folders with --tables TDIR and --figures FIGDIR)", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - one line, AVLIB_DEBUG=1 re-raises
        return print_error(exc)
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    return _report(args.dir, args.figures, classes=args.classes, time=args.time, readme=args.readme,
                   tables=args.tables)


def _cmd_train_ssl(args: argparse.Namespace) -> int:
    import time

    from avlib.learning.fitting import parse_components, train_all
    from avlib.learning.selfsup import (
        DATA_FILE,
        GEN_DIR,
        PARAMS_FILE,
        GenParams,
        SSLError,
        generate,
        generation_stats,
        load_generated,
        write_data,
    )
    from avlib.policies.models import ssl_model_dir

    nc = parse_components(args.components)  # a ValueError is main's `error:` line, exit 2
    if not args.train_only:
        from avlib.sim.objects import resolve_objects

        _check_count(args.poses, "--poses", "random poses per training object, e.g. --poses 20")
        args.workers = _cap_workers(args.workers)
        resolve_objects(args.objects)  # an unknown object: the ObjectError line, before any work
    out = check_out_dir(ssl_model_dir(args.out), "--out")
    t0 = time.perf_counter()
    try:
        if not args.train_only:
            objs = [o.strip() for o in args.objects.split(",") if o.strip()]
            generate(args.poses, out, objects=objs, seed=args.seed, workers=args.workers, executor=args.executor,
                     params=GenParams(tree=args.tree), progress=not args.no_progress)
        elif (out / GEN_DIR / PARAMS_FILE).is_file():  # e.g. after an interrupted generation: rebuild the table
            write_data(load_generated(out / GEN_DIR), out / DATA_FILE)
        gen_s = time.perf_counter() - t0
        meta = train_all(out, nc, args.seed)
    except SSLError as e:  # too little data, mixed parameters: one line, exit 2 like every other error
        print_error(e)
        return 2
    summary = {"out": str(out), "generation_s": round(gen_s, 1),
               **({"generation": generation_stats(out / GEN_DIR)} if (out / GEN_DIR).is_dir() else {}),
               **{k: {f: v.get(f) for f in ("n_rows", "n_poses", "label_counts", "n_components_fitted",
                                             "train_accuracy", "held_out_accuracy")} for k, v in meta.items()}}
    print(json.dumps(summary, indent=2))
    return 0


def _cmd_train_dqn(args: argparse.Namespace) -> int:
    import torch

    from avlib.learning.dqn import DQNSettings, curve_summary, train_dqn
    from avlib.learning.gym_env import ActiveVisionEnv
    from avlib.policies.models import DQN_MODEL_FILE
    from avlib.sim.objects import resolve_objects

    if args.episodes < 1:
        args.parser.error("--episodes must be >= 1")
    check_out_dir(args.out, "--out")
    torch.set_num_threads(max(1, args.threads))
    objects = resolve_objects(args.objects)  # an ObjectError is main's `error:` line, exit 2
    start = None
    if args.start:
        from avlib.geometry import InvalidViewpointError, check_valid

        try:
            az, pol = (float(x) for x in args.start.split(","))
        except ValueError:
            args.parser.error(f"--start must be AZ,POLAR in degrees, got {args.start!r}")
        try:
            check_valid(Viewpoint(az, pol))
        except InvalidViewpointError as exc:
            raise UsageError(f"--start {args.start}: {exc}") from None
        start = (az, pol)
    if args.double and args.target_sync <= 0:
        raise UsageError("--double needs a target network (add --target-sync K, e.g. --target-sync 100)")
    settings = DQNSettings(target_sync=args.target_sync, loss="huber" if args.huber else "mse", double=args.double)
    env = ActiveVisionEnv(objects, start=start)
    try:
        _, rows = train_dqn(env, episodes=args.episodes, seed=args.seed, out_dir=Path(args.out), settings=settings,
                            resume=not args.no_resume)
    finally:
        env.close()
    print(json.dumps({"model": str(Path(args.out) / DQN_MODEL_FILE), "episodes": len(rows),
                      "last_100": curve_summary(rows[-100:])}))
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from avlib.reproduce import STAGES, ReproduceError, describe_machine, machine_info, make_plan, reproduce, where

    stages = tuple(x.strip() for x in args.stages.split(",") if x.strip()) if args.stages else STAGES
    bad = [x for x in stages if x not in STAGES]
    if bad:
        print(f"error: unknown stage(s) {', '.join(bad)} (choose from {','.join(STAGES)})", file=sys.stderr)
        return 2
    workers = _cap_workers(args.workers)
    if args.out:
        check_out_dir(args.out, "--out")
    plan = make_plan(args.smoke, args.out, workers=workers)
    print(f"reproduce ({'smoke' if plan.smoke else 'full size'}): stages {','.join(stages)}; record {plan.state}")
    print(f"machine: {describe_machine(machine_info())} (wall times depend on it; each stage records it)")
    try:
        state = reproduce(plan, stages, progress=not args.no_progress)
    except ReproduceError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    total = sum(float(state["stages"][s].get("seconds", 0)) for s in stages if s in state["stages"])
    print(f"reproduce: finished in {state['seconds_this_run']:.0f} s; the stages took {total:.0f} s in all "
          "(wall time, every run that worked on them included)")
    for line in where(plan):
        print(f"  {line}")
    return 0


def _add_reproduce_parser(sub) -> None:
    s = sub.add_parser("reproduce", help="the paper end to end: data, fitting, DQN, benchmark, Table 2, report",
                       description="Run the paper's simulation study end to end, one resumable stage after "
                                   "another (data, fit, dqn, bench, table2, report); a rerun skips finished "
                                   "stages and resumes an interrupted one. Full size writes the committed "
                                   "folders (results/models, results/paper12, figures/paper12) unless --out "
                                   "is given; --smoke runs the same chain in minutes under --out (default "
                                   "results/reproduce_smoke).")
    s.add_argument("--smoke", action="store_true", help="smoke sizes (minutes) instead of the paper's")
    s.add_argument("--out", default=None, help="folder for everything (full size default: the committed folders)")
    s.add_argument("--stages", default=None, help="comma-separated subset of data,fit,dqn,bench,table2,report")
    s.add_argument("--workers", type=int, default=2, help="worker processes for data and bench (default 2)")
    s.add_argument("--no-progress", action="store_true", help="no progress bars")
    s.set_defaults(func=_cmd_reproduce, parser=s)


def _add_report_parser(sub) -> None:
    s = sub.add_parser("report", help="figures and tables from a results folder: report DIR --figures DIR",
                       description="Figure 10/11, difficulty classes, Tables 1/2 and the comparison with the "
                                   "paper (comparison.md) from a result folder")
    s.add_argument("dir", help="result folder written by `python -m avlib bench` (parquet chunks)")
    s.add_argument("--figures", default=None, help="folder for the PNG figures (default: DIR/figures)")
    s.add_argument("--tables", default=None, metavar="TDIR",
                   help="folder for the CSV/markdown tables and comparison.md (default: DIR)")
    s.add_argument("--classes", choices=("computed", "paper"), default="computed",
                   help="difficulty classes for Figure 11: from this data's Random/BFS ratio (default) or the "
                        "paper's list")
    s.add_argument("--time", choices=("policy", "total"), default="policy",
                   help="Table 1 time per search: summed policy_s (default) or all timers")
    s.add_argument("--readme", default=None, metavar="README.md",
                   help="also write the comparison with the paper (DIR/comparison.md) into this file, replacing "
                        "only what is between <!-- comparison:begin --> and <!-- comparison:end -->")
    s.set_defaults(func=_cmd_report)


def _add_train_parsers(sub) -> None:
    from avlib.paths import models_dir
    from avlib.policies.models import DQN_SEED
    from avlib.study.presets import TRAIN_PRISMS

    t = sub.add_parser("train", help="train the learned policies: train ssl [--poses N] | train dqn [--episodes N]",
                       description="Train the learned policies: `train ssl` (self-supervised data, then the "
                                   "pca_lda and pca_lr models) or `train dqn` (the deep Q-network); "
                                   "`train ssl --help` and `train dqn --help` list their options.")
    tsub = t.add_subparsers(dest="train_command", required=True, metavar="{ssl,dqn}")
    p = tsub.add_parser("ssl", help="self-supervised data and the PCA policies",
                        description="generate self-supervised training data (resumable) and fit the "
                                    "pca_lda and pca_lr policies")
    p.add_argument("--poses", type=int, default=1000, help="random poses per training prism (paper: 1000)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1; at most the cores)")
    p.add_argument("--executor", choices=("serial", "process", "ray"), default=None,
                   help="default: serial for 1 worker, process otherwise")
    p.add_argument("--out", default=None, help="model folder (default $AVLIB_MODELS/ssl or results/models/ssl)")
    p.add_argument("--components", default="26",
                   help="PCA components (26, the paper) or a variance fraction (0.85, the original code)")
    p.add_argument("--seed", type=int, default=0, help="seed of the poses and of the fitting (default 0)")
    p.add_argument("--objects", default=",".join(TRAIN_PRISMS), help="comma-separated training objects")
    p.add_argument("--tree", choices=("d0", "d1", "d2"), default="d2", help="home-pose tree (default d2)")
    p.add_argument("--train-only", action="store_true", help="skip generation; fit on the stored data")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_cmd_train_ssl)
    p = tsub.add_parser("dqn", help="the deep Q-network",
                        description="Train the paper's deep Q-learning viewpoint policy on "
                                    "avlib/ActiveVision-v0 (resumes from OUT/checkpoint.pt).")
    p.add_argument("--episodes", type=int, default=1300, help="training episodes (paper: about 1300)")
    p.add_argument("--seed", type=int, default=DQN_SEED,
                   help=f"training seed (default {DQN_SEED}, the committed model's; docs/choices.md C29)")
    p.add_argument("--out", default=str(models_dir("dqn")), help="output folder")
    p.add_argument("--objects", default="train",
                   help="comma-separated object ids, or train / paper12 / all (default: the six training objects)")
    p.add_argument("--start", default=None, metavar="AZ,POLAR",
                   help="start viewpoint in degrees (default: the benchmark start 180,25.714; original: 180,45)")
    p.add_argument("--target-sync", type=int, default=0, help="target network sync period (0: paper, none)")
    p.add_argument("--huber", action="store_true", help="Huber loss instead of the paper's MSE")
    p.add_argument("--double", action="store_true",
                   help="double DQN (needs --target-sync K > 0: the target network values the online argmax)")
    p.add_argument("--no-resume", action="store_true", help="ignore an existing checkpoint")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.set_defaults(func=_cmd_train_dqn, parser=p)


VIEWS_HELP = ('"AZIMUTH,POLAR;AZIMUTH,POLAR" in degrees, polar 0..85 (a negative first azimuth: '
              '--views=-10,30 or --views -10,30)')


# the names of avlib.grasp.presets.GRASP_PRESETS (not imported here: the parser stays light; a test checks them)
GRASP_PRESET_CHOICES = ("paper", "robust")


def _add_grasp_preset(s: argparse.ArgumentParser) -> None:
    s.add_argument("--grasp-preset", choices=GRASP_PRESET_CHOICES, default="paper",
                   help="grasp synthesiser: paper (default, the paper's) or robust (novel shapes; docs/method.md M3.12)")


def _object_help() -> str:
    from avlib.sim.objects import PAPER12, procedural_ids

    return (f"Objects: the YCB ids under the YCB root (AVLIB_YCB_ROOT; the paper's: {', '.join(PAPER12)}) and the "
            f"procedural {', '.join(procedural_ids())}; `python -m avlib objects` lists those available")


def _policy_help() -> str:
    from avlib.policies import DQN_ENSEMBLES, DQN_VARIANTS, NO_REVISIT, NR_SUFFIX, POLICY_NAMES
    from avlib.policies.models import SSL_MULTI_KINDS

    extra = [*SSL_MULTI_KINDS, *DQN_VARIANTS, *DQN_ENSEMBLES, *(f"{n}{NR_SUFFIX}" for n in NO_REVISIT)]
    return (f"Policies: {', '.join(POLICY_NAMES)} (the paper's); beyond the paper {', '.join(extra)} (README); or "
            "one registered through AVLIB_POLICY_MODULES")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m avlib", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("objects", help="list available object ids (YCB under the YCB root, then procedural)")
    s.set_defaults(func=_cmd_objects)

    scene_args = argparse.ArgumentParser(add_help=False)  # the scene of capture, grasp and episode
    scene_args.add_argument("--object", required=True, metavar="ID", help="object id. " + _object_help())
    scene_args.add_argument("--yaw", type=float, default=0.0, metavar="DEG",
                            help="turn of the object about the vertical axis, degrees (default 0)")
    scene_args.add_argument("--pose", type=int, default=0, metavar="K", help="stable pose index (default 0)")

    s = sub.add_parser("capture", parents=[scene_args], help="fuse depth views of an object and save the state (.npz)")
    s.add_argument("--views", required=True, help=VIEWS_HELP)
    s.add_argument("--out", required=True, help="output .npz")
    s.add_argument("--rrd", help="also write a rerun recording to this file")
    s.add_argument("--renderer", choices=("open3d", "convex", "pybullet"), default=None)
    s.set_defaults(func=_cmd_capture)

    s = sub.add_parser("grasp", parents=[scene_args],
                       help="fuse views, synthesise a grasp, optionally try it in physics")
    s.add_argument("--views", required=True, help=VIEWS_HELP)
    s.add_argument("--trial", action="store_true", help="run the physics grasp trial (lift, rotate, shake)")
    s.add_argument("--seed", type=int, default=0, help="seed of the physics trial (default 0)")
    s.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    _add_grasp_preset(s)
    s.set_defaults(func=_cmd_grasp)

    s = sub.add_parser("episode", parents=[scene_args], help="run one active-vision episode and print its record")
    s.add_argument("--policy", required=True, metavar="NAME", help=_policy_help())
    s.add_argument("--seed", type=int, default=0, help="episode seed (default 0; random and dqn use it)")
    s.add_argument("--rrd", help="write a rerun recording of the episode")
    s.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    _add_grasp_preset(s)
    s.set_defaults(func=_cmd_episode)

    s = sub.add_parser("bench", help="run the benchmark grid (objects x poses x policies), resumable")
    s.add_argument("--objects", required=True, metavar="LIST",
                   help="comma-separated ids, or paper12 / devset / train / all. " + _object_help())
    s.add_argument("--poses", type=int, required=True, help="poses per object (>= 1)")
    s.add_argument("--policies", required=True, metavar="LIST", help="comma-separated names. " + _policy_help())
    s.add_argument("--workers", type=int, default=1, help="worker processes (default 1; at most the cores)")
    s.add_argument("--executor", choices=("serial", "process", "ray"), default=None,
                   help="default: serial for 1 worker, process otherwise")
    s.add_argument("--seed", type=int, default=0, help="grid seed: pose yaws and episode seeds (default 0)")
    s.add_argument("--out", required=True, help="results folder (parquet chunks + manifest.json)")
    s.add_argument("--force", action="store_true", help="allow mixing with results of another configuration")
    s.add_argument("--keep-errors", action="store_true",
                   help="keep the stored episodes that raised an error (default: a rerun runs them again)")
    _add_grasp_preset(s)
    s.set_defaults(func=_cmd_bench)

    _add_report_parser(sub)
    _add_train_parsers(sub)
    _add_reproduce_parser(sub)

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
    s.add_argument("--renderer", choices=("open3d", "convex", "pybullet"), default=None)
    s.add_argument("--poses", type=int, default=5, help="poses per object in the demo study (0: capture only)")
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--figures", default="figures/demo")
    s.set_defaults(func=_cmd_demo)
    return p


EXIT_TERMINATED = 143  # 128 + SIGTERM, as a shell reports a process killed by it


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; every error is one `error: <what> (<what to do>)` line and exit code 2, Ctrl-C exit code
    130, SIGTERM the same clean stop with exit code 143 (avlib.cli_errors; AVLIB_DEBUG=1 shows the traceback
    instead)."""
    argv = fix_negative_values(list(sys.argv[1:] if argv is None else argv))
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2, message already printed)
        return int(exc.code or 0)
    if getattr(args, "command", None) == "bench" and args.executor is None:
        args.executor = "serial" if args.workers <= 1 else "process"
    terminated: list[bool] = []
    installed, previous = False, None

    def on_term(*_) -> None:  # once: a second SIGTERM kills at once (the default)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        terminated.append(True)
        raise KeyboardInterrupt

    with contextlib.suppress(ValueError):  # not the main thread (main() called from a thread): keep the default
        previous, installed = signal.signal(signal.SIGTERM, on_term), True
    try:
        return int(args.func(args) or 0)
    except SystemExit as exc:  # parser.error() inside a handler: the message is printed
        return int(exc.code or 0) if isinstance(exc.code, int) or exc.code is None else print_error(exc)
    except KeyboardInterrupt as exc:  # Ctrl-C (130), or SIGTERM (kill PID; 143): the same clean stop
        code = print_interrupted(exc)
        return EXIT_TERMINATED if terminated else code
    except BrokenPipeError:  # the reader went away (e.g. `| head`): nothing to say; as a tool killed by SIGPIPE
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except Exception as exc:  # noqa: BLE001 - the contract: one line, never a traceback
        return print_error(exc)
    finally:
        if installed:  # None: a handler set outside Python; the default is the closest
            signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)

if __name__ == "__main__":
    sys.exit(main())
