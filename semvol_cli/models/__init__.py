"""The dual-loss GAN volumetric network (paper Sec. 3.3-3.6): pure torch, no file I/O.

* :class:`ModelConfig` and :data:`PRESETS` (``paper``, ``cpu``) -- :mod:`.config`
* :class:`Generator` (:class:`Encoder`, :class:`Decoder`) -- :mod:`.generator`
* :class:`Discriminator` -- :mod:`.discriminator`
* :class:`JointLSTM`, :func:`smooth_sequence` -- :mod:`.temporal`
* the dual loss (Eq. 5), adversarial losses (Eq. 6), MPJPE -- :mod:`.losses`
* joint normalisation and vertical-axis rotation -- :mod:`.augment`
* :func:`build_model`, :class:`VolumetricModel` and the update steps -- :mod:`.training`

See ``docs/model.md``.
"""

from semvol_cli.models.augment import (
    denormalize_joints,
    normalize_joints,
    quarter_turn_average,
    random_vertical_rotation,
    rotate_joints,
    rotate_volume,
)
from semvol_cli.models.config import (
    JOINT_HEADS,
    LAMBDA_ON,
    PRESETS,
    TRAINING_FIELDS,
    VOLUME_LOSSES,
    ModelConfig,
    get_preset,
)
from semvol_cli.models.discriminator import Discriminator
from semvol_cli.models.generator import (
    Decoder,
    Encoder,
    EncoderOutput,
    Generator,
    GeneratorOutput,
    soft_argmax3d,
    switch_joint_head,
)
from semvol_cli.models.losses import (
    DualLoss,
    discriminator_loss,
    dual_loss,
    dual_loss_for,
    generator_adversarial_loss,
    joint_distance,
    joint_loss,
    joint_mse,
    mpjpe_mm,
    volume_bce,
    volume_mse,
)
from semvol_cli.models.summary import LayerRow, layer_table
from semvol_cli.models.temporal import JointLSTM, shift_to_reference, smooth_sequence
from semvol_cli.models.training import (
    Optimizers,
    VolumetricModel,
    build_model,
    encoder_pretrain_step,
    make_optimizers,
    temporal_step,
    train_step,
)

__all__ = [
    "JOINT_HEADS", "LAMBDA_ON", "PRESETS", "TRAINING_FIELDS", "VOLUME_LOSSES", "Decoder", "Discriminator",
    "DualLoss", "Encoder", "EncoderOutput", "Generator", "GeneratorOutput", "JointLSTM", "LayerRow", "ModelConfig",
    "Optimizers", "VolumetricModel", "build_model",
    "denormalize_joints", "discriminator_loss", "dual_loss", "dual_loss_for", "encoder_pretrain_step",
    "generator_adversarial_loss", "get_preset", "joint_distance", "joint_loss",
    "joint_mse", "layer_table", "make_optimizers", "mpjpe_mm",
    "normalize_joints", "quarter_turn_average", "random_vertical_rotation", "rotate_joints", "rotate_volume",
    "shift_to_reference", "smooth_sequence", "soft_argmax3d", "switch_joint_head", "temporal_step", "train_step",
    "volume_bce", "volume_mse",
]
