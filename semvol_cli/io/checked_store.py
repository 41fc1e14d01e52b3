"""Reading a store whose chunk files may be damaged: one clear error instead of a codec's.

A chunk file truncated by a full disk, an interrupted copy or a bad download makes the
compressor raise deep inside zarr (``RuntimeError: Zstd decompression error``). The group that
:func:`~semvol_cli.io.stores.open_store` returns wraps its arrays so that such a failure becomes a
:class:`~semvol_cli.errors.StoreError` naming the store, the array and the stage command that
makes it again. An array stored quantised (:mod:`semvol_cli.io.codecs`) reads as the values it
stands for. Everything else (shapes, attributes, writing) passes through to zarr unchanged.

(A chunk file that is *missing* cannot be told from one never written: zarr reads it as the
fill value. :func:`~semvol_cli.io.stores.open_store` therefore counts the chunk files against the
manifest the store recorded when it was completed.)
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.errors import StoreError
from semvol_cli.io.codecs import decode, encoding_of

__all__ = ["CheckedArray", "CheckedGroup", "is_decode_failure"]

#: modules in which a failure means the stored bytes could not be decoded
_DECODERS = ("numcodecs", "zarr.codecs", "zarr.core.codec_pipeline", "zarr.abc.codec")


def is_decode_failure(exc: BaseException) -> bool:
    """Whether ``exc`` (or an exception it was raised from) passed through a zarr codec."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        tb = exc.__traceback__
        while tb is not None:
            name = str(tb.tb_frame.f_globals.get("__name__", ""))
            if name.startswith(_DECODERS):
                return True
            tb = tb.tb_next
        exc = exc.__cause__ or exc.__context__
    return False


def _let_pending_reads_finish(timeout_s: float = 10.0) -> None:
    """Wait for the chunk reads still running on zarr's event loop after one of them failed.

    zarr gathers a selection's chunk reads concurrently; when one fails the others run on, and
    if the process exits meanwhile Python prints a screenful of "Task was destroyed but it is
    pending" and "Event loop is closed" under the one-line error. Best effort: any failure here
    is ignored.
    """
    import asyncio

    try:
        from zarr.core.sync import _get_loop

        loop = _get_loop()
    except Exception:  # noqa: BLE001 - another zarr: nothing to wait for
        return

    async def wait() -> None:
        others = [task for task in asyncio.all_tasks() if task is not asyncio.current_task()]
        if others:
            await asyncio.wait(others, timeout=timeout_s)

    try:
        asyncio.run_coroutine_threadsafe(wait(), loop).result(timeout_s + 1.0)
    except Exception:  # noqa: BLE001
        pass


class CheckedArray:
    """A zarr array whose reads turn decoding failures into a :class:`StoreError` and give a quantised
    array's values (:func:`~semvol_cli.io.codecs.decode`)."""

    __slots__ = ("_array", "_name", "_path", "_command", "_encoding")

    def __init__(self, array: Any, *, name: str, path: Path, command: str) -> None:
        self._array, self._name, self._path, self._command = array, name, path, command
        self._encoding = encoding_of(array)

    @property
    def dtype(self) -> np.dtype:
        """The dtype of the values read (``float32`` for a quantised volume)."""
        return np.dtype(self._encoding["dtype"]) if self._encoding else self._array.dtype

    def __getitem__(self, selection: Any) -> Any:
        try:
            return decode(self._encoding, self._array[selection])
        except Exception as exc:
            if not is_decode_failure(exc):
                raise
            _let_pending_reads_finish()
            raise StoreError(f"{self._path}: the data of its {self._name!r} array is damaged ({exc}); a chunk file "
                             f"was truncated or corrupted: make the store again with `{self._command}`") from None

    def __setitem__(self, selection: Any, value: Any) -> None:
        if self._encoding:
            raise StoreError(f"{self._path}: its {self._name!r} array is stored quantised and is not edited in place; "
                             "make the store again")
        self._array[selection] = value

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        data = np.asarray(self[...])
        return data if dtype is None else data.astype(dtype)

    def __getattr__(self, attr: str) -> Any:
        return getattr(self._array, attr)

    def __repr__(self) -> str:
        return f"CheckedArray({self._array!r})"


class CheckedGroup:
    """A zarr group whose arrays are :class:`CheckedArray`; everything else is the group's."""

    __slots__ = ("_group", "_path", "_command", "_meta")

    def __init__(self, group: Any, *, path: Path, command: str, meta: Any = None) -> None:
        self._group, self._path, self._command, self._meta = group, Path(path), command, meta

    @property
    def meta(self) -> Any:
        """The store's typed ``semvol`` block (:mod:`semvol_cli.io.schema`), None for a kind without a schema.

        Raises
        ------
        StoreError
            The block lacks a key its kind requires (found when the store was opened, raised here: a
            reader of the arrays alone does not need every key).
        """
        if isinstance(self._meta, StoreError):
            raise self._meta
        return self._meta

    def __getitem__(self, key: str) -> Any:
        item = self._group[key]
        if hasattr(item, "shape") and hasattr(item, "dtype"):
            return CheckedArray(item, name=key, path=self._path, command=self._command)
        return CheckedGroup(item, path=self._path / key, command=self._command)  # a subgroup: no block

    def __contains__(self, key: object) -> bool:
        return key in self._group

    def __iter__(self) -> Iterator[str]:
        return iter(self._group)

    def __len__(self) -> int:
        return len(self._group)

    def __getattr__(self, attr: str) -> Any:
        return getattr(self._group, attr)

    def __repr__(self) -> str:
        return f"CheckedGroup({self._group!r})"
