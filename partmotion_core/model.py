"""The part-motion model of Du et al. (BMVC 2023) in plain PyTorch.

Reads top to bottom like the paper:
  1. geometry encoder   PointNet++ set abstraction on I1 and I2 (shared weights), N' centres
  2. cross attention    h = [h1, softmax(h1 h2ᵀ / √d) h2]
  3. propagation        features back to the points of I1
  4. grid               scatter-mean into a K×K×K grid, z_art = [μ1, μ2] joins, 3D U-Net → G
  5. query              trilinear interpolation of G at any point (F.grid_sample)
  6. motion decoder     MLP([G(p), cues(p), p]) → a screw per point and joint, scaled by φ3 - φ1;
                        Î3 = T·I1

No part masks go in. Clouds are in the canonical frame of the data (centred, largest extent 1).

Where this departs from the paper, and why:
- Motion cues (motion_cues): each point enters the encoder with its displacement to its match in
  the other frame. Static surface has near-zero cues, a moving part large ones, and a rotating
  part's cues grow with the distance from its hinge; without them the network did not find this
  from the cross attention alone within a CPU training budget. The cues also say which way the
  part moves per unit of positive joint motion, and the local rotation and hinge of the
  displacement field (local_rotation); the decoder reads them at the query point as well, so the
  screw's axis and pivot are a short path from the cues. A point that moved is matched among the
  other frame's moved points only (nearest_displacements), which fixes the cues of a part closed
  in one frame. The measurements behind each: docs/design.md.
- The screw decoder (MotionDecoder) in place of the paper's free 3×3 + t read from [G(p), μ3]:
  a 1-DoF joint's motion in closed form, learned within the CPU budget where a rigid 6D-rotation
  head stayed at the identity. μ1 and μ2 still enter the grid as z_art.
- The loss (partmotion_core.apps.train) is the end-point error on the generator's correspondences
  plus a regression of the screws onto its joints, in place of the paper's EMD.

Checkpoints from before this file lost its options (format 1) are carried over by
tools/convert_checkpoint.py.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

import torch
import torch.nn as nn
import torch.nn.functional as F

from partmotion_core.rigid import MOVED_SPACINGS


@dataclass
class ModelConfig:
    n_joints: int = 3  # φ is padded to this many joints, with a mask
    points: int = 1024  # points per frame the encoder sees (the Predictor resamples to this)
    sa1_points: int = 256
    sa1_radius: float = 0.1
    sa1_k: int = 32
    sa1_mlp: tuple[int, ...] = (32, 32, 64)
    sa2_points: int = 128  # N' in the paper
    sa2_radius: float = 0.25
    sa2_k: int = 32
    sa2_mlp: tuple[int, ...] = (64, 64, 128)  # the last width is d of the attention
    point_dim: int = 32  # per-point feature after propagation
    pose_dim: int = 32  # width of μ
    art_channels: int = 8  # z_art enters the grid as this many constant channels
    grid: int = 16  # K
    grid_extent: float = 0.6  # the grid spans [-extent, extent]³ of the canonical frame
    unet_channels: tuple[int, ...] = (24, 48, 96)
    decoder_hidden: tuple[int, ...] = (128, 128)
    use_grid: bool = True  # False: the paper's "w/o NIR" ablation, decoding per-point features directly

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> ModelConfig:
        return ModelConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


PRESETS = {
    # CPU-friendly: meets the latency goals of `make bench` on two cores.
    "default": ModelConfig(),
    # The paper's sizes (K = 32, wider encoder and U-Net), for GPUs.
    "paper": ModelConfig(
        points=2048,
        sa1_points=512,
        sa1_radius=0.08,
        sa1_mlp=(64, 64, 128),
        sa2_mlp=(128, 128, 256),
        point_dim=128,
        pose_dim=64,
        grid=32,
        unet_channels=(64, 128, 256),
        decoder_hidden=(256, 256, 256),
    ),
}


def mlp(widths: list[int], last_act: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(widths) - 1):
        layers.append(nn.Linear(widths[i], widths[i + 1]))
        if i < len(widths) - 2 or last_act:
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (B, N, C), idx (B, ...) -> (B, ..., C)."""
    b = x.shape[0]
    flat = idx.reshape(b, -1)
    out = torch.gather(x, 1, flat.unsqueeze(-1).expand(-1, -1, x.shape[-1]))
    return out.reshape(*idx.shape, x.shape[-1])


# ---------------------------------------------------------------------------------------------
# 1. Geometry encoder: PointNet++ set abstraction (farthest point sampling, ball query, MLPs)
# ---------------------------------------------------------------------------------------------
def farthest_point_sample(xyz: torch.Tensor, m: int) -> torch.Tensor:
    """Indices (B, m) of m points spread over each cloud, starting from point 0."""
    b, n, _ = xyz.shape
    xyz = xyz.detach()  # indices only; the loop's buffers are reused in place (m small steps)
    dist = torch.full((b, n), float("inf"), device=xyz.device)
    d, diff = torch.empty_like(dist), torch.empty_like(xyz)
    farthest = torch.zeros(b, dtype=torch.long, device=xyz.device)
    rows = torch.arange(b, device=xyz.device)
    chosen = []
    for _ in range(m):
        chosen.append(farthest)
        torch.sub(xyz, xyz[rows, farthest].unsqueeze(1), out=diff)
        torch.sum(diff.square_(), -1, out=d)
        torch.minimum(dist, d, out=dist)
        farthest = dist.argmax(-1)
    return torch.stack(chosen, 1)


def ball_query(xyz: torch.Tensor, centres: torch.Tensor, radius: float, k: int) -> torch.Tensor:
    """For each centre, k indices of points within radius (the nearest point repeats when fewer)."""
    d2 = torch.cdist(centres, xyz).square_()  # (B, M, N)
    k = min(k, xyz.shape[1])
    near_d, near = d2.topk(k, dim=-1, largest=False)
    inside = near_d <= radius * radius
    return torch.where(inside, near, near[..., :1])  # the nearest is the centre itself: always inside


class SetAbstraction(nn.Module):
    def __init__(self, points: int, radius: float, k: int, in_dim: int, widths: tuple[int, ...]):
        super().__init__()
        self.points, self.radius, self.k = points, radius, k
        self.mlp = mlp([in_dim + 3, *widths])

    def forward(self, xyz: torch.Tensor, feats: torch.Tensor | None):
        centres = gather(xyz, farthest_point_sample(xyz, min(self.points, xyz.shape[1])))
        group = ball_query(xyz, centres, self.radius, self.k)  # (B, M, k)
        local = (gather(xyz, group) - centres.unsqueeze(2)) / self.radius
        if feats is not None:
            local = torch.cat([local, gather(feats, group)], dim=-1)
        return centres, self.mlp(local).max(dim=2).values


def local_rotation(xyz: torch.Tensor, d: torch.Tensor, smooth: int = 32, k: int = 64) -> torch.Tensor:
    """Rotation and hinge cues of a displacement field d at the points xyz: (B, N, 6).

    d and |d| are first averaged over each point's `smooth` nearest neighbours (nearest-neighbour
    displacements between independent samplings are noisy at the point spacing; raw, their
    derivatives were noise). Then least-squares fits over k neighbours, d(x0 + δ) ≈ d(x0) + J δ
    and |d|(x0 + δ) ≈ |d|(x0) + g·δ. For a rigid motion d = ω × (x - c), J = [ω]× and its
    antisymmetric part gives ω back, sign included, even on a flat door leaf where only the in-plane
    derivatives are seen (the ridge term sets the rest to zero). A hinged part's |d| grows linearly
    away from its hinge, so -|d| g / |g|² is the offset from the point to the hinge (softened where
    g is small). Both are local: which way a part turns and where its hinge is are otherwise global,
    mirror-sensitive questions (a door hinged left is the mirror image of one hinged right)."""
    n = xyz.shape[1]
    order = torch.cdist(xyz, xyz).topk(min(max(smooth, k), n), dim=-1, largest=False).indices  # nearest first
    field = torch.cat([d, d.norm(dim=-1, keepdim=True)], dim=-1)
    field = gather(field, order[..., :smooth]).mean(2)
    near = order[..., :k]
    x = gather(xyz, near) - xyz.unsqueeze(2)  # (B, N, k, 3)
    y = gather(field, near) - field.unsqueeze(2)
    xtx = x.transpose(-1, -2) @ x
    ridge = 1e-2 * xtx.diagonal(dim1=-2, dim2=-1).sum(-1).clamp(min=1e-8)[..., None, None] / 3
    grad = torch.linalg.solve(
        xtx + ridge * torch.eye(3, dtype=xyz.dtype, device=xyz.device), x.transpose(-1, -2) @ y
    )
    j, g = grad[..., :3].transpose(-1, -2), grad[..., 3]
    omega = 0.5 * torch.stack(
        [j[..., 2, 1] - j[..., 1, 2], j[..., 0, 2] - j[..., 2, 0], j[..., 1, 0] - j[..., 0, 1]], -1
    )
    hinge = -field[..., 3:] * g / ((g * g).sum(-1, keepdim=True) + 0.05**2)
    return torch.cat([omega, hinge], dim=-1)


def point_spacing(xyz: torch.Tensor) -> torch.Tensor:
    """Median distance from a point to its nearest other point: (B,)."""
    # exact distances, so a point's own (and a duplicate's, from resampling a small cloud) are 0
    own = torch.cdist(xyz, xyz, compute_mode="donot_use_mm_for_euclid_dist")
    return own.masked_fill(own == 0, float("inf")).min(dim=-1).values.median(dim=-1).values


def nearest_displacements(points1: torch.Tensor, points2: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Displacement from each point of either frame to its match in the other: (B, N1, 3), (B, N2, 3).

    The match is the nearest point, except that a point that moved (farther than MOVED_SPACINGS
    point spacings of its own frame from the other frame) is matched among the other frame's moved
    points only: a closed door leaf's nearest points in a frame where it is open are the cabinet's
    edges and shelves around the hole it left, while its nearest moved points are the open leaf
    itself.
    Each direction's gaps serve the other's moved test."""
    # one matrix per direction: a second cdist is cheaper than transposing the first, and than
    # reducing it along its strided dimension
    dist12, dist21 = torch.cdist(points1, points2), torch.cdist(points2, points1)
    gap1, near1 = dist12.min(dim=-1)
    gap2, near2 = dist21.min(dim=-1)

    def among_moved(dist, gap, gap_other, nearest, tau):
        moved, moved_other = gap > tau, gap_other > tau
        among = dist.masked_fill(~moved_other.unsqueeze(1), float("inf")).argmin(dim=-1)
        return torch.where(moved & moved_other.any(dim=-1, keepdim=True), among, nearest)

    tau1 = MOVED_SPACINGS * point_spacing(points1).view(-1, 1)
    tau2 = MOVED_SPACINGS * point_spacing(points2).view(-1, 1)
    near1 = among_moved(dist12, gap1, gap2, near1, tau1)
    near2 = among_moved(dist21, gap2, gap1, near2, tau2)
    return gather(points2, near1) - points1, gather(points1, near2) - points2


def motion_cues(xyz: torch.Tensor, d: torch.Tensor, sign: torch.Tensor) -> torch.Tensor:
    """Per point (B, N, 10 + 6J): the displacement d to its match in the other frame
    (nearest_displacements) and |d|; d·sign_j per joint, with sign (B, J) the sign of the other
    frame's joint motion; the local rotation ω and hinge offset of d (local_rotation); and ω·sign_j.

    d·sign_j is the direction a point moves per unit of positive joint motion: where the shape
    alone does not tell which way a part turns (a door hinged left or right), the screw's axis sign
    is this product, which a ReLU network otherwise has to learn from φ entering far downstream.
    ω·sign_j is the rotation per unit of positive joint motion, the screw decoder's w."""
    per_joint = lambda v: (v.unsqueeze(2) * sign.view(sign.shape[0], 1, -1, 1)).flatten(2)
    rot = local_rotation(xyz, d)
    return torch.cat([d, d.norm(dim=-1, keepdim=True), per_joint(d), rot, per_joint(rot[..., :3])], dim=-1)


def cue_dim(cfg: ModelConfig) -> int:
    """Channels motion_cues gives."""
    return 10 + 6 * cfg.n_joints


class Levels(NamedTuple):
    """The encoder's two set-abstraction levels: each level's centres and their features."""

    l1_xyz: torch.Tensor
    l1_f: torch.Tensor
    l2_xyz: torch.Tensor
    l2_f: torch.Tensor


class GeometryEncoder(nn.Module):
    """Two set-abstraction levels; the same weights encode I1 and I2."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.sa1 = SetAbstraction(cfg.sa1_points, cfg.sa1_radius, cfg.sa1_k, cue_dim(cfg), cfg.sa1_mlp)
        self.sa2 = SetAbstraction(cfg.sa2_points, cfg.sa2_radius, cfg.sa2_k, cfg.sa1_mlp[-1], cfg.sa2_mlp)

    def forward(self, xyz: torch.Tensor, cues: torch.Tensor | None = None) -> Levels:
        l1_xyz, l1_f = self.sa1(xyz, cues)
        l2_xyz, l2_f = self.sa2(l1_xyz, l1_f)
        return Levels(l1_xyz, l1_f, l2_xyz, l2_f)


# ---------------------------------------------------------------------------------------------
# 2. Cross attention between the two frames' N' features
# ---------------------------------------------------------------------------------------------
def cross_attention(h1: torch.Tensor, h2: torch.Tensor) -> torch.Tensor:
    """h = [h1, softmax(h1 h2ᵀ / √d) h2]."""
    attn = torch.softmax(h1 @ h2.transpose(1, 2) / math.sqrt(h1.shape[-1]), dim=-1)
    return torch.cat([h1, attn @ h2], dim=-1)


# ---------------------------------------------------------------------------------------------
# 3. Feature propagation back to the points of I1 (inverse-distance 3-NN interpolation)
# ---------------------------------------------------------------------------------------------
def interpolate(xyz_from: torch.Tensor, f_from: torch.Tensor, xyz_to: torch.Tensor) -> torch.Tensor:
    d, idx = torch.cdist(xyz_to, xyz_from).topk(min(3, xyz_from.shape[1]), dim=-1, largest=False)
    w = 1.0 / (d + 1e-8)
    w = w / w.sum(-1, keepdim=True)
    return (gather(f_from, idx) * w.unsqueeze(-1)).sum(2)


class FeaturePropagation(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        attended = 2 * cfg.sa2_mlp[-1]
        self.to_level1 = mlp([attended + cfg.sa1_mlp[-1], 128, 128])
        self.to_points = mlp([128 + 3, cfg.point_dim, cfg.point_dim])

    def forward(self, l1_xyz, l1_f, l2_xyz, h, query_xyz):
        f1 = self.to_level1(torch.cat([interpolate(l2_xyz, h, l1_xyz), l1_f], dim=-1))
        return self.to_points(torch.cat([interpolate(l1_xyz, f1, query_xyz), query_xyz], dim=-1))


# ---------------------------------------------------------------------------------------------
# 4. The grid: voxel binning, scatter-mean, 3D U-Net
# ---------------------------------------------------------------------------------------------
# Grid nodes sit at -e + i·2e/(K-1), i = 0..K-1 (align_corners=True), and each point is binned
# to its nearest node. Trilinear interpolation between nodes then returns a linear field exactly
# anywhere in [-e, e]³; beyond it, queries clamp to the border.
def voxel_index(xyz: torch.Tensor, k: int, extent: float) -> torch.Tensor:
    ijk = torch.round((xyz / extent + 1) * 0.5 * (k - 1)).long().clamp_(0, k - 1)
    return (ijk[..., 2] * k + ijk[..., 1]) * k + ijk[..., 0]  # (z, y, x) = (D, H, W) order


def scatter_to_grid(xyz: torch.Tensor, feats: torch.Tensor, k: int, extent: float) -> torch.Tensor:
    """Mean of the features binned to each node, plus an occupancy channel: (B, C+1, K, K, K)."""
    b, n, c = feats.shape
    idx = voxel_index(xyz, k, extent).unsqueeze(-1)
    values = torch.cat([feats, torch.ones(b, n, 1, dtype=feats.dtype, device=feats.device)], -1)
    grid = torch.zeros(b, k**3, c + 1, dtype=feats.dtype, device=feats.device)
    grid = grid.scatter_reduce(1, idx.expand(-1, -1, c + 1), values, reduce="mean", include_self=False)
    return grid.transpose(1, 2).reshape(b, c + 1, k, k, k)


def query_grid(grid: torch.Tensor, xyz: torch.Tensor, extent: float) -> torch.Tensor:
    """Trilinear interpolation of grid (B, C, K, K, K) at points (B, M, 3) -> (B, M, C)."""
    coords = (xyz / extent).view(xyz.shape[0], 1, 1, -1, 3)  # grid_sample wants (x, y, z) = (W, H, D)
    out = F.grid_sample(grid, coords, mode="bilinear", padding_mode="border", align_corners=True)
    return out.view(grid.shape[0], grid.shape[1], -1).transpose(1, 2)


class Conv3d(nn.Conv3d):
    """nn.Conv3d whose CPU inference always takes oneDNN: for one grid (batch 1) torch's size
    heuristic, made for 2D convolutions, picks its native 3D kernel, 3-5x slower on two cores."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if (
            x.device.type == "cpu"
            and x.dtype == torch.float32
            and not torch.is_grad_enabled()
            and torch.backends.mkldnn.is_available()
            and torch.backends.mkldnn.enabled
        ):
            return torch.mkldnn_convolution(
                x, self.weight, self.bias, self.padding, self.stride, self.dilation, self.groups
            )
        return super().forward(x)


def conv_block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        Conv3d(cin, cout, 3, padding=1),
        nn.GroupNorm(8, cout),
        nn.ReLU(inplace=True),
        Conv3d(cout, cout, 3, padding=1),
        nn.GroupNorm(8, cout),
        nn.ReLU(inplace=True),
    )


class UNet3D(nn.Module):
    def __init__(self, cin: int, channels: tuple[int, ...]):
        super().__init__()
        self.down = nn.ModuleList()
        c = cin
        for ch in channels:
            self.down.append(conv_block(c, ch))
            c = ch
        self.up = nn.ModuleList(
            conv_block(channels[i + 1] + channels[i], channels[i]) for i in reversed(range(len(channels) - 1))
        )
        self.out_dim = channels[0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips = []
        for i, block in enumerate(self.down):
            x = block(x if i == 0 else F.max_pool3d(x, 2))
            skips.append(x)
        for block, skip in zip(self.up, reversed(skips[:-1])):
            x = block(
                torch.cat(
                    [F.interpolate(x, size=skip.shape[2:], mode="trilinear", align_corners=False), skip], 1
                )
            )
        return x


# ---------------------------------------------------------------------------------------------
# Pose encoder and motion decoder
# ---------------------------------------------------------------------------------------------
class PoseEncoder(nn.Module):
    """μ = MLP([φ ⊙ mask, mask]): a vector of J joint positions, padded joints masked."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.net = mlp([2 * cfg.n_joints, 64, cfg.pose_dim], last_act=False)

    def forward(self, phi: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        m = mask.to(phi.dtype)
        return self.net(torch.cat([phi * m, m], dim=-1))


def skew(w: torch.Tensor) -> torch.Tensor:
    zero = torch.zeros_like(w[..., 0])
    return torch.stack(
        [zero, -w[..., 2], w[..., 1], w[..., 2], zero, -w[..., 0], -w[..., 1], w[..., 0], zero], -1
    ).reshape(*w.shape, 3)


def exp_so3(w: torch.Tensor) -> torch.Tensor:
    """Rodrigues: rotation by |w| about w/|w|, smooth at w = 0."""
    theta2 = (w * w).sum(-1, keepdim=True).unsqueeze(-1)
    theta = theta2.clamp(min=1e-12).sqrt()
    small = theta2 < 1e-8
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2.clamp(min=1e-12))
    k = skew(w)
    return torch.eye(3, dtype=w.dtype, device=w.device) + a * k + b * (k @ k)


class MotionDecoder(nn.Module):
    """MLP(feature) -> per point and joint j a rotation rate w_j, a pivot c_j and a slide rate v_j;
    the transform composes x -> exp(Δφ_j [w_j]×)(x - c_j) + c_j + Δφ_j v_j over the joints, with
    Δφ = φ3 - φ1 (screw_scale). A 1-DoF joint's motion in closed form, so the field to learn does
    not depend on the target pose. The last layer starts at zero: the identity transform."""

    def __init__(self, cfg: ModelConfig, feat_dim: int):
        super().__init__()
        self.n_joints = cfg.n_joints
        self.net = mlp([feat_dim, *cfg.decoder_hidden, 9 * cfg.n_joints], last_act=False)
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    def screw(self, feat: torch.Tensor) -> torch.Tensor:
        """(B, M, J, 9): per point and joint the rotation rate w, pivot c and slide rate v."""
        return self.net(feat).view(*feat.shape[:2], self.n_joints, 9)

    @staticmethod
    def apply_screw(y: torch.Tensor, delta: torch.Tensor):
        """Compose x -> exp(Δφ_j [w_j]×)(x - c_j) + c_j + Δφ_j v_j over the joints: (R, t)."""
        b, m = y.shape[:2]
        rot = torch.eye(3, dtype=y.dtype, device=y.device).expand(b, m, 3, 3)
        t = y.new_zeros(b, m, 3)
        for j in range(y.shape[2]):
            d = delta[:, j].view(-1, 1, 1)
            r = exp_so3(y[..., j, :3] * d)
            c = y[..., j, 3:6]
            tj = c - (r @ c.unsqueeze(-1)).squeeze(-1) + y[..., j, 6:] * d
            rot, t = r @ rot, (r @ t.unsqueeze(-1)).squeeze(-1) + tj
        return rot, t

    def forward(self, feat: torch.Tensor, delta: torch.Tensor):
        """feat (B, M, C), delta = φ3 - φ1 masked (B, J) -> R (B, M, 3, 3), t (B, M, 3)."""
        return self.apply_screw(self.screw(feat), delta)


def screw_scale(pose1: torch.Tensor, pose3: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Δφ = φ3 - φ1 per joint (B, J), masked joints 0: what the screws' rates are scaled by
    (rates per unit of φ, not the motion from φ1 to φ2 rescaled: docs/design.md)."""
    return (pose3 - pose1) * mask.to(pose3.dtype).expand(len(pose3), -1)


# ---------------------------------------------------------------------------------------------
# The whole model
# ---------------------------------------------------------------------------------------------
@dataclass
class Encoding:
    """What encoding a frame pair yields; decoding any number of points and poses reuses it."""

    grid: torch.Tensor | None  # (B, C, K, K, K) G, when the model uses the grid
    point_xyz: torch.Tensor  # (B, M, 3) level-1 centres of I1 (for the w/o-NIR decoder)
    point_f: torch.Tensor  # (B, M, C) their features
    l2_xyz: torch.Tensor
    h: torch.Tensor  # cross-attended features at the N' centres of I1
    z_art: torch.Tensor  # (B, 2·pose_dim)
    mask: torch.Tensor  # (B, J)
    pose1: torch.Tensor  # (B, J)
    pose2: torch.Tensor  # (B, J)
    points1: torch.Tensor  # (B, N, 3) I1 and its motion cues, which the decoder reads at each query
    cues1: torch.Tensor


def move(rot: torch.Tensor, t: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Points (..., M, 3) moved by per-point rigid motions: R (..., M, 3, 3) times each point, plus t."""
    return torch.einsum("...ij,...j->...i", rot, points) + t


class PartMotionModel(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = GeometryEncoder(cfg)
        self.propagate = FeaturePropagation(cfg)
        self.pose = PoseEncoder(cfg)
        z = 2 * cfg.pose_dim
        if cfg.use_grid:
            self.art = nn.Linear(z, cfg.art_channels)
            self.unet = UNet3D(cfg.point_dim + 1 + cfg.art_channels, cfg.unet_channels)
            feat_dim = self.unet.out_dim
        else:
            self.point_head = mlp([cfg.point_dim + z, cfg.point_dim, cfg.point_dim])
            feat_dim = cfg.point_dim
        self.decoder = MotionDecoder(cfg, feat_dim + cue_dim(cfg) + 3)

    def encode(self, points1, pose1, points2, pose2, mask) -> Encoding:
        sign = torch.sign(pose2 - pose1) * mask.to(pose1.dtype)
        d12, d21 = nearest_displacements(points1, points2)
        b = points1.shape[0]
        if points1.shape == points2.shape:  # both frames in one batch: half the sequential work
            cues = motion_cues(torch.cat([points1, points2]), torch.cat([d12, d21]), torch.cat([sign, -sign]))
            cues1 = cues[:b]
            levels = self.encoder(torch.cat([points1, points2]), cues)
            (l1_xyz, l1_f, c1, h1), h2 = (t[:b] for t in levels), levels.l2_f[b:]
        else:
            cues1, cues2 = motion_cues(points1, d12, sign), motion_cues(points2, d21, -sign)
            l1_xyz, l1_f, c1, h1 = self.encoder(points1, cues1)
            h2 = self.encoder(points2, cues2).l2_f
        h = cross_attention(h1, h2)
        z_art = torch.cat([self.pose(pose1, mask), self.pose(pose2, mask)], dim=-1)
        enc = Encoding(None, l1_xyz, l1_f, c1, h, z_art, mask, pose1, pose2, points1, cues1)
        if self.cfg.use_grid:
            k, e = self.cfg.grid, self.cfg.grid_extent
            feats = self.propagate(l1_xyz, l1_f, c1, h, points1)
            grid = scatter_to_grid(points1, feats, k, e)
            z = self.art(z_art).view(z_art.shape[0], -1, 1, 1, 1).expand(-1, -1, k, k, k)
            enc.grid = self.unet(torch.cat([grid, z], dim=1))
        return enc

    def query(self, enc: Encoding, xyz: torch.Tensor) -> torch.Tensor:
        """Decoder input features at any points (B, M, 3)."""
        if self.cfg.use_grid:
            f = query_grid(enc.grid, xyz, self.cfg.grid_extent)
        else:
            f = self.propagate(enc.point_xyz, enc.point_f, enc.l2_xyz, enc.h, xyz)
            f = self.point_head(torch.cat([f, enc.z_art.unsqueeze(1).expand(-1, f.shape[1], -1)], -1))
        # The cues at the point itself, next to its position: the hinge cue is an offset from it,
        # and the screw's pivot an absolute position.
        return torch.cat([f, interpolate(enc.points1, enc.cues1, xyz), xyz], dim=-1)

    def transforms(
        self, enc: Encoding, xyz: torch.Tensor, pose3: torch.Tensor, decoder: MotionDecoder | None = None
    ):
        """Per-point (R, t) moving each point from φ1 to φ3 (decoder: see transforms_from_features)."""
        return self.transforms_from_features(enc, self.query(enc, xyz), pose3, decoder)

    def motion_scale(self, enc: Encoding, pose3: torch.Tensor) -> torch.Tensor:
        """What the screw decoder's motion is scaled by, per joint (B, J); padded joints are 0."""
        return screw_scale(enc.pose1, pose3, enc.mask)

    def transforms_from_features(
        self, enc: Encoding, feat: torch.Tensor, pose3: torch.Tensor, decoder: MotionDecoder | None = None
    ):
        """(R, t) from decoder features already queried; pose3 (B, J), B may broadcast enc's 1.
        decoder: a refined copy (partmotion_core.fit.refine) in place of the trained one."""
        return (decoder or self.decoder)(feat.expand(len(pose3), -1, -1), self.motion_scale(enc, pose3))

    def decode(
        self, enc: Encoding, xyz: torch.Tensor, pose3: torch.Tensor, decoder: MotionDecoder | None = None
    ) -> torch.Tensor:
        """Î3 = T·xyz for points (B, M, 3) at target poses (B, J) (decoder: see transforms_from_features)."""
        rot, t = self.transforms(enc, xyz, pose3, decoder)
        return move(rot, t, xyz)

    def forward(self, points1, pose1, points2, pose2, pose3, mask, return_screw: bool = False):
        """Î3 for the points of I1; with return_screw also the decoder's (B, N, J, 9) screws."""
        enc = self.encode(points1, pose1, points2, pose2, mask)
        if not return_screw:
            return self.decode(enc, points1, pose3)
        y = self.decoder.screw(self.query(enc, points1))
        rot, t = self.decoder.apply_screw(y, self.motion_scale(enc, pose3))
        return move(rot, t, points1), y
