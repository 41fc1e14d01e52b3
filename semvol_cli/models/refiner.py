"""The joint refiner: each joint placed again on a fine local grid from the views' detection rays.

The volumetric network reads the subject's cube at 32³ voxels of about 7 cm and its joints cannot be
finer than that grid lets them (docs/results.md: 58 mm from 2 views even with exact 2D joints). The
refiner works per joint around the network's estimate, as the volumetric read-out of Learnable
Triangulation (Iskakov et al., ICCV 2019) and V2V-PoseNet (Moon et al., CVPR 2018) do over a whole
cube, but on a small grid of its own, coarse to fine:

1. **local grid**: ``L³`` points spaced ``s`` metres, centred on the joint's current estimate;
2. **ray evidence**: for each view, the joint's detection is a world ray (``semvol label``'s keypoint,
   undistorted, any detector); a point's evidence from that view is ``conf exp(-d² / 2σ²)`` with ``d``
   its distance to the ray, metres. The views' evidence is pooled without order (largest, second
   largest, mean over the views that detected the joint), so that one model serves 1-12 views; the
   same three channels of the *other side's* joint (left for right) let the model see a limb whose
   sides a view has exchanged; a channel holds how many views detected the joint (a quarter each, at
   most 1);
3. **a small 3D CNN**, shared by the joints (a learned per-joint embedding tells them apart), scores the
   points; the **integral soft-argmax** of the scores (Sun et al., ECCV 2018) is the joint's new place,
   finer than the grid's spacing. The next stage centres a finer grid on it.

Where no view detected a joint the evidence is zero and the scores follow the prior channel (a
Gaussian of the distance to the grid's centre): the estimate stays where the network put it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from semvol_cli.errors import ModelFileError, ParameterError, check_shape
from semvol_cli.joints import JOINT_NAMES, N_JOINTS

__all__ = ["JointRefiner", "RefinerConfig", "RefinerStage", "mirror_index", "refine_sequence"]


def mirror_index() -> list[int]:
    """For each of the 26 joints, the index of the same joint on the other side (itself on the spine)."""
    out = []
    for name in JOINT_NAMES:
        other = name.replace("Left", "\0").replace("Right", "Left").replace("\0", "Right")
        out.append(JOINT_NAMES.index(other))
    return out


@dataclass(frozen=True, kw_only=True)
class RefinerStage:
    """One coarse-to-fine stage.

    Parameters
    ----------
    points : int
        Grid points per edge, ``L`` (odd: the centre is a point).
    spacing_m : float
        Distance between neighbouring points, metres.
    sigma_m : float
        Width of a ray's evidence, metres.
    """

    points: int
    spacing_m: float
    sigma_m: float

    def __post_init__(self) -> None:
        if self.points < 3 or self.points % 2 == 0:
            raise ParameterError(f"refiner stage: points={self.points} must be odd and >= 3", "points")
        if not (self.spacing_m > 0 and self.sigma_m > 0):
            raise ParameterError(f"refiner stage: spacing_m={self.spacing_m} and sigma_m={self.sigma_m} must be > 0",
                                 "spacing_m")

    @property
    def reach_m(self) -> float:
        """Distance from the centre to a face of the grid, metres."""
        return self.spacing_m * (self.points - 1) / 2.0


@dataclass(frozen=True, kw_only=True)
class RefinerConfig:
    """The refiner's architecture.

    Parameters
    ----------
    stages : tuple of RefinerStage
        Coarse to fine; the default reaches 36 cm round the network's joint, then 12 cm and 4.5 cm
        round the previous stage's.
    channels : int
        Feature channels of each stage's CNN.
    embed : int
        Channels of the learned per-joint embedding.
    count_channel : bool
        Give the CNN how many views detected the joint (a channel; files before it have none).
    """

    stages: tuple[RefinerStage, ...] = (RefinerStage(points=7, spacing_m=0.12, sigma_m=0.12),
                                        RefinerStage(points=7, spacing_m=0.04, sigma_m=0.05),
                                        RefinerStage(points=7, spacing_m=0.015, sigma_m=0.0225))
    channels: int = 16
    embed: int = 4
    count_channel: bool = True

    def __post_init__(self) -> None:
        if not self.stages:
            raise ParameterError("refiner: stages=(): give at least one stage", "stages")
        if self.channels < 1 or self.embed < 0:
            raise ParameterError(f"refiner: channels={self.channels} must be >= 1 and embed={self.embed} >= 0",
                                 "channels")

    def to_dict(self) -> dict[str, Any]:
        return {"stages": [asdict(s) for s in self.stages], "channels": self.channels, "embed": self.embed,
                "count_channel": self.count_channel}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RefinerConfig:
        try:
            stages = tuple(RefinerStage(**dict(s)) for s in data["stages"])
            return cls(stages=stages, channels=int(data["channels"]), embed=int(data["embed"]),
                       count_channel=bool(data.get("count_channel", False)))
        except (KeyError, TypeError, ValueError, ParameterError) as exc:
            raise ModelFileError(f"refiner config: {exc}; the weights file is not a semvol refiner's") from exc


EVIDENCE_CHANNELS = 7  # top, second, mean of the joint; the same of the other side's; the prior


def ray_evidence(points: torch.Tensor, centres: torch.Tensor, directions: torch.Tensor, conf: torch.Tensor,
                 sigma_m: float) -> torch.Tensor:
    """Each view's evidence at ``points`` for one joint per point set.

    Parameters
    ----------
    points : (B, J, P, 3) tensor
        World points, metres.
    centres : (B, V, 3) tensor
        Camera centres.
    directions : (B, V, J, 3) tensor
        Unit ray directions of the joints' detections (any value where ``conf`` is 0).
    conf : (B, V, J) tensor
        Detection confidences, 0 where a view has none.
    sigma_m : float

    Returns
    -------
    (B, V, J, P) tensor
        ``conf * exp(-d² / 2σ²)``, ``d`` the point's distance to the ray (0 behind the camera).
    """
    w = points[:, None] - centres[:, :, None, None, :]  # (B, V, J, P, 3)
    d = directions[:, :, :, None, :].expand_as(w)
    along = (w * d).sum(-1)
    perp2 = torch.linalg.cross(w, d).square().sum(-1)  # |w x d|²: no cancellation at metres from the camera
    ev = torch.exp(-perp2 / (2.0 * sigma_m * sigma_m)) * (along > 0)
    return ev * conf[..., None]


def grid_ray_evidence(centre: torch.Tensor, offsets: torch.Tensor, centres: torch.Tensor, directions: torch.Tensor,
                      conf: torch.Tensor, sigma_m: float) -> torch.Tensor:
    """:func:`ray_evidence` at the points ``centre + offsets`` of one grid per joint, without the
    ``(B, V, J, P, 3)`` intermediates.

    With ``w0`` a grid centre less the camera centre and ``d`` the unit ray, the part of ``w0``
    across the ray is ``a = d x (w0 x d)``, and a grid point ``o`` away lies
    ``|a|² + 2 a . o + |o|² - (o . d)²`` (squared) from the ray (``a . d = 0``) and ``w0 . d + o . d``
    along it: three ``(J, 3) x (3, P)`` products, every term of the size of the grid, not of the
    camera's distance (no cancellation in float32).

    Parameters
    ----------
    centre : (B, J, 3) tensor
        Grid centres, world metres.
    offsets : (P, 3) tensor
        The grid's points about its centre, metres.
    centres, directions, conf, sigma_m
        As for :func:`ray_evidence`.

    Returns
    -------
    (B, V, J, P) tensor
        As :func:`ray_evidence` of ``centre[:, :, None] + offsets``.
    """
    w0 = centre[:, None] - centres[:, :, None, :]  # (B, V, J, 3)
    along0 = (w0 * directions).sum(-1, keepdim=True)  # (B, V, J, 1)
    a = torch.linalg.cross(directions, torch.linalg.cross(w0, directions))  # across the ray, as accurate as |w0 x d|
    od = directions @ offsets.t()  # (B, V, J, P)
    perp2 = (a.square().sum(-1, keepdim=True) + 2.0 * (a @ offsets.t()) + offsets.square().sum(-1) - od.square())
    ev = torch.exp(-perp2.clamp_min(0.0) / (2.0 * sigma_m * sigma_m)) * ((along0 + od) > 0)
    return ev * conf[..., None]


def pooled(ev: torch.Tensor, detected: torch.Tensor) -> torch.Tensor:
    """``(B, V, J, P)`` evidence -> ``(B, 3, J, P)``: largest, second largest, mean over detecting views."""
    if ev.shape[1] >= 2:
        top = torch.topk(ev, 2, dim=1).values
        first, second = top[:, 0], top[:, 1]
    else:
        first, second = ev[:, 0], torch.zeros_like(ev[:, 0])
    count = detected.float().sum(1).clamp_min(1.0)[..., None]  # (B, J, 1)
    return torch.stack([first, second, ev.sum(1) / count], dim=1)


class _StageNet(nn.Module):
    def __init__(self, stage: RefinerStage, channels: int, embed: int, count_channel: bool) -> None:
        super().__init__()
        self.stage = stage
        self.count_channel = count_channel
        n = stage.points
        ax = (torch.arange(n, dtype=torch.float32) - (n - 1) / 2.0) * stage.spacing_m
        zz, yy, xx = torch.meshgrid(ax, ax, ax, indexing="ij")
        self.register_buffer("offsets", torch.stack([xx, yy, zz], -1).reshape(-1, 3), persistent=False)
        prior = torch.exp(-(self.offsets ** 2).sum(-1) / (2.0 * (stage.reach_m / 2.0) ** 2))
        self.register_buffer("prior", prior, persistent=False)
        self.embedding = nn.Embedding(N_JOINTS, embed) if embed else None
        c_in = EVIDENCE_CHANNELS + int(count_channel) + embed
        # pointwise mixing of the evidence, two 3³ convolutions of context (5³ points), pointwise score
        self.body = nn.Sequential(
            nn.Conv3d(c_in, channels, 1), nn.ReLU(inplace=True),
            nn.Conv3d(channels, channels, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv3d(channels, channels, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv3d(channels, 1, 1))

    def forward(self, centre: torch.Tensor, centres: torch.Tensor, directions: torch.Tensor,
                conf: torch.Tensor, mirror: list[int]) -> torch.Tensor:
        b, j = centre.shape[:2]
        n = self.stage.points
        p = self.offsets.shape[0]
        detected = conf > 0
        sigma = self.stage.sigma_m
        own = pooled(grid_ray_evidence(centre, self.offsets, centres, directions, conf, sigma), detected)
        other = pooled(grid_ray_evidence(centre, self.offsets, centres, directions[:, :, mirror], conf[:, :, mirror],
                                         sigma), detected[:, :, mirror])
        feats = [own, other, self.prior.expand(b, 1, j, -1)]
        if self.count_channel:
            count = (detected.float().sum(1) / 4.0).clamp(max=1.0)  # (B, J): views that detected it, / 4
            feats.append(count[:, None, :, None].expand(b, 1, j, p))
        if self.embedding is not None:
            e = self.embedding.weight.t()[None, :, :, None].expand(b, -1, -1, p)
            feats.append(e)
        # (B, J, P, C) in one copy: the (B J, C, n, n, n) view of it is channels-last, as the loaded
        # refiner's convolutions take it (docs/performance.md)
        x = torch.cat([f.permute(0, 2, 3, 1) for f in feats], dim=-1)
        x = x.reshape(b * j, n, n, n, x.shape[-1]).permute(0, 4, 1, 2, 3)
        score = self.body(x).reshape(b, j, -1)
        weights = torch.softmax(score, dim=-1)
        return centre + weights @ self.offsets


class JointRefiner(nn.Module):
    """Coarse-to-fine joint refinement from detection rays (module docstring).

    Parameters
    ----------
    config : RefinerConfig
    """

    def __init__(self, config: RefinerConfig | None = None) -> None:
        super().__init__()
        self.config = config or RefinerConfig()
        c = self.config
        self.stages = nn.ModuleList(_StageNet(s, c.channels, c.embed, c.count_channel) for s in c.stages)
        self.mirror = mirror_index()

    def forward(self, joints: torch.Tensor, centres: torch.Tensor, directions: torch.Tensor,
                conf: torch.Tensor) -> list[torch.Tensor]:
        """Refine ``joints``.

        Parameters
        ----------
        joints : (B, 26, 3) tensor
            The estimates to refine, world metres (finite).
        centres : (B, V, 3) tensor
            The views' camera centres, metres.
        directions : (B, V, 26, 3) tensor
            Unit world directions of each view's detection of each joint; NaN or any value where
            ``conf`` is 0.
        conf : (B, V, 26) tensor
            Confidences in [0, 1]; 0 (or NaN) where the view did not detect the joint.

        Returns
        -------
        list of (B, 26, 3) tensor
            Each stage's joints, metres; the last is the refiner's answer.
        """
        b = joints.shape[0]
        check_shape("joints", joints, (None, N_JOINTS, 3))
        v = centres.shape[1]
        check_shape("centres", centres, (b, None, 3))
        check_shape("directions", directions, (b, v, N_JOINTS, 3))
        check_shape("conf", conf, (b, v, N_JOINTS))
        ok = torch.isfinite(conf) & torch.isfinite(directions).all(-1) & (conf > 0)
        conf = torch.where(ok, conf, torch.zeros_like(conf))
        directions = torch.where(ok[..., None], directions, torch.zeros_like(directions))
        out, current = [], joints
        for stage in self.stages:
            current = stage(current.detach(), centres, directions, conf, self.mirror)
            out.append(current)
        return out


@torch.no_grad()
def refine_sequence(model: JointRefiner, joints, centres, directions, conf, *, chunk: int = 64):
    """:class:`JointRefiner` over the frames of a take (numpy in and out).

    Parameters
    ----------
    model : JointRefiner
    joints : (T, 26, 3) ndarray
        Estimates, world metres; a frame with a non-finite joint is left as it is.
    centres : (V, 3) ndarray
    directions : (T, V, 26, 3) ndarray
        NaN where a view has no detection.
    conf : (T, V, 26) ndarray
    chunk : int
        Frames per pass.

    Returns
    -------
    (T, 26, 3) float64 ndarray
    """
    joints = np.asarray(joints, dtype=np.float64)
    centres, directions = np.asarray(centres, dtype=np.float32), np.asarray(directions, dtype=np.float32)
    conf = np.nan_to_num(np.asarray(conf, dtype=np.float32), nan=0.0)
    t, v = joints.shape[0], centres.shape[0]
    check_shape("joints", joints, (None, N_JOINTS, 3))
    check_shape("centres", centres, (v, 3))
    check_shape("directions", directions, (t, v, N_JOINTS, 3))
    check_shape("conf", conf, (t, v, N_JOINTS))
    out = joints.copy()
    ok = np.flatnonzero(np.isfinite(joints).all(axis=(1, 2)))
    model.eval()
    cen = torch.from_numpy(centres)
    for i in range(0, len(ok), chunk):
        sel = ok[i:i + chunk]
        j = torch.from_numpy(joints[sel].astype(np.float32))
        out[sel] = model(j, cen.expand(len(sel), -1, -1), torch.from_numpy(directions[sel]),
                         torch.from_numpy(conf[sel]))[-1].double().numpy()
    return out
