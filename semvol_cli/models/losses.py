"""Losses: the dual loss of Eq. 5, the adversarial losses of Eq. 6, and MPJPE.

Dual loss and λ
---------------
The paper prints ``L = L_joint + λ L_PVH`` and, in the same equation, expands it as
``(1/N) Σ ||F(x) - z||² + λ ||E(x) - j||²`` -- λ on the volume in the first form, on the joints in
the second. It then says that λ = 1e-3 "ensures both terms are of a similar magnitude". A volume
MSE of occupancy probabilities is about 1e-2 (the paper's Tab. 4: 7e-3 after, 2.5e-2 before
refinement), and joint errors of a few centimetres are 1e2..1e4 in mm², so only λ on the joint
term, in mm², brings the two near each other; λ on the volume would make it 1e-5 against a
joint term in the hundreds. (The tex source's commented-out draft says so too: "A factor of λ
scales the pose term ... below 1e-3 the bottleneck converges to a semantic representation ...
above 1e-2 the network will not converge".) semvol's joints are normalised grid coordinates, so
``L_joint`` multiplies errors by ``joint_scale`` (1100 = mm per unit for a 2.2 m cube) before
squaring, and the default is ``L = L_PVH + λ L_joint`` with λ = 1e-3. Both readings are available
(``lambda_on``); note that λ on the volume with joints in metres (``joint_scale = 1.1``) balances
the terms exactly as λ on the joints in mm does, because 1e-3 x mm² = 1e3 x m².

Adversarial loss
----------------
Eq. 6, ``min_G max_D E[log D(x)] + E[log(1 - D(G(z)))]``, is optimised in the usual
non-saturating form on logits: the discriminator minimises
``BCE(D(real), 1) + BCE(D(fake), 0)`` (that is, maximises V), and the generator minimises
``BCE(D(fake), 1) = -log D(G(z))`` rather than ``log(1 - D(G(z)))``, which has the same fixed point
but does not vanish while the discriminator still wins easily (Goodfellow et al. 2014, Sec. 3).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.models.config import JOINT_LOSSES, LAMBDA_ON, VOLUME_LOSSES, ModelConfig

__all__ = ["DualLoss", "discriminator_loss", "dual_loss", "dual_loss_for", "generator_adversarial_loss",
           "joint_distance", "joint_loss", "joint_mse",
           "mpjpe_mm", "volume_bce", "volume_mse"]


class DualLoss(NamedTuple):
    """The dual loss and its two terms (scalar tensors).

    Attributes
    ----------
    total : tensor
        What is minimised: ``volume + λ joints`` or ``joints + λ volume``.
    volume : tensor
        ``L_PVH``: mean squared error of occupancy probabilities over all voxels and channels
        (occupancy weighted by ``occupancy_weight``, :func:`volume_mse`).
    joints : tensor
        ``L_joint``: mean squared error of the joint coordinates times ``joint_scale²``.
    """

    total: torch.Tensor
    volume: torch.Tensor
    joints: torch.Tensor


def volume_mse(pred: torch.Tensor, target: torch.Tensor, *, occupancy_weight: float = 1.0) -> torch.Tensor:
    """``L_PVH``: mean over all ``B x C x D x H x W`` of ``(pred - target)²``, channel 0 weighted.

    Parameters
    ----------
    pred : (B, C, D, H, W) tensor
        Occupancy probabilities (``sigmoid`` of the generator's logits).
    target : (B, C, D, H, W) tensor
        High camera count PVH.
    occupancy_weight : float
        ``w``: the squared errors of channel 0 (occupancy) count ``w`` times, those of the other
        channels once, and the sum is divided by the voxel count of all ``C`` channels:
        ``(1/C) (w MSE_0 + sum_{c>0} MSE_c)``. 1 gives the plain mean; with ``C = 1`` it is
        ignored (the plain mean).
    """
    if pred.shape != target.shape:
        raise ShapeError(f"volume_mse: prediction {tuple(pred.shape)} and target {tuple(target.shape)} differ")
    if pred.ndim != 5:
        raise ShapeError(f"volume_mse: expected (B, C, D, H, W) volumes, got {tuple(pred.shape)}")
    if occupancy_weight == 1.0 or pred.shape[1] == 1:
        return F.mse_loss(pred, target)
    return _weighted((pred - target).pow(2).mean(dim=(0, 2, 3, 4)), occupancy_weight)


def _weighted(per_channel: torch.Tensor, occupancy_weight: float) -> torch.Tensor:
    weights = torch.ones_like(per_channel)
    weights[0] = float(occupancy_weight)
    return (per_channel * weights).sum() / per_channel.numel()


def volume_bce(logits: torch.Tensor, target: torch.Tensor, *, occupancy_weight: float = 1.0) -> torch.Tensor:
    """``L_PVH`` as binary cross-entropy of logits against target probabilities, channel 0 weighted.

    Parameters
    ----------
    logits : (B, C, D, H, W) tensor
        The generator's volume logits (before the sigmoid).
    target : (B, C, D, H, W) tensor
        High camera count PVH, probabilities in [0, 1].
    occupancy_weight : float
        As :func:`volume_mse`.
    """
    if logits.shape != target.shape:
        raise ShapeError(f"volume_bce: logits {tuple(logits.shape)} and target {tuple(target.shape)} differ")
    if logits.ndim != 5:
        raise ShapeError(f"volume_bce: expected (B, C, D, H, W) volumes, got {tuple(logits.shape)}")
    per = F.binary_cross_entropy_with_logits(logits, target, reduction="none").mean(dim=(0, 2, 3, 4))
    return _weighted(per, 1.0 if logits.shape[1] == 1 else occupancy_weight)


def joint_mse(pred: torch.Tensor, target: torch.Tensor, *, scale: float = 1.0) -> torch.Tensor:
    """``L_joint``: mean squared coordinate error, ignoring ground-truth joints that are not finite.

    Parameters
    ----------
    pred, target : (B, J, 3) tensors
        Normalised joints; a NaN in ``target`` (a joint that was not captured) is left out.
    scale : float
        Errors are multiplied by ``scale`` before squaring (1100: millimetres for a 2.2 m cube).

    Returns
    -------
    scalar tensor
        0 when no target joint is finite.
    """
    if pred.shape != target.shape:
        raise ShapeError(f"joint_mse: prediction {tuple(pred.shape)} and target {tuple(target.shape)} differ")
    ok = torch.isfinite(target)
    diff = torch.where(ok, pred - torch.where(ok, target, torch.zeros_like(target)), torch.zeros_like(pred))
    return (diff * scale).pow(2).sum() / ok.sum().clamp(min=1)


def joint_distance(pred: torch.Tensor, target: torch.Tensor, *, scale: float = 1.0) -> torch.Tensor:
    """``L_joint`` as the mean per-joint Euclidean distance (MPJPE, in ``scale`` units), ignoring
    ground-truth joints that are not finite: grows linearly with an error, so that a few gross
    errors (a swapped side, a lost limb) do not dominate a batch as they do the squared error.

    Parameters
    ----------
    pred, target : (B, J, 3) tensors
        Normalised joints.
    scale : float
        1100: millimetres for a 2.2 m cube.
    """
    if pred.shape != target.shape:
        raise ShapeError(f"joint_distance: prediction {tuple(pred.shape)} and target {tuple(target.shape)} differ")
    ok = torch.isfinite(target).all(dim=-1)
    diff = torch.where(ok[..., None], pred - torch.where(ok[..., None], target, torch.zeros_like(target)),
                       torch.zeros_like(pred))
    dist = (diff * scale).pow(2).sum(dim=-1).add(1e-12).sqrt()
    return (dist * ok).sum() / ok.sum().clamp(min=1)


def joint_loss(pred: torch.Tensor, target: torch.Tensor, *, kind: str = "mse", scale: float = 1.0) -> torch.Tensor:
    """:func:`joint_mse` (``"mse"``, the paper's) or :func:`joint_distance` (``"mpjpe"``)."""
    if kind not in JOINT_LOSSES:
        raise ParameterError(f"joint loss must be one of {', '.join(JOINT_LOSSES)}, got {kind!r}")
    return joint_mse(pred, target, scale=scale) if kind == "mse" else joint_distance(pred, target, scale=scale)


def dual_loss(pred_volume: torch.Tensor, target_volume: torch.Tensor, pred_joints: torch.Tensor,
              target_joints: torch.Tensor, *, lambda_: float = 1e-3, lambda_on: str = "joints",
              joint_scale: float = 1100.0, occupancy_weight: float = 1.0, volume_loss: str = "mse",
              pred_logits: torch.Tensor | None = None, joint_kind: str = "mse") -> DualLoss:
    """Eq. 5: volume MSE against the high camera count PVH plus joint MSE, one of them scaled by λ.

    Parameters
    ----------
    pred_volume, target_volume : (B, C, D, H, W) tensors
        Predicted occupancy probabilities and the high camera count PVH.
    pred_joints, target_joints : (B, J, 3) tensors
        Normalised joints.
    lambda_ : float
        λ (1e-3 in the paper).
    lambda_on : {"joints", "volume"}
        The term λ multiplies (module docstring).
    joint_scale : float
        See :func:`joint_mse`.
    occupancy_weight : float
        See :func:`volume_mse`.
    volume_loss : {"mse", "bce"}
        ``L_PVH`` as :func:`volume_mse` of ``pred_volume``, or :func:`volume_bce` of ``pred_logits``.
    pred_logits : (B, C, D, H, W) tensor, optional
        The logits whose sigmoid is ``pred_volume``; needed for ``"bce"``.
    joint_kind : {"mse", "mpjpe"}
        ``L_joint`` as :func:`joint_loss` computes it.
    """
    if lambda_on not in LAMBDA_ON:
        raise ParameterError(f"dual_loss: lambda_on must be one of {', '.join(LAMBDA_ON)}, got {lambda_on!r}")
    if volume_loss not in VOLUME_LOSSES:
        raise ParameterError(f"dual_loss: volume_loss must be one of {', '.join(VOLUME_LOSSES)}, got {volume_loss!r}")
    if volume_loss == "bce":
        if pred_logits is None:
            raise ParameterError("dual_loss: volume_loss 'bce' needs pred_logits")
        v = volume_bce(pred_logits, target_volume, occupancy_weight=occupancy_weight)
    else:
        v = volume_mse(pred_volume, target_volume, occupancy_weight=occupancy_weight)
    j = joint_loss(pred_joints, target_joints, kind=joint_kind, scale=joint_scale)
    total = v + lambda_ * j if lambda_on == "joints" else j + lambda_ * v
    return DualLoss(total=total, volume=v, joints=j)


def dual_loss_for(config: ModelConfig, pred_volume: torch.Tensor, target_volume: torch.Tensor,
                  pred_joints: torch.Tensor, target_joints: torch.Tensor, *,
                  pred_logits: torch.Tensor | None = None) -> DualLoss:
    """:func:`dual_loss` with λ, its term, the joint scale, the volume loss and the occupancy weight
    taken from ``config``."""
    return dual_loss(pred_volume, target_volume, pred_joints, target_joints, lambda_=config.lambda_,
                     lambda_on=config.lambda_on, joint_scale=config.joint_loss_scale,
                     occupancy_weight=config.occupancy_weight_value, volume_loss=config.volume_loss,
                     pred_logits=pred_logits, joint_kind=config.joint_loss)


def discriminator_loss(real_logits: torch.Tensor, fake_logits: torch.Tensor) -> torch.Tensor:
    """``-V(D, G)`` of Eq. 6: ``BCE(D(real), 1) + BCE(D(fake), 0)`` on ``(B,)`` logits."""
    return (F.binary_cross_entropy_with_logits(real_logits, torch.ones_like(real_logits))
            + F.binary_cross_entropy_with_logits(fake_logits, torch.zeros_like(fake_logits)))


def generator_adversarial_loss(fake_logits: torch.Tensor) -> torch.Tensor:
    """Non-saturating generator loss ``-log D(G(x))`` = ``BCE(D(fake), 1)`` on ``(B,)`` logits."""
    return F.binary_cross_entropy_with_logits(fake_logits, torch.ones_like(fake_logits))


def mpjpe_mm(pred: torch.Tensor, target: torch.Tensor, *, unit_m: float = 1.0) -> torch.Tensor:
    """Mean per-joint position error in millimetres, over the joints whose target is finite.

    Parameters
    ----------
    pred, target : (..., J, 3) tensors
        Joints in one frame of reference (world, or the same grid for both).
    unit_m : float
        Metres per unit of ``pred``/``target``: 1 for world metres, ``size / 2`` (1.1 for a 2.2 m
        cube) for normalised grid coordinates.

    Returns
    -------
    scalar tensor
        NaN when no target joint is finite.
    """
    if pred.shape != target.shape or pred.shape[-1] != 3:
        raise ShapeError(f"mpjpe_mm: expected two (..., J, 3) tensors of one shape, got {tuple(pred.shape)} "
                         f"and {tuple(target.shape)}")
    d = torch.linalg.vector_norm(pred - target, dim=-1) * (unit_m * 1000.0)
    ok = torch.isfinite(d)
    return d[ok].mean() if ok.any() else torch.full((), float("nan"), dtype=d.dtype, device=d.device)
