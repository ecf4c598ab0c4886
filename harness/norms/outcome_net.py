"""The outcome model's network (Supp. Note 6.2, Fig. S11), in its own module so that loading a
model, hashing it and reading its metadata need no torch (:mod:`harness.norms.outcome_model`
builds the network on its first forward pass; the sizes and :func:`state_shapes` are in
:mod:`harness.norms.outcome_arch`, which both import)."""

from __future__ import annotations

import torch
from torch import nn

from harness.norms.features import N_FEATURES
from harness.norms.outcome_arch import HEAD, HIDDEN, N_CLASSES


class OutcomeNet(nn.Module):
    """Two-layer LSTM + MLP head of Supp. Note 6.2; input (B, 20, 8), output logits (B, 3)."""

    def __init__(self, hidden: int = HIDDEN, head: int = HEAD) -> None:
        super().__init__()
        self.lstm = nn.LSTM(N_FEATURES, hidden, num_layers=2, dropout=0.2, batch_first=True)
        self.head = nn.Sequential(nn.Linear(hidden, head), nn.ReLU(), nn.Dropout(0.1),
                                  nn.Linear(head, N_CLASSES))

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # noqa: D102
        out, _ = self.lstm(x)
        return self.head(out[:, -1, :])
