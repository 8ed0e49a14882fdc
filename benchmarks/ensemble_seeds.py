"""How much a Q-network seed ensemble's benchmark score depends on which seeds it holds (docs/choices.md C31).

The registered ensembles (`dqn_ens`, `dqn_double_ens`) average training seeds 0, 1 and 2. This script builds an
ensemble of any trainings given as folders (each holding a dqn.pt from `python -m avlib train dqn --seed S --out
DIR`, all with the same settings, episodes and environment, distinct seeds), registers it for the run as
`ens_check` and `ens_check_nr` (the no-revisit rule), and runs

    AVLIB_POLICY_MODULES=ensemble_seeds python -m avlib bench --objects OBJECTS --poses N --seed SEED
        --policies ens_check,ens_check_nr --workers W --out OUT

(resumable; OUT must be empty or hold the same members' rows). It prints the average steps per object and
over all objects (failures = 6 moves), and, when the grid is the committed study's (paper12, 100 poses, grid
seed 0), each policy's ratio to the 3D heuristic of results/paper12 with a 95 % bootstrap interval over the
poses (`avlib.metrics.tables.steps_ratio_interval`). It chooses nothing and asserts nothing.

Measured at e7c97fe (2 workers, about 4 min per ensemble): without arguments (the committed seeds 0, 1, 2) the
same rows as `dqn_double_ens` / `dqn_double_ens_nr` in results/paper12 (2400 of 2400), 2.079 / 2.006 average
steps, 1.179 / 1.137 x the 3D heuristic; seeds 3, 4, 5 of `train dqn --target-sync 100 --double --huber`
(not committed; 6.5 min each to train) 2.105 / 2.063, 1.193 / 1.170 x (docs/choices.md C31).

Usage: python benchmarks/ensemble_seeds.py [DIR DIR ...] [--objects paper12] [--poses 100] [--seed 0]
       [--workers 2] [--out /tmp/avlib_ensemble_seeds]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

NAME = "ens_check"
MEMBERS_ENV = "AVLIB_ENSEMBLE_MEMBERS"  # os.pathsep-separated member folders, read by the worker processes too


def _register() -> None:
    """Register NAME and NAME_nr from the folders in $AVLIB_ENSEMBLE_MEMBERS (run when imported as a policy
    module by the benchmark's processes)."""
    from avlib.policies import PolicyError, register_policy
    from avlib.policies.dqn_policy import DQNPolicy
    from avlib.policies.ensemble import DQNEnsemble, metadata_mismatch
    from avlib.policies.revisit import NoRevisit

    dirs = [d for d in os.environ.get(MEMBERS_ENV, "").split(os.pathsep) if d]

    def members(config=None):
        pols = [DQNPolicy(config, model=d) for d in dirs]
        for p in pols[1:]:
            bad = metadata_mismatch(p, pols[0])
            if bad:
                raise PolicyError(f"{p.model_path}: {', '.join(bad)} differ from {pols[0].model_path}")
        seeds = [p.metadata.get("seed") for p in pols]
        if len(set(seeds)) != len(seeds):
            raise PolicyError(f"the members' seeds repeat: {seeds}")
        return pols

    def ens(config=None, **kwargs):
        return DQNEnsemble(members(config), NAME)

    def ens_nr(config=None, **kwargs):
        return NoRevisit(DQNEnsemble(members(config), NAME), config)

    register_policy(NAME, ens, replace=True)
    register_policy(NAME + "_nr", ens_nr, replace=True)


if __name__ != "__main__":
    _register()


def main() -> None:
    import pandas as pd

    from avlib.metrics.tables import average_steps, steps_ratio_interval
    from avlib.study import presets
    from avlib.study.store import load_results

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("models", nargs="*", help="folders holding a dqn.pt, two or more (default: the members of the "
                                             "registered dqn_double_ens, a check that this script gives its rows)")
    p.add_argument("--objects", default="paper12")
    p.add_argument("--poses", type=int, default=100)
    p.add_argument("--seed", type=int, default=0, help="grid seed (the benchmark's: 0)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default="/tmp/avlib_ensemble_seeds")
    a = p.parse_args()
    if not a.models:
        from avlib.policies.models import member_paths

        a.models = [str(q.parent) for _, q in member_paths("dqn_double_ens")]
    dirs = [str(Path(d).resolve()) for d in a.models]
    if len(dirs) < 2 or not all((Path(d) / "dqn.pt").is_file() for d in dirs):
        sys.exit("error: give two or more folders that each hold a dqn.pt (python -m avlib train dqn --out DIR)")
    here = str(Path(__file__).resolve().parent)
    env = {**os.environ, MEMBERS_ENV: os.pathsep.join(dirs), "AVLIB_POLICY_MODULES": "ensemble_seeds",
           "PYTHONPATH": os.pathsep.join([here, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    cmd = [sys.executable, "-m", "avlib", "bench", "--objects", a.objects, "--poses", str(a.poses), "--seed",
           str(a.seed), "--policies", f"{NAME},{NAME}_nr", "--workers", str(a.workers), "--out", a.out]
    print("members:", ", ".join(dirs))
    subprocess.run(cmd, env=env, check=True)
    df = load_results(a.out)
    avg = average_steps(df, by=("object", "policy")).pivot(index="object", columns="policy", values="average_steps")
    pd.set_option("display.width", 200)
    print(avg.round(2).to_string())
    print(average_steps(df, by=("policy",))[["policy", "average_steps", "success_rate"]].round(3).to_string(index=False))
    if a.objects == "paper12" and a.poses == 100 and a.seed == 0:
        study = load_results(presets.committed("paper12"))
        both = pd.concat([df, study[study["policy"] == "heuristic3d"]], ignore_index=True)
        for pol in (NAME, NAME + "_nr"):
            r, lo, hi = steps_ratio_interval(both, pol)
            print(f"{pol}: {r:.3f} x the 3D heuristic of results/paper12 (95 % over the poses {lo:.3f}-{hi:.3f})")


if __name__ == "__main__":
    main()
