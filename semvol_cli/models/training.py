"""The whole model and its update steps (paper Sec. 4), pure torch: no data loading, no files.

The paper trains in two phases: the encoder alone on the joint loss (a pose regressor: no
decoder, no discriminator), then the whole generator on the dual loss alternately with the
discriminator, "with the opposing network weights fixed". :func:`encoder_pretrain_step` is the
first phase; :func:`train_step` one alternation of the second:

1. the generator runs once on the batch;
2. discriminator update, generator fixed: ``BCE(D(target), 1) + BCE(D(fake.detach()), 0)``;
3. generator update, discriminator fixed (its parameters do not take gradients):
   ``dual loss + adv_weight * BCE(D(fake), 1)``.

:func:`temporal_step` trains the LSTM on sequences of raw joints from a trained (fixed)
generator.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from semvol_cli.errors import ParameterError
from semvol_cli.models.config import ModelConfig, get_preset
from semvol_cli.models.discriminator import Discriminator
from semvol_cli.models.generator import Generator
from semvol_cli.models.losses import (
    discriminator_loss,
    dual_loss_for,
    generator_adversarial_loss,
    joint_loss,
)
from semvol_cli.models.temporal import JointLSTM, shift_to_reference

__all__ = ["Optimizers", "VolumetricModel", "build_model", "encoder_pretrain_step", "make_optimizers",
           "temporal_step", "train_step"]


class VolumetricModel(nn.Module):
    """Generator, discriminator and temporal LSTM of one configuration (one ``state_dict``).

    Parameters
    ----------
    config : ModelConfig
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.generator = Generator(config)
        self.discriminator = Discriminator(config)
        self.temporal = JointLSTM(config)

    def forward(self, x: torch.Tensor):
        """The generator's output for ``x`` (B, C_in, G, G, G); see :class:`GeneratorOutput`."""
        return self.generator(x)

    def parameter_counts(self) -> dict[str, int]:
        """Parameters per part and in total."""
        parts = {"encoder": self.generator.encoder, "decoder": self.generator.decoder,
                 "discriminator": self.discriminator, "temporal": self.temporal}
        out = {k: sum(p.numel() for p in m.parameters()) for k, m in parts.items()}
        out["generator"] = out["encoder"] + out["decoder"]
        out["total"] = out["generator"] + out["discriminator"] + out["temporal"]
        return out


def build_model(preset_or_config: str | ModelConfig = "cpu", *, seed: int | None = None,
                **overrides) -> VolumetricModel:
    """Build the model of a preset name or a :class:`ModelConfig`, with optional field overrides.

    Parameters
    ----------
    preset_or_config : str or ModelConfig
        ``"paper"``, ``"cpu"`` or a configuration.
    seed : int, optional
        Seed of the weight initialisation: the same seed gives the same weights. The global RNG
        is left as it was.
    **overrides
        :class:`ModelConfig` fields to change (e.g. ``in_channels=3``).
    """
    if isinstance(preset_or_config, str):
        config = get_preset(preset_or_config)
    elif isinstance(preset_or_config, ModelConfig):
        config = preset_or_config
    else:
        raise ParameterError("build_model: expected a preset name or a ModelConfig, got "
                             f"{type(preset_or_config).__name__}")
    if overrides:
        config = config.replace(**overrides)
    if seed is None:
        return VolumetricModel(config)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return VolumetricModel(config)


class Optimizers(NamedTuple):
    """One Adam optimiser per network."""

    generator: torch.optim.Optimizer
    discriminator: torch.optim.Optimizer
    temporal: torch.optim.Optimizer


def make_optimizers(model: VolumetricModel, *, learning_rate: float | None = None) -> Optimizers:
    """Adam (β = (0.5, 0.999), the usual GAN setting) for each network, ``config.learning_rate`` by default."""
    lr = model.config.learning_rate if learning_rate is None else float(learning_rate)
    betas = (0.5, 0.999)
    return Optimizers(generator=torch.optim.Adam(model.generator.parameters(), lr=lr, betas=betas),
                      discriminator=torch.optim.Adam(model.discriminator.parameters(), lr=lr, betas=betas),
                      temporal=torch.optim.Adam(model.temporal.parameters(), lr=lr))


def train_step(model: VolumetricModel, opts: Optimizers, inputs: torch.Tensor, target: torch.Tensor,
               joints: torch.Tensor, *, adversarial: bool = True,
               outputs: list[torch.Tensor] | None = None) -> dict[str, float]:
    """One alternating update of the discriminator and the generator.

    Parameters
    ----------
    model : VolumetricModel
        Put in training mode by the caller.
    opts : Optimizers
    inputs : (B, C_in, G, G, G) tensor
        Low camera count PVH.
    target : (B, C_out, G, G, G) tensor
        High camera count PVH.
    joints : (B, n_joints, 3) tensor
        Ground-truth joints, normalised grid coordinates (NaN where unknown).
    adversarial : bool
        False: the generator on the dual loss alone (the discriminator is not run).
    outputs : list, optional
        The generator's joints (detached) are appended to it (for an LSTM step on the same frames).

    Returns
    -------
    dict of float
        ``loss`` (generator total), ``volume``, ``joints``, ``adv`` and ``disc`` (0 without the
        adversarial part).
    """
    cfg = model.config
    g, d = model.generator, model.discriminator
    out = g(inputs)
    fake = out.volume
    disc_value = adv_value = 0.0
    adv = None
    if adversarial:
        opts.discriminator.zero_grad(set_to_none=True)
        loss_d = discriminator_loss(d(target), d(fake.detach()))
        loss_d.backward()
        opts.discriminator.step()
        disc_value = float(loss_d.detach())
        d.requires_grad_(False)
        try:
            adv = generator_adversarial_loss(d(fake))
        finally:
            d.requires_grad_(True)
        adv_value = float(adv.detach())
    dual = dual_loss_for(cfg, fake, target, out.joints, joints, pred_logits=out.logits)
    loss_g = dual.total if adv is None else dual.total + cfg.adv_weight * adv
    if out.code_joints is not None:  # the dense head: the bottleneck's joints as an auxiliary term
        loss_g = loss_g + cfg.code_joint_weight * _joint_term(cfg, _joints(cfg, out.code_joints, joints))
    opts.generator.zero_grad(set_to_none=True)
    loss_g.backward()
    _clip(cfg, g)
    opts.generator.step()
    if outputs is not None:
        outputs.append(out.joints.detach())
    return {"loss": float(loss_g.detach()), "volume": float(dual.volume.detach()),
            "joints": float(dual.joints.detach()), "adv": adv_value, "disc": disc_value}


def _joints(cfg, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return joint_loss(pred, target, kind=cfg.joint_loss, scale=cfg.joint_loss_scale)


def _clip(cfg, net: nn.Module) -> None:
    if cfg.grad_clip is not None:
        torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)


def _joint_term(cfg, j: torch.Tensor) -> torch.Tensor:
    """A joint loss weighted as in the dual loss (λ where λ scales the joints)."""
    return cfg.lambda_ * j if cfg.lambda_on == "joints" else j


def encoder_pretrain_step(model: VolumetricModel, optimizer: torch.optim.Optimizer, inputs: torch.Tensor,
                          joints: torch.Tensor) -> float:
    """Phase 1: the encoder alone as a pose regressor on ``L_joint`` (decoder and discriminator idle).

    ``optimizer`` may be the generator's: the decoder's parameters get no gradient here, and Adam
    leaves parameters without a gradient untouched. Returns the joint loss (``joint_loss_scale``
    units squared).
    """
    cfg = model.config
    if getattr(model.generator, "joint_maps", None) is not None:  # the dense head reads the decoder: both read-outs
        out = model.generator(inputs)
        loss = _joints(cfg, out.joints, joints) + cfg.code_joint_weight * _joints(cfg, out.code_joints, joints)
    else:
        loss = _joints(cfg, model.generator.joints(inputs), joints)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return float(loss.detach())


def temporal_step(model: VolumetricModel, optimizer: torch.optim.Optimizer, raw: torch.Tensor,
                  target: torch.Tensor, *, offsets: torch.Tensor | None = None) -> float:
    """One update of the LSTM on windows of raw joints.

    Parameters
    ----------
    raw, target : (B, T, n_joints, 3) tensors
        The generator's joints and the ground truth of ``T`` consecutive frames, each frame in
        its own grid.
    offsets : (B, T, 3) tensor, optional
        Grid centres in a common frame (normalised units); the window is then expressed in the
        grid of its last frame (:func:`shift_to_reference`) for the LSTM and the loss.

    Returns
    -------
    float
        ``L_joint`` of the smoothed joints over all ``T`` frames.
    """
    if offsets is not None:
        raw = shift_to_reference(raw, offsets)
        target = shift_to_reference(target, offsets)
    smooth = model.temporal(raw)
    b, t = raw.shape[:2]
    loss = _joints(model.config, smooth.reshape(b * t, -1, 3), target.reshape(b * t, -1, 3))
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    _clip(model.config, model.temporal)
    optimizer.step()
    return float(loss.detach())
