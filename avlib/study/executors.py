"""Executors of the benchmark: run one task into a normalised row (errors become failure rows), and the
serial / spawned-process / ray ways of running many. They take the tasks in units (lists of tasks; the runner's
pose groups, avlib.study.schedule), hand each unit to one worker, which runs its tasks in order, and start the
units in the order given. Workers use one BLAS/OpenMP thread each; when a worker process dies, the tasks of the
units it took down are retried alone, one at a time, and a task that kills a worker alone is recorded as error
"WorkerCrash: ...".
"""
from __future__ import annotations

import contextlib
import functools
import os
import pickle
import sys
import time
import traceback
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping

from avlib.config import FAILED_STEPS
from avlib.study.store import (
    TASK_COLUMNS,
    BenchmarkError,
    SetupError,
    _cell,
    _rows_table,
    _write_table,
)
from avlib.study.tasks import Task

if TYPE_CHECKING:  # pandas/pyarrow are imported lazily: worker processes never need pandas

    from avlib.config import AvConfig
THREAD_ENV = {v: "1" for v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS",
                               "VECLIB_MAXIMUM_THREADS")}


def failure_fields(exc: BaseException) -> dict:
    """Row fields of an episode that raised: a failure (steps 6) with the error text."""
    return {"success": False, "steps": FAILED_STEPS, "error": f"{type(exc).__name__}: {exc}",
            "traceback": "".join(traceback.format_exception(exc))[-2000:]}


def setup_error(task: Task, exc: BaseException) -> SetupError:
    """The SetupError of a task whose object, mesh or model is broken (never an episode row)."""
    if isinstance(exc, SetupError):
        return exc
    return SetupError(f"task {task.key}: {exc}")


def run_one(episode_fn: Callable, config: "AvConfig", task: Task) -> dict:
    """Run one episode; return its normalised row (task fields first). Exceptions become failure rows, except
    setup errors (SetupError, or an ObjectError: a missing or broken object or mesh), which are raised."""
    from avlib.sim.objects import ObjectError

    try:
        out = episode_fn(task, config)
        if not isinstance(out, Mapping):
            raise TypeError(f"the episode function returned {type(out).__name__}, expected a dict")
        row = {str(k): _cell(v) for k, v in out.items() if k not in TASK_COLUMNS}  # the task's fields win
    except (SetupError, ObjectError) as exc:
        raise setup_error(task, exc) from None
    except Exception as exc:  # noqa: BLE001 - a long run records the failed episode and carries on
        row = failure_fields(exc)
    row.setdefault("error", "")
    return {**task.fields(), **row}


_WORKER: dict[str, Any] = {}
_CACHE: dict[Any, Any] = {}


def worker_cache() -> dict:
    """A per-process dict where episode functions may keep state (scenes, models) across tasks."""
    return _CACHE


def fn_ref(fn: Callable) -> str:
    """"module:qualname" naming an episode function in the manifest (stable across runs)."""
    if isinstance(fn, functools.partial):
        return f"partial({fn_ref(fn.func)})"
    target = fn if hasattr(fn, "__qualname__") else type(fn)
    return f"{target.__module__}:{target.__qualname__}"


def _worker_init(fn_bytes: bytes, config_bytes: bytes) -> None:
    """Worker initializer: one BLAS/OpenMP thread, then load the episode function and the config once. Ctrl-C is
    left to the parent (which saves the rows and stops the workers), so workers print no traceback."""
    import signal

    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.update(THREAD_ENV)
    with contextlib.suppress(Exception):
        from threadpoolctl import threadpool_limits
        threadpool_limits(1)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    _WORKER.update(fn=pickle.loads(fn_bytes), config=pickle.loads(config_bytes), key=(fn_bytes, config_bytes))


TRIM_ABOVE_MB = 768  # a worker hands freed heap memory back once its RSS exceeds this


def _rss_mb() -> float:
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return 0.0


def release_memory(above_mb: float = TRIM_ABOVE_MB) -> bool:
    """Hand freed heap memory back to the system (glibc's malloc_trim) when the process's RSS exceeds
    `above_mb`; True if it trimmed. Episodes free large temporaries that glibc otherwise keeps mapped (a worker
    grew to 4.5 GB over the full study); trimming only above the limit avoids re-faulting that memory in every
    pose group (trimming after every task made a sub-study 1.7x slower). A no-op off Linux."""
    if not sys.platform.startswith("linux") or _rss_mb() <= above_mb:
        return False
    import gc

    gc.collect()
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
        return True
    return False


def _worker_run(unit: list[Task], fn_bytes: bytes | None = None, config_bytes: bytes = b"") -> list[dict]:
    """Run a unit of tasks (a pose group) in a worker, in order, then release freed memory; ray passes (function,
    config) with every unit and the worker loads them once."""
    if fn_bytes is not None and _WORKER.get("key") != (fn_bytes, config_bytes):
        _worker_init(fn_bytes, config_bytes)
    rows = [run_one(_WORKER["fn"], _WORKER["config"], t) for t in unit]
    release_memory()
    return rows


class _Sink:
    """Buffers rows in the parent; flushes them as atomic chunks every chunk_size rows or flush_s seconds."""

    def __init__(self, out_dir: Path, chunk_size: int, flush_s: float, bar):
        self.out_dir, self.chunk_size, self.flush_s, self.bar = out_dir, max(1, chunk_size), flush_s, bar
        self.buf: list[dict] = []
        self.t0 = time.monotonic()
        self.n_new = self.n_failed = self.n_errors = 0

    def add(self, row: dict) -> None:
        self.t0 = time.monotonic() if not self.buf else self.t0
        self.buf.append(row)
        self.n_new, self.n_failed, self.n_errors = (self.n_new + 1, self.n_failed + (not row.get("success")),
                                                    self.n_errors + bool(row.get("error")))
        self.bar.update(1)
        self.bar.set_postfix(failed=self.n_failed, errors=self.n_errors, refresh=False)
        self.tick()

    def tick(self) -> None:
        if len(self.buf) >= self.chunk_size or (self.buf and time.monotonic() - self.t0 >= self.flush_s):
            self.flush()

    def flush(self) -> None:
        if self.buf:
            table = _rows_table(self.buf)
            with signals_deferred():  # a Ctrl-C after the chunk landed but before the buffer emptied would
                _write_table(self.out_dir, table)  # have the final flush write its rows a second time
                self.buf = []


@contextlib.contextmanager
def signals_deferred():
    """Ctrl-C (SIGINT) and SIGTERM arriving inside the block take effect when it ends (main thread; elsewhere a
    no-op), so that the block runs whole: a chunk written and its rows dropped from the buffer together. The
    signals' Python handlers are held for the block, then restored and called for each signal that came."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    sigs = [s for s in (signal.SIGINT, getattr(signal, "SIGTERM", None)) if s is not None]
    old = {s: signal.signal(s, lambda signum, frame: came.append(signum)) for s in sigs}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, signal.SIG_DFL if h is None else h)
        for s in came:
            h = old[s]
            if callable(h):
                h(s, None)  # KeyboardInterrupt for SIGINT, and for SIGTERM under the command line
            elif h == signal.SIG_DFL:
                signal.raise_signal(s)



def _run_process(units: list[list[Task]], fn_bytes: bytes, cfg_bytes: bytes, workers: int, sink: _Sink) -> None:
    """Spawned process pool, bounded in-flight window of units, started in the order given (a free worker takes
    the next one). A dead worker (segfault, OOM kill) breaks the pool, which shows as failed futures or as a
    refused submit: the tasks of the units in flight are retried one at a time in a fresh pool (a refused unit
    never started and keeps its place in the queue); a task that kills a worker alone is a failure row."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    def new_pool():
        return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_worker_init, initargs=(fn_bytes, cfg_bytes))

    order = {t.key: i for i, t in enumerate(t for u in units for t in u)}
    queue, suspects, inflight = deque(units), set(), {}
    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)  # spawned workers inherit it before they import numpy; restored below
    pool = new_pool()
    stopping = True
    try:
        while queue or inflight:
            while queue and len(inflight) < 2 * workers and not (queue[0][0].key in suspects and inflight):
                u = queue.popleft()
                try:
                    inflight[pool.submit(_worker_run, u)] = u
                except BrokenProcessPool:  # a worker died since the last wait: u never started
                    queue.appendleft(u)
                    if not inflight:  # nothing in flight to report the crash: start over in a fresh pool
                        pool.shutdown(wait=True, cancel_futures=True)
                        pool = new_pool()
                        continue
                    break  # the in-flight futures fail with BrokenProcessPool and are handled below
                if u[0].key in suspects:
                    break  # suspects run alone
            done, _ = wait(list(inflight), timeout=sink.flush_s, return_when=FIRST_COMPLETED)
            if any(isinstance(f.exception(), BrokenProcessPool) for f in done):
                wait(list(inflight))  # a broken pool fails every pending future
                done = set(inflight)
            crashed = []
            for f in sorted(done, key=lambda f: order[inflight[f][0].key]):
                u, exc = inflight.pop(f), f.exception()
                if exc is None:
                    for row in f.result():
                        sink.add(row)
                elif isinstance(exc, BrokenProcessPool):
                    crashed += u
                elif isinstance(exc, SetupError):
                    raise exc
                elif isinstance(exc, Exception):  # e.g. a result that cannot be pickled
                    for t in u:
                        sink.add({**t.fields(), **failure_fields(exc)})
                # KeyboardInterrupt/SystemExit inside a worker: not recorded, the tasks stay pending
            sink.tick()
            if crashed:
                pool.shutdown(wait=True, cancel_futures=True)
                if len(crashed) == 1 and crashed[0].key in suspects:
                    sink.add({**crashed[0].fields(), "success": False, "steps": FAILED_STEPS,
                              "error": "WorkerCrash: the worker process died while running this task alone"})
                else:
                    suspects.update(t.key for t in crashed)
                    queue.extendleft([t] for t in reversed(crashed))
                pool = new_pool()
        stopping = False
    finally:
        if stopping and inflight:  # Ctrl-C or a setup error: stop the workers now, their rows are not wanted
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                with contextlib.suppress(Exception):
                    proc.terminate()
        pool.shutdown(wait=not inflight, cancel_futures=True)
        for k, v in saved.items():
            os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)


def ray_runtime_env() -> dict:
    """What ray workers need to run avlib tasks as this process would: one BLAS thread, this process's AVLIB_*
    variables (YCB root, model folders, policy modules) and its import path (so that an episode function defined
    next to the caller's script or test imports in the workers, as with the process executor)."""
    env = dict(THREAD_ENV)
    env.update({k: v for k, v in os.environ.items() if k.startswith("AVLIB_")})
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p and os.path.isdir(p))
    return {"env_vars": env}


def _run_ray(units: list[list[Task]], fn_bytes: bytes, cfg_bytes: bytes, workers: int, sink: _Sink) -> None:
    """Ray tasks, one per unit, bounded in-flight window, submitted in the order given. A unit whose ray task
    fails (its worker died) is retried task by task; a single task that fails so is a failure row."""
    try:
        import ray
    except ImportError:
        raise BenchmarkError("executor 'ray' needs ray: pip install 'avlib[ray]' (or use executor 'process')") from None
    if not ray.is_initialized():  # call ray.init(address=..., runtime_env=ray_runtime_env()) first for a cluster
        try:
            ray.init(num_cpus=workers, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False,
                     runtime_env=ray_runtime_env())
        except Exception as exc:  # noqa: BLE001 - ray raises bare Exception (e.g. its 30 s node-startup timeout)
            raise BenchmarkError(f"ray could not start a local node ({exc}); on a busy machine its startup can time "
                                 "out: rerun when the machine is less loaded, or use executor 'process'") from None
    remote = ray.remote(num_cpus=1)(_worker_run)
    queue, inflight = deque(units), {}
    while queue or inflight:
        while queue and len(inflight) < 2 * workers:
            u = queue.popleft()
            inflight[remote.remote(u, fn_bytes, cfg_bytes)] = u
        done, _ = ray.wait(list(inflight), num_returns=1, timeout=sink.flush_s)
        for obj in done:
            u = inflight.pop(obj)
            try:
                rows = ray.get(obj)
            except Exception as exc:  # noqa: BLE001 - e.g. the worker died: retry alone, then record it
                cause = exc if isinstance(exc, SetupError) else getattr(exc, "cause", None)
                if isinstance(cause, SetupError):
                    raise SetupError(str(cause)) from None
                if len(u) > 1:
                    queue.extendleft([t] for t in reversed(u))
                    continue
                rows = [{**u[0].fields(), **failure_fields(exc)}]
            for row in rows:
                sink.add(row)
        sink.tick()
