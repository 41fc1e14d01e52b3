"""How the stages' arrays are laid out on disk: the one place that chooses codecs, chunk keys and
the quantisation of volumes.

* Every array a stage writes is compressed with zstd (:data:`ZSTD_LEVEL`) and keeps its chunk
  files in the array's own folder (``c.0.1.0``, :data:`CHUNK_KEYS`) rather than one folder per
  chunk index: a 100-frame PVH store had ~2 000 folders, and creating and deleting folders is
  what a loaded file system is slowest at.
* Volumes of probabilities in [0, 1] (a PVH's channels, a result's refined occupancy) are stored
  as ``uint8`` ``round(255 p)``, with the array attribute :data:`ENCODING_KEY`
  ``{"dtype": "float32", "scale": 255}``. Reading one through
  :func:`~semvol_cli.io.stores.open_store` gives ``float32`` ``k / 255`` back
  (:func:`decode`), so no reader changes; the error is at most ``0.5 / 255`` (:data:`UNIT_MAX_ERROR`)
  per voxel, below the matte's own quantisation (mattes have always been ``uint8``). A store
  written before (``float32`` volumes, nested chunk folders, zstd level 0) reads as it did.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from zarr.codecs import ZstdCodec

__all__ = ["CHUNK_KEYS", "ENCODING_KEY", "UNIT_MAX_ERROR", "UNIT_SCALE", "ZSTD_LEVEL", "UnitVolume",
           "array_options", "create_unit_volume", "decode", "encoding_of", "quantize_unit"]

#: zstd level of every chunk (3: zstd's default; 9 made the 32³ result volume 6 % smaller at 4x the time)
ZSTD_LEVEL = 3
#: chunk files ``c.<i>.<j>...`` side by side in the array's folder
CHUNK_KEYS = {"name": "default", "separator": "."}
#: the array attribute that marks a quantised volume and says how to read it back
ENCODING_KEY = "semvol_encoding"
#: a probability p is stored as round(UNIT_SCALE * p)
UNIT_SCALE = 255
#: the largest difference between a probability in [0, 1] and the value read back
UNIT_MAX_ERROR = 0.5 / UNIT_SCALE


def array_options() -> dict[str, Any]:
    """Keyword arguments of ``zarr.Group.create_array`` for every array a stage writes."""
    return {"compressors": (ZstdCodec(level=ZSTD_LEVEL),), "chunk_key_encoding": dict(CHUNK_KEYS)}


def quantize_unit(values: np.ndarray) -> np.ndarray:
    """``round(255 p)`` as ``uint8`` of probabilities ``p`` (clipped to [0, 1]); any shape."""
    return np.rint(np.clip(np.asarray(values, dtype=np.float32), 0.0, 1.0) * UNIT_SCALE).astype(np.uint8)


def encoding_of(array: Any) -> dict[str, Any] | None:
    """The :data:`ENCODING_KEY` attribute of a zarr array (None for an array stored as it reads)."""
    enc = dict(getattr(array, "attrs", {}) or {}).get(ENCODING_KEY)
    return enc if isinstance(enc, dict) else None


def decode(encoding: dict[str, Any] | None, data: Any) -> Any:
    """What an array with ``encoding`` holds, from the ``data`` read from its chunks (unchanged without one)."""
    if encoding is None:
        return data
    return np.asarray(data).astype(encoding.get("dtype", "float32")) / np.float32(encoding["scale"])


class UnitVolume:
    """A ``uint8`` zarr array of quantised probabilities that is written and read as ``float32``."""

    __slots__ = ("array",)

    def __init__(self, array: Any) -> None:
        self.array = array

    def __setitem__(self, selection: Any, value: Any) -> None:
        self.array[selection] = quantize_unit(value)

    def __getitem__(self, selection: Any) -> np.ndarray:
        return decode(encoding_of(self.array), self.array[selection])

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.array.shape)


def create_unit_volume(group: Any, name: str, *, shape: tuple[int, ...], chunks: tuple[int, ...],
                       dimension_names: tuple[str, ...]) -> UnitVolume:
    """Create the array ``name`` of probabilities in [0, 1] in ``group`` (module notes), filled with 0.

    Parameters
    ----------
    group : zarr.Group
    name : str
    shape, chunks : tuple of int
        As ``zarr.Group.create_array``'s (e.g. ``(t, c, z, y, x)`` and ``(1, c, z, y, x)``).
    dimension_names : tuple of str
    """
    arr = group.create_array(name, shape=shape, chunks=chunks, dtype="uint8", fill_value=0,
                             dimension_names=dimension_names,
                             attributes={ENCODING_KEY: {"dtype": "float32", "scale": UNIT_SCALE,
                                                        "max_error": UNIT_MAX_ERROR}},
                             **array_options())
    return UnitVolume(arr)
