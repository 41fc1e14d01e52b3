"""The ``export-mesh`` stage: a volume store (PVH or refined result) -> one mesh file per frame."""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from semvol_cli.errors import ConfigError, NoSubjectError, StoreError
from semvol_cli.io.atomic import atomic_dir
from semvol_cli.io.meshes import MESH_FORMATS, PointCacheWriter, write_mesh
from semvol_cli.io.stores import check_output_path, open_store, open_typed
from semvol_cli.pipeline.export_joints import result_joints
from semvol_cli.pipeline.pvh import Progress, read_grid
from semvol_cli.pipeline.selection import parse_frames
from semvol_cli.profiling import stage
from semvol_cli.synth.body import BodyModel
from semvol_cli.volume.body_shape import BodyShapeConfig, body_occupancy, bone_radii, size_scale
from semvol_cli.volume.mesh import MeshConfig, Surface, extract_mesh, extract_surface, needs_trimesh
from semvol_cli.volume.skinned_body import SkinnedBody, performer_body

__all__ = ["MeshExportResult", "POINT_CACHE", "SHAPES", "export_mesh_frames", "export_meshes", "VOLUME_STAGES"]

log = logging.getLogger(__name__)

#: stores that hold per-frame volumes in a ``pvh``-shaped array, and that array's name
VOLUME_STAGES = {"pvh": "pvh", "result": "volume"}
#: what ``export-mesh --shape`` meshes: the store's volume, or (result stores) the capsule body
#: around the joints (:mod:`semvol_cli.volume.body_shape`) or the body model's surface posed by
#: them (:mod:`semvol_cli.volume.skinned_body`)
SHAPES = ("volume", "body", "skinned")
#: the point cache ``export-mesh --shape skinned --point-cache`` writes beside the meshes
POINT_CACHE = "meshes.pc2"


class _BodyShape:
    """The capsule body of a result store's joints: radii from the body model, scaled to the take."""

    def __init__(self, joints: np.ndarray, config: BodyShapeConfig) -> None:
        body = BodyModel.default()
        self.scale = size_scale(joints, body.rest_joints26)
        self.radii = bone_radii(body.rest_joints26, body.vertices) * self.scale
        self.config = config

    def volume(self, joints: np.ndarray):
        return body_occupancy(joints, self.radii, self.config)


@dataclass(frozen=True, kw_only=True)
class MeshExportResult:
    path: Path
    written: tuple[Path, ...]
    skipped: tuple[int, ...]


def export_meshes(
    store: Path,
    out_dir: Path,
    *,
    format: str = "obj",
    channel: str | None = None,
    config: MeshConfig | None = None,
    positions: Sequence[int] | None = None,
    overwrite: bool = False,
    advance: Callable[[int], None] | None = None,
    shape: str | None = None,
    body: BodyShapeConfig | None = None,
    point_cache: bool = False,
    joints: str = "final",
) -> MeshExportResult:
    """Marching-cubes meshes of one channel of a volume store, one file per frame.

    Files are named ``frame_<index:06d>.<format>`` after the take's frame index and written in
    world metres. The folder is assembled under a temporary name and renamed when complete;
    ``export-mesh.json`` beside the meshes records the options and the source.

    Parameters
    ----------
    store : Path
        A ``pvh`` or ``result`` store.
    out_dir : Path
        Folder to create.
    format : str
        ``obj`` or ``ply``.
    channel : str, optional
        Channel name (the first channel by default).
    config : MeshConfig, optional
    positions : sequence of int, optional
        Entries of the store to export (all by default).
    shape : {"volume", "body"}, optional
        ``volume``: the store's volume channel; ``body``: a result store's capsule body around its
        (fused) joints, sampled at ``body.voxel_m`` (:mod:`semvol_cli.volume.body_shape`): one
        watertight piece with the limbs attached. Default: ``body`` for result stores, ``volume``
        for PVH stores.
    body : BodyShapeConfig, optional
    point_cache : bool
        With ``shape="skinned"``: also :data:`POINT_CACHE`, every selected frame's vertices in one PC2
        file (a frame without a subject holds the last pose), for the per-frame meshes' vertex order.
    joints : {"final", "refined", "lstm", "raw"}
        The result's joints the body shapes are made of (``semvol export-joints --joints``).
    """
    config = config or MeshConfig()
    fmt = format.lower()
    if fmt not in MESH_FORMATS:
        raise ConfigError(f"unknown mesh format {format!r}; supported: {', '.join(MESH_FORMATS)}")
    group, stored = open_typed(store, tuple(VOLUME_STAGES))
    kind = stored.KIND
    shape = _chosen_shape(shape, kind, store, channel=channel, config=config, point_cache=point_cache, joints=joints)
    group = open_store(store, stage=kind, arrays=(VOLUME_STAGES[kind],))
    arr = group[VOLUME_STAGES[kind]]
    names = list(stored.channel_names)
    ch = names[0] if channel is None else channel
    if ch not in names:
        raise StoreError(f"{store} has no channel {ch!r}; its channels are {', '.join(names)}")
    c = names.index(ch)
    n = arr.shape[0]
    pos = list(range(n)) if positions is None else list(positions)
    if pos and (min(pos) < 0 or max(pos) >= n):
        raise ConfigError(f"--frames selects beyond the {n} frames of {store}")
    present = np.asarray(group["present"][:])
    frame_index = np.asarray(group["frame_index"][:])

    out_dir = Path(out_dir)
    check_output_path(out_dir, overwrite=overwrite, folder=True, replaces="meshes", inputs=(store,))
    written: list[Path] = []
    skipped: list[int] = []
    mesher = (_BodyMesher(group, pos, body or BodyShapeConfig(), store, joints) if shape == "body" else
              _SkinnedMesher(group, pos, store, fmt, joints) if shape == "skinned" else None)
    extract = _extractor(fmt, config)
    with atomic_dir(out_dir) as tmp:
        if point_cache and pos:
            mesher.start_cache(tmp / POINT_CACHE, frame_index[pos])
        for p in pos:
            f = int(frame_index[p])
            mesh = None
            if mesher is not None:
                with stage("mesh"):
                    mesh = mesher.mesh(p, config, extract)
            elif present[p]:
                volume = np.asarray(arr[p, c])
                origin = np.asarray(group["origin"][p])
                if not (np.isfinite(volume).all() and np.isfinite(origin).all()):
                    what = "volume" if np.isfinite(origin).all() else "grid origin"
                    again = stored.COMMAND
                    raise StoreError(f"{store}: frame {f} has a {what} that is not finite (NaN or infinite); the store "
                                     f"is damaged: make it again with `{again}`")
                with stage("mesh"):
                    mesh = extract(volume, read_grid(group, p), config)
            if mesh is None or len(mesh.faces) == 0:
                skipped.append(f)
                log.warning("frame %d: nothing at level %.2f of %r; no mesh written", f, config.level,
                            "the body" if mesher else ch)
            else:
                name = f"frame_{f:06d}.{fmt}"
                with stage("write"):
                    write_mesh(mesh, tmp / name, format=fmt)
                written.append(out_dir / name)
            if advance:
                advance(1)
        if pos and not written:
            raise StoreError(f"{store}: no frame has anything at level {config.level:g} of {ch!r} (every frame "
                             f"{'has no subject' if not present[pos].any() else 'is empty there'}); no mesh written"
                             + ("" if not out_dir.exists() else f" and {out_dir} left as it was"))
        if point_cache and pos:
            mesher.finish_cache()
        meta = {"source": str(store), "source_stage": kind, "shape": shape,
                "channel": None if mesher else ch, "format": fmt, "mesh": config.to_dict(),
                "body": mesher.record() if mesher else None, "units": "metres, world frame of the calibration (Z up)",
                "written": [p.name for p in written], "skipped_frames": skipped}
        (tmp / "export-mesh.json").write_text(json.dumps(meta, indent=2))
    log.info("read %s (%d frames, %s); wrote %d %s meshes to %s%s", store, len(pos),
             mesher.described if mesher else f"channel {ch!r}",
             len(written), fmt.upper(), out_dir, f", {len(skipped)} frames empty" if skipped else "")
    return MeshExportResult(path=out_dir, written=tuple(written), skipped=tuple(skipped))


def _chosen_shape(shape: str | None, kind: str, store: Path, *, channel: str | None, config: MeshConfig,
                  point_cache: bool, joints: str = "final") -> str:
    """``export_meshes``' shape (its default for the store's ``kind``), refused with the options it cannot take."""
    shape = shape or ("body" if kind == "result" else "volume")
    if shape not in SHAPES:
        raise ConfigError(f"--shape {shape!r}: choose {' or '.join(SHAPES)}")
    if shape != "volume" and kind != "result":
        raise StoreError(f"--shape {shape} needs a result store (`semvol infer`), and {store} is a "
                         f"{kind!r} store; mesh its volume with --shape volume")
    if shape != "volume" and channel is not None:
        raise ConfigError("--channel meshes a channel of the volume: give it with --shape volume")
    if joints != "final" and shape == "volume":
        raise ConfigError(f"--joints {joints} chooses the joints of the body shapes: give it with --shape body or "
                          "skinned")
    if point_cache and shape != "skinned":
        raise ConfigError("--point-cache needs --shape skinned: only the skinned body keeps its vertices from "
                          "frame to frame")
    if shape == "skinned" and config != MeshConfig():
        raise ConfigError("--shape skinned writes the body model's own surface: --level, --smooth, --decimate, "
                          "--upsample and --largest apply to the other shapes only")
    return shape


def export_mesh_frames(store: Path, out_dir: Path, *, progress: Progress, frames: str | None = None,
                       format: str = "obj", channel: str | None = None, config: MeshConfig | None = None,
                       shape: str | None = None, body: BodyShapeConfig | None = None,
                       overwrite: bool = False, point_cache: bool = False, joints: str = "final") -> MeshExportResult:
    """``semvol export-mesh``: the output path checked before the store is read, then
    :func:`export_meshes` of the store's entries ``frames`` (``START:STOP[:STEP]`` text; all by
    default) under ``progress("export-mesh", count)``. The other parameters are :func:`export_meshes`'s.
    """
    check_output_path(out_dir, overwrite=overwrite, folder=True, replaces="meshes", inputs=(store,))
    group = open_store(store, stage=tuple(VOLUME_STAGES))
    positions = parse_frames(frames, group["frame_index"].shape[0])
    with progress("export-mesh", len(positions)) as advance:
        return export_meshes(store, out_dir, format=format, channel=channel, config=config, positions=positions,
                             overwrite=overwrite, advance=advance, shape=shape, body=body, point_cache=point_cache,
                             joints=joints)


def _extractor(fmt: str, config: MeshConfig) -> Callable:
    """What makes each frame's mesh: the arrays of :func:`extract_surface` where the file is an OBJ of
    plain marching cubes (the same mesh, without trimesh's import and objects), else :func:`extract_mesh`."""
    return extract_surface if fmt == "obj" and not needs_trimesh(config) else extract_mesh


def _result_joints(group, store: Path, which: str) -> tuple[np.ndarray, np.ndarray]:
    """A result store's ``(t, 26, 3)`` joints of ``--joints which`` (:data:`~semvol_cli.pipeline.export_joints.
    JOINT_KINDS`) and its ``(t,)`` present flags (a StoreError without joints)."""
    if "joints" not in group:
        raise StoreError(f"{store} has no joints array; make it again with `semvol infer`")
    return np.asarray(result_joints(group, which)[1], dtype=np.float64), np.asarray(group["present"][:])


class _BodyMesher:
    """Meshes of the capsule body around a result store's joints (``export-mesh --shape body``)."""

    described = "the capsule body of its joints"

    def __init__(self, group, positions: Sequence[int], config: BodyShapeConfig, store: Path, which: str) -> None:
        self.joints, self.present = _result_joints(group, store, which)
        self.which = which
        self.shape = _BodyShape(self.joints[list(positions)], config)

    def mesh(self, p: int, config: MeshConfig, extract: Callable = extract_mesh):
        joints = self.joints[p]
        if not self.present[p] or not np.isfinite(joints).any():
            return None
        made = self.shape.volume(joints)
        if made is None:
            return None
        return extract(made[0], made[1], config)

    def record(self) -> dict:
        return {"joints": self.which, "voxel_m": self.shape.config.voxel_m, "size_scale": round(self.shape.scale, 4),
                "radii_m": [round(float(r), 4) for r in self.shape.radii],
                "note": "capsules of the body model's girths around the result's joints (volume/body_shape.py)"}


class _SkinnedMesher:
    """The body model's surface posed by a result store's joints (``export-mesh --shape skinned``): the
    rig fitted over the whole take (its tracks are continuous), the body at the selected frames' size."""

    described = "the body model posed by its joints"

    def __init__(self, group, positions: Sequence[int], store: Path, fmt: str, which: str) -> None:
        joints, present = _result_joints(group, store, which)
        self.which = which
        body, self.scale = performer_body(BodyModel.default(), joints[list(positions)])
        self.present = present & np.isfinite(joints).any(axis=(1, 2))
        try:
            self.posed = SkinnedBody(np.where(self.present[:, None, None], joints, np.nan), body)
        except NoSubjectError as exc:
            raise NoSubjectError(f"{store}: {exc}; no body to pose (see `semvol inspect {store}`)") from exc
        self.fmt = fmt
        self.cache: PointCacheWriter | None = None

    def start_cache(self, path: Path, frames: np.ndarray) -> None:
        """Write every frame :meth:`mesh` is asked for into a PC2 point cache at ``path`` (take ``frames``)."""
        step = float(np.median(np.diff(frames))) if len(frames) > 1 else 1.0
        self.cache = PointCacheWriter(path, points=self.posed.body.n_body, samples=len(frames),
                                      start_frame=float(frames[0]), frame_step=max(step, 1.0))

    def finish_cache(self) -> None:
        if self.cache is not None:
            self.cache.close()

    def mesh(self, p: int, config: MeshConfig, extract: Callable = extract_mesh):
        vertices = self.posed.vertices(p)
        if self.cache is not None:  # every frame has a sample: one without a subject holds the last pose
            self.cache.write(vertices)
        if not self.present[p]:
            return None
        surface = Surface(vertices=vertices, faces=np.asarray(self.posed.faces, dtype=np.int64))
        if self.fmt == "obj":
            return surface
        import trimesh  # inner import: trimesh costs 0.3 s and only the PLY writer needs a trimesh object

        return trimesh.Trimesh(surface.vertices, surface.faces, process=False)

    def record(self) -> dict:
        return {"joints": self.which, "size_scale": round(self.scale, 4),
                "height_m": round(float(self.posed.body.height), 4),
                "vertices": int(self.posed.body.n_body),
                "point_cache": None if self.cache is None else self.cache.path.name,
                "note": "the body model's surface posed by the result's joints (volume/skinned_body.py)"}
