"""Where avlib reads and writes files: the repository root, results/, and the trained-model folders.

One lookup for every layer: `models_dir("ssl")` is $AVLIB_MODELS/ssl when AVLIB_MODELS is set, else
<repo>/results/models/ssl (likewise "dqn"). Procedural meshes and caches live under `assets_dir()`
($AVLIB_ASSETS or <repo>/assets); the YCB root is found by avlib.sim.objects.
"""
from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
RESULTS_DIR = REPO_ROOT / "results"
FIGURES_DIR = REPO_ROOT / "figures"
MODELS_ENV = "AVLIB_MODELS"
ASSETS_ENV = "AVLIB_ASSETS"


def models_root() -> Path:
    """$AVLIB_MODELS, else <repo>/results/models."""
    return Path(os.environ.get(MODELS_ENV) or RESULTS_DIR / "models")


def models_dir(kind: str) -> Path:
    """The folder of one kind of trained model ("ssl" or "dqn"): models_root() / kind."""
    return models_root() / kind


def models_hint(kind: str) -> str:
    """How a user selects another model folder, for error messages."""
    where = f"${MODELS_ENV}/{kind}" if os.environ.get(MODELS_ENV) else f"<repo>/results/models/{kind}"
    return f"looked in {where}; set {MODELS_ENV}=DIR to use DIR/{kind}, or pass model=PATH"


def assets_dir() -> Path:
    """$AVLIB_ASSETS, else <repo>/assets (generated meshes, hand URDF, V-HACD cache)."""
    return Path(os.environ.get(ASSETS_ENV) or REPO_ROOT / "assets")
