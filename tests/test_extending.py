"""docs/extending.md: the policy registry, and the example policy (avlib.policies.examples) run through `bench`
the way a researcher would, in this process (serial) and in spawned workers (process, via AVLIB_POLICY_MODULES)."""
from __future__ import annotations

import contextlib
import functools
import io

import numpy as np
import pytest

from avlib.cli import main
from avlib.config import MAX_MOVES
from avlib.geometry import is_valid, move
from avlib.policies import (
    POLICY_MODULES_ENV,
    POLICY_NAMES,
    PolicyError,
    RandomPolicy,
    available_policies,
    make_policy,
    register_policy,
    unregister_policy,
)
from avlib.policies.base import Policy
from avlib.policies.examples import UnexploredSide
from avlib.study import make_tasks, run_benchmark
from avlib.study.store import load_results

EXAMPLE = "unexplored_side"
OBJECT = "prism_10x8x4"  # procedural: no YCB root needed; 2 stable poses -> 2 poses = one per stable pose
BENCH = ["bench", "--objects", OBJECT, "--poses", "2"]


@pytest.fixture
def scratch():
    """Names registered by a test, unregistered afterwards."""
    names: list[str] = []
    yield names
    for n in names:
        unregister_policy(n)


# ------------------------------------------------------------------------------------------------------ registry
def test_register_make_and_list(scratch):
    scratch.append("my_random")
    register_policy("my_random", RandomPolicy)
    pol = make_policy("my_random")
    assert isinstance(pol, Policy) and pol.name == "my_random"  # the registered name, not the class's "random"
    assert available_policies()[:len(POLICY_NAMES)] == POLICY_NAMES and "my_random" in available_policies()
    assert POLICY_NAMES == ("random", "brick", "bfs", "heuristic2d", "heuristic3d", "infogain", "pca_lda", "pca_lr",
                            "dqn")  # the paper's nine, unchanged
    register_policy("my_random", RandomPolicy)  # the same factory again: a no-op


@pytest.mark.parametrize("name", ["", "a|b", "a,b", " pad", "pad ", "x y", "-x", "ü", None, 3])
def test_bad_names_are_refused(name):
    with pytest.raises(PolicyError, match="bad policy name"):
        register_policy(name, RandomPolicy)


@pytest.mark.parametrize("name", POLICY_NAMES)
def test_builtin_names_cannot_be_taken_or_removed(name):
    with pytest.raises(PolicyError, match="built-in"):
        register_policy(name, RandomPolicy, replace=True)
    with pytest.raises(PolicyError, match="built-in"):
        unregister_policy(name)


def test_clash_needs_replace_and_bad_factories_are_clear(scratch):
    scratch += ["mine", "broken"]
    register_policy("mine", RandomPolicy)
    with pytest.raises(PolicyError, match="already registered.*replace=True"):
        register_policy("mine", UnexploredSide)
    register_policy("mine", UnexploredSide, replace=True)
    assert isinstance(make_policy("mine"), UnexploredSide) and make_policy("mine").name == "mine"
    assert make_policy("mine", None, frontier=0.04).frontier == 0.04  # make_policy's kwargs reach the factory
    register_policy("mine", functools.partial(UnexploredSide, frontier=0.04), replace=True)  # a variant
    assert make_policy("mine").frontier == 0.04
    with pytest.raises(PolicyError, match="already registered"):  # another partial is another factory
        register_policy("mine", functools.partial(UnexploredSide, frontier=0.01))
    with pytest.raises(PolicyError, match="callable"):
        register_policy("broken", 42)
    register_policy("broken", lambda config=None: object())
    with pytest.raises(PolicyError, match="lacks the Policy interface"):
        make_policy("broken")


def test_unknown_name_says_how_to_add_one():
    with pytest.raises(PolicyError, match=f"policies: random, brick.*register_policy.*{POLICY_MODULES_ENV}"):
        make_policy("telepathy")


def test_policy_modules_env_imports_and_registers(tmp_path, monkeypatch, scratch):
    (tmp_path / "avlib_ext_probe.py").write_text(
        "from avlib.policies import BrickPolicy, register_policy\nregister_policy('probe_brick', BrickPolicy)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv(POLICY_MODULES_ENV, " avlib_ext_probe , ")
    scratch.append("probe_brick")
    assert "probe_brick" in available_policies() and make_policy("probe_brick").choose(None, []) == 1
    monkeypatch.setenv(POLICY_MODULES_ENV, "avlib_ext_no_such_module")
    with pytest.raises(PolicyError, match="avlib_ext_no_such_module.*cannot be imported"):
        available_policies()


# --------------------------------------------------------------------------------------------- the example policy
class FakeState:
    """Object points around the origin, unexplored points on the +x side above the table (z = 0)."""

    def __init__(self, side: float = 1.0):
        g = np.linspace(-0.03, 0.03, 7)
        self.object_points = np.array([(x, y, z) for x in g for y in g for z in (0.01, 0.04)])
        self.unexplored_points = np.array([(side * 0.045, y, z) for y in g for z in (0.01, 0.03, -0.02)])
        self.table_height = 0.0
        self.config = None


def test_example_moves_towards_the_unexplored_side_and_is_deterministic():
    from avlib.geometry import Viewpoint

    pol = make_policy(EXAMPLE)  # registered when this file imported avlib.policies.examples
    here = Viewpoint(0.0, 45.0)  # camera on the +x side
    for seed in (0, 1):
        pol.reset(seed)
        d_far = pol.choose(FakeState(-1.0), [here])  # unknown space at -x: go over the top, i.e. north
        d_near = pol.choose(FakeState(+1.0), [here])  # at +x: come down on that side, i.e. south
        assert (d_far, d_near) == (0, 4)
    assert is_valid(move(Viewpoint(0.0, 80.0), pol.choose(FakeState(+1.0), [Viewpoint(0.0, 80.0)])))


def _check_bench_rows(df, policies):
    assert len(df) == 2 * len(policies) and df["key"].is_unique  # one row per task
    assert set(df["policy"]) == set(policies) and set(df["object"]) == {OBJECT}
    for r in df.itertuples():
        assert isinstance(r.success, (bool, np.bool_))
        assert r.error == "", r.error  # a failure is a recorded failure (success False), not an error
        assert 0 <= r.steps <= MAX_MOVES and len(r.path) == r.steps + 1
        assert r.success == np.isfinite(r.grasp_quality)


@pytest.fixture(scope="module")
def serial_bench(tmp_path_factory):
    """`python -m avlib bench --objects prism_10x8x4 --poses 2 --policies bfs,unexplored_side` in this process."""
    out = tmp_path_factory.mktemp("bench_serial")
    register_policy(EXAMPLE, UnexploredSide)  # importing avlib.policies.examples did this already: a no-op
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main([*BENCH, "--policies", f"bfs,{EXAMPLE}", "--out", str(out)]) == 0
    return out, printed.getvalue()


@pytest.mark.slow
def test_example_runs_through_bench_and_bfs_is_never_worse(serial_bench):
    out, printed = serial_bench
    assert EXAMPLE in printed and "results:" in printed  # the bench command's progress summary
    df = load_results(out)
    _check_bench_rows(df, ["bfs", EXAMPLE])
    by = df.set_index(["pose_number", "policy"])
    for p in (0, 1):
        bfs, ex = by.loc[(p, "bfs")], by.loc[(p, EXAMPLE)]
        if ex.success:  # BFS is the optimum over compass-move paths, which is all the example makes
            assert bfs.success and bfs.steps <= ex.steps
    # resumable like any policy: a second run finds every task done and adds nothing
    with contextlib.redirect_stdout(io.StringIO()):
        assert main([*BENCH, "--policies", f"bfs,{EXAMPLE}", "--out", str(out)]) == 0
    assert len(load_results(out)) == 4


@pytest.mark.slow
def test_spawned_workers_find_the_policy_through_the_environment(serial_bench, tmp_path, monkeypatch):
    """The notebook way (make_tasks + run_benchmark) with 2 spawned workers: they start with an empty registry and
    import avlib.policies.examples because AVLIB_POLICY_MODULES names it; rows equal the serial ones."""
    monkeypatch.setenv(POLICY_MODULES_ENV, "avlib.policies.examples")
    tasks = make_tasks(OBJECT, 2, [EXAMPLE])
    proc = run_benchmark(tasks, tmp_path, executor="process", workers=2, progress=False)
    _check_bench_rows(proc, [EXAMPLE])
    ser = load_results(serial_bench[0])
    ser = ser[ser["policy"] == EXAMPLE].reset_index(drop=True)
    cols = ["key", "seed", "success", "steps", "path"]
    assert proc[cols].to_dict("records") == ser[cols].to_dict("records")
