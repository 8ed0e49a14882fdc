"""`python -m avlib reproduce`: the paper's simulation study end to end, one resumable stage after another.

Stages, in order (full size = the paper's; `smoke=True` = the same chain in minutes):

    data    self-supervised training data (avlib.learning.selfsup.generate; resumable per pose)
    fit     PCA+LDA and PCA+LR on that data (avlib.learning.fitting.train_all; seconds)
    dqn     the Q-network (avlib.learning.dqn.train_dqn; resumes from its checkpoint every 50 episodes)
    bench   the benchmark grid with every policy (avlib.study.run_benchmark; resumable per episode)
    table2  Table 2 in simulation (avlib.study.table2.run_table2; a minute, re-run whole if interrupted)
    report  figures, tables and the comparison with the paper (avlib.metrics.report.write_report)

Each finished stage is recorded in <out>/reproduce.json with its parameters and its wall seconds; a rerun skips the
finished stages whose parameters are unchanged and resumes the one that was interrupted. The running stage's
seconds are kept in the record's "running" entry (every HEARTBEAT_S, and at an interrupt), so a resumed stage's
"seconds" add up all its segments ("segments", "seconds_last_segment"). Wall times depend on the machine: each
finished stage records the one its last segment ran on ("machine": `machine_info`). Folders: at full size the committed
ones (results/models/{ssl,dqn}, results/paper12, figures/paper12); at smoke size everything goes under `out`
(default results/reproduce_smoke), and the benchmark's learned policies read the models trained there.
"""
from __future__ import annotations

import json
import os
import platform
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from avlib.files import atomic_write
from avlib.paths import FIGURES_DIR, MODELS_ENV, RESULTS_DIR, models_root
from avlib.policies import NO_REVISIT, NR_SUFFIX
from avlib.policies.models import DQN_SEED

STAGES: tuple[str, ...] = ("data", "fit", "dqn", "bench", "table2", "report")
STATE_FILE = "reproduce.json"
SMOKE_DIR = RESULTS_DIR / "reproduce_smoke"


@dataclass(frozen=True)
class Plan:
    """What each stage runs and where it writes (paths absolute)."""

    smoke: bool
    models: Path  # models root: <models>/ssl and <models>/dqn
    bench: Path  # benchmark store (also Table 2's trials.parquet and the report's tables)
    figures: Path
    state: Path  # the stage record (reproduce.json)
    ssl_objects: tuple[str, ...]
    ssl_poses: int
    ssl_components: int | float
    dqn_objects: tuple[str, ...]
    dqn_episodes: int
    dqn_max_moves: int
    bench_objects: tuple[str, ...]
    bench_poses: int
    policies: tuple[str, ...]
    table2_objects: tuple[str, ...] | None
    table2_policies: tuple[str, ...]
    table2_trials: int
    workers: int
    seed: int = 0
    dqn_seed: int = DQN_SEED  # the Q-network's training seed (the committed model's; smoke: 0)

    def params(self, stage: str) -> dict:
        """The parameters a finished stage is recorded with (a change re-runs it)."""
        p = {"data": {"objects": self.ssl_objects, "poses": self.ssl_poses, "seed": self.seed},
             "fit": {"components": self.ssl_components, "seed": self.seed},
             "dqn": {"objects": self.dqn_objects, "episodes": self.dqn_episodes, "max_moves": self.dqn_max_moves,
                     "seed": self.dqn_seed},
             "bench": {"objects": self.bench_objects, "poses": self.bench_poses, "policies": self.policies,
                       "seed": self.seed},
             "table2": {"objects": self.table2_objects, "policies": self.table2_policies,
                        "trials": self.table2_trials, "seed": self.seed},
             "report": {}}[stage]
        return json.loads(json.dumps(p))  # tuples -> lists, as stored


def make_plan(smoke: bool = False, out: str | Path | None = None, workers: int = 2) -> Plan:
    """The full-size plan (the paper's sizes, committed folders) or the smoke plan (minutes, under `out`)."""
    from avlib.study import presets

    bench, train, t2 = presets.benchmark(smoke), presets.training(smoke), presets.table2(smoke)
    if smoke:
        root = Path(out) if out is not None else SMOKE_DIR
        return Plan(True, root / "models", root / "bench", root / "figures", root / STATE_FILE,
                    ssl_objects=train.objects, ssl_poses=max(train.poses, 4), ssl_components=0.85,
                    dqn_objects=train.dqn_objects, dqn_episodes=train.dqn_episodes,
                    dqn_max_moves=train.dqn_max_moves, bench_objects=bench.objects, bench_poses=bench.poses,
                    policies=tuple(dict.fromkeys([*bench.policies, "pca_lda", "pca_lr", "dqn"])),
                    table2_objects=t2.objects, table2_policies=t2.policies, table2_trials=t2.trials,
                    workers=1)
    root = Path(out) if out is not None else None
    return Plan(False, root / "models" if root else models_root(), root / "paper12" if root else presets.committed("paper12"),
                root / "figures" if root else FIGURES_DIR / "paper12",
                (root if root else RESULTS_DIR) / STATE_FILE,
                ssl_objects=train.objects, ssl_poses=train.poses, ssl_components=26,
                dqn_objects=train.dqn_objects, dqn_episodes=train.dqn_episodes, dqn_max_moves=train.dqn_max_moves,
                bench_objects=bench.objects, bench_poses=bench.poses, policies=bench.policies,
                table2_objects=t2.objects, table2_policies=t2.policies, table2_trials=t2.trials,
                workers=workers, dqn_seed=train.dqn_seed)


def machine_info() -> dict:
    """What a stage's wall time depends on: the machine (avlib.study.store.host_info: CPU model and its family,
    model and stepping numbers, logical CPUs usable and in all, platform) and the Python version."""
    from avlib.study.store import host_info

    return {**host_info(), "python": platform.python_version()}


def describe_machine(m: dict) -> str:
    """One line for the log: 'AMD EPYC (family 26 model 2 stepping 1), 2 of 2 logical CPUs, Linux-..., Python 3.11.7'."""
    cpu = m.get("cpu") or "unknown CPU"
    if m.get("cpu_id"):
        cpu += f" ({m['cpu_id']})"
    return (f"{cpu}, {m.get('cpus_usable')} of {m.get('cpu_count')} logical CPUs, {m.get('platform')}, "
            f"Python {m.get('python')}")


def _load_state(path: Path) -> dict:
    if not path.is_file():
        return {"stages": {}, "running": {}}
    try:
        st = json.loads(path.read_text())
    except ValueError:
        raise ReproduceError(f"{path} is not valid JSON: move it aside and rerun (finished stages resume from "
                             "their own stores)") from None
    if not isinstance(st, dict) or not isinstance(st.get("stages"), dict) or \
            not all(isinstance(v, dict) for v in st["stages"].values()):
        raise ReproduceError(f"{path} is not a reproduce record: move it aside and rerun (finished stages resume "
                             "from their own stores)")
    run = st.get("running")
    if not (isinstance(run, dict) and all(isinstance(v, dict) for v in run.values())):
        st["running"] = {}  # none, or unreadable: earlier segments' seconds are not counted
    return st


class ReproduceError(RuntimeError):
    """A stage cannot run (missing input, unreadable record); the message says what to do."""


def _with_models(plan: Plan, fn: Callable[[], object]) -> object:
    """Run fn with AVLIB_MODELS pointing at the plan's models root (the policies and the workers read it)."""
    old = os.environ.get(MODELS_ENV)
    os.environ[MODELS_ENV] = str(plan.models)
    try:
        return fn()
    finally:
        if old is None:
            os.environ.pop(MODELS_ENV, None)
        else:
            os.environ[MODELS_ENV] = old


def run_stage(stage: str, plan: Plan, progress: bool = True) -> dict:
    """Run one stage of `plan` (resuming what its store already holds); returns a summary for the record."""
    if stage == "data":
        from avlib.learning.selfsup import generate

        df = generate(plan.ssl_poses, plan.models / "ssl", objects=plan.ssl_objects, seed=plan.seed,
                      workers=plan.workers, progress=progress)
        return {"rows": int(len(df)), "folder": str(plan.models / "ssl")}
    if stage == "fit":
        from avlib.learning.fitting import train_all

        meta = train_all(plan.models / "ssl", plan.ssl_components, plan.seed)
        return {k: {"n_rows": v["n_rows"], "held_out_accuracy": v.get("held_out_accuracy")} for k, v in meta.items()}
    if stage == "dqn":
        from avlib.learning.dqn import curve_summary, train_dqn
        from avlib.learning.gym_env import ActiveVisionEnv

        env = ActiveVisionEnv(list(plan.dqn_objects), max_moves=plan.dqn_max_moves)
        try:
            _, rows = train_dqn(env, episodes=plan.dqn_episodes, seed=plan.dqn_seed, out_dir=plan.models / "dqn",
                                log=print if progress else None)
        finally:
            env.close()
        return {"episodes": len(rows), "last_100": curve_summary(rows[-100:])}
    if stage == "bench":
        from avlib.study.runner import run_benchmark
        from avlib.study.tasks import make_tasks

        tasks = make_tasks(list(plan.bench_objects), plan.bench_poses, list(plan.policies), seed=plan.seed)
        executor = "serial" if plan.workers <= 1 else "process"
        df = _with_models(plan, lambda: run_benchmark(tasks, plan.bench, executor=executor, workers=plan.workers,
                                                       progress=progress, retry_errors=True))
        errors = int((df["error"].fillna("").astype(str) != "").sum()) if "error" in df else 0
        return {"rows": int(len(df)), "errors": errors, "folder": str(plan.bench)}
    if stage == "table2":
        from avlib.study.table2 import run_table2

        df = _with_models(plan, lambda: run_table2(plan.table2_objects, policies=plan.table2_policies,
                                                   trials=plan.table2_trials, seed=plan.seed, out=plan.bench,
                                                   progress=progress))
        return {"trials": int(len(df))}
    if stage == "report":
        from avlib.metrics.report import write_report

        write_report(plan.bench, plan.figures)
        return {"figures": str(plan.figures), "tables": str(plan.bench)}
    raise ValueError(f"unknown stage {stage!r}; stages are {', '.join(STAGES)}")


# what each stage reads from the stages before it (a stage is stale when one of them changes)
DEPENDS: dict[str, tuple[str, ...]] = {"data": (), "fit": ("data",), "dqn": (), "bench": ("fit", "dqn"),
                                       "table2": ("dqn",), "report": ("bench", "table2")}
LEARNED = NO_REVISIT + tuple(f"{p}{NR_SUFFIX}" for p in NO_REVISIT)
"""Policies whose rows depend on trained models (the paper's three, the registered variants and their no-revisit
forms; a store holding rows of any of them is not mixed with rows of retrained models)."""


def _dependents(stage: str) -> set[str]:
    """Every stage that reads `stage`'s output, directly or through others."""
    out: set[str] = set()
    todo = [stage]
    while todo:
        s = todo.pop()
        for t, deps in DEPENDS.items():
            if s in deps and t not in out:
                out.add(t)
                todo.append(t)
    return out


def _input_files(stage: str, plan: Plan) -> list[Path]:
    ssl, dqn = plan.models / "ssl", plan.models / "dqn"
    return {"data": [], "fit": [ssl / "data.parquet"], "dqn": [],
            "bench": [ssl / "pca_lda.joblib", ssl / "pca_lr.joblib", dqn / "dqn.pt"],
            "table2": [dqn / "dqn.pt"], "report": []}[stage]


def _fingerprints(stage: str, plan: Plan) -> dict[str, str | None]:
    """sha256 of every file the stage reads (None when missing)."""
    from avlib.files import file_sha256

    return {p.name: (file_sha256(p) if p.is_file() else None) for p in _input_files(stage, plan)}


def _outputs_present(stage: str, plan: Plan) -> bool:
    """Whether what the stage wrote is still there (a deleted output makes the stage run again)."""
    ssl, dqn = plan.models / "ssl", plan.models / "dqn"
    if stage == "data":
        return (ssl / "data.parquet").is_file()
    if stage == "fit":
        return all((ssl / f"{k}.joblib").is_file() for k in ("pca_lda", "pca_lr"))
    if stage == "dqn":
        return (dqn / "dqn.pt").is_file()
    if stage == "bench":
        return plan.bench.is_dir() and any(plan.bench.glob("part-*.parquet"))
    if stage == "table2":
        return (plan.bench / "trials.parquet").is_file()
    return True


def _stored_learned_rows(folder: Path) -> int:
    """Rows of learned policies already in a benchmark store (0 when there is none)."""
    from avlib.study.store import load_results

    if not folder.is_dir() or not any(folder.glob("part-*.parquet")):
        return 0
    df = load_results(folder, decode=False)  # the policy column is all it needs: JSON cells stay undecoded
    return int(df["policy"].isin(LEARNED).sum()) if len(df) else 0


def _finished(stage: str, plan: Plan, state: dict) -> bool:
    """Recorded as finished with the same parameters, the same inputs (file hashes), and its outputs present."""
    done = state["stages"].get(stage)
    return (stage != "report" and isinstance(done, dict) and done.get("params") == plan.params(stage)
            and done.get("inputs") == _fingerprints(stage, plan) and _outputs_present(stage, plan))


def plan_stages(plan: Plan, stages: tuple[str, ...], state: dict) -> list[str]:
    """The stages of `stages` that will run: those not finished (`_finished`) and every requested stage that
    reads one of them."""
    todo = [s for s in STAGES if s in stages]
    run = {s for s in todo if not _finished(s, plan, state)}
    for s in list(run):
        run |= _dependents(s) & set(todo)
    return [s for s in todo if s in run]


def reproduce(plan: Plan, stages: tuple[str, ...] = STAGES, progress: bool = True,
              log: Callable[[str], None] = print) -> dict:
    """Run the stages of `plan` in order, skipping those finished before (same parameters, same input files by
    sha256, outputs present) unless a stage they read runs now. Returns the record: {"stages": {name: {"params",
    "inputs", "summary", "seconds", "segments", "seconds_last_segment", "finished", "machine"}}, "running": {name: {"params",
    "inputs", "segments", "seconds"}} for stages begun but not finished, "seconds_this_run"}. A stage's "seconds"
    is the wall time of all its segments (runs that resumed it with the same parameters and inputs), work redone
    after an interrupt included (Table 2 restarts whole).

    A benchmark store that holds learned-policy rows is never mixed with rows of other models: when the data,
    the fitting or the DQN would run again before the benchmark, nothing runs and a ReproduceError says to move
    the store aside (or to use --out DIR for a fresh run)."""
    unknown = [s for s in stages if s not in STAGES]
    if unknown:
        raise ValueError(f"unknown stage(s) {', '.join(unknown)}; stages are {', '.join(STAGES)}")
    state = _load_state(plan.state)
    todo = [s for s in STAGES if s in stages]
    will = plan_stages(plan, stages, state)
    retrain = [s for s in will if s in ("data", "fit", "dqn")]
    bench_inputs = _fingerprints("bench", plan)
    rec = state["stages"].get("bench") or state["running"].get("bench")  # finished, or begun and interrupted
    swapped = rec is not None and rec.get("inputs") != bench_inputs  # models replaced since
    if "bench" in will and (retrain or swapped) and _stored_learned_rows(plan.bench):
        why = f"this run would train them again ({', '.join(retrain)})" if retrain else \
            "the model files changed since the benchmark ran"
        raise ReproduceError(
            f"{plan.bench} holds learned-policy rows of the models trained before, and {why}: move {plan.bench} "
            "aside and rerun, use --out DIR for a fresh run, or --stages bench,table2,report to keep the models")
    plan.state.parent.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    lock = threading.Lock()

    def save() -> None:
        with lock:  # one writer at a time: the heartbeat thread saves too
            text = json.dumps(state, indent=2).encode()
            atomic_write(plan.state, lambda fh: fh.write(text))

    for i, stage in enumerate(todo):
        head = f"[{i + 1}/{len(todo)}] {stage}"
        if stage not in will:
            log(f"{head}: finished before ({state['stages'][stage].get('seconds', 0):.0f} s), skipped")
            continue
        for later in _dependents(stage) | {stage}:  # their records no longer hold, even if this run stops here
            state["stages"].pop(later, None)
        params, inputs = plan.params(stage), _fingerprints(stage, plan)
        before = _earlier_segments(state["running"].get(stage), params, inputs)
        running = state["running"][stage] = {"params": params, "inputs": inputs, "segments": before, "seconds": 0.0}
        save()
        log(f"{head}: running" + (f" (resumed; {sum(before):.0f} s in {len(before)} earlier segment(s))"
                                   if before else ""))
        t0 = time.perf_counter()
        with _Heartbeat(running, t0, lock, save, log):
            summary = run_stage(stage, plan, progress)
        secs = time.perf_counter() - t0
        state["running"].pop(stage, None)
        total = sum(before) + secs
        state["stages"][stage] = {"params": params, "inputs": inputs, "summary": summary,
                                  "seconds": round(total, 1), "segments": len(before) + 1,
                                  "seconds_last_segment": round(secs, 1),
                                  "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "machine": machine_info()}
        save()
        log(f"{head}: done in {secs:.0f} s" + (f" ({total:.0f} s in {len(before) + 1} segments)" if before else ""))
    state["seconds_this_run"] = round(time.perf_counter() - t_all, 1)
    return state


HEARTBEAT_S = 30.0
"""How often (s) the running stage's seconds are written to the record: a killed run loses at most this much of
its last segment's time (an interrupt or an exception records it exactly)."""


def _earlier_segments(running: object, params: dict, inputs: dict) -> list[float]:
    """Seconds (wall) of a stage's earlier, interrupted segments from its "running" entry, when they ran with the
    same parameters and inputs (else none: that work does not count towards this run). A segment killed before
    its first heartbeat counts with 0 s."""
    if not (isinstance(running, dict) and running.get("params") == params and running.get("inputs") == inputs):
        return []
    segs, last = running.get("segments"), running.get("seconds")
    if not isinstance(segs, list) or not all(isinstance(x, (int, float)) for x in segs) or \
            not isinstance(last, (int, float)):
        return []
    return [float(x) for x in segs] + [float(last)]


class _Heartbeat:
    """While the stage runs, writes its seconds so far into `running["seconds"]` every HEARTBEAT_S (and once more
    when it ends by an exception or Ctrl-C), saving the record each time. A failed save (disk full, folder gone)
    is reported once through `log` and never replaces the stage's own error."""

    def __init__(self, running: dict, t0: float, lock: threading.Lock, save: Callable[[], None],
                 log: Callable[[str], None]):
        self.running, self.t0, self.lock, self.save, self.log = running, t0, lock, save, log
        self.stop = threading.Event()
        self.failed = False
        self.thread = threading.Thread(target=self._beat, name="reproduce-heartbeat", daemon=True)

    def _tick(self) -> None:
        with self.lock:
            self.running["seconds"] = round(time.perf_counter() - self.t0, 1)
        try:
            self.save()  # takes the lock again (not reentrant: released above)
        except OSError as e:
            if not self.failed:
                self.failed = True
                self.log(f"warning: could not update the stage record ({e}); the stage goes on, but if this run "
                         "is killed its time so far is not counted")

    def _beat(self) -> None:
        while not self.stop.wait(HEARTBEAT_S):
            self._tick()

    def __enter__(self) -> "_Heartbeat":
        self.thread.start()
        return self

    def __exit__(self, exc_type: type | None, exc: BaseException | None, tb: object) -> None:
        self.stop.set()
        self.thread.join()
        if exc_type is not None:  # the interrupted segment, exactly
            self._tick()


def where(plan: Plan) -> list[str]:
    """Where each figure and table of the report is."""
    f, b = plan.figures, plan.bench
    return [f"Figure 10 (success vs steps per object): {f / 'fig10.png'}",
            f"Figure 11 (policy/BFS ratio per class): {f / 'fig11.png'}",
            f"difficulty classes: {b / 'classes.csv'}",
            f"Table 1 (3D heuristic vs information gain): {b / 'table1.csv'}",
            f"Table 2 in simulation: {b / 'table2.csv'}",
            f"comparison with the paper: {b / 'comparison.md'}",
            f"trained models: {plan.models / 'ssl'}, {plan.models / 'dqn'}"]


__all__ = ["STAGES", "Plan", "ReproduceError", "describe_machine", "machine_info", "make_plan", "reproduce",
           "run_stage", "where"]
