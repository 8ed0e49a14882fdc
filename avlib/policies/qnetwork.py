"""The Q-network of the DQN policy (docs/method.md M4.9): an MLP from the 52-long HAF observation to the Q-values of
the 8 directions. Defined here, with the loading code, so that inference never imports the training code."""
from __future__ import annotations

from typing import Sequence

import torch
from torch import nn


class QNetwork(nn.Module):
    """MLP obs_dim -> hidden... -> n_actions with ReLU between layers and a linear output."""

    def __init__(self, obs_dim: int = 52, n_actions: int = 8, hidden: Sequence[int] = (128, 128, 128, 128),
                 init: str = "glorot"):
        super().__init__()
        layers: list[nn.Module] = []
        d = int(obs_dim)
        for h in hidden:
            layers += [nn.Linear(d, int(h)), nn.ReLU()]
            d = int(h)
        layers.append(nn.Linear(d, int(n_actions)))
        self.net = nn.Sequential(*layers)
        self.obs_dim, self.n_actions, self.hidden = int(obs_dim), int(n_actions), tuple(int(h) for h in hidden)
        if init == "glorot":
            for m in self.net:
                if isinstance(m, nn.Linear):
                    nn.init.xavier_uniform_(m.weight)
                    nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)
