"""The volumetric model file and the training checkpoint: their layout, written and read in one place.

A model file (``model.pt`` of a ``semvol train`` run, the packaged default) is a :func:`torch.save`
of a plain dictionary, read back with ``weights_only=True`` (:func:`~semvol_cli.io.torch_files.read_torch_file`),
so that a file a user is handed can hold tensors and plain values but never runs code::

    kind          "semvol-volumetric-model" (a checkpoint: "semvol-checkpoint")
    format        layout version (:data:`FORMAT`); a newer one is refused with the fix
    model         {name: tensor}: the weights (float32 or float16)
    config        ModelConfig.to_dict()
    grid          {"size_m", "resolution", "channel_names", ...}: the PVH grid the network reads
    pvh           the PVH and semantic options its inputs were built with
    joints        the 26 joint names of ../CONTRACT.md, in output order
    cams          camera counts of its training inputs
    phases_done, phase, epoch, steps, frames_seen, next_sample, stream, history, val_mpjpe_mm
                  training provenance (:class:`TrainingRecord`)

A checkpoint holds the same plus what resuming needs (optimiser states, RNG state, the run's
options): :attr:`ModelFile.extra`.  Files written before ``format`` 2 lack ``joints``; they are
read as the contract's joints.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from semvol_cli.errors import ModelFileError, ParameterError
from semvol_cli.io.atomic import atomic_file
from semvol_cli.io.torch_files import read_torch_file
from semvol_cli.joints import JOINT_NAMES

if TYPE_CHECKING:
    import torch

    from semvol_cli.models.config import ModelConfig

__all__ = ["CHECKPOINT", "CHECKPOINT_KIND", "FORMAT", "MODEL_FILE", "MODEL_KIND", "ModelFile", "TrainingRecord",
           "model_file_in", "read_checkpoint", "read_model_file", "write_checkpoint", "write_model_file"]

#: the model file of a run folder
MODEL_FILE = "model.pt"
#: the checkpoint of a run folder
CHECKPOINT = "checkpoint.pt"
MODEL_KIND = "semvol-volumetric-model"
CHECKPOINT_KIND = "semvol-checkpoint"
#: the layout written; 1: before the joint names were recorded
FORMAT = 2
_REQUIRED = ("model", "config", "grid")
_EXTRA_KEYS = ("optimizers", "rng", "options")


@dataclass(frozen=True, kw_only=True)
class TrainingRecord:
    """How a model was trained: what ``--resume`` and ``--init-from`` continue, and what reports show.

    Parameters
    ----------
    phases_done : tuple of str
        The training phases finished (``encoder``, ``gan``, ``lstm``).
    phase : str
        The phase the weights are from (``stream`` for ``semvol train --stream``).
    epoch, steps : int
        Epoch within the phase and optimiser steps so far.
    frames_seen, next_sample : int
        Streamed runs: frames trained on and the index of the next sample (no sample is seen twice).
    cams : tuple of int
        Camera counts of the training inputs (empty: not recorded).
    stream : dict
        Streamed runs: ``StreamConfig.describe()``.
    history : tuple of dict
        One row per validation or epoch.
    val_mpjpe_mm : float, optional
        The last validation MPJPE.
    """

    phases_done: tuple[str, ...] = ()
    phase: str = ""
    epoch: int = 0
    steps: int = 0
    frames_seen: int = 0
    next_sample: int = 0
    cams: tuple[int, ...] = ()
    stream: Mapping[str, Any] = field(default_factory=dict)
    history: tuple[Mapping[str, Any], ...] = ()
    val_mpjpe_mm: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"phases_done": list(self.phases_done), "phase": self.phase, "epoch": int(self.epoch),
                "steps": int(self.steps), "frames_seen": int(self.frames_seen),
                "next_sample": int(self.next_sample), "cams": [int(c) for c in self.cams],
                "stream": dict(self.stream), "history": [dict(r) for r in self.history],
                "val_mpjpe_mm": self.val_mpjpe_mm}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainingRecord:
        val = data.get("val_mpjpe_mm")
        return cls(phases_done=tuple(str(p) for p in data.get("phases_done") or ()), phase=str(data.get("phase") or ""),
                   epoch=int(data.get("epoch") or 0), steps=int(data.get("steps") or 0),
                   frames_seen=int(data.get("frames_seen") or 0), next_sample=int(data.get("next_sample") or 0),
                   cams=tuple(int(c) for c in data.get("cams") or ()), stream=dict(data.get("stream") or {}),
                   history=tuple(dict(r) for r in data.get("history") or ()),
                   val_mpjpe_mm=None if val is None else float(val))


@dataclass(frozen=True, kw_only=True)
class ModelFile:
    """The contents of a model file or checkpoint.

    Parameters
    ----------
    weights : mapping of str to tensor
        The network's ``state_dict`` (on the CPU).
    config : ModelConfig
    grid : dict
        The PVH grid the network reads (``size_m``, ``resolution``, ``channel_names``, ...).
    pvh : dict
        The PVH and semantic options of its inputs.
    training : TrainingRecord
    joints : tuple of str
        Output joint names, in order: the 26 of the contract.
    extra : mapping
        Checkpoints only: ``optimizers``, ``rng``, ``options``; anything else a file carries
        beside the layout (``packaged_from``) is kept here too.
    format : int
        The layout version read (:data:`FORMAT` when written).
    """

    weights: Mapping[str, torch.Tensor]
    config: ModelConfig
    grid: Mapping[str, Any]
    pvh: Mapping[str, Any] = field(default_factory=dict)
    training: TrainingRecord = field(default_factory=TrainingRecord)
    joints: tuple[str, ...] = JOINT_NAMES
    extra: Mapping[str, Any] = field(default_factory=dict)
    format: int = FORMAT

    def __post_init__(self) -> None:
        object.__setattr__(self, "grid", MappingProxyType(dict(self.grid)))
        object.__setattr__(self, "pvh", MappingProxyType(dict(self.pvh)))
        object.__setattr__(self, "joints", tuple(self.joints))

    def to_dict(self, kind: str = MODEL_KIND) -> dict[str, Any]:
        """The dictionary :func:`torch.save` writes (``kind`` :data:`MODEL_KIND` or :data:`CHECKPOINT_KIND`)."""
        if kind not in (MODEL_KIND, CHECKPOINT_KIND):
            raise ParameterError(f"a model file's kind is {MODEL_KIND!r} or {CHECKPOINT_KIND!r}, not {kind!r}")
        extra = dict(self.extra) if kind == CHECKPOINT_KIND else \
            {k: v for k, v in self.extra.items() if k not in _EXTRA_KEYS}
        return extra | self.training.to_dict() | {
            "kind": kind, "format": FORMAT, "model": {k: v.detach().cpu() for k, v in self.weights.items()},
            "config": self.config.to_dict(), "grid": dict(self.grid), "pvh": dict(self.pvh),
            "joints": list(self.joints)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, path: Path | str = "model file") -> ModelFile:
        """Validate a loaded dictionary: the layout's keys, a known format, a config that parses,
        tensor weights, and the contract's joints.

        Raises
        ------
        ModelFileError
            Naming ``path`` and what is wrong.
        """
        missing = [k for k in _REQUIRED if k not in data]
        if missing:
            raise ModelFileError(f"{path} is not a complete semvol model file (no {', '.join(missing)}); give a "
                                 "`semvol train` run folder or its model.pt")
        version = int(data.get("format") or 1)
        if version > FORMAT:
            raise ModelFileError(f"{path}: model file format {version} is newer than this semvol reads ({FORMAT}); "
                                 "upgrade semvol")
        import torch  # only where a file is read or written: importing the layout stays cheap (no torch)

        from semvol_cli.models.config import ModelConfig  # inner import: the models package loads torch

        weights = data["model"]
        if not isinstance(weights, Mapping) or not all(torch.is_tensor(v) for v in weights.values()):
            raise ModelFileError(f"{path}: its weights are not a mapping of tensors; the file is damaged: retrain it")
        joints = tuple(data.get("joints") or JOINT_NAMES)
        if joints != JOINT_NAMES:
            raise ModelFileError(f"{path}: the model outputs {len(joints)} joints ({', '.join(joints[:3])}, ...) that "
                                 "are not the contract's 26 in order; retrain it with this semvol")
        known = {"kind", "format", "joints", *_REQUIRED, "pvh", *TrainingRecord.__dataclass_fields__}
        try:
            return cls(weights=dict(weights), config=ModelConfig.from_dict(data["config"]), grid=dict(data["grid"]),
                       pvh=dict(data.get("pvh") or {}), training=TrainingRecord.from_dict(data), joints=joints,
                       extra={k: v for k, v in data.items() if k not in known}, format=version)
        except (ValueError, TypeError, KeyError, AttributeError) as exc:  # ConfigError is a ValueError
            raise ModelFileError(f"{path}: its config, grid or training record cannot be read "
                                 f"({str(exc).splitlines()[0]}); the file is damaged or hand-edited: "
                                 "retrain it") from None


def model_file_in(path: Path) -> Path:
    """``path`` itself, or the :data:`MODEL_FILE` of a run folder."""
    path = Path(path)
    return path / MODEL_FILE if path.is_dir() else path


def write_model_file(path: Path, model: ModelFile, *, kind: str = MODEL_KIND) -> None:
    """Write ``model`` to ``path`` atomically (under a temporary name, then renamed)."""
    import torch

    data = model.to_dict(kind)
    with atomic_file(Path(path)) as tmp:
        torch.save(data, tmp)


def write_checkpoint(path: Path, model: ModelFile) -> None:
    """:func:`write_model_file` as a checkpoint (with ``model.extra``: optimisers, RNG, options)."""
    write_model_file(path, model, kind=CHECKPOINT_KIND)


def read_model_file(path: Path, *, kinds: Collection[str] = (MODEL_KIND, CHECKPOINT_KIND),
                    fix: str = "give a `semvol train` run folder or its model.pt") -> ModelFile:
    """The model file at ``path`` (a run folder: its :data:`MODEL_FILE`), validated.

    Read with ``weights_only=True``: a file holding code (a crafted pickle) is refused unread.

    Raises
    ------
    ModelFileError
        If the file is missing, unreadable, of another kind or incomplete (the message names it
        and ``fix``).
    """
    file = model_file_in(path)
    data = read_torch_file(file, kinds=kinds, what="a semvol model file", fix=fix)
    return ModelFile.from_dict(data, path=file)


def read_checkpoint(path: Path, *, fix: str) -> ModelFile:
    """The training checkpoint at ``path`` (:func:`read_model_file` of kind :data:`CHECKPOINT_KIND`)."""
    data = read_torch_file(Path(path), kinds=(CHECKPOINT_KIND,), what="a semvol training checkpoint", fix=fix)
    return ModelFile.from_dict(data, path=path)
