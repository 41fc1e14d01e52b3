"""What a synthetic take is made of: :class:`SynthConfig`, and the seeded random streams.

Determinism: every random choice of a take comes from its own stream,
``numpy.random.SeedSequence(seed, spawn_key=(stream, ...))`` (:func:`stream`, :data:`STREAMS`);
per-frame and per-camera streams are keyed by frame and camera index, so frame ``i`` of camera
``c`` is the same bit for bit whatever else is rendered, in whatever order.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.errors import ConfigError
from semvol_cli.volume.grid import GridConfig

__all__ = ["DEFAULT_MOTION", "RING", "STREAMS", "SynthConfig", "stream"]

#: the bundled motion (CMU 02_01, walking, 2.9 s): used when no BVH is given
DEFAULT_MOTION = Path(__file__).resolve().parents[1] / "data" / "motion" / "02_01.bvh"
#: RNG stream numbers (``spawn_key[0]``) of the seeded choices
STREAMS = {"rig": 1, "body": 2, "appearance": 3, "lighting": 4, "placement": 5, "room": 6,
           "noise": 7, "frame_noise": 8, "people": 9}
#: rig kinds ``ring<N>``: N cameras of :func:`~semvol_cli.synth.rigs.totalcapture_rig`
RING = re.compile(r"ring(\d+)")


def stream(seed: int, name: str, *key: int) -> np.random.Generator:
    """The generator of stream ``name`` (a key of :data:`STREAMS`) of ``seed``, sub-keyed by ``key``."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(STREAMS[name], *key)))


# ------------------------------------------------------------------------------------ config
@dataclass(frozen=True, kw_only=True)
class SynthConfig:
    """What :func:`build_scene` makes.  Every field is recorded in the capture's ``capture.toml``.

    Parameters
    ----------
    motion : str, optional
        BVH file; the bundled walking clip (:data:`DEFAULT_MOTION`) by default.
    scheme, name_map : str, optional
        BVH naming scheme or a name-map TOML (:func:`semvol_cli.synth.motion.load_motion`).
    fps : float
        Frame rate of the capture; the clip is resampled to it.
    start : int
        First frame of the resampled clip to render.
    max_frames : int, optional
        At most this many frames (all from ``start`` by default).
    duration_s : float, optional
        At most this many seconds.
    rig : str
        ``"ring8"`` (TotalCapture-like, :func:`~semvol_cli.synth.rigs.totalcapture_rig`; any
        ``"ringN"`` gives N cameras), ``"h36m4"`` (:func:`~semvol_cli.synth.rigs.h36m_rig`) or the
        path of a calibration file (any format semvol reads; its cameras must stand inside the
        14 m room and see the subject near the point they look at).
    size : (int, int), optional
        Image width and height; 640 x 360 by default for the built-in rigs, the file's sizes for
        a calibration file (a different size of the same aspect ratio rescales its cameras).
    distortion : bool
        Mild random lens distortion per camera (built-in rigs; a file keeps its own).
    seed : int
        Seeds everything not overridden below.
    subject_seed : int, optional
        Seeds the body shape and the clothes instead (the same subject in several captures).
    rig_seed, room_seed : int, optional
        Seed the cameras and the room instead (the same studio in several captures).
    body_shape : mapping, optional
        Keyword arguments of :meth:`BodyModel.shaped` (``height_m``, ``proportions``,
        ``girth``) instead of a random shape.
    subject, sequence : str, optional
        Names written to ``capture.toml``.
    jpeg_quality : int or None
        Frames as JPEG of this quality (1-100), or PNG (lossless) with None (or 0, which is how
        :meth:`to_dict` writes None).
    noise_sigma : float
        Mean sensor read noise in grey levels; each camera draws 0.6-1.4 times it, and shot noise.
    lighting_variation : float
        Relative amplitude of the slow lighting changes over the take (0: constant).
    grid_size_m, grid_resolution : float, int
        The true occupancy cube, centred on the Hips joint each frame (lattice-snapped).
    supersample : int
        Occupancy samples per voxel edge (the stored value is the fraction inside).
    masks : bool
        Also write the true silhouettes (``ground_truth/masks``).
    people : int
        People in the take: 1 (the subject) or 2 (a second person passing the subject,
        :mod:`~semvol_cli.synth.crowd`); recorded only when not 1.
    """

    motion: str | None = None
    scheme: str | None = None
    name_map: str | None = None
    fps: float = 30.0
    start: int = 0
    max_frames: int | None = None
    duration_s: float | None = None
    rig: str = "ring8"
    size: tuple[int, int] | None = None
    distortion: bool = True
    seed: int = 0
    subject_seed: int | None = None
    rig_seed: int | None = None
    room_seed: int | None = None
    body_shape: Mapping[str, Any] | None = None
    subject: str | None = None
    sequence: str | None = None
    jpeg_quality: int | None = 90
    noise_sigma: float = 2.0
    lighting_variation: float = 0.05
    grid_size_m: float = 2.2
    grid_resolution: int = 64
    supersample: int = 2
    masks: bool = True
    people: int = 1

    def __post_init__(self) -> None:
        def bad(msg: str) -> ConfigError:
            return ConfigError(f"synth config: {msg}")

        for name in ("seed", "subject_seed", "rig_seed", "room_seed"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0):
                raise bad(f"{name} must be a non-negative integer, got {v!r}")
        if not 0 < float(self.fps) <= 1000:
            raise bad(f"fps {self.fps} must lie in (0, 1000]")
        object.__setattr__(self, "fps", float(self.fps))
        if int(self.start) < 0:
            raise bad(f"start {self.start} must be >= 0")
        if self.max_frames is not None and int(self.max_frames) < 1:
            raise bad(f"max_frames {self.max_frames} must be at least 1")
        if self.duration_s is not None and not float(self.duration_s) > 0:
            raise bad(f"duration_s {self.duration_s} must be positive seconds")
        if not isinstance(self.rig, str) or not self.rig:
            raise bad(f"rig {self.rig!r} must be ring8, h36m4 or a calibration file")
        if not (RING.fullmatch(self.rig) or self.rig == "h36m4" or _looks_like_path(self.rig)):
            raise bad(f"unknown rig {self.rig!r}; use ring8 (or ringN), h36m4 or the path of a "
                      "calibration file")
        if RING.fullmatch(self.rig) and not 2 <= int(self.rig[4:]) <= 64:
            raise bad(f"rig {self.rig!r}: a ring has 2-64 cameras")
        if self.size is not None:
            try:
                w, h = (int(self.size[0]), int(self.size[1]))
            except (TypeError, ValueError, IndexError):
                raise bad(f"size {self.size!r} must be (width, height) in pixels") from None
            if len(self.size) != 2 or not (16 <= w <= 8192 and 16 <= h <= 8192):
                raise bad(f"size {self.size!r} must be two integers in 16-8192 pixels")
            object.__setattr__(self, "size", (w, h))
        if self.jpeg_quality == 0:
            object.__setattr__(self, "jpeg_quality", None)
        if self.jpeg_quality is not None and not 1 <= int(self.jpeg_quality) <= 100:
            raise bad(f"jpeg_quality {self.jpeg_quality} must lie in 1-100 (or None for PNG)")
        if not 0 <= float(self.noise_sigma) <= 50:
            raise bad(f"noise_sigma {self.noise_sigma} must lie in 0-50 grey levels")
        if not 0 <= float(self.lighting_variation) <= 0.5:
            raise bad(f"lighting_variation {self.lighting_variation} must lie in 0-0.5")
        if not 1 <= int(self.supersample) <= 4:
            raise bad(f"supersample {self.supersample} must lie in 1-4")
        if not isinstance(self.people, (int, np.integer)) or isinstance(self.people, bool) \
                or not 1 <= self.people <= 2:
            raise bad(f"people {self.people!r} must be 1 or 2")
        GridConfig(size_m=float(self.grid_size_m), resolution=int(self.grid_resolution))
        if self.body_shape is not None:
            object.__setattr__(self, "body_shape", dict(self.body_shape))

    def frame_count(self, clip_frames: int, *, source: str = "the clip") -> int:
        """Frames rendered from a clip of ``clip_frames`` frames (at :attr:`fps`).

        Raises
        ------
        ConfigError
            If :attr:`start` is beyond the clip.
        """
        if self.start >= clip_frames:
            raise ConfigError(f"{source}: start frame {self.start} is beyond the clip's {clip_frames} frames at "
                              f"{self.fps:g} fps; choose a smaller start")
        count = clip_frames - int(self.start)
        if self.max_frames is not None:
            count = min(count, int(self.max_frames))
        if self.duration_s is not None:
            count = min(count, max(1, int(round(self.duration_s * self.fps))))
        return count

    @property
    def grid(self) -> GridConfig:
        """The occupancy cube."""
        return GridConfig(size_m=float(self.grid_size_m), resolution=int(self.grid_resolution))

    def to_dict(self) -> dict[str, Any]:
        """Plain values (lists for tuples; TOML-ready): :meth:`from_dict` reads it back.

        ``None`` fields are left out (their default is None), and so is ``people = 1`` (a take of
        one person reads as before); ``jpeg_quality = None`` (PNG) is written as 0.
        """
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is not None:
                out[f.name] = list(v) if isinstance(v, tuple) else v
        if self.jpeg_quality is None:
            out["jpeg_quality"] = 0
        if self.people == 1:
            del out["people"]
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SynthConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`ConfigError`."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"synth config: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        d = dict(data)
        if d.get("size") is not None:
            d["size"] = tuple(d["size"])
        return cls(**d)


def _looks_like_path(text: str) -> bool:
    return "/" in text or "\\" in text or "." in Path(text).name
