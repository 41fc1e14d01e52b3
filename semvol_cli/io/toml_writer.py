"""TOML writing for semvol's own metadata files (``capture.toml``, ``dataset.toml``) and the
calibration, through the maintained ``tomli-w`` library.

The standard library reads TOML (:mod:`tomllib`) but does not write it. :func:`dumps` first turns
what semvol records into what TOML holds: ``None`` values are left out (TOML has no null), numpy
scalars and arrays become Python numbers and lists, tuples lists and paths strings; ``inf`` and
``nan`` are written as TOML spells them. ``tomllib.loads(dumps(d))`` gives ``d`` back, less the
``None`` entries, with tuples as lists.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from semvol_cli.io.atomic import write_text

__all__ = ["dumps", "plain", "write_toml_file"]


def plain(value: Any) -> Any:
    """``value`` with numpy types, tuples and paths made TOML's, and ``None`` entries dropped."""
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, Sequence) and not isinstance(value, (str, bytes)):
        return [plain(v) for v in value if v is not None]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"cannot write a {type(value).__name__} to TOML")


def dumps(data: Mapping[str, Any]) -> str:
    """TOML text of a mapping (see the module notes for the types written); ends with a newline."""
    return tomli_w.dumps(plain(data))


def write_toml_file(path: Path, data: Mapping[str, Any]) -> None:
    """Write :func:`dumps` of ``data`` to ``path`` atomically (temporary name, then rename)."""
    write_text(Path(path), dumps(data))
