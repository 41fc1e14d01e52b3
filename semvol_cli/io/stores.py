"""Zarr v3 stores passed between the stages, written atomically.

Every store is a zarr group with one namespaced attribute block::

    "semvol": {"format": 1, "stage": "pvh", "complete": true, "software": "semvol 0.1.0", ...}

A stage writes its store under a hidden temporary name beside the target
(``.<name>.partial``) and renames it into place only once everything is written, so a crash or a
kill never leaves a store that looks finished. A reader checks the stage, the format version and
the ``complete`` flag before it touches any array.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli import __version__
from semvol_cli.errors import OutputExistsError, OutputPathError, StoreError, StoreNotFoundError
from semvol_cli.io.atomic import atomic_dir
from semvol_cli.io.checked_store import CheckedGroup
from semvol_cli.io.manifest import array_folders, check_files, manifest_of
from semvol_cli.io.schema import (
    SCHEMAS,
    STAGE_COMMANDS,
    STORE_FORMAT,
    MissingKeyError,
    StoreMeta,
    meta_from_attrs,
)

__all__ = [
    "FINGERPRINT_KEY",
    "Provenance",
    "STORE_FORMAT",
    "STAGE_ARRAYS",
    "STAGE_COMMANDS",
    "capture_fingerprint",
    "check_output_path",
    "check_provenance",
    "create_store",
    "lstm_joints_name",
    "open_store",
    "open_typed",
    "record_manifest",
    "recorded_path",
    "semvol_attrs",
    "stored_block",
]

log = logging.getLogger(__name__)


#: the arrays every store of a stage has (a store without one is damaged)
STAGE_ARRAYS = {
    "mattes": ("frame_index", "matte"),
    "labels": ("frame_index", "keypoints"),
    "pvh": ("frame_index", "origin", "present"),  # a grids-only store (evaluate's --grid-like) has no pvh
    "result": ("frame_index", "joints", "volume", "origin", "present"),
}


#: the key of the ``semvol`` block that holds the fingerprint of the capture a store was made from
FINGERPRINT_KEY = "capture_fingerprint"
#: stores of an older semvol (no fingerprint) already warned about, so that each is named once
_UNCHECKED: set[Path] = set()


def capture_fingerprint(cameras: Sequence[Any], frame_count: int) -> str:
    """A digest of a capture's calibration and length: sha256 of the camera names, image sizes, K, R
    and t (rounded to 1e-6, R to 1e-9) and the frame count, as ``"sha256:<hex>"``.

    Parameters
    ----------
    cameras : sequence of Camera
        The capture's cameras, in rig order, sized as its frames.
    frame_count : int
        Frames every camera has.
    """
    def rounded(a: Any, digits: int) -> list:
        return (np.round(np.asarray(a, dtype=np.float64), digits) + 0.0).tolist()  # + 0.0: no -0.0

    items = [[c.name, [int(v) for v in c.size], rounded(c.matrix, 6), rounded(c.rotation, 9),
              rounded(c.translation, 6)] for c in cameras]
    text = json.dumps({"cameras": items, "frames": int(frame_count)}, sort_keys=True)
    return "sha256:" + hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True, kw_only=True)
class Provenance:
    """The capture a store must come from: its folder (for messages) and :func:`capture_fingerprint`."""

    capture: str
    fingerprint: str


def check_provenance(path: Path, block: dict[str, Any], made_from: Provenance) -> None:
    """Refuse a store made from another capture (or calibration) than ``made_from``.

    A store of an older semvol, without a fingerprint, is read with one warning.

    Raises
    ------
    StoreError
        One line naming both captures and both fingerprints.
    """
    found = block.get(FINGERPRINT_KEY)
    stage = block.get("stage")
    if found is None:
        if Path(path) not in _UNCHECKED:
            _UNCHECKED.add(Path(path))
            log.warning("%s records no capture fingerprint (made by %s); cannot check that it comes from %s",
                        path, block.get("software", "an older semvol"), made_from.capture)
        return
    if found != made_from.fingerprint:
        raise StoreError(
            f"{path} was made from another capture or calibration ({block.get('capture') or 'unrecorded'}, "
            f"{str(found)[:19]}) than {made_from.capture} ({made_from.fingerprint[:19]}); make it again from this "
            f"capture with `{STAGE_COMMANDS.get(stage, stage)}`")


def record_manifest(path: Path) -> dict[str, dict[str, Any]]:
    """Record in a store's ``semvol`` block what its arrays hold on disk: per array the number of chunk
    files, their total size in bytes, and each file's size and CRC-32
    (``"manifest": {name: {"chunks": n, "bytes": b, "files": {chunk: [size, crc32]}}}``,
    :func:`~semvol_cli.io.manifest.manifest_of`).

    :func:`create_store` records it when a store is complete; :func:`open_store` then refuses a store
    with a missing chunk file (a partial copy) or one of another size, and ``semvol check`` compares the
    checksums. A program that edits a finished store in place (writing changes chunk files; fill values
    delete them) calls it again afterwards.

    Returns
    -------
    dict
        The manifest recorded.
    """
    import zarr

    manifest = manifest_of(path)
    group = zarr.open_group(str(path), mode="r+")
    group.attrs["semvol"] = {**dict(group.attrs.get("semvol", {})), "manifest": manifest}
    return manifest


def _check_metadata(path: Path, stage: str) -> dict[str, dict[str, Any]]:
    """Refuse a store whose array metadata cannot be read (a truncated ``zarr.json``); else each array's
    metadata (its ``zarr.json``, by array name), which the other checks read instead of opening the arrays."""
    arrays = {}
    for name, folder in array_folders(path):
        try:
            arrays[name] = json.loads((folder / "zarr.json").read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise StoreError(f"{path}: the metadata of its {name!r} array ({name}/zarr.json) is damaged "
                             f"({type(exc).__name__}); make the store again with "
                             f"`{STAGE_COMMANDS.get(stage, stage)}`") from None
    return arrays


def _check_files(path: Path, block: dict[str, Any], stage: str) -> None:
    """Refuse a store whose chunk files are not those of its manifest: fewer (a partial copy) or, where it
    records their sizes, one of another size (:func:`~semvol_cli.io.manifest.check_files`; no file is read)."""
    command = STAGE_COMMANDS.get(stage, stage)
    manifest = block.get("manifest")
    if not isinstance(manifest, dict):
        return  # a store of an older semvol
    damage = check_files(path, manifest)
    if damage is None:
        return
    if damage.missing:
        raise StoreError(f"{path} is incomplete: {damage.missing} chunk file(s) of array {damage.array!r} are missing "
                         f"(a partial copy?); copy it again or rerun `{command}`")
    raise StoreError(f"{path} is damaged: {damage.describe()}; rerun the stage that made it (`{command}`)")


def _partial_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.partial")


#: suffixes of the files a capture or a take's detections are made of: ``--overwrite`` never replaces
#: one with a file of another kind
INPUT_SUFFIXES = frozenset({".toml", ".txt", ".yml", ".yaml", ".xml", ".json", ".csv", ".bvh", ".mp4", ".avi",
                            ".mov", ".mkv", ".png", ".jpg", ".jpeg", ".zarr"})
#: what ``check_output_path(replaces=...)`` lets ``--overwrite`` replace: a folder holding this file
REPLACEABLE_FOLDERS = {"meshes": "export-mesh.json", "report": "metrics.json"}


def stored_block(path: Path) -> dict[str, Any] | None:
    """The ``semvol`` attribute block in a store's ``zarr.json``, read as JSON without opening the store
    (so also of an incomplete or foreign one); None when there is none."""
    import json

    try:
        block = json.loads((Path(path) / "zarr.json").read_text(encoding="utf-8"))["attributes"]["semvol"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return block if isinstance(block, dict) else None


def _replaceable(path: Path, replaces: str | tuple[str, ...]) -> tuple[bool, str]:
    """Whether an existing ``path`` is an output of the kind ``replaces`` (and that kind in words)."""

    if isinstance(replaces, tuple):  # file suffixes; another name is replaced unless it may be an input
        suffix = path.suffix.lower()
        what = f"a {' or '.join(s.lstrip('.').upper() for s in replaces)} file"
        if suffix in INPUT_SUFFIXES and suffix not in replaces:
            what += f" (a {suffix} file may be a capture's calibration, video, image or detections)"
            return False, what
        return True, what
    if path.is_dir() and not any(path.iterdir()):
        return True, "an empty folder"
    if replaces.startswith("store:"):
        stage = replaces.split(":", 1)[1]
        block = stored_block(path)
        return block is not None and block.get("stage") == stage, f"a {stage!r} store"
    marker = REPLACEABLE_FOLDERS[replaces]
    return (path / marker).is_file(), f"a {replaces} folder (one with {marker})"


def recorded_path(path: Path | str | None) -> str | None:
    """``path`` as a store records it: absolute, so that a later command run from another folder finds it."""
    return None if path is None or str(path) == "" else str(Path(path).absolute())


def check_output_path(path: Path, *, overwrite: bool, folder: bool | None = None,
                      replaces: str | tuple[str, ...] | None = None, inputs: Sequence[Path] = (),
                      within: Sequence[Path | str | None] = ()) -> None:
    """Refuse an output that cannot be written: an existing one unless ``overwrite``, one whose
    folder (or a folder above it) is a file, and, with ``folder`` given, a file where the command
    writes a folder (``folder=True``: stores, mesh and report folders) or the reverse.

    With ``replaces``, ``overwrite`` replaces only an output of that kind, so that a mistyped
    ``-o`` never deletes a capture, a project folder or the command's own input:
    ``"store:<stage>"`` (a semvol store of that stage), ``"meshes"`` or ``"report"`` (a folder
    holding :data:`REPLACEABLE_FOLDERS`' file), or a tuple of file suffixes (``(".csv", ".trc")``: a file
    of those, or of a suffix no input has, :data:`INPUT_SUFFIXES`).
    An empty folder is always replaceable. An existing output that is or holds one of ``inputs``,
    or lies inside one of the folders ``within`` (the input capture: its ``joints3d.csv``), is never
    replaced; nor is anything that is not a regular file or folder (a device such as ``/dev/full``, a
    FIFO, a socket).

    Raises
    ------
    OutputExistsError
    OutputPathError
    """
    path = Path(path)
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputPathError(f"{path}: {parent} is a file, not a folder; choose an output inside a folder")
            break
    if not path.exists():
        return
    if not (path.is_file() or path.is_dir()):
        raise OutputPathError(f"{path} is not a regular file or folder (a device, FIFO or socket); semvol writes only "
                              "files and folders: choose another output")
    if not overwrite:
        raise OutputExistsError(f"{path} exists; choose another output or pass --overwrite to replace it")
    if folder is True and not path.is_dir():
        raise OutputPathError(f"{path} is a file and this command writes a folder there; choose another output "
                              "(--overwrite replaces only what this command writes)")
    if folder is False and path.is_dir():
        raise OutputPathError(f"{path} is a folder and this command writes a file there; choose another output "
                              "(--overwrite replaces only what this command writes)")
    here = path.resolve()
    for source in inputs:
        source = Path(source).resolve()
        if source == here or here in source.parents:
            raise OutputPathError(f"{path} is or holds the input {source}; choose another output (replacing it "
                                  "would delete the input)")
    for folder in within:
        if folder and Path(folder).is_dir() and Path(folder).resolve() in here.parents:
            raise OutputPathError(f"{path} is inside the input capture {folder}; choose an output outside it "
                                  "(replacing it would change the capture)")
    if replaces is not None:
        ok, what = _replaceable(path, replaces)
        if not ok:
            raise OutputExistsError(f"{path} exists and is not {what}; semvol will not replace it (--overwrite "
                                    "replaces only what this command writes): choose another output")


@contextmanager
def create_store(path: Path, *, stage: str, overwrite: bool, attrs: dict[str, Any]) -> Iterator[Any]:
    """Create a store atomically.

    Yields a writable ``zarr.Group`` at a temporary path; when the block ends without an
    exception the group is marked complete and renamed to ``path`` (replacing an existing store
    only if ``overwrite``). On an exception the temporary store is removed and nothing at
    ``path`` changes. While the block runs, the output's lock file is held
    (:func:`~semvol_cli.io.atomic.output_lock`): a second run on the same output stops at once.

    Parameters
    ----------
    path : Path
        Final location of the store (a directory ending in ``.zarr`` by convention).
    stage : str
        The kind of store (``"mattes"``, ``"pvh"``, ...).
    overwrite : bool
    attrs : dict
        Stage metadata stored in the ``semvol`` block (JSON-serialisable).
    """
    import zarr

    path = Path(path)
    check_output_path(path, overwrite=overwrite, folder=True, replaces=f"store:{stage}")
    if not path.parent.exists():
        path.parent.mkdir(parents=True)
    block = {"format": STORE_FORMAT, "stage": stage, "complete": False,
             "software": f"semvol {__version__}", **attrs}
    with atomic_dir(path) as tmp:  # one writer (its lock); a stale partial store is removed first
        group = zarr.open_group(str(tmp), mode="w", zarr_format=3)
        group.attrs["semvol"] = block
        yield group
        block = dict(group.attrs["semvol"])
        block["complete"] = True
        block["manifest"] = manifest_of(tmp)
        group.attrs["semvol"] = block
    log.info("wrote %s store %s", stage, path)


def semvol_attrs(group: Any) -> dict[str, Any]:
    """The ``semvol`` attribute block of an open group."""
    return dict(group.attrs.get("semvol", {}))


def lstm_joints_name(group: Any) -> str:
    """The array of a result store that holds the network's joints after the LSTM: ``joints_lstm``,
    or ``joints`` in a store written before the fusion (whose joints are the LSTM's)."""
    return "joints_lstm" if "joints_lstm" in group else "joints"


def open_store(path: Path, *, stage: str | Sequence[str], mode: str = "r", arrays: Sequence[str] = (),
               made_from: Provenance | None = None) -> Any:
    """Open a finished store of the given stage.

    Parameters
    ----------
    path : Path
    stage : str or sequence of str
        Acceptable stages.
    mode : str
        zarr open mode (``"r"`` by default).
    arrays : sequence of str
        Arrays the caller reads beyond :data:`STAGE_ARRAYS` (``("pvh",)`` for the volumes of a
        ``pvh`` store, which a grids-only one lacks).
    made_from : Provenance, optional
        The capture the store must come from (:func:`check_provenance`).

    Returns
    -------
    CheckedGroup
        The zarr group, whose arrays raise a :class:`StoreError` naming the store when a chunk
        cannot be decoded (:mod:`semvol_cli.io.checked_store`); its ``meta`` is the typed ``semvol``
        block of a kind in :data:`~semvol_cli.io.schema.SCHEMAS` (:func:`open_typed`), else None.

    Raises
    ------
    StoreNotFoundError, StoreError
    """
    import zarr

    stages = (stage,) if isinstance(stage, str) else tuple(stage)
    want = " or ".join(f"a {s!r} store (made by `{STAGE_COMMANDS.get(s, s)}`)" for s in stages)
    path = Path(path)
    if not path.exists():
        partial = _partial_path(path)
        hint = " (an interrupted run left only a partial store; run the stage again)" if partial.exists() else ""
        raise StoreNotFoundError(f"{path} does not exist{hint}; this command needs {want}")
    try:
        group = zarr.open_group(str(path), mode=mode)
    except Exception as exc:  # zarr raises several kinds
        raise StoreError(f"{path} is not a zarr store ({type(exc).__name__}); this command needs {want}") from None
    block = semvol_attrs(group)
    if not block:
        raise StoreError(f"{path} is a zarr store but not one written by semvol; this command needs {want}")
    found = block.get("stage")
    if found not in stages:
        raise StoreError(f"{path} is a {found!r} store; this command needs {want}")
    try:  # refuses a newer format or a mistyped key now; a missing key when the typed block is asked for
        meta: StoreMeta | MissingKeyError | None = meta_from_attrs(block, path=path)
    except MissingKeyError as exc:
        meta = exc
    if not block.get("complete", False):
        raise StoreError(f"{path} is incomplete (its stage did not finish); run the stage again")
    stored = _check_metadata(path, found)
    missing = [a for a in (*STAGE_ARRAYS.get(found, ()), *arrays) if a not in stored]
    if missing:
        raise StoreError(f"{path} is a damaged {found!r} store: it has no {', '.join(missing)} array; make it "
                         f"again with `{STAGE_COMMANDS.get(found, found)}`")
    _check_files(path, block, found)
    _check_shapes(stored, path, found, block)
    if made_from is not None:
        check_provenance(path, block, made_from)
    return CheckedGroup(group, path=path, command=STAGE_COMMANDS.get(found, found), meta=meta)


def open_typed(path: Path, kind: str | Sequence[str], **options: Any) -> tuple[Any, StoreMeta]:
    """Open a finished store of a kind in :data:`~semvol_cli.io.schema.SCHEMAS` and its typed block.

    Parameters
    ----------
    path : Path
    kind : str or sequence of str
        Acceptable kinds (``"mattes"``, ``"labels"``, ``"pvh"``, ``"result"``, ``"pairs"``).
    **options
        As :func:`open_store` (``mode``, ``arrays``, ``made_from``).

    Returns
    -------
    group : CheckedGroup
    meta : StoreMeta
        The store's ``semvol`` block as its kind's dataclass (:mod:`semvol_cli.io.schema`), checked.

    Raises
    ------
    StoreNotFoundError, StoreError
    """
    kinds = (kind,) if isinstance(kind, str) else tuple(kind)
    unknown = [k for k in kinds if k not in SCHEMAS]
    if unknown:
        raise ValueError(f"kind {unknown[0]!r} has no schema; kinds: {', '.join(SCHEMAS)}")
    group = open_store(path, stage=kinds, **options)
    return group, group.meta


#: per-frame arrays whose trailing shape is fixed: (name, trailing shape; -1 any, "cameras" the store's count)
_TRAILING = {"joints": (26, 3), "joints_raw": (26, 3), "joints_lstm": (26, 3), "joints_refined": (26, 3),
             "origin": (3,), "keypoints": ("cameras", 26, 3), "present": ()}
_PER_FRAME = ("present", "origin", "joints", "joints_raw", "joints_lstm", "joints_refined", "volume", "pvh",
              "keypoints", "matte")


def _shape(metadata: dict[str, Any]) -> tuple[int, ...]:
    """The shape an array's ``zarr.json`` records (``(-1,)`` where it records none: refused as damaged)."""
    shape = metadata.get("shape") if isinstance(metadata, dict) else None
    return tuple(int(n) for n in shape) if isinstance(shape, list) else (-1,)


def _check_shapes(arrays: dict[str, dict[str, Any]], path: Path, stage: str, block: dict[str, Any]) -> None:
    """Refuse a store whose per-frame arrays (their metadata ``arrays``, by name) disagree with its
    ``frame_index`` or their fixed shapes."""
    if "frame_index" not in arrays:
        return
    frames = _shape(arrays["frame_index"])[0]
    cameras = len(block.get("cameras") or ())
    for name in _PER_FRAME:
        if name not in arrays:
            continue
        shape = _shape(arrays[name])
        want = _TRAILING.get(name)
        expected = None
        if not shape or shape[0] != frames:
            expected = f"{frames} frames first (its frame_index)"
        elif want is not None:
            trailing = tuple(cameras if w == "cameras" else w for w in want)
            unknown_cameras = bool(want) and want[0] == "cameras" and not cameras  # no count recorded
            if shape[1:] != trailing and not (unknown_cameras and shape[2:] == trailing[1:]):
                expected = f"(frames, {', '.join(map(str, trailing))})" if trailing else "(frames,)"
        if expected is not None:
            raise StoreError(f"{path} is a damaged {stage!r} store: {name} has shape {shape}, expected "
                             f"{expected}; make it again with `{STAGE_COMMANDS.get(stage, stage)}`")
