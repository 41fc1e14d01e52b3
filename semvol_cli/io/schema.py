"""Typed metadata of the stores: one frozen dataclass per kind for its ``"semvol"`` attribute block.

:func:`~semvol_cli.io.stores.create_store` writes the block (``format``, ``stage``, ``complete``,
``software``, then the stage's own keys) and :func:`~semvol_cli.io.stores.open_store` reads it back
through :func:`meta_from_attrs`: the types and the required keys are checked there, once, and a
reader takes ``meta.cameras`` or ``meta.voxel_size_m`` instead of ``block["cameras"]``.

Keys that a store of an older semvol may lack have defaults, so such a store is still read; keys
this module does not name are kept in ``extra`` (and written back by :meth:`StoreMeta.to_attrs`).
A block of a newer format than :data:`STORE_FORMAT` is refused. :func:`check_same_rig` compares
the cameras and image sizes of a store with those of a capture or of another store, in one line.

============  ===================  ====================================================
kind          class                written by
============  ===================  ====================================================
``mattes``    :class:`MattesMeta`  ``semvol mattes`` (:mod:`semvol_cli.pipeline.mattes`)
``labels``    :class:`LabelsMeta`  ``semvol label`` (:mod:`semvol_cli.pipeline.label`)
``pvh``       :class:`PVHMeta`     ``semvol build-pvh`` (:mod:`semvol_cli.pipeline.pvh`)
``result``    :class:`ResultMeta`  ``semvol infer`` (:mod:`semvol_cli.pipeline.infer`)
``pairs``     :class:`PairsMeta`   ``semvol train`` (:mod:`semvol_cli.training.pairs`)
============  ===================  ====================================================
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from semvol_cli.errors import StoreError

__all__ = [
    "LabelsMeta",
    "MattesMeta",
    "MissingKeyError",
    "PVHMeta",
    "PairsMeta",
    "ResultMeta",
    "SCHEMAS",
    "STAGE_COMMANDS",
    "STORE_FORMAT",
    "StoreMeta",
    "check_same_rig",
    "meta_from_attrs",
]

#: version of the store layout written by this semvol; readers refuse newer ones
STORE_FORMAT = 1

#: which command writes each kind of store (for messages)
STAGE_COMMANDS = {
    "mattes": "semvol mattes",
    "labels": "semvol label",
    "pvh": "semvol build-pvh",
    "result": "semvol infer",
}

#: the keys every block has, written by ``create_store`` (not fields of the stage's own)
_HEADER = ("format", "stage", "complete", "software")


class MissingKeyError(StoreError):
    """A store's ``semvol`` block lacks a key its kind requires (:meth:`StoreMeta.from_attrs`)."""


class _Mistyped(Exception):
    """A value of a block is not of its key's type (caught and worded by :meth:`StoreMeta.from_attrs`)."""

    def __init__(self, want: str) -> None:
        super().__init__(want)
        self.want = want


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_list(value: Any) -> bool:
    return isinstance(value, (list, tuple))


def _parser(ok: Callable[[Any], bool], want: str, convert: Callable[[Any], Any] = lambda v: v):
    """A reader of one key's value: ``convert(value)`` where ``ok(value)``, else :class:`_Mistyped` (``want``)."""
    def parse(value: Any) -> Any:
        if not ok(value):
            raise _Mistyped(want)
        return convert(value)
    return parse


_names = _parser(lambda v: _is_list(v) and all(isinstance(x, str) for x in v), "a list of names", tuple)
_sizes = _parser(lambda v: _is_list(v) and all(_is_list(s) and len(s) == 2 and all(map(_is_number, s)) for s in v),
                 "a list of [width, height]", lambda v: tuple((int(s[0]), int(s[1])) for s in v))
_shape = _parser(lambda v: _is_list(v) and len(v) == 3 and all(_is_count(x) and x > 0 for x in v),
                 "three positive voxel counts [nz, ny, nx]", tuple)
_positive = _parser(lambda v: _is_number(v) and v > 0, "a positive number", float)
_number_or_none = _parser(lambda v: v is None or _is_number(v), "a number or null",
                          lambda v: None if v is None else float(v))
_text = _parser(lambda v: isinstance(v, str), "a string")
_text_or_none = _parser(lambda v: v is None or isinstance(v, str), "a string or null")
_flag = _parser(lambda v: isinstance(v, bool), "true or false")
_format = _parser(lambda v: _is_count(v) and v >= 0, "a format version (a whole number)")
_mapping = _parser(lambda v: v is None or isinstance(v, Mapping), "a table (JSON object)", lambda v: dict(v or {}))
_mapping_or_none = _parser(lambda v: v is None or isinstance(v, Mapping), "a table (JSON object) or null",
                           lambda v: None if v is None else dict(v))
_variants = _parser(lambda v: _is_list(v) and all(isinstance(x, Mapping) and _is_count(x.get("cams")) for x in v),
                    "a list of {cams, start, views}", lambda v: tuple(dict(x) for x in v))


def _key(parse: Callable[[Any], Any], default: Any = dataclasses.MISSING, *, factory: Any = dataclasses.MISSING):
    """A field read from the block key of its name by ``parse`` (required unless it has a default)."""
    return field(default=default, default_factory=factory, metadata={"parse": parse})


def _jsonable(value: Any) -> Any:
    """``value`` with tuples as lists (as JSON reads it back)."""
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _jsonable(v) for k, v in value.items()}
    return value


@dataclass(frozen=True, kw_only=True)
class StoreMeta:
    """The keys every store's ``semvol`` block has (a base: each kind adds its own).

    Attributes
    ----------
    format : int
        Store layout version (:data:`STORE_FORMAT`; 0 for a block that records none).
    complete : bool
        Set when the stage finished writing the store.
    software : str
        ``"semvol <version>"`` that wrote it.
    capture : str or None
        The capture folder the store was made from (absolute).
    capture_fingerprint : str or None
        :func:`~semvol_cli.io.stores.capture_fingerprint` of that capture; None in older stores.
    fps : float or None
        Frames per second of the take, where known.
    manifest : dict or None
        Chunk files per array (:func:`~semvol_cli.io.manifest.manifest_of`); None in older stores.
    extra : dict
        The block's other keys, kept as read.
    """

    KIND: ClassVar[str] = ""
    COMMAND: ClassVar[str] = ""

    format: int = _key(_format, STORE_FORMAT)
    complete: bool = _key(_flag, False)
    software: str = _key(_text, "")
    capture: str | None = _key(_text_or_none, None)
    capture_fingerprint: str | None = _key(_text_or_none, None)
    fps: float | None = _key(_number_or_none, None)
    manifest: dict[str, Any] | None = _key(_mapping_or_none, None)
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_attrs(cls, block: Mapping[str, Any], *, path: Path | str) -> StoreMeta:
        """Read and check a ``semvol`` block.

        Parameters
        ----------
        block : mapping
            The block as stored (JSON types).
        path : Path or str
            The store, for messages.

        Raises
        ------
        StoreError
            One line naming the store and the command that makes it again: a block of a newer format,
            a value of the wrong type (every key present is checked first), or a required key missing
            (:class:`MissingKeyError`).
        """
        found = block.get("format", 0)
        if isinstance(found, int) and not isinstance(found, bool) and found > STORE_FORMAT:
            raise StoreError(f"{path} has store format {found}, written by a newer semvol ({block.get('software')}); "
                             f"this semvol reads format {STORE_FORMAT} and older: upgrade semvol")
        values: dict[str, Any] = {"format": 0}
        missing = []
        for f in dataclasses.fields(cls):
            parse = f.metadata.get("parse")
            if parse is None:
                continue
            if f.name not in block:
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                    missing.append(f.name)
                continue
            try:
                values[f.name] = parse(block[f.name])
            except _Mistyped as exc:
                raise StoreError(f"{path}: the {f.name!r} of its semvol block is {_short(block[f.name])}, not "
                                 f"{exc.want} (a damaged {cls.KIND} store); make it again with "
                                 f"`{cls.COMMAND}`") from None
        if missing:
            raise MissingKeyError(f"{path} records no {', '.join(map(repr, missing))} in its semvol block (a damaged "
                                  f"or foreign {cls.KIND} store); make it again with `{cls.COMMAND}`")
        named = {f.name for f in dataclasses.fields(cls)}
        values["extra"] = {k: v for k, v in block.items() if k not in named and k not in _HEADER}
        meta = cls(**values)
        meta._check(path)
        return meta

    def _check(self, path: Path | str) -> None:
        """Checks across keys (a subclass's); raise :class:`StoreError`."""

    def to_attrs(self) -> dict[str, Any]:
        """The ``semvol`` block (JSON types) that :meth:`from_attrs` reads back as this."""
        block: dict[str, Any] = {"format": self.format, "stage": self.KIND, "complete": self.complete,
                                 "software": self.software}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            unset = value is None if f.default is None else (value == () and f.default == ())
            if f.metadata.get("parse") is not None and f.name not in block and not unset:
                block[f.name] = _jsonable(value)  # an optional key left unset (None, an empty default) is not written
        return block | _jsonable(self.extra)

    def stage_attrs(self) -> dict[str, Any]:
        """:meth:`to_attrs` without the keys ``create_store`` writes itself (format, stage, complete,
        software) and without the manifest: what a stage passes on to a store it makes from this one."""
        return {k: v for k, v in self.to_attrs().items() if k not in (*_HEADER, "manifest")}

    def get(self, key: str, default: Any = None) -> Any:
        """A key of the block that has no field (``extra``), or ``default``."""
        return self.extra.get(key, default)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _check_sizes(meta: Any, path: Path | str) -> None:
    if meta.image_sizes and len(meta.image_sizes) != len(meta.cameras):
        raise StoreError(f"{path} records {len(meta.image_sizes)} image size(s) for {len(meta.cameras)} camera(s) "
                         f"(a damaged {meta.KIND} store); make it again with `{meta.COMMAND}`")


@dataclass(frozen=True, kw_only=True)
class MattesMeta(StoreMeta):
    """A ``mattes`` store's block.

    Attributes
    ----------
    cameras : tuple of str
        The cameras, in the store's column order.
    image_sizes : tuple of (int, int)
        Per camera, the frame size (width, height) in pixels.
    matte : dict
        The :class:`~semvol_cli.imaging.mattes.MatteConfig` used.
    calibration : str or None
        The calibration file, where not the capture's own.
    stored_sizes : tuple of (int, int)
        Per camera, the size (width, height) of the mattes the store holds, where the mattes were kept at
        a reduced resolution (``infer --matte-side``); empty in a store that holds them at the frames'
        sizes (every store written before that). :meth:`held_size` reads either.
    """

    KIND: ClassVar[str] = "mattes"
    COMMAND: ClassVar[str] = STAGE_COMMANDS["mattes"]

    cameras: tuple[str, ...] = _key(_names)
    image_sizes: tuple[tuple[int, int], ...] = _key(_sizes)
    matte: dict[str, Any] = _key(_mapping, factory=dict)
    calibration: str | None = _key(_text_or_none, None)
    stored_sizes: tuple[tuple[int, int], ...] = _key(_sizes, ())

    def _check(self, path: Path | str) -> None:
        _check_sizes(self, path)
        if self.stored_sizes and len(self.stored_sizes) != len(self.cameras):
            raise StoreError(f"{path} records {len(self.stored_sizes)} stored size(s) for {len(self.cameras)} "
                             f"camera(s) (a damaged mattes store); make it again with `{self.COMMAND}`")

    def held_size(self, camera: str) -> tuple[int, int]:
        """``(width, height)`` in pixels of the mattes of ``camera`` the store holds: its stored size, or the
        frame's in a store at full resolution."""
        sizes = self.stored_sizes or self.image_sizes
        return sizes[self.cameras.index(camera)]


@dataclass(frozen=True, kw_only=True)
class LabelsMeta(StoreMeta):
    """A ``labels`` store's block.

    Attributes
    ----------
    cameras : tuple of str
        The cameras, in the store's column order.
    image_sizes : tuple of (int, int)
        Per camera, the frame size (width, height) in pixels; empty in a store that records none.
    joint_names : tuple of str
        The 26 joints of the labels' encoding.
    detector : dict
        The labeller (name, keypoint_format, mapping, sources, ...).
    belief_scale : float or None
        The belief maps' scale of the largest frame (stores with ``beliefs``).
    mattes : str or None
        The mattes store that gated the labels.
    calibration : str or None
        The calibration file, where not the capture's own.
    sides : dict
        Whose left and right the detections name (``detector``: ``"image"`` or ``"body"``, ...).
    """

    KIND: ClassVar[str] = "labels"
    COMMAND: ClassVar[str] = STAGE_COMMANDS["labels"]

    cameras: tuple[str, ...] = _key(_names)
    image_sizes: tuple[tuple[int, int], ...] = _key(_sizes, ())
    joint_names: tuple[str, ...] = _key(_names, ())
    detector: dict[str, Any] = _key(_mapping, factory=dict)
    belief_scale: float | None = _key(_number_or_none, None)
    mattes: str | None = _key(_text_or_none, None)
    calibration: str | None = _key(_text_or_none, None)
    sides: dict[str, Any] = _key(_mapping, factory=dict)

    def _check(self, path: Path | str) -> None:
        _check_sizes(self, path)


@dataclass(frozen=True, kw_only=True)
class PVHMeta(StoreMeta):
    """A ``pvh`` store's block (and the first part of a ``result`` store's).

    Attributes
    ----------
    channel_names : tuple of str
        The volume's channels (``occupancy``, then the semantic ones); empty in a grids-only store.
    voxel_size_m : float
        Edge of a voxel, metres.
    grid_shape : (int, int, int)
        Voxels per grid, (nz, ny, nx).
    grid_size_m : float
        Edge of a grid cube, metres.
    cameras : tuple of str
        The views combined; empty in a store that records none.
    pvh : dict
        The :class:`~semvol_cli.volume.pvh.PVHConfig` used.
    semantic : dict
        The semantic channels' options (form, combine, labels store, ...).
    mattes : str or None
        The mattes store it was built from.
    """

    KIND: ClassVar[str] = "pvh"
    COMMAND: ClassVar[str] = STAGE_COMMANDS["pvh"]

    channel_names: tuple[str, ...] = _key(_names, ())
    voxel_size_m: float = _key(_positive)
    grid_shape: tuple[int, int, int] = _key(_shape)
    grid_size_m: float = _key(_positive)
    cameras: tuple[str, ...] = _key(_names, ())
    pvh: dict[str, Any] = _key(_mapping, factory=dict)
    semantic: dict[str, Any] = _key(_mapping, factory=dict)
    mattes: str | None = _key(_text_or_none, None)


@dataclass(frozen=True, kw_only=True)
class ResultMeta(PVHMeta):
    """A ``result`` store's block: its PVH store's keys plus the model's.

    Attributes
    ----------
    model : dict
        The model file (path, config, phases_done, quarter_turns); empty in a store written otherwise.
    source_pvh : str or None
        The PVH store the model read.
    fusion : dict
        The fusion with the 2D detections (applied, labels, ...); empty where none ran.
    """

    KIND: ClassVar[str] = "result"
    COMMAND: ClassVar[str] = STAGE_COMMANDS["result"]

    model: dict[str, Any] = _key(_mapping, factory=dict)
    source_pvh: str | None = _key(_text_or_none, None)
    fusion: dict[str, Any] = _key(_mapping, factory=dict)


@dataclass(frozen=True, kw_only=True)
class PairsMeta(StoreMeta):
    """A ``pairs`` store's block (training pairs of one capture).

    Attributes
    ----------
    variants : tuple of dict
        Per input PVH, ``{cams, start, views}``.
    cameras : tuple of str
        The target's views.
    channel_names : tuple of str
    voxel_size_m, grid_size_m : float
        Metres.
    grid_shape : (int, int, int)
    pairs : dict
        The :class:`~semvol_cli.training.pairs.PairsConfig` used (older stores: without the semantic options).
    pvh : dict
        How the PVHs were made (combine, outside, semantic, labels): what ``semvol infer`` rebuilds.
    split : str or None
        ``train``, ``val`` or ``test``.
    """

    KIND: ClassVar[str] = "pairs"
    COMMAND: ClassVar[str] = "semvol train"

    variants: tuple[dict[str, Any], ...] = _key(_variants)
    cameras: tuple[str, ...] = _key(_names, ())
    channel_names: tuple[str, ...] = _key(_names)
    voxel_size_m: float = _key(_positive)
    grid_size_m: float = _key(_positive)
    grid_shape: tuple[int, int, int] = _key(_shape)
    pairs: dict[str, Any] = _key(_mapping, factory=dict)
    pvh: dict[str, Any] = _key(_mapping, factory=dict)
    split: str | None = _key(_text_or_none, None)


#: the schema of each kind of store
SCHEMAS: dict[str, type[StoreMeta]] = {cls.KIND: cls for cls in (MattesMeta, LabelsMeta, PVHMeta, ResultMeta,
                                                                  PairsMeta)}


def meta_from_attrs(block: Mapping[str, Any], *, path: Path | str) -> StoreMeta | None:
    """The typed block of a store of a kind in :data:`SCHEMAS` (by its ``stage``); None for another kind.

    Raises
    ------
    StoreError
        As :meth:`StoreMeta.from_attrs`.
    """
    schema = SCHEMAS.get(str(block.get("stage")))
    return None if schema is None else schema.from_attrs(block, path=path)


def check_same_rig(want: Mapping[str, tuple[int, int] | None], meta: StoreMeta, *, path: Path | str, against: str,
                   fix: str | None = None, any_of: bool = False) -> list[str]:
    """Check that a store holds the cameras ``want`` at their image sizes.

    Parameters
    ----------
    want : mapping of str to (int, int) or None
        Camera name -> (width, height) in pixels, as the capture (or the other store) has them (None: the
        name only).
    meta : StoreMeta
        The store's block; its ``cameras`` and, where it records them, ``image_sizes``.
    path : Path or str
        The store, for the message.
    against : str
        What ``want`` comes from, for the message ("the calibration of CAPTURE", "the result store R"):
        "STORE has no labels of camera(s) ... for AGAINST", "... are W1xH1 px, not W2xH2 as in AGAINST".
    fix : str, optional
        What to do (default: make the store again from the same capture with its command).
    any_of : bool
        Need only one camera of ``want`` in the store (the views it lacks are skipped).

    Returns
    -------
    list of str
        The cameras of ``want`` the store has, in ``want``'s order.

    Raises
    ------
    StoreError
        One line naming the store, the cameras at fault, ``against`` and the fix.
    """
    stored = list(getattr(meta, "cameras", ()))
    fix = fix or f"make it again from the same capture with `{meta.COMMAND}`"
    used = [c for c in want if c in stored]
    missing = [c for c in want if c not in stored]
    if (missing and not any_of) or not used:
        lacks = missing if not any_of else list(want)
        raise StoreError(f"{path} has no {meta.KIND} of camera(s) {', '.join(lacks)} (it has "
                         f"{', '.join(stored) or 'none'}) for {against}; {fix}")
    sizes = dict(zip(stored, getattr(meta, "image_sizes", ()), strict=False))
    for name in used:
        if want[name] is None:
            continue  # a size not compared (a view named without its camera)
        have, need = sizes.get(name), tuple(int(v) for v in want[name])
        if have is not None and have != need:
            raise StoreError(f"{path}: the {meta.KIND} of camera {name!r} are {have[0]}x{have[1]} px, not "
                             f"{need[0]}x{need[1]} as in {against}; {fix}")
    return used
