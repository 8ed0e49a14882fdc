"""Training the learned policies (paper §3.5): the gymnasium environment avlib/ActiveVision-v0, deep Q-learning,
self-supervised training-data generation and the fitting of the PCA+LDA / PCA+LR pipelines. The trained models
are loaded by avlib.policies.models, which never imports this package. May import avlib.study and every layer
below it. (avlib.learning.dqn needs torch and is not imported here.)
"""
from __future__ import annotations

from avlib.learning.fitting import fit, make_pipeline, train, train_all
from avlib.learning.gym_env import ActiveVisionEnv
from avlib.learning.selfsup import GenParams, SSLError, generate, generate_pose, load_data

__all__ = ["ActiveVisionEnv", "GenParams", "SSLError", "generate", "generate_pose", "load_data", "fit", "make_pipeline", "train", "train_all"]
