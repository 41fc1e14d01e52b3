"""The ``synth capture`` stage: a :class:`~semvol_cli.synth.config.SynthConfig` -> a capture folder.

Layout (CONTRACT §1-3 plus ground truth)::

    DEST/
      calibration.toml                 the rig (CONTRACT §2)
      images/<cam>/<frame:04d>.jpg     frames (.png when jpeg_quality is None)
      background/<cam>.png             clean plates: the empty room, no shadow, no noise
      joints3d.csv                     the 26 joints per frame, world metres (CONTRACT §3)
      capture.toml                     fps, up_axis, subject, sequence, notes; [synth]: every seeded choice
      ground_truth/
        joints2d/<cam>.csv             frame, <joint>_u, <joint>_v, <joint>_visible (io/joints2d_csv.py)
        masks/<cam>/<frame:04d>.png    true silhouettes, 1-bit PNG read as 0/255 (when config.masks)
        lighting.csv                   the lighting of every frame
        occupancy.zarr                 true occupancy, a semvol store of stage "occupancy":
          occupancy    (t, z, y, x) uint8   fraction of the voxel inside the body x 255;
                                            chunks of one frame, 32 frames per shard (file)
          origin       (t, 3) float64       world (x, y, z) of voxel [0, 0, 0]'s centre, metres
          present      (t,) bool            all True
          clipped      (t,) bool            part of the body lies outside the cube
          frame_index  (t,) int64
          attrs["semvol"]: voxel_size_m, grid_size_m, grid_shape, axes, supersample, centre, capture

With ``config.people = 2`` (:mod:`~semvol_cli.synth.crowd`: a second person passing the subject)
the images show both people, and these are added (:func:`write_people_truth`); everything above
is the subject's (its masks are its whole silhouette, the parts behind the other person included)::

      joints3d_P2.csv                  the second person's 26 joints (CONTRACT §3 layout)
      ground_truth/
        joints2d_P2/<cam>.csv          its 2D joints; visibility counts either person as cover
        keypoints/<cam>_json/<cam>.<frame:04d>.json
                                       both people's visible joints as a detector's OpenPose files

The capture is written under ``.DEST.partial`` beside ``DEST`` and renamed when complete, so a
folder under the final name is always a finished capture.  Frames are rendered, written and
dropped one at a time (with ``workers > 1``, by a pool of processes, each rendering whole frames
of its own copy of the scene: the output is bit-identical to one worker's).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli import __version__
from semvol_cli.errors import CaptureError, OutputExistsError
from semvol_cli.io.atomic import atomic_dir
from semvol_cli.io.calibration import write_calibration
from semvol_cli.io.joints2d_csv import write_joints2d_csv
from semvol_cli.io.joints_csv import write_joints_csv
from semvol_cli.io.keypoints import write_openpose_json
from semvol_cli.io.stores import check_output_path, create_store
from semvol_cli.io.toml_writer import write_toml_file
from semvol_cli.joints import N_JOINTS
from semvol_cli.pipeline.pvh import AXES_NOTE
from semvol_cli.synth.config import SynthConfig, stream
from semvol_cli.synth.motion import load_motion
from semvol_cli.synth.scene import DEFAULT_MOTION, SynthScene, build_scene

__all__ = ["OCCUPANCY_STAGE", "SynthCaptureResult", "check_capture_dest", "write_synth_capture"]

log = logging.getLogger(__name__)

#: joints in view a person needs to be written to a keypoint file (as a detector needs some)
MIN_DETECTED_JOINTS = 4

OCCUPANCY_STAGE = "occupancy"
#: frames per shard (one file) of the occupancy array, written together: 32 x 256 KiB at 64^3
_SHARD = 32


@dataclass(frozen=True, kw_only=True)
class SynthCaptureResult:
    """What :func:`write_synth_capture` wrote."""

    path: Path
    frames: int
    cameras: tuple[str, ...]
    seconds: float


@dataclass(frozen=True, kw_only=True, eq=False)
class _Encoded:
    """One rendered frame, images already encoded (what a worker sends back)."""

    index: int
    images: tuple[bytes, ...]
    masks: tuple[bytes, ...] | None
    joints2d: np.ndarray
    depth: np.ndarray
    visible: np.ndarray
    occupancy: np.ndarray
    origin: np.ndarray
    clipped: bool
    lighting: tuple[float, ...]
    others: tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...] = ()  # (joints2d, depth, visible) a person


def _encode(image: np.ndarray, ext: str, params: list[int], what: str) -> bytes:
    import cv2

    ok, buf = cv2.imencode(ext, image, params)
    if not ok:
        raise CaptureError(f"{what}: OpenCV could not encode the image")
    return buf.tobytes()


def _image_format(config: SynthConfig) -> tuple[str, list[int]]:
    import cv2

    if config.jpeg_quality is None:
        return ".png", [cv2.IMWRITE_PNG_COMPRESSION, 3]
    return ".jpg", [cv2.IMWRITE_JPEG_QUALITY, int(config.jpeg_quality)]


def _render(scene: SynthScene, i: int) -> _Encoded:
    import cv2

    f = scene.frame(i)
    ext, params = _image_format(scene.config)
    bilevel = [cv2.IMWRITE_PNG_BILEVEL, 1]
    masks = None
    if scene.config.masks:
        masks = tuple(_encode(m.astype(np.uint8) * 255, ".png", bilevel, f"mask {i}") for m in f.masks)
    light = f.lighting
    assert f.occupancy is not None
    return _Encoded(
        index=i, images=tuple(_encode(im, ext, params, f"frame {i}") for im in f.images), masks=masks,
        joints2d=f.joints2d, depth=f.depth, visible=f.visible,
        occupancy=np.rint(f.occupancy * 255.0).astype(np.uint8), origin=f.grid.origin, clipped=f.clipped,
        lighting=(light.exposure, light.intensity, light.ambient, light.temperature_k, *light.direction),
        others=tuple((o.joints2d, o.depth, o.visible) for o in f.others))


# ------------------------------------------------------------------------------------ workers
_WORKER_SCENE: SynthScene | None = None


def _worker_init(config: SynthConfig, clip: Any, room_plates: tuple[np.ndarray, ...]) -> None:
    import cv2

    global _WORKER_SCENE
    cv2.setNumThreads(1)
    _WORKER_SCENE = build_scene(config, clip=clip, room_plates=room_plates)


def _worker_render(i: int) -> _Encoded:
    assert _WORKER_SCENE is not None
    return _render(_WORKER_SCENE, i)


def _rendered(scene: SynthScene, clip: Any, workers: int) -> Iterator[_Encoded]:
    n = scene.n_frames
    if workers <= 1 or n < 2:
        for i in range(n):
            yield _render(scene, i)
        return
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # zarr and OpenCV hold threads: never fork
    with ctx.Pool(min(workers, n), initializer=_worker_init,
                  initargs=(scene.config, clip, scene.room_plates)) as pool:
        yield from pool.imap(_worker_render, range(n), chunksize=1)


# ------------------------------------------------------------------------------------ writing
def check_capture_dest(dest: Path, overwrite: bool) -> None:
    """Refuse an existing ``dest`` unless ``overwrite`` and it is a capture folder (or empty).

    Raises
    ------
    OutputExistsError, OutputPathError
    """
    check_output_path(dest, overwrite=True, folder=True)  # a file on the way, or a file there
    if not dest.exists():
        return
    if not overwrite:
        raise OutputExistsError(f"{dest} exists; choose another output or pass --overwrite to replace it")
    looks = dest.is_dir() and (not any(dest.iterdir()) or (dest / "calibration.toml").exists()
                               or (dest / "capture.toml").exists())
    if not looks:
        raise OutputExistsError(f"{dest} exists and is not a capture folder; semvol will not replace it, "
                                "choose another output")


@dataclass(frozen=True, kw_only=True, eq=False)
class _Truth2D:
    """The 2D ground truth of every person, gathered frame by frame (person 0: the subject).

    ``joints2d`` (P, C, T, 26, 2) pixels, NaN behind a camera; ``visible`` (P, C, T, 26) bool.
    """

    joints2d: np.ndarray
    visible: np.ndarray

    @classmethod
    def empty(cls, people: int, cameras: int, frames: int) -> _Truth2D:
        return cls(joints2d=np.full((people, cameras, frames, N_JOINTS, 2), np.nan),
                   visible=np.zeros((people, cameras, frames, N_JOINTS), dtype=bool))

    def add(self, e: _Encoded) -> None:
        """Frame ``e.index`` of every person."""
        for k, (uv, depth, visible) in enumerate(((e.joints2d, e.depth, e.visible), *e.others)):
            front = depth > 0
            self.joints2d[k, :, e.index] = np.where(front[..., None], uv, np.nan)
            self.visible[k, :, e.index] = visible & front


def write_people_truth(tmp: Path, scene: SynthScene, truth2d: _Truth2D) -> None:
    """The other people's ground truth and every person's keypoint files (module notes).

    ``joints3d_P<k>.csv``, ``ground_truth/joints2d_P<k>/<cam>.csv`` for person ``k`` = 2, 3, ...;
    ``ground_truth/keypoints/<cam>_json/<cam>.<frame:04d>.json``: OpenPose files of the 26 joints
    (``keypoint_format`` semvol26), every person with at least :data:`MIN_DETECTED_JOINTS` joints
    in view in a seeded random order (``person_id`` -1, as a detector writes them), a joint
    hidden or outside the image written ``0, 0, 0``, confidence 1 otherwise.
    """
    names = scene.rig.names
    n = scene.n_frames
    frames = np.arange(n)
    for k, other in enumerate(scene.others, start=2):
        write_joints_csv(tmp / f"joints3d_P{k}.csv", frames, other.posed.joints26)
        folder = tmp / "ground_truth" / f"joints2d_P{k}"
        folder.mkdir()
        for c, name in enumerate(names):
            write_joints2d_csv(folder / f"{name}.csv", frames, truth2d.joints2d[k - 1, c], truth2d.visible[k - 1, c])
    kp = np.concatenate([truth2d.joints2d, truth2d.visible[..., None].astype(np.float64)], axis=-1)
    kp[~truth2d.visible] = np.nan
    for c, name in enumerate(names):
        folder = tmp / "ground_truth" / "keypoints" / f"{name}_json"
        folder.mkdir(parents=True)
        for i in range(n):
            people = [p for p in kp[:, c, i] if (p[:, 2] > 0).sum() >= MIN_DETECTED_JOINTS]
            order = stream(scene.config.seed, "people", i, c).permutation(len(people))
            write_openpose_json(folder / f"{name}.{i:04d}.json",
                                np.stack([people[j] for j in order]) if people else np.zeros((0, N_JOINTS, 3)),
                                keypoint_format="semvol26")


def _write_lighting(path: Path, rows: list[tuple[float, ...]]) -> None:
    head = "frame,exposure,intensity,ambient,temperature_k,direction_x,direction_y,direction_z\n"
    body = "".join(f"{i}," + ",".join(f"{v:.6g}" for v in r) + "\n" for i, r in enumerate(rows))
    path.write_text(head + body, encoding="utf-8")


def _capture_toml(scene: SynthScene, n: int) -> dict[str, Any]:
    cfg = scene.config
    rec = scene.record
    motion = rec["motion"]
    body = scene.posed.body
    subject = cfg.subject or f"synthetic body {body.height:.2f} m, girth x{body.shape.get('girth', 1.0):.2f}"
    sequence = cfg.sequence or f"{Path(motion['file']).stem} frames {motion['start']}-{motion['start'] + n - 1}"
    notes = (f"Synthetic capture made by semvol {__version__} (`semvol synth capture`, seed {cfg.seed}): the CC0 "
             f"MakeHuman body, shaped and dressed at random, performing {motion['file']} (CMU mocap, "
             f"mocap.cs.cmu.edu) in a textured room, {len(scene.rig)} cameras. Ground truth: joints3d.csv, "
             "ground_truth/ (2D joints with visibility, silhouettes, lighting, occupancy.zarr). The [synth] "
             "table records every seeded choice; its config regenerates the capture bit for bit.")
    if cfg.people > 1:
        notes += (f" {cfg.people} people: a second body passes the subject ([synth.people]); its ground truth is "
                  "joints3d_P2.csv and ground_truth/joints2d_P2/, both people's keypoints ground_truth/keypoints/.")
    return {"fps": cfg.fps, "up_axis": "z", "subject": subject, "sequence": sequence, "notes": notes,
            "synth": {**rec, "software": f"semvol {__version__}"}}


def write_synth_capture(
    config: SynthConfig,
    dest: Path,
    *,
    overwrite: bool = False,
    advance: Callable[[int], None] | None = None,
    workers: int = 1,
    clip: Any = None,
    room_plates: tuple[np.ndarray, ...] | None = None,
) -> SynthCaptureResult:
    """Render a synthetic take and write it as a capture folder (module notes).

    Parameters
    ----------
    config : SynthConfig
    dest : Path
        The capture folder to create.
    overwrite : bool
        Replace ``dest`` if it holds a capture (a folder that is not one is never replaced).
    advance : callable, optional
        Called with 1 after each frame is written (a progress bar).
    workers : int
        Processes rendering frames (1: in this process).
    clip : MotionClip, optional
        The motion, already loaded at ``config.fps``.
    room_plates : tuple of ndarray, optional
        Unblurred room plates of the same rig and room (:attr:`SynthScene.room_plates`).

    Returns
    -------
    SynthCaptureResult

    Raises
    ------
    OutputExistsError
        If ``dest`` exists without ``overwrite``, or is not a capture folder.
    MotionError, ConfigError, CalibrationError
        From reading the motion and the rig (:func:`~semvol_cli.synth.scene.build_scene`).
    """
    from zarr.codecs import ZstdCodec

    t0 = time.perf_counter()
    dest = Path(dest)
    check_capture_dest(dest, overwrite)
    if clip is None:
        clip = load_motion(Path(config.motion) if config.motion else DEFAULT_MOTION, scheme=config.scheme,
                           name_map=Path(config.name_map) if config.name_map else None, fps=config.fps)
    scene = build_scene(config, clip=clip, room_plates=room_plates)
    n, names = scene.n_frames, scene.rig.names
    with atomic_dir(dest) as tmp:
        write_calibration(scene.rig, tmp / "calibration.toml")
        ext, params = _image_format(config)
        import cv2

        png = [cv2.IMWRITE_PNG_COMPRESSION, 6]  # 9 is 10 times slower on these plates, for 6 % less
        for d in ("background", "ground_truth/joints2d"):
            (tmp / d).mkdir(parents=True)
        for name, plate in zip(names, scene.plates, strict=True):
            (tmp / "background" / f"{name}.png").write_bytes(_encode(plate, ".png", png, f"plate {name}"))
            (tmp / "images" / name).mkdir(parents=True)
            if config.masks:
                (tmp / "ground_truth" / "masks" / name).mkdir(parents=True)
        grid = config.grid
        res = grid.resolution
        truth2d = _Truth2D.empty(config.people, len(names), n)
        lighting: list[tuple[float, ...]] = []
        attrs = {"channel_names": ["occupancy"], "voxel_size_m": grid.voxel_size, "grid_size_m": grid.size_m,
                 "grid_shape": list(grid.shape), "axes": AXES_NOTE, "dtype_note": "uint8: fraction of the voxel "
                 "inside the body x 255", "supersample": int(config.supersample),
                 "centre": "Hips joint (CONTRACT §4), lattice-snapped", "fps": config.fps}
        with create_store(tmp / "ground_truth" / "occupancy.zarr", stage=OCCUPANCY_STAGE, overwrite=False,
                          attrs=attrs) as g:
            occ = g.create_array("occupancy", shape=(n, res, res, res), chunks=(1, res, res, res),
                                 shards=(min(_SHARD, n), res, res, res), dtype="uint8", fill_value=0,
                                 compressors=ZstdCodec(level=9), dimension_names=("t", "z", "y", "x"))
            origin = np.full((n, 3), np.nan)
            clipped = np.zeros(n, dtype=bool)
            block: list[np.ndarray] = []
            for e in _rendered(scene, clip, workers):
                i = e.index
                for c, name in enumerate(names):
                    (tmp / "images" / name / f"{i:04d}{ext}").write_bytes(e.images[c])
                    if e.masks is not None:
                        (tmp / "ground_truth" / "masks" / name / f"{i:04d}.png").write_bytes(e.masks[c])
                truth2d.add(e)
                origin[i], clipped[i] = e.origin, e.clipped
                lighting.append(e.lighting)
                block.append(e.occupancy)
                if len(block) == _SHARD or i == n - 1:
                    occ[i + 1 - len(block):i + 1] = np.stack(block)
                    block = []
                if advance:
                    advance(1)
            for key, arr, dims in (("origin", origin, ("t", "xyz")), ("present", np.ones(n, bool), ("t",)),
                                   ("clipped", clipped, ("t",)), ("frame_index", np.arange(n, dtype=np.int64),
                                                                  ("t",))):
                a = g.create_array(key, shape=arr.shape, chunks=arr.shape, dtype=arr.dtype,
                                   dimension_names=dims)
                a[:] = arr
        frames = np.arange(n)
        write_joints_csv(tmp / "joints3d.csv", frames, scene.joints3d)
        for c, name in enumerate(names):
            write_joints2d_csv(tmp / "ground_truth" / "joints2d" / f"{name}.csv", frames, truth2d.joints2d[0, c],
                               truth2d.visible[0, c])
        if config.people > 1:
            write_people_truth(tmp, scene, truth2d)
        _write_lighting(tmp / "ground_truth" / "lighting.csv", lighting)
        record = _capture_toml(scene, n)
        record["synth"]["occupancy"]["clipped_frames"] = int(clipped.sum())
        write_toml_file(tmp / "capture.toml", record)
    secs = time.perf_counter() - t0
    if clipped.any():
        log.warning("%s: the body leaves the %.1f m occupancy cube in %d of %d frames; raise --grid-size",
                    dest, grid.size_m, int(clipped.sum()), n)
    log.info("wrote synthetic capture %s (%d cameras, %d frames) in %.1f s", dest, len(names), n, secs)
    return SynthCaptureResult(path=dest, frames=n, cameras=tuple(names), seconds=secs)
