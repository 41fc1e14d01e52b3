"""Training samples made on the fly, without rendering: (input PVH, true occupancy, joints).

Rendering a capture and running the detector on it costs seconds per frame; a training step
needs a sample in tens of milliseconds, and a fixed set of renders teaches the network one
renderer, one rig and one detector. :class:`SampleMaker` makes every sample from scratch instead,
from what a capture varies and what the network actually reads:

1. **motion**: a window of ``T`` consecutive frames of a random clip of the
   :class:`~semvol_cli.training.motion_library.MotionLibrary` split, played at 0.8-1.25 x speed,
   mirrored left/right half of the time, turned to a random heading and placed on the stage;
2. **body**: the MakeHuman body shaped to a random height, girth and limb proportions
   (:meth:`~semvol_cli.synth.body.BodyModel.shaped`), retargeted to the window;
3. **rig**: a random rig (:func:`~semvol_cli.synth.random_rig.random_rig`: rings, arcs, room
   corners, irregular layouts, 2-12 cameras, 2.5-7 m, 0.5-3 m high, 40-95 degrees, landscape and
   portrait), and ``C`` of its cameras as the input views, neighbouring or not;
4. **occupancy**: each input view's silhouette of the posed body (:mod:`semvol_cli.synth.silhouette`)
   at the resolution the PVH needs, turned into a soft matte with realistic errors
   (:mod:`semvol_cli.training.matte_noise`), a bystander now and then;
5. **semantic channels**: each view's true 2D joints corrupted by a detector-error model
   (:mod:`semvol_cli.training.detector_noise`), then labelled by
   :func:`~semvol_cli.imaging.joint_maps.keypoint_labels`: the code ``semvol label`` runs on any
   detector's keypoints;
6. **the PVH** by :class:`~semvol_cli.volume.semantic.SemanticPVHBuilder` on the grid that
   :class:`~semvol_cli.volume.locate.SubjectLocator` centres on the input views' hull, as
   ``semvol infer`` does; the **target** is the true occupancy of the posed body on that grid
   (:func:`~semvol_cli.synth.voxelize.voxelize_mesh`), the **joints** are the true CONTRACT §4
   joints in its normalised coordinates.

Sample ``i`` of a stream is a pure function of ``(seed, i)``: a run that is killed and resumed at
sample ``i`` sees exactly the samples it would have seen. :class:`SampleStream` serves the
samples to a torch ``DataLoader`` from worker processes.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from types import SimpleNamespace
from typing import Any

import numpy as np

from semvol_cli.errors import ConfigError, MotionError
from semvol_cli.geometry.camera import Camera
from semvol_cli.imaging.joint_maps import keypoint_labels, person_scale_px
from semvol_cli.joints import JOINT_NAMES, SIDE_CHAINS
from semvol_cli.synth.body import BONE_NAMES, BodyModel, rotation_about
from semvol_cli.synth.random_rig import RigRanges, random_rig
from semvol_cli.synth.retarget import retarget
from semvol_cli.synth.silhouette import proxy_mesh, silhouette, working_scale
from semvol_cli.synth.voxelize import voxelize_mesh
from semvol_cli.training.detector_noise import DetectorNoise, corrupt_keypoints
from semvol_cli.training.matte_noise import MatteNoise, corrupt_matte
from semvol_cli.training.motion_library import BONE_MIRROR, Clip, MotionLibrary
from semvol_cli.volume.grid import GridConfig
from semvol_cli.volume.locate import SearchBox, SubjectLocator
from semvol_cli.volume.pvh import PVHConfig
from semvol_cli.volume.semantic import SemanticConfig, SemanticPVHBuilder

log = logging.getLogger(__name__)

__all__ = ["Sample", "SampleMaker", "StreamConfig", "leg_swap_index", "view_truth"]

_MIRROR = np.diag([-1.0, 1.0, 1.0])


@dataclass(frozen=True, kw_only=True)
class StreamConfig:
    """What a streamed sample varies (see the module docstring).

    Parameters
    ----------
    grid : int
        Voxels per cube edge.
    size_m : float
        Cube edge, metres.
    window : int
        ``T`` consecutive frames per sample.
    cams : tuple of int
        Input view counts, drawn uniformly (repeat a count to weight it).
    neighbours : float
        Probability that the input views are neighbours along the ring (else any cameras).
    fps : (float, float)
        Frame rate of the simulated capture.
    speed : (float, float)
        Playback speed of the clip.
    mirror : float
        Probability of a left/right mirrored clip.
    height_m, girth : (float, float)
        Body height and girth factor ranges.
    proportions : float
        Largest relative change of the legs, torso and arms lengths.
    stage_m : float
        Largest distance of the performer's start from the stage centre.
    bystander : float
        Probability that a second person stands in the input views' mattes.
    leg_swap : float
        Probability that a window's legs are swapped in **every** input view and frame, from the
        knees, the ankles or the hips down (a detector's consistent mistake on crossed or close legs,
        which no view can undo: the labels then agree on the wrong 3D handedness), so that the
        network learns the legs' sides from the body itself rather than copying the channels.
    leg_swap_from : (float, float, float)
        Relative weights of a swap starting at the hips, the knees and the ankles.
    px_per_voxel : float
        Working resolution: pixels a voxel spans at the performer.
    semantic : SemanticConfig
        Channels of the input PVH (``parts``: occupancy + 10 joint groups).
    pvh : PVHConfig
        Occupancy combination.
    rig : RigRanges
    matte : MatteNoise
    detector : DetectorNoise
    split : {"train", "test"}
        Which clips of the library.
    """

    grid: int = 32
    size_m: float = 2.2
    window: int = 5
    cams: tuple[int, ...] = (2, 2, 2, 2, 3, 4, 4, 6, 8)
    neighbours: float = 0.8
    fps: tuple[float, float] = (25.0, 60.0)
    speed: tuple[float, float] = (0.8, 1.25)
    mirror: float = 0.5
    height_m: tuple[float, float] = (1.45, 1.98)
    girth: tuple[float, float] = (0.8, 1.35)
    proportions: float = 0.08
    stage_m: float = 1.0
    bystander: float = 0.05
    leg_swap: float = 0.12
    leg_swap_from: tuple[float, float, float] = (0.3, 0.4, 0.3)
    px_per_voxel: float = 3.0
    semantic: SemanticConfig = field(default_factory=lambda: SemanticConfig(form="parts"))
    pvh: PVHConfig = field(default_factory=PVHConfig)
    rig: RigRanges = field(default_factory=RigRanges)
    matte: MatteNoise = field(default_factory=MatteNoise)
    detector: DetectorNoise = field(default_factory=DetectorNoise)
    split: str = "train"

    def __post_init__(self) -> None:
        if self.window < 1:
            raise ConfigError(f"stream: window {self.window}; give at least 1 frame")
        if not self.cams or min(self.cams) < 1 or max(self.cams) > self.rig.cameras[1]:
            raise ConfigError(f"stream: input view counts {self.cams} must be 1..{self.rig.cameras[1]}")
        if not 0.0 <= self.leg_swap <= 1.0:
            raise ConfigError(f"stream: leg_swap {self.leg_swap}; give a probability in [0, 1]")
        if len(self.leg_swap_from) != 3 or min(self.leg_swap_from) < 0 or sum(self.leg_swap_from) <= 0:
            raise ConfigError(f"stream: leg_swap_from {self.leg_swap_from}; give 3 weights >= 0 (hips, knees, "
                              "ankles), not all 0")
        if self.split not in ("train", "test"):
            raise ConfigError(f"stream: split {self.split!r}; choose train or test")
        GridConfig(size_m=self.size_m, resolution=self.grid)

    @property
    def grid_config(self) -> GridConfig:
        return GridConfig(size_m=self.size_m, resolution=self.grid)

    @property
    def channels(self) -> list[str]:
        return ["occupancy", *self.semantic.channel_names()]

    def describe(self) -> dict[str, Any]:
        """A JSON-able record of the configuration (for run folders and model files)."""
        return {"grid": self.grid, "size_m": self.size_m, "window": self.window, "cams": list(self.cams),
                "neighbours": self.neighbours, "fps": list(self.fps), "speed": list(self.speed),
                "mirror": self.mirror, "height_m": list(self.height_m), "girth": list(self.girth),
                "proportions": self.proportions, "bystander": self.bystander, "leg_swap": self.leg_swap,
                "leg_swap_from": list(self.leg_swap_from), "px_per_voxel": self.px_per_voxel,
                "semantic": self.semantic.to_dict(), "pvh": self.pvh.to_dict(), "split": self.split,
                "rig": dict(vars(self.rig)), "matte": dict(vars(self.matte)), "detector": dict(vars(self.detector))}

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, base: StreamConfig | None = None) -> StreamConfig:
        """The configuration :meth:`describe` recorded, or ``base`` with the fields that ``data`` gives.

        ``rig``, ``matte`` and ``detector`` may give some of their fields only (the others are
        ``base``'s); lists become tuples. An unknown field raises :class:`ConfigError` naming it.
        """
        base = cls() if base is None else base
        if not isinstance(data, dict):
            raise ConfigError(f"stream: expected a JSON object of stream fields, got {type(data).__name__}")
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"stream: unknown field(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        values: dict[str, Any] = {}
        for name, value in data.items():
            if name == "semantic":
                values[name] = SemanticConfig.from_dict(value)
            elif name == "pvh":
                values[name] = PVHConfig.from_dict(value)
            elif name in ("rig", "matte", "detector"):
                part = getattr(base, name)
                fields = set(type(part).__dataclass_fields__)
                wrong = sorted(set(value) - fields) if isinstance(value, dict) else value
                if not isinstance(value, dict) or wrong:
                    raise ConfigError(f"stream: {name} fields {wrong!r} unknown; known: {', '.join(sorted(fields))}")
                values[name] = replace(part, **{k: _tuples(v) for k, v in value.items()})
            else:
                values[name] = _tuples(value)
        try:
            return replace(base, **values)
        except TypeError as exc:
            raise ConfigError(f"stream: {exc}") from None


@dataclass(frozen=True, kw_only=True, eq=False)
class Sample:
    """One window of ``T`` frames.

    Attributes
    ----------
    inputs : (T, C_in, G, G, G) float32 ndarray
        Input PVH (occupancy + semantic channels).
    target : (T, 1, G, G, G) float32 ndarray
        True occupancy.
    joints : (T, 26, 3) float32 ndarray
        Normalised grid coordinates of each frame's grid.
    offsets : (T, 3) float32 ndarray
        Each frame's grid centre in normalised units of a common frame (for the LSTM).
    joints_world : (T, 26, 3) float64 ndarray
        Metres.
    origins : (T, 3) float64 ndarray
        Each frame's grid origin, metres.
    info : dict
        What was drawn (clip, views, layout, joint set, ...).
    """

    inputs: np.ndarray
    target: np.ndarray
    joints: np.ndarray
    offsets: np.ndarray
    joints_world: np.ndarray
    origins: np.ndarray
    info: dict


def _window_of(clip: Clip, frames: np.ndarray) -> SimpleNamespace:
    rot = clip.rotations[frames].astype(np.float64)
    heads = clip.heads[frames].astype(np.float64)
    tails = clip.tails[frames].astype(np.float64)
    rest_h = clip.rest_heads.astype(np.float64)
    rest_t = clip.rest_tails.astype(np.float64)
    return SimpleNamespace(fps=clip.fps, bone_names=BONE_NAMES, rest_heads=rest_h, rest_tails=rest_t, heads=heads,
                           tails=tails, rotations=rot)


def _mirror(ns: SimpleNamespace) -> SimpleNamespace:
    m = BONE_MIRROR
    return SimpleNamespace(fps=ns.fps, bone_names=ns.bone_names, rest_heads=ns.rest_heads[m] @ _MIRROR,
                           rest_tails=ns.rest_tails[m] @ _MIRROR, heads=ns.heads[:, m] @ _MIRROR,
                           tails=ns.tails[:, m] @ _MIRROR, rotations=_MIRROR @ ns.rotations[:, m] @ _MIRROR)


#: where a swapped leg starts: the hips, the knees or the ankles (weighted by ``StreamConfig.leg_swap_from``)
_LEG_SWAP_FROM = ("UpLeg", "Leg", "Foot")
#: the third word of the seed of a sample's leg-swap draw (``[seed, index, _LEG_SWAP_STREAM]``)
_LEG_SWAP_STREAM = 1729


def _tuples(value: Any) -> Any:
    """JSON lists as tuples, nested (the frozen configs hold tuples)."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def leg_swap_index(start: str) -> np.ndarray:
    """The joint order of a detector that swaps the legs from ``start`` down.

    Parameters
    ----------
    start : {"UpLeg", "Leg", "Foot"}
        The first joint of the swapped part of each leg (hips, knees, ankles).

    Returns
    -------
    (26,) int ndarray
        ``detected = truth[index]``: the left leg's joints from ``start`` on are the right leg's, and back.
    """
    left, right = SIDE_CHAINS["legs"]
    names = [JOINT_NAMES[j][4:] for j in left]
    if start not in names:
        raise ConfigError(f"leg_swap_index: start={start!r}; choose one of {', '.join(names[:3])}")
    k = names.index(start)
    idx = np.arange(len(JOINT_NAMES))
    idx[list(left[k:])], idx[list(right[k:])] = right[k:], left[k:]
    return idx


def view_truth(cam: Camera, joints: np.ndarray, order: np.ndarray | None = None
               ) -> tuple[np.ndarray, float, np.ndarray]:
    """One view's true 2D joints, as a detector with joint order ``order`` (None: the true one) sees them.

    Parameters
    ----------
    cam : Camera
    joints : (26, 3) ndarray
        World metres.
    order : (26,) int ndarray, optional

    Returns
    -------
    truth : (26, 2) ndarray
        Pixels; NaN behind the camera.
    person_px : float
        The person's size in the image (:func:`~semvol_cli.imaging.joint_maps.person_scale_px`).
    visible : (26,) bool ndarray
        Joints in front of the camera and inside the image.
    """
    pix, depth = cam.project(joints if order is None else joints[order])
    truth = np.where((depth > 0.1)[:, None], pix, np.nan)
    size_px = person_scale_px(np.concatenate([truth, np.ones((len(truth), 1))], axis=1))
    return truth, size_px, cam.in_image(pix, depth)


def _yaw(angle: float) -> np.ndarray:
    return rotation_about(np.array([0.0, 0.0, 1.0]), angle)


class SampleMaker:
    """Makes the samples of one stream (pure computation once the library is read).

    Parameters
    ----------
    config : StreamConfig
    library : MotionLibrary
    seed : int
        Stream seed; sample ``i`` depends only on ``(seed, i)``.
    """

    def __init__(self, config: StreamConfig, library: MotionLibrary, *, seed: int = 0) -> None:
        self.config = config
        self.clips = library.split(config.split)
        if not self.clips:
            raise MotionError(f"stream: the mocap library has no {config.split} clip; give more clips")
        lengths = np.array([c.n_frames for c in self.clips], dtype=np.float64)
        # clips weighted by the square root of their length: long takes do not drown short ones
        self.weights = np.sqrt(lengths) / np.sqrt(lengths).sum()
        self.seed = int(seed)
        self.base = BodyModel.default()
        self.proxy_index, self.proxy_faces = proxy_mesh(self.base.vertices, self.base.faces)

    # ------------------------------------------------------------------ draws
    def _body(self, rng: np.random.Generator) -> BodyModel:
        c = self.config
        p = c.proportions
        props = {k: float(rng.uniform(1 - p, 1 + p)) for k in ("legs", "torso", "arms")}
        return self.base.shaped(float(rng.uniform(*c.height_m)), proportions=props, girth=float(rng.uniform(*c.girth)))

    def _motion(self, rng: np.random.Generator) -> tuple[SimpleNamespace, dict]:
        c = self.config
        k = int(rng.choice(len(self.clips), p=self.weights))
        clip = self.clips[k]
        fps = rng.uniform(*c.fps)
        step = clip.fps * rng.uniform(*c.speed) / fps  # clip frames per capture frame
        span = step * (c.window - 1)
        start = rng.uniform(0, max(clip.n_frames - 1 - span, 0))
        frames = np.clip(np.round(start + step * np.arange(c.window)).astype(int), 0, clip.n_frames - 1)
        ns = _window_of(clip, frames)
        mirrored = bool(rng.random() < c.mirror)
        if mirrored:
            ns = _mirror(ns)
        return ns, {"clip": clip.name, "start": int(frames[0]), "step": round(float(step), 3),
                    "fps": round(float(fps), 2), "mirrored": mirrored}

    def _views(self, rng: np.random.Generator, rig) -> list[Camera]:
        c = self.config
        n = min(int(rng.choice(c.cams)), len(rig))
        if rng.random() < c.neighbours:
            start = rig.names[int(rng.integers(len(rig)))]
            return list(rig.neighbours(n, start).cameras)
        pick = np.sort(rng.choice(len(rig), size=n, replace=False))
        return [rig.cameras[i] for i in pick]

    # ------------------------------------------------------------------ one sample
    def sample(self, index: int) -> Sample:
        """Sample ``index`` of this stream (deterministic)."""
        rng = np.random.default_rng([self.seed, int(index)])
        for _ in range(10):
            out = self._try(rng, index)
            if out is not None:
                return out
        raise RuntimeError(f"stream sample {index}: no usable rig in 10 draws")  # pragma: no cover

    def _working_views(self, views: list[Camera], centre: np.ndarray) -> list[Camera]:
        """``views`` scaled to the working resolution of the grid at ``centre`` (world metres, (3,))."""
        c = self.config
        work = []
        for cam in views:
            s = working_scale(cam, c.grid_config.voxel_size, float(np.linalg.norm(cam.center - centre)),
                              px_per_voxel=c.px_per_voxel)
            w, h = max(8, round(cam.width * s)), max(8, round(cam.height * s))
            work.append(cam.scaled(w / cam.width, h / cam.height))
        return work

    def _view_inputs(self, rng: np.random.Generator, work: list[Camera], proxy: np.ndarray,
                     other: np.ndarray | None, joints: np.ndarray, *, joint_set: str,
                     order: np.ndarray | None = None) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """One frame's mattes and keypoint labels in each of ``work``'s views, with the error models' errors.

        ``proxy`` (V, 3) and ``other`` (V, 3) or None: the performer's and a bystander's proxy vertices,
        ``joints`` (26, 3): the frame's true joints, world metres; ``order`` (26,): the detector's joint
        order (:func:`leg_swap_index`), None for the true one.
        """
        c = self.config
        mattes, labels = [], []
        for cam in work:
            mask = silhouette(cam, proxy, self.proxy_faces)
            extra = silhouette(cam, other, self.proxy_faces) if other is not None else None
            truth, size_px, visible = view_truth(cam, joints, order)
            matte = corrupt_matte(mask, rng, c.matte, person_px=size_px, keypoints=truth, extra=extra)
            kp = corrupt_keypoints(truth, rng, c.detector, person_px=size_px, joint_set=joint_set, visible=visible)
            lab, _ = keypoint_labels(kp, cam.size, matte=matte)
            mattes.append(matte)
            labels.append(lab)
        return mattes, labels

    def _leg_swap(self, rng: np.random.Generator) -> tuple[np.ndarray | None, str | None]:
        """Whether a window's detections have the legs exchanged (``StreamConfig.leg_swap``) and from which
        joint down: the detector's joint order (:func:`leg_swap_index`) and the start, or ``(None, None)``."""
        if rng.random() >= self.config.leg_swap:
            return None, None
        weights = np.asarray(self.config.leg_swap_from, dtype=float)
        start = _LEG_SWAP_FROM[int(rng.choice(3, p=weights / weights.sum()))]
        return leg_swap_index(start), start

    def _placement(self, rng: np.random.Generator, posed) -> Callable[[np.ndarray], np.ndarray]:
        """The map of a posed window's points (metres, (..., 3)) onto the stage: its first hips to a random
        stage point, turned to a random heading."""
        rot = _yaw(rng.uniform(0, 2 * np.pi))
        hips0 = posed.joints26[0, 0].copy()
        r, a = self.config.stage_m * np.sqrt(rng.random()), rng.uniform(0, 2 * np.pi)
        place = np.array([r * np.cos(a), r * np.sin(a), 0.0])

        def moved(p: np.ndarray) -> np.ndarray:
            return (p - np.array([hips0[0], hips0[1], 0.0])) @ rot.T + place

        return moved

    def _scene(self, rng: np.random.Generator) -> SimpleNamespace | None:
        """A window's body, motion, placement, rig and input views (None where a view misses the performer)."""
        body = self._body(rng)
        motion, info = self._motion(rng)
        posed = retarget(body, motion)
        moved = self._placement(rng, posed)
        joints = moved(posed.joints26)
        rig, layout = random_rig(rng, self.config.rig, target=np.array([0.0, 0.0, 1.0]))
        views = self._views(rng, rig)
        # every input view sees the performer's hips and head in every frame
        for cam in views:
            pix, depth = cam.project(joints[:, [0, 4]])
            if (depth <= 0.3).any() or not cam.in_image(pix).all():
                return None
        return SimpleNamespace(body=body, info=info, posed=posed, moved=moved, joints=joints, rig=rig, layout=layout,
                               views=views)

    def _try(self, rng: np.random.Generator, index: int) -> Sample | None:
        c = self.config
        scene = self._scene(rng)
        if scene is None:
            return None
        body, info, posed, moved, joints = scene.body, scene.info, scene.posed, scene.moved, scene.joints
        rig, layout, views = scene.rig, scene.layout, scene.views
        grid_cfg = c.grid_config
        centre = joints[:, 0].mean(axis=0)
        work = self._working_views(views, centre)
        bystander = None
        if rng.random() < c.bystander:
            d, b = rng.uniform(0.9, 2.5), rng.uniform(0, 2 * np.pi)
            bystander = (np.array([d * np.cos(b), d * np.sin(b), 0.0]), _yaw(rng.uniform(0, 2 * np.pi)))
        joint_set = c.detector.draw_joint_set(rng)
        # drawn apart from ``rng``: the other draws of a sample are those of a stream without leg swaps
        order, swap_from = self._leg_swap(np.random.default_rng([self.seed, int(index), _LEG_SWAP_STREAM]))
        rig_work = type(rig)(cameras=tuple(work), source=rig.source)
        locator = SubjectLocator(work, SearchBox.around_rig(rig_work), config=c.pvh)
        builder = SemanticPVHBuilder(work, c.pvh, c.semantic)
        t_count = c.window
        g = c.grid
        inputs = np.zeros((t_count, len(builder.channel_names), g, g, g), dtype=np.float32)
        target = np.zeros((t_count, 1, g, g, g), dtype=np.float32)
        origins = np.zeros((t_count, 3))
        verts_all = posed.vertices_range(0, t_count)
        for t in range(t_count):
            verts = moved(verts_all[t])
            proxy = verts[self.proxy_index]
            other = None
            if bystander is not None:
                off, yaw = bystander
                other = (verts[self.proxy_index] - centre * np.array([1, 1, 0])) @ yaw.T + centre * [1, 1, 0] + off
            mattes, labels = self._view_inputs(rng, work, proxy, other, joints[t], joint_set=joint_set,
                                                order=order)
            found = locator.locate(mattes)
            if found is None:
                found = joints[t, 0] + rng.normal(0, 0.1, 3)
            grid = grid_cfg.grid_at(found)
            inputs[t] = builder.build(grid, mattes, labels)
            target[t, 0] = voxelize_mesh(verts, body.faces, grid)
            origins[t] = grid.origin
        half = grid_cfg.size_m / 2.0
        centres = origins + grid_cfg.voxel_size * (g - 1) / 2.0
        norm = (joints - centres[:, None, :]) / half
        info |= {"index": int(index), "views": len(work), "rig_cameras": len(rig), "layout": layout,
                 "joint_set": joint_set, "legs_swapped_from": swap_from,
                 "bystander": bystander is not None, "height_m": round(body.height, 3),
                 "image_size": list(views[0].size)}
        return Sample(inputs=inputs, target=target, joints=norm.astype(np.float32),
                      offsets=((centres - centres[-1]) / half).astype(np.float32), joints_world=joints,
                      origins=origins, info=info)
