"""Loading the learned policies' models: where the files are, their metadata, and clear errors when one is missing.

Model folders come from avlib.paths.models_dir: $AVLIB_MODELS/<kind> when AVLIB_MODELS is set, else
<repo>/results/models/<kind>. Self-supervised pipelines are <ssl dir>/pca_lda.joblib and pca_lr.joblib (with a
.json of metadata each, written by avlib.learning.fitting); the Q-network is <dqn dir>/dqn.pt (with dqn.json,
written by avlib.learning.dqn). Training code lives in avlib.learning; nothing here imports it.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from avlib.paths import models_dir, models_hint
from avlib.policies.base import PolicyError

if TYPE_CHECKING:
    from sklearn.pipeline import Pipeline

    from avlib.policies.qnetwork import QNetwork

SSL_KINDS: tuple[str, ...] = ("pca_lda", "pca_lr")  # the paper's: trained on the single label of each state
# beyond the paper: trained on every direction known to reach a grasp within the remaining moves (multi-label)
SSL_MULTI_KINDS: tuple[str, ...] = ("pca_lda_multi", "pca_lr_multi")
SSL_ALL_KINDS: tuple[str, ...] = SSL_KINDS + SSL_MULTI_KINDS
SSL_TRAIN_HINT = "python -m avlib train ssl --poses 1000"
# The training seed of the committed Q-networks (results/models/dqn and dqn_double): the best of seeds 0-2 on a
# validation grid of the training objects, never the benchmark (docs/choices.md C29, benchmarks/dqn_seeds.py).
DQN_SEED = 1


def dqn_train_hint(options: str = "", out: str | Path | None = None, seed: int = DQN_SEED) -> str:
    """The command that trains the committed Q-network (the paper's settings, DQN_SEED), with extra `train dqn`
    options (a DQN_VARIANTS entry), an output folder and another seed if given."""
    cmd = f"python -m avlib train dqn --episodes 1300 --seed {seed}"
    return cmd + (f" {options}" if options else "") + (f" --out {out}" if out is not None else "")


DQN_TRAIN_HINT = dqn_train_hint()
DQN_MODEL_FILE = "dqn.pt"
DQN_METADATA_FILE = "dqn.json"
NR_SUFFIX = "_nr"  # "<learned policy>_nr": the same model under the no-revisit rule (avlib.policies.revisit)
DQN_VARIANTS: dict[str, str] = {"dqn_double": "--target-sync 100 --double --huber"}
"""Q-network variants beyond the paper: policy name -> the `train dqn` options of its model, which lives in
models_dir(<name>)/dqn.pt (results/models/<name>)."""
DQN_ENSEMBLES: dict[str, tuple[str, tuple[int, ...]]] = {"dqn_ens": ("dqn", (0, 1, 2)),
                                                          "dqn_double_ens": ("dqn_double", (0, 1, 2))}
"""Seed ensembles beyond the paper (avlib.policies.ensemble): policy name -> (the Q-network it repeats, the
training seeds averaged). The DQN_SEED member is the base's own model; the others are models_dir(<name>)/seed<S>."""


def ssl_model_dir(path: str | Path | None = None) -> Path:
    """Where the self-supervised models live: `path`, else models_dir("ssl")."""
    return Path(path) if path is not None else models_dir("ssl")


def ssl_model_path(kind: str, directory: str | Path | None = None) -> Path:
    """<ssl model dir>/<kind>.joblib."""
    return ssl_model_dir(directory) / f"{kind}.joblib"


def load_ssl_model(kind: str, path: str | Path | None = None) -> Pipeline:
    """A saved pipeline: `path` (a .joblib file or a model folder), else <ssl model dir>/<kind>.joblib.
    Missing -> PolicyError saying how to train it and where it looked."""
    import joblib

    if kind not in SSL_ALL_KINDS:
        raise PolicyError(f"unknown self-supervised model {kind!r}: {', '.join(SSL_ALL_KINDS)}")
    p = Path(path) if path is not None else ssl_model_path(kind)
    if p.is_dir():
        p = p / f"{kind}.joblib"
    if not p.is_file():
        raise PolicyError(f"no trained {kind} model at {p}: train it with `{SSL_TRAIN_HINT}` (writes "
                          f"{ssl_model_dir()}; {models_hint('ssl')})")
    return joblib.load(p)


def dqn_model_path(model: str | Path | None = None) -> Path:
    """The dqn.pt in use: `model` (a file, or a folder holding dqn.pt), else models_dir("dqn")/dqn.pt."""
    if model is None:
        return models_dir("dqn") / DQN_MODEL_FILE
    p = Path(model).expanduser()
    return p / DQN_MODEL_FILE if p.is_dir() or p.suffix == "" else p


def load_dqn_model(path: str | Path) -> tuple[QNetwork, dict]:
    """(network in eval mode, metadata) from a dqn.pt written by avlib.learning.dqn.save_model."""
    import torch

    from avlib.policies.qnetwork import QNetwork

    d = torch.load(Path(path), map_location="cpu", weights_only=True)
    meta = d["metadata"]
    q = QNetwork(meta["obs_dim"], meta["n_actions"], meta["hidden"], init="torch")
    q.load_state_dict(d["state_dict"])
    q.eval()
    return q, meta


def member_paths(name: str) -> list[tuple[int, Path]]:
    """(seed, dqn.pt path) of every member of the DQN_ENSEMBLES entry `name`, in seed order: the DQN_SEED member
    is the base's own model (models_dir(base)), the others models_dir(name)/seed<S>."""
    if name not in DQN_ENSEMBLES:
        raise PolicyError(f"unknown Q-network ensemble {name!r}: {', '.join(DQN_ENSEMBLES)}")
    base, seeds = DQN_ENSEMBLES[name]
    return [(s, dqn_model_path(models_dir(base) if s == DQN_SEED else models_dir(name) / f"seed{s}"))
            for s in seeds]


def members_sha256(paths) -> str:
    """One provenance hash for several model files: sha256 of their sha256s, in order."""
    import hashlib

    from avlib.files import file_sha256

    return hashlib.sha256("\n".join(file_sha256(p) for p in paths).encode()).hexdigest()


def model_files(policies) -> dict[str, dict[str, str]]:
    """The trained model file each of `policies` would load now, for provenance: policy -> {"path", "sha256"}.
    Policies without a model (random, the heuristics, BFS) and models not trained yet are left out."""
    from avlib.files import file_sha256

    out: dict[str, dict[str, str]] = {}
    for policy in dict.fromkeys(policies):
        name = policy.removesuffix(NR_SUFFIX)  # a no-revisit variant reads its inner model
        if name in SSL_ALL_KINDS:
            p = ssl_model_path(name)
        elif name == "dqn":
            p = dqn_model_path()
        elif name in DQN_VARIANTS:
            p = dqn_model_path(models_dir(name))
        elif name in DQN_ENSEMBLES:
            paths = [q for _, q in member_paths(name)]
            if all(q.is_file() for q in paths):
                out[policy] = {"path": ";".join(str(q) for q in paths), "sha256": members_sha256(paths)}
            continue
        else:
            continue
        if p.is_file():
            out[policy] = {"path": str(p), "sha256": file_sha256(p)}
    return out
