"""Training the learned policies (paper §3.5): the gymnasium environment avlib/ActiveVision-v0, deep Q-learning,
self-supervised training-data generation and the fitting of the PCA+LDA / PCA+LR pipelines. The trained models
are loaded by avlib.policies.models, which never imports this package. May import avlib.study and every layer
below it. (avlib.learning.dqn needs torch and is not imported here.)
"""
from __future__ import annotations

from avlib.exports import lazy_exports

# public name -> the submodule that defines it (imported on first use: avlib/exports.py)
_EXPORTS = {
    "ActiveVisionEnv": "gym_env",
    "GenParams": "selfsup", "SSLError": "selfsup", "generate": "selfsup", "generate_pose": "selfsup",
    "load_data": "selfsup",
    "fit": "fitting", "make_pipeline": "fitting", "train": "fitting", "train_all": "fitting",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
