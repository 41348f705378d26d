"""Test-time refinement: fit a copy of the motion decoder to the pair's own second frame.

Moved to φ2, the decoder's motion must carry I1 onto I2: a check the two observed frames give
for free, with no labels. The trained model does not pass it exactly (on unseen objects its
moving-part error at φ2 is about as large as at any other pose), so a few Adam steps on the
Chamfer distance between T(φ2)·I1 and I2 refine the decoder for this one pair. The screw outputs
are anchored to the trained ones, because the Chamfer distance cannot see every motion (a
drawer's sides slide within their own planes) and should not undo what it cannot see. The grid
and the shipped weights stay as they are; only a per-pair copy of the decoder changes.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch

from partmotion_core.metrics import chamfer_loss
from partmotion_core.model import Encoding, MotionDecoder, PartMotionModel, move


@dataclass(frozen=True)
class RefineConfig:
    steps: int = 30  # Adam steps per pair (30 cost about four encodes)
    lr: float = 1e-3
    points: int = 1024  # points of I1 and of I2 the Chamfer distance compares
    anchor: float = 1.0  # weight of the squared change of the screw outputs

    def __post_init__(self):
        if self.steps < 1 or self.points < 16:
            raise ValueError(
                f"refinement needs at least 1 step and 16 points, got {self.steps} and {self.points}"
            )
        if not (self.lr > 0 and self.anchor >= 0):
            raise ValueError(f"refinement needs lr > 0 and anchor ≥ 0, got {self.lr} and {self.anchor}")


def refine_decoder(
    model: PartMotionModel,
    enc: Encoding,
    features: torch.Tensor,
    points1: torch.Tensor,
    points2: torch.Tensor,
    cfg: RefineConfig,
    seed: int = 0,
) -> MotionDecoder:
    """A copy of model's decoder fitted so that T(φ2) moves points1 onto points2.

    features (1, M, C): decoder inputs at points1 (1, M, 3); points2 (1, K, 3); both canonical."""
    rng = np.random.default_rng(seed)
    take1 = torch.as_tensor(rng.permutation(points1.shape[1])[: cfg.points], device=points1.device)
    take2 = torch.as_tensor(rng.permutation(points2.shape[1])[: cfg.points], device=points2.device)
    x1, f1, x2 = points1[:, take1], features[:, take1].detach(), points2[0, take2]
    delta2 = model.motion_scale(enc, enc.pose2)
    decoder = copy.deepcopy(model.decoder).train()
    opt = torch.optim.Adam(decoder.parameters(), lr=cfg.lr)
    with torch.enable_grad():
        with torch.no_grad():
            y0 = decoder.screw(f1)
        for _ in range(cfg.steps):
            opt.zero_grad()
            y = decoder.screw(f1)
            rot, t = decoder.apply_screw(y, delta2)
            moved = move(rot, t, x1).squeeze(0)
            loss = chamfer_loss(moved, x2) + cfg.anchor * (y - y0).pow(2).mean()
            loss.backward()
            opt.step()
    return decoder.eval().requires_grad_(False)
