"""Configuration of the dual-loss GAN volumetric network (paper Sec. 3.3-3.5, Sec. 4).

One code path builds every size of the network; :data:`PRESETS` names the two sizes semvol ships:

* ``paper`` -- the paper's widths (``n_E = [64, 64, 128, 128, 256]``, ``n_D`` mirrored, 3³ kernels,
  skips ``k_s = [0, 1, 0, 1, 0]``, ``e = 200``, two LSTM layers of 1024 cells, ``T = 5``) on a 32³
  input, for GPUs;
* ``cpu`` -- the same topology four times narrower (``[16, 16, 32, 32, 64]``, ``e = 64``, LSTM 128),
  sized so that one training step (generator + discriminator) on a batch of 8 takes well under a
  second on 2 CPU cores.

Strides: the paper says only that some layers of the encoder and decoder are strided. semvol
downsamples at encoder layers 1, 3 and 4 (``strides = (1, 2, 1, 2, 2)``): a 32³ input becomes
32³ -> 16³ -> 16³ -> 8³ -> 4³, the first layer sees the full resolution, the two skipped maps
(layers 1 and 3) are the 16³ and 8³ ones, and the bottleneck is 4³ x 256 = 16 384 features
before the ``78 + e`` code. The decoder mirrors it (see :mod:`semvol_cli.models.generator`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from semvol_cli.errors import ConfigError

__all__ = ["JOINT_HEADS", "JOINT_LOSSES", "LAMBDA_ON", "PRESETS", "TRAINING_FIELDS", "VOLUME_LOSSES", "ModelConfig",
           "get_preset"]

#: which term of the dual loss (Eq. 5) ``lambda_`` multiplies
LAMBDA_ON = ("joints", "volume")
#: the volume term ``L_PVH`` of the dual loss: the paper's squared error, or binary cross-entropy
VOLUME_LOSSES = ("mse", "bce")
#: the joint term ``L_joint``: the paper's squared error, or the mean per-joint distance
JOINT_LOSSES = ("mse", "mpjpe")
#: the ``soft_argmax`` joint head reads the deepest encoder map with at least this edge (voxels)
MIN_HEATMAP_EDGE = 8
#: how the encoder computes the joints of the bottleneck (:class:`ModelConfig` ``joint_head``)
JOINT_HEADS = ("linear", "soft_argmax", "dense")
#: fields of :class:`ModelConfig` that shape the training (losses, optimiser), not the network
TRAINING_FIELDS = ("lambda_", "lambda_on", "joint_loss_scale", "volume_loss", "occupancy_weight", "adv_weight",
                   "code_joint_weight", "joint_loss", "grad_clip",
                   "learning_rate", "batch_size")


def _ints(name: str, value: Any) -> tuple[int, ...]:
    bad = ConfigError(f"model config: {name} must be a list of integers, got {value!r}")
    if isinstance(value, (str, bytes, dict)):
        raise bad
    try:
        items = list(value)
    except TypeError:
        raise bad from None
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and float(v).is_integer()
               for v in items):
        raise bad
    return tuple(int(v) for v in items)


@dataclass(frozen=True, kw_only=True)
class ModelConfig:
    """Sizes and loss weights of the generator, discriminator and temporal LSTM.

    Parameters
    ----------
    in_channels : int
        Channels of the input (low camera count) PVH: 1 for occupancy only, more with the
        semantic joint channels.
    out_channels : int
        Channels of the output (high camera count) PVH; the paper uses the input's channels.
    grid : int
        Edge of the cubic input volume in voxels (the paper's input is about 32³). Must be
        divisible by the product of ``strides``.
    enc_filters : tuple of int
        Filters of each encoder layer, ``n_E``.
    dec_filters : tuple of int
        Filters of each decoder layer, ``n_D`` (same length as ``enc_filters``). Decoder layer
        ``j`` mirrors encoder layer ``L - 1 - j``: it outputs a map of that layer's resolution.
    enc_kernels, dec_kernels : tuple of int
        Kernel edges ``k_E`` and ``k_D`` (odd).
    skips : tuple of int
        ``k_s``: 1 where encoder layer ``i``'s output is averaged with decoder layer
        ``L - 1 - i``'s (so ``enc_filters[i] == dec_filters[L - 1 - i]`` there).
    strides : tuple of int
        Stride (1 or 2) of each encoder layer; the decoder up-samples at the mirrored layers.
    latent : int
        ``e``: free latent units appended to the 78-D joint vector in the bottleneck.
    n_joints : int
        Joints in the pose vector (26: CONTRACT §4).
    lstm_hidden, lstm_layers : int
        Cells per LSTM layer and number of layers of the temporal model.
    window : int
        ``T``: frames the temporal model looks back over (5 in the paper).
    disc_filters : tuple of int
        Filters of the discriminator's strided 3D convolutions (3 in the paper).
    disc_kernel : int
        Kernel edge of the discriminator's convolutions.
    leaky_slope : float
        Negative slope of the discriminator's leaky ReLUs.
    lambda_ : float
        λ of Eq. 5 (1e-3 in the paper).
    lambda_on : {"joints", "volume"}
        Which term λ scales (see ``docs/model.md``): ``"joints"`` gives
        ``L = L_PVH + λ L_joint`` (the printed formula and the paper's "similar magnitude"
        argument), ``"volume"`` gives ``L = L_joint + λ L_PVH`` (the text before the formula).
    joint_loss_scale : float
        Joint errors are multiplied by this before squaring in ``L_joint``. Joints are in
        normalised grid units (one unit is half the cube edge); the default 1100 turns them into
        millimetres for the default 2.2 m cube, the unit in which the paper's λ = 1e-3 balances
        the two terms. 1.0 keeps normalised units; 1.1 gives metres.
    volume_loss : {"mse", "bce"}
        ``L_PVH``: ``"mse"`` (default, the paper's Eq. 5) is the squared error of the occupancy
        probabilities; ``"bce"`` the binary cross-entropy of the generator's logits against the
        target probabilities, whose gradient does not vanish where the sigmoid saturates (a voxel
        predicted empty that the target fills), so sparse volumes are not under-predicted.
    occupancy_weight : float, optional
        Weight of channel 0 (occupancy) in ``L_PVH`` next to 1 for each semantic channel:
        ``L_PVH = (1/C) (w MSE_0 + sum_{c>0} MSE_c)``. None (default) means ``w = C``
        (:attr:`occupancy_weight_value`; 11 for ``parts``): the occupancy term counts as much as
        in an occupancy-only model, the semantic channels come on top at ``1/C`` each. 1 is the
        plain mean over the channels. No effect with one channel.
    adv_weight : float
        Weight of the generator's adversarial term added to the dual loss (not given in the
        paper). The term ``-log D(G(x))`` stays at 4-6 while the discriminator wins, so 1e-4
        puts it near a converged ``L_PVH`` (2e-4-2e-3); 1e-3 made it 3-15 times ``L_PVH`` and
        the refined occupancy faded (``docs/model.md``, "The adversarial objective").
    learning_rate : float
        Adam learning rate of the generator, discriminator and LSTM (trainer default).
    batch_size : int
        Trainer default batch size (32 in the paper).
    joint_head : {"linear", "soft_argmax"}
        How the encoder fills the joint part of the bottleneck. ``"linear"`` (the paper's): the
        bottleneck's linear layer outputs the 78 joint coordinates with the latent.
        ``"soft_argmax"``: a small convolutional head on the encoder map of
        :attr:`heatmap_layer` (8³ for the presets) gives one 3D score map per joint, and each
        joint is the soft-argmax (the softmax-weighted mean voxel centre) of its map; the linear
        layer then outputs only the latent. The joints still are the first 78 units of the code
        that the decoder reads. docs/model.md ("The joint head") has the measurements.
        ``"dense"`` (beyond the paper): the bottleneck keeps the paper's 78 joint units (trained
        as an auxiliary read-out, weight :attr:`code_joint_weight`), and the joints the model
        returns come from per-joint score maps at the grid's full resolution, read off the
        decoder's last two maps, by an integral soft-argmax (Sun et al. 2018; V2V-PoseNet).
    code_joint_weight : float
        ``"dense"`` only: weight of the bottleneck joints' term next to the dense joints' in
        ``L_joint``.
    joint_loss : {"mse", "mpjpe"}
        ``L_joint``: ``"mse"`` (the paper's squared error, ``joint_loss_scale`` units squared) or
        ``"mpjpe"`` (the mean per-joint distance in ``joint_loss_scale`` units, robust to the gross
        errors of streamed samples; give it a λ about 100 times the squared error's).
    grad_clip : float, optional
        Largest gradient norm of each network per step (None: no clipping).
    """

    in_channels: int = 1
    out_channels: int = 1
    grid: int = 32
    enc_filters: tuple[int, ...] = (64, 64, 128, 128, 256)
    dec_filters: tuple[int, ...] = (256, 128, 128, 64, 64)
    enc_kernels: tuple[int, ...] = (3, 3, 3, 3, 3)
    dec_kernels: tuple[int, ...] = (3, 3, 3, 3, 3)
    skips: tuple[int, ...] = (0, 1, 0, 1, 0)
    strides: tuple[int, ...] = (1, 2, 1, 2, 2)
    latent: int = 200
    n_joints: int = 26
    lstm_hidden: int = 1024
    lstm_layers: int = 2
    window: int = 5
    disc_filters: tuple[int, ...] = (64, 128, 256)
    disc_kernel: int = 3
    leaky_slope: float = 0.2
    lambda_: float = 1e-3
    lambda_on: str = "joints"
    joint_loss_scale: float = 1100.0
    volume_loss: str = "mse"
    occupancy_weight: float | None = None
    adv_weight: float = 1e-4
    learning_rate: float = 2e-4
    batch_size: int = 32
    joint_head: str = "linear"
    code_joint_weight: float = 0.5
    joint_loss: str = "mse"
    grad_clip: float | None = None

    def __post_init__(self) -> None:
        for name in ("enc_filters", "dec_filters", "enc_kernels", "dec_kernels", "skips", "strides",
                     "disc_filters"):
            object.__setattr__(self, name, _ints(name, getattr(self, name)))
        n = len(self.enc_filters)
        if n < 1:
            raise ConfigError("model config: enc_filters needs at least one layer")
        for name in ("dec_filters", "enc_kernels", "dec_kernels", "skips", "strides"):
            if len(getattr(self, name)) != n:
                raise ConfigError(f"model config: {name} has {len(getattr(self, name))} entries, "
                                  f"enc_filters has {n}; give one per layer")
        for name in ("in_channels", "out_channels", "grid", "n_joints", "lstm_hidden", "lstm_layers",
                     "window", "batch_size"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"model config: {name} must be >= 1, got {getattr(self, name)}")
        if self.latent < 0:
            raise ConfigError(f"model config: latent must be >= 0, got {self.latent}")
        if any(f < 1 for f in self.enc_filters + self.dec_filters + self.disc_filters):
            raise ConfigError("model config: every filter count must be >= 1")
        if not self.disc_filters:
            raise ConfigError("model config: disc_filters needs at least one layer")
        if any(k < 1 or k % 2 == 0 for k in self.enc_kernels + self.dec_kernels + (self.disc_kernel,)):
            raise ConfigError("model config: kernel sizes must be odd and >= 1")
        if any(s not in (1, 2) for s in self.strides):
            raise ConfigError(f"model config: strides must be 1 or 2, got {list(self.strides)}")
        if any(s not in (0, 1) for s in self.skips):
            raise ConfigError(f"model config: skips must be 0 or 1, got {list(self.skips)}")
        for i, s in enumerate(self.skips):
            if s and self.enc_filters[i] != self.dec_filters[n - 1 - i]:
                raise ConfigError(f"model config: the skip at encoder layer {i} needs "
                                  f"enc_filters[{i}] == dec_filters[{n - 1 - i}], got "
                                  f"{self.enc_filters[i]} and {self.dec_filters[n - 1 - i]}")
        down = math.prod(self.strides)
        if self.grid % down:
            raise ConfigError(f"model config: grid {self.grid} is not divisible by the product of the "
                              f"strides ({down}); use a multiple of {down}")
        if self.grid // (2 ** len(self.disc_filters)) < 1:
            raise ConfigError(f"model config: grid {self.grid} is too small for "
                              f"{len(self.disc_filters)} stride-2 discriminator layers")
        if self.lambda_on not in LAMBDA_ON:
            raise ConfigError(f"model config: lambda_on must be one of {', '.join(LAMBDA_ON)}, "
                              f"got {self.lambda_on!r}")
        if self.joint_loss not in JOINT_LOSSES:
            raise ConfigError(f"model config: joint_loss must be one of {', '.join(JOINT_LOSSES)}, "
                              f"got {self.joint_loss!r}")
        if self.grad_clip is not None and not self.grad_clip > 0:
            raise ConfigError(f"model config: grad_clip must be positive or null, got {self.grad_clip}")
        if self.joint_head not in JOINT_HEADS:
            raise ConfigError(f"model config: joint_head must be one of {', '.join(JOINT_HEADS)}, "
                              f"got {self.joint_head!r}")
        if self.joint_head == "soft_argmax" and self.heatmap_layer < 0:
            raise ConfigError(f"model config: joint_head soft_argmax needs an encoder map of at least "
                              f"{MIN_HEATMAP_EDGE}³ voxels; the grid {self.grid} with strides {list(self.strides)} "
                              "has none")
        if self.volume_loss not in VOLUME_LOSSES:
            raise ConfigError(f"model config: volume_loss must be one of {', '.join(VOLUME_LOSSES)}, "
                              f"got {self.volume_loss!r}")
        if self.occupancy_weight is not None:
            w = float(self.occupancy_weight)
            if not (math.isfinite(w) and w >= 0):
                raise ConfigError(f"model config: occupancy_weight must be finite and >= 0 (or null: the channel "
                                  f"count), got {w}")
            object.__setattr__(self, "occupancy_weight", w)
        for name in ("lambda_", "adv_weight", "leaky_slope", "code_joint_weight"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"model config: {name} must be finite and >= 0, got {v}")
        for name in ("joint_loss_scale", "learning_rate"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"model config: {name} must be finite and > 0, got {v}")

    # ----------------------------------------------------------------- derived sizes
    @property
    def n_layers(self) -> int:
        """Layers in the encoder (and in the decoder)."""
        return len(self.enc_filters)

    @property
    def joint_dim(self) -> int:
        """Length of the pose vector, ``3 * n_joints`` (78)."""
        return 3 * self.n_joints

    @property
    def code_dim(self) -> int:
        """Length of the bottleneck code, ``78 + e``."""
        return self.joint_dim + self.latent

    @property
    def occupancy_weight_value(self) -> float:
        """The occupancy weight ``L_PVH`` uses: :attr:`occupancy_weight`, or the output channel count."""
        return float(self.out_channels) if self.occupancy_weight is None else float(self.occupancy_weight)

    @property
    def bottleneck_grid(self) -> int:
        """Edge in voxels of the last encoder map."""
        return self.grid // math.prod(self.strides)

    @property
    def heatmap_layer(self) -> int:
        """The encoder layer whose map the ``soft_argmax`` joint head reads: the deepest one with
        an edge of at least :data:`MIN_HEATMAP_EDGE` voxels (-1 where none has)."""
        edge, best = self.grid, -1
        for i, s in enumerate(self.strides):
            edge //= s
            if edge >= MIN_HEATMAP_EDGE:
                best = i
        return best

    @property
    def bottleneck_features(self) -> int:
        """Features of the flattened last encoder map."""
        return self.enc_filters[-1] * self.bottleneck_grid**3

    # ----------------------------------------------------------------- (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        """Plain-typed dictionary (lists for tuples), e.g. for TOML or JSON."""
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`ConfigError`, missing keys take defaults."""
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ConfigError(f"model config: unknown keys {', '.join(unknown)}; valid keys are "
                              f"{', '.join(known)}")
        kw: dict[str, Any] = {}
        for k, v in data.items():
            default = known[k].default
            if default is None:  # an optional number
                try:
                    kw[k] = None if v is None else float(v)
                except (TypeError, ValueError) as exc:
                    raise ConfigError(f"model config: {k} must be a number or null, got {v!r}") from exc
            elif isinstance(default, tuple):
                kw[k] = _ints(k, v)
            elif isinstance(default, bool):
                if not isinstance(v, bool):
                    raise ConfigError(f"model config: {k} must be true or false, got {v!r}")
                kw[k] = v
            elif isinstance(default, str):
                if not isinstance(v, str):
                    raise ConfigError(f"model config: {k} must be a string, got {v!r}")
                kw[k] = v
            elif isinstance(default, int):
                if isinstance(v, float) and not v.is_integer():
                    raise ConfigError(f"model config: {k} must be an integer, got {v}")
                try:
                    kw[k] = int(v)
                except (TypeError, ValueError) as exc:
                    raise ConfigError(f"model config: {k} must be an integer, got {v!r}") from exc
            else:
                try:
                    kw[k] = float(v)
                except (TypeError, ValueError) as exc:
                    raise ConfigError(f"model config: {k} must be a number, got {v!r}") from exc
        return cls(**kw)

    def with_training_fields_of(self, other: ModelConfig) -> ModelConfig:
        """This network's sizes with ``other``'s loss weights and optimiser settings
        (:data:`TRAINING_FIELDS`): what fine-tuning from a trained model uses."""
        return self.replace(**{k: getattr(other, k) for k in TRAINING_FIELDS})

    def replace(self, **changes: Any) -> ModelConfig:
        """A copy with ``changes`` applied (and validated)."""
        return replace(self, **changes)


PRESETS: dict[str, ModelConfig] = {
    "paper": ModelConfig(),
    "cpu": ModelConfig(
        enc_filters=(16, 16, 32, 32, 64),
        dec_filters=(64, 32, 32, 16, 16),
        latent=64,
        lstm_hidden=128,
        disc_filters=(16, 32, 64),
        learning_rate=1e-3,
        batch_size=8,
    ),
}


def get_preset(name: str) -> ModelConfig:
    """The preset called ``name``; an unknown name raises :class:`ConfigError` listing the valid ones."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown model preset {name!r}; choose one of {', '.join(PRESETS)}") from None
