"""Where avlib reads and writes files: the repository root, results/, and the trained-model folders.

One lookup for every layer: `models_dir("ssl")` is $AVLIB_MODELS/ssl when AVLIB_MODELS is set, else
<repo>/results/models/ssl (likewise "dqn"); the older AVLIB_SSL_DIR, when set, still selects the ssl folder. Procedural meshes and caches live under `assets_dir()`
($AVLIB_ASSETS or <repo>/assets); the YCB root is found by avlib.sim.objects.
"""
from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
RESULTS_DIR = REPO_ROOT / "results"
FIGURES_DIR = REPO_ROOT / "figures"
MODELS_ENV = "AVLIB_MODELS"
SSL_DIR_ENV = "AVLIB_SSL_DIR"  # the older name of the ssl model folder alone; still honoured (it wins for "ssl")
ASSETS_ENV = "AVLIB_ASSETS"


def models_root() -> Path:
    """$AVLIB_MODELS, else <repo>/results/models."""
    return Path(os.environ.get(MODELS_ENV) or RESULTS_DIR / "models")


def models_dir(kind: str) -> Path:
    """The folder of one kind of trained model ("ssl", "dqn", or a variant such as "dqn_double"): models_root() /
    kind; for "ssl", $AVLIB_SSL_DIR when it is set (the variable of avlib 0.1.0, kept so that existing scripts keep
    working)."""
    if kind == "ssl" and os.environ.get(SSL_DIR_ENV):
        return Path(os.environ[SSL_DIR_ENV])
    return models_root() / kind


def models_hint(kind: str) -> str:
    """How a user selects another model folder, for error messages."""
    if kind == "ssl" and os.environ.get(SSL_DIR_ENV):
        return f"looked in ${SSL_DIR_ENV}; unset it to use ${MODELS_ENV}/ssl or <repo>/results/models/ssl, or pass model=PATH"
    where = f"${MODELS_ENV}/{kind}" if os.environ.get(MODELS_ENV) else f"<repo>/results/models/{kind}"
    return f"looked in {where}; set {MODELS_ENV}=DIR to use DIR/{kind}, or pass model=PATH"


def assets_dir() -> Path:
    """$AVLIB_ASSETS, else <repo>/assets (generated meshes, hand URDF, V-HACD cache)."""
    return Path(os.environ.get(ASSETS_ENV) or REPO_ROOT / "assets")
