"""A small TOML writer for semvol's own metadata files (``capture.toml``, ``dataset.toml``).

The standard library reads TOML (:mod:`tomllib`) but does not write it.  :func:`dumps` covers
what semvol records: strings, booleans, integers, floats (shortest round-trip form; ``inf`` and
``nan`` as TOML spells them), lists of those, nested mappings as ``[tables]`` and lists of
mappings as ``[[arrays of tables]]``.  ``None`` values are left out (TOML has no null).
``tomllib.loads(dumps(d))`` gives ``d`` back, less the ``None`` entries, with tuples as lists.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["dumps", "write_toml_file"]

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: Any) -> str:
    k = str(k)
    return k if _BARE.match(k) else _string(k)


def _string(s: str) -> str:
    # JSON string escapes are a subset of TOML basic-string escapes
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def _is_table(v: Any) -> bool:
    return isinstance(v, Mapping)


def _is_table_array(v: Any) -> bool:
    return (isinstance(v, Sequence) and not isinstance(v, (str, bytes)) and len(v) > 0
            and all(isinstance(x, Mapping) for x in v))


def _value(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return repr(f)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, Path):
        return _string(str(v))
    if isinstance(v, np.ndarray):
        return _value(v.tolist())
    if isinstance(v, Mapping):
        inner = ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items() if x is not None)
        return "{ " + inner + " }" if inner else "{}"
    if isinstance(v, Sequence):
        return "[" + ", ".join(_value(x) for x in v if x is not None) + "]"
    raise TypeError(f"cannot write a {type(v).__name__} to TOML")


def _emit(table: Mapping[str, Any], path: list[str], out: list[str]) -> None:
    scalars = [(k, v) for k, v in table.items()
               if v is not None and not _is_table(v) and not _is_table_array(v)]
    for k, v in scalars:
        out.append(f"{_key(k)} = {_value(v)}")
    for k, v in table.items():
        if _is_table(v):
            sub = [*path, _key(k)]
            out.append("")
            out.append(f"[{'.'.join(sub)}]")
            _emit(v, sub, out)
        elif _is_table_array(v):
            sub = [*path, _key(k)]
            for item in v:
                out.append("")
                out.append(f"[[{'.'.join(sub)}]]")
                _emit(item, sub, out)


def dumps(data: Mapping[str, Any]) -> str:
    """TOML text of a mapping (see the module notes for the types written).

    Parameters
    ----------
    data : mapping
        String keys; values as above.

    Returns
    -------
    str
        Ends with a newline.
    """
    out: list[str] = []
    _emit(data, [], out)
    return "\n".join(out).lstrip("\n") + "\n"


def write_toml_file(path: Path, data: Mapping[str, Any]) -> None:
    """Write :func:`dumps` of ``data`` to ``path`` atomically (temporary name, then rename)."""
    from semvol_cli.io.atomic import write_text

    write_text(Path(path), dumps(data))
