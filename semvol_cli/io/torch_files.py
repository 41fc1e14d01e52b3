"""Reading the files semvol writes with :func:`torch.save`: models, checkpoints, detector weights.

One reader, so that a truncated, foreign or mislabelled file gives the same one-line error
everywhere (a :class:`~semvol_cli.errors.SemvolError` naming the file and the fix) instead of
one of the many exceptions :func:`torch.load` raises.  Files are always loaded with
``weights_only=True`` onto the CPU.
"""

from __future__ import annotations

from collections.abc import Collection
from pathlib import Path
from typing import Any

from semvol_cli.errors import ModelFileError, SemvolError

__all__ = ["read_torch_file"]


def read_torch_file(path: Path, *, kinds: Collection[str], what: str, fix: str,
                    error: type[SemvolError] = ModelFileError) -> dict[str, Any]:
    """The dictionary saved in ``path``, whose ``"kind"`` is one of ``kinds``.

    Parameters
    ----------
    path : Path
        A file written by ``torch.save``.
    kinds : collection of str
        The accepted values of the file's ``"kind"`` entry.
    what : str
        What the file should be, for the message ("a semvol model file").
    fix : str
        What the user should do instead, for the message.
    error : type
        The error class raised (a :class:`~semvol_cli.errors.ModelFileError` unless told).

    Raises
    ------
    error
        If the file is missing, unreadable (truncated, not a torch file, unsafe to unpickle) or
        of another kind.
    """
    import torch

    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: no such file; {fix}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a bad file
        raise error(f"{path} is not {what} (unreadable: {type(exc).__name__}; truncated or foreign); {fix}") from None
    if not isinstance(data, dict) or data.get("kind") not in kinds:
        found = data.get("kind") if isinstance(data, dict) else None
        extra = f" (its kind is {found!r})" if isinstance(found, str) else ""
        raise error(f"{path} is not {what}{extra}; {fix}")
    return data
