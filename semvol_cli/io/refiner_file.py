"""Joint refiner weights files (:mod:`semvol_cli.models.refiner`): ``torch.save`` of
``{"format": 1, "kind": "semvol-refiner", "config": RefinerConfig.to_dict(), "state_dict", "meta"}``,
written under a temporary name and renamed, read with ``weights_only=True``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from semvol_cli.errors import ModelFileError
from semvol_cli.io.atomic import atomic_file
from semvol_cli.io.torch_files import read_torch_file
from semvol_cli.models.refiner import JointRefiner, RefinerConfig

__all__ = ["KIND", "load_refiner", "save_refiner"]

KIND = "semvol-refiner"


def save_refiner(path: Path, model: JointRefiner, *, meta: dict[str, Any] | None = None) -> None:
    """Write refiner weights (``torch.save`` of ``{"format", "kind", "config", "state_dict", "meta"}``)."""
    data = {"format": 1, "kind": KIND, "config": model.config.to_dict(),
            "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()}, "meta": meta or {}}
    with atomic_file(Path(path)) as tmp:
        torch.save(data, tmp)


def load_refiner(path: Path) -> tuple[JointRefiner, dict[str, Any]]:
    """A refiner and its ``meta`` from a file of :func:`save_refiner`.

    Raises
    ------
    ModelFileError
        If the file is missing, unreadable or not a refiner's.
    """
    data = read_torch_file(path, kinds=(KIND,), what="a semvol refiner file",
                           fix="give a file written by `semvol train-refiner`")
    model = JointRefiner(RefinerConfig.from_dict(data["config"]))
    try:
        model.load_state_dict(data["state_dict"])
    except RuntimeError as exc:
        raise ModelFileError(f"{path}: its weights do not fit its config ({str(exc).splitlines()[0]}); "
                             "write it again with `semvol train-refiner`") from None
    model.eval()
    return model, dict(data.get("meta") or {})
