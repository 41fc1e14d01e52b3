"""A synthetic multi-view take: a shaped, dressed body performing real mocap in a lit studio.

:class:`~semvol_cli.synth.config.SynthConfig` says what to make; :func:`build_scene` draws every
random choice from the seed (streams of :func:`~semvol_cli.synth.config.stream`) and returns a
:class:`SynthScene`, whose :meth:`SynthScene.frame` renders one instant for every camera: images,
silhouettes, the 2D joints with their visibility (:mod:`semvol_cli.synth.ground_truth`), the 3D
joints and the true occupancy volume.  Writing a capture folder is
:mod:`semvol_cli.pipeline.synth`'s job.

Conventions: world metres, right-handed, Z up, floor z = 0 (CONTRACT §2); images BGR uint8;
pixel (0, 0) is the centre of the top-left pixel (:class:`~semvol_cli.geometry.camera.Camera`).

A frame is: the body posed and skinned; rasterized per camera (z-buffer); textured, shaded by the
lighting of that instant (:class:`TakeLighting`); composited over the room plate, whose exposure
follows the lighting and which is darkened by the soft floor shadow of the feet; blurred by
:data:`OPTICS_BLUR_PX`; sensor noise added.  The stored clean plate is the same room, blurred,
at the plate's own exposure, without body, shadow or noise.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.errors import CalibrationError, CaptureError, ParameterError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.rig import Rig
from semvol_cli.io.body import REGION_NAMES
from semvol_cli.io.calibration import read_calibration
from semvol_cli.joints import N_JOINTS
from semvol_cli.synth.analytic import FLOOR_BGR, ROOM_HALF_M, ROOM_HEIGHT_M, textured_background
from semvol_cli.synth.appearance import Appearance, random_appearance
from semvol_cli.synth.body import BodyModel, random_shape
from semvol_cli.synth.config import DEFAULT_MOTION, RING, SynthConfig, stream
from semvol_cli.synth.crowd import (
    OtherPerson,
    PersonTruth,
    extended_bones,
    people_fragments,
    place_take,
    second_person,
    select_frames,
)
from semvol_cli.synth.ground_truth import (
    VISIBILITY_TOLERANCE_M,
    joint_adjacency,
    joint_visibility,
    occupancy_of,
)
from semvol_cli.synth.lighting import (
    Lighting,
    add_sensor_noise,
    compose,
    floor_shadow,
    random_lighting,
    shade,
    vertex_normals,
)
from semvol_cli.synth.motion import load_motion
from semvol_cli.synth.raster import rasterize
from semvol_cli.synth.retarget import retarget
from semvol_cli.synth.rigs import h36m_rig, totalcapture_rig
from semvol_cli.volume.grid import VoxelGrid

__all__ = [
    "DEFAULT_MOTION", "OPTICS_BLUR_PX", "SynthConfig", "SynthFrame", "SynthScene", "TakeLighting",
    "build_scene", "floor_map", "optics_blur", "room_plate", "room_plates_for", "shadow_factor",
]

log = logging.getLogger(__name__)

#: Gaussian blur of every frame and plate, pixels (lens and sensor: it also anti-aliases edges)
OPTICS_BLUR_PX = 0.5


# ------------------------------------------------------------------------------------ lighting
@dataclass(frozen=True, kw_only=True)
class TakeLighting:
    """Lighting that drifts slowly over a take: a base :class:`Lighting` and four sinusoids.

    At time ``t`` seconds, with ``s_i = sin(2 pi t / periods[i] + phases[i])`` and ``a`` =
    ``amount``: exposure ``x (1 + a s_0)``, key intensity ``x (1 + a s_1)``, key azimuth
    ``+ 2 a s_2`` radians, colour temperature ``x (1 + a s_3 / 2)``.

    Parameters
    ----------
    base : Lighting
    amount : float
    periods : (4,) tuple of float
        Seconds (2-8 s when drawn).
    phases : (4,) tuple of float
        Radians.
    """

    base: Lighting
    amount: float = 0.0
    periods: tuple[float, ...] = (4.0, 5.0, 6.0, 7.0)
    phases: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)

    @classmethod
    def draw(cls, rng: np.random.Generator, amount: float) -> TakeLighting:
        """A random base lighting (:func:`random_lighting`) and random slow changes."""
        base = random_lighting(rng)
        return cls(base=base, amount=float(amount),
                   periods=tuple(float(p) for p in rng.uniform(2.0, 8.0, 4)),
                   phases=tuple(float(p) for p in rng.uniform(0.0, 2 * np.pi, 4)))

    def at(self, t: float) -> Lighting:
        """The lighting at time ``t`` seconds."""
        s = [np.sin(2 * np.pi * t / p + ph) for p, ph in zip(self.periods, self.phases, strict=True)]
        a = self.amount
        d = np.array(self.base.direction)
        az = np.arctan2(d[1], d[0]) + 2.0 * a * s[2]
        horiz = np.hypot(d[0], d[1])
        return Lighting(direction=(horiz * np.cos(az), horiz * np.sin(az), d[2]),
                        intensity=self.base.intensity * (1 + a * s[1]), ambient=self.base.ambient,
                        temperature_k=self.base.temperature_k * (1 + 0.5 * a * s[3]),
                        exposure=self.base.exposure * (1 + a * s[0]))

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON description that :meth:`from_dict` reads back exactly."""
        return {"base": self.base.to_dict(), "amount": self.amount, "periods_s": list(self.periods),
                "phases_rad": list(self.phases)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TakeLighting:
        """Inverse of :meth:`to_dict`."""
        return cls(base=Lighting.from_dict(dict(data["base"])), amount=float(data["amount"]),
                   periods=tuple(data["periods_s"]), phases=tuple(data["phases_rad"]))


# ------------------------------------------------------------------------------------ helpers
def optics_blur(image: np.ndarray, sigma: float = OPTICS_BLUR_PX) -> np.ndarray:
    """(H, W, 3) uint8 image blurred by a 3 x 3 Gaussian of ``sigma`` pixels (lens and sensor)."""
    import cv2

    return cv2.GaussianBlur(image, (3, 3), sigma) if sigma > 0 else image


def floor_map(camera: Any, *, floor_z: float = 0.0) -> np.ndarray:
    """(2, H, W) float32 world x and y (metres) of the floor point each pixel sees; -1e4 where none.

    Rays are traced exactly (lens distortion included) every ``width / 160`` pixels (2 to 8) and
    interpolated bilinearly in between, as :meth:`FloorShadow.factor` does per call; a take
    computes it once per camera.
    """
    import cv2

    step = int(np.clip(camera.width // 160, 2, 8))
    w, h = camera.size
    nu, nv = -(-w // step), -(-h // step)
    half = (step - 1) / 2.0
    u, v = np.meshgrid(half + step * np.arange(nu, dtype=np.float64), half + step * np.arange(nv, dtype=np.float64))
    d = camera.pixel_rays(np.stack([u, v], axis=-1).reshape(-1, 2))
    c = camera.center
    down = d[:, 2] < -1e-9
    t = np.where(down, (floor_z - c[2]) / np.where(down, d[:, 2], -1.0), -1.0)
    out = np.empty((2, h, w), dtype=np.float32)
    for k in range(2):
        m = np.where(t > 0, c[k] + t * d[:, k], -1e4).astype(np.float32).reshape(nv, nu)
        out[k] = cv2.resize(m, (nu * step, nv * step), interpolation=cv2.INTER_LINEAR)[:h, :w]
    return out


def shadow_factor(shadow: Any, floor_xy: np.ndarray) -> np.ndarray:
    """(H, W) float32 brightness factor of a :class:`FloorShadow` seen through ``floor_map(camera)``."""
    import cv2

    mx = (floor_xy[0] - np.float32(shadow.origin[0])) / np.float32(shadow.cell_m)
    my = (floor_xy[1] - np.float32(shadow.origin[1])) / np.float32(shadow.cell_m)
    dark = cv2.remap(shadow.darkness, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    return 1.0 - dark


# ------------------------------------------------------------------------------------ the scene
@dataclass(frozen=True, kw_only=True, eq=False)
class SynthFrame:
    """One instant of a take, seen by every camera.

    Attributes
    ----------
    index : int
        Frame index in the capture (from 0).
    time_s : float
        ``index / fps``.
    images : tuple of (H, W, 3) uint8 ndarray
        BGR frames per camera (rig order): shading, shadow, lighting and sensor noise applied;
        not JPEG-compressed (the writer encodes them once).
    masks : tuple of (H, W) bool ndarray
        True silhouettes: pixel centres covered by the body.
    joints2d : (C, 26, 2) float64 ndarray
        Pixel coordinates of the joints (Camera's convention, lens distortion included).
    depth : (C, 26) float64 ndarray
        Depth of the joints along each optical axis, metres (<= 0 behind the camera).
    visible : (C, 26) bool ndarray
        See :func:`~semvol_cli.synth.ground_truth.joint_visibility`.
    joints3d : (26, 3) float64 ndarray
        World metres (CONTRACT §4).
    occupancy : (nz, ny, nx) float32 ndarray or None
        Fraction of each voxel inside the body (None when not asked for).
    grid : VoxelGrid
        The occupancy cube (centred on the Hips joint, lattice-snapped).
    clipped : bool
        Part of the body lies outside the cube.
    lighting : Lighting
        The lighting of this instant.
    others : tuple of PersonTruth
        The ground truth of the other people (``config.people > 1``); ``images`` show them all and
        ``visible`` counts them as cover, while ``masks``, ``occupancy`` and ``clipped`` are the
        subject's alone (its whole silhouette, the parts behind another person included).
    """

    index: int
    time_s: float
    images: tuple[np.ndarray, ...]
    masks: tuple[np.ndarray, ...]
    joints2d: np.ndarray
    depth: np.ndarray
    visible: np.ndarray
    joints3d: np.ndarray
    occupancy: np.ndarray | None
    grid: VoxelGrid
    clipped: bool
    lighting: Lighting
    others: tuple[PersonTruth, ...] = ()


@dataclass(frozen=True, kw_only=True, eq=False)
class SynthScene:
    """Everything drawn for a take; :meth:`frame` renders instant ``i`` (a pure function of ``i``).

    Build with :func:`build_scene`.  ``posed`` already holds the selected frames only, turned
    and moved onto the centre of the capture area; ``others`` the other people, placed.
    """

    config: SynthConfig
    rig: Rig
    posed: Any  # PosedSequence
    appearance: Appearance
    lighting: TakeLighting
    room_plates: tuple[np.ndarray, ...]
    room_seed: int
    noise_sigma: tuple[float, ...]
    noise_shot: tuple[float, ...]
    record: dict[str, Any] = field(default_factory=dict)
    others: tuple[OtherPerson, ...] = ()
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def n_frames(self) -> int:
        return len(self.posed)

    @property
    def fps(self) -> float:
        return self.config.fps

    @property
    def plates(self) -> tuple[np.ndarray, ...]:
        """(H, W, 3) uint8 clean plate per camera: the empty room as the camera records it
        (optics blur, no noise, the plate's own lighting: exposure 1)."""
        if "plates" not in self._cache:
            self._cache["plates"] = tuple(optics_blur(p) for p in self.room_plates)
        return self._cache["plates"]

    @property
    def joints3d(self) -> np.ndarray:
        """(T, 26, 3) world metres."""
        return self.posed.joints26

    def _static(self) -> dict[str, Any]:
        if "regions" not in self._cache:
            body = self.posed.body
            self._cache.update(
                regions=self.appearance.clothing_regions(body.regions, REGION_NAMES, vertices=body.vertices),
                vertex_bones=body.weights.argmax(axis=1),
                floor_maps=[floor_map(cam) for cam in self.rig],
                adjacency=joint_adjacency(body.bone_names, body.parents),
            )
        return self._cache

    def frame(self, i: int, *, occupancy: bool = True, cameras: range | None = None) -> SynthFrame:
        """Render frame ``i`` for every camera (or the camera indices ``cameras``).

        Parameters
        ----------
        i : int
            0 <= i < :attr:`n_frames`.
        occupancy : bool
            Voxelize the body into the true occupancy volume (a few ms at 64^3 with 2^3 samples).
        cameras : range, optional
            Camera indices into the rig; all by default.
        """
        if not 0 <= i < self.n_frames:
            raise ParameterError(f"frame {i} is outside this {self.n_frames}-frame take")
        faces = self.posed.body.faces
        t = i / self.fps
        light = self.lighting.at(t)
        v = self.posed.vertices(i)
        j3 = self.posed.joints26[i]
        cams = range(len(self.rig)) if cameras is None else cameras
        others: tuple[PersonTruth, ...] = ()
        if self.others:
            images, masks, seen, others = self._people_views(i, v, light, cams)
        else:
            images, masks, seen = self._views(i, v, light, cams)
        uvs, depths, vis = zip(*seen, strict=True) if seen else ((), (), ())
        grid = self.config.grid.grid_at(j3[0])
        lo = grid.origin - grid.voxel_size / 2
        hi = lo + grid.voxel_size * np.array(grid.shape[::-1])
        clipped = bool((v < lo).any() or (v > hi).any())
        occ = occupancy_of(v, faces, grid, supersample=int(self.config.supersample)) if occupancy else None
        return SynthFrame(index=i, time_s=t, images=tuple(images), masks=tuple(masks),
                          joints2d=np.array(uvs).reshape(len(uvs), N_JOINTS, 2),
                          depth=np.array(depths).reshape(len(uvs), N_JOINTS),
                          visible=np.array(vis, dtype=bool).reshape(len(vis), N_JOINTS),
                          joints3d=j3, occupancy=occ, grid=grid, clipped=clipped, lighting=light, others=others)

    def _finish(self, i: int, c: int, image: np.ndarray) -> np.ndarray:
        """Optics blur and sensor noise of camera ``c``'s frame ``i``."""
        rng = stream(self.config.seed, "frame_noise", i, c)
        return add_sensor_noise(optics_blur(image), self.noise_sigma[c], rng, shot=self.noise_shot[c])

    def _views(self, i: int, v: np.ndarray, light: Lighting, cams: range) -> tuple[list, list, list]:
        """The subject alone: images, silhouettes and (uv, depth, visible) per camera."""
        st = self._static()
        body = self.posed.body
        faces = body.faces
        normals = vertex_normals(v, faces)
        shadow = floor_shadow(v, faces, light)
        j3 = self.posed.joints26[i]
        images, masks, seen = [], [], []
        for c in cams:
            cam = self.rig.cameras[c]
            fr = rasterize(cam, v, faces)
            albedo = self.appearance.pixel_albedo(fr, st["regions"], body.vertices)
            img, mask = compose(self.room_plates[c], fr, shade(fr, normals, albedo, light),
                                shadow_factor(shadow, st["floor_maps"][c]), plate_gain=light.exposure)
            images.append(self._finish(i, c, img))
            masks.append(mask)
            seen.append(joint_visibility(cam, fr, j3, vertex_bones=st["vertex_bones"], adjacency=st["adjacency"]))
        return images, masks, seen

    def _person_static(self, k: int) -> dict[str, Any]:
        """:meth:`_static`'s per-body items of person ``k`` (0: the subject)."""
        if k == 0:
            return self._static()
        key = f"person{k}"
        if key not in self._cache:
            other = self.others[k - 1]
            body = other.posed.body
            self._cache[key] = {
                "regions": other.appearance.clothing_regions(body.regions, REGION_NAMES, vertices=body.vertices),
                "vertex_bones": body.weights.argmax(axis=1),
                "adjacency": joint_adjacency(body.bone_names, body.parents)}
        return self._cache[key]

    def _people_views(self, i: int, v: np.ndarray, light: Lighting, cams: range
                      ) -> tuple[list, list, list, tuple[PersonTruth, ...]]:
        """Every person in one z-buffer: images, the subject's silhouettes and (uv, depth, visible)
        per camera, and the other people's ground truth."""
        posed = [self.posed] + [o.posed for o in self.others]
        looks = [self.appearance] + [o.appearance for o in self.others]
        statics = [self._person_static(k) for k in range(len(posed))]
        verts = [v] + [p.vertices(i) for p in posed[1:]]
        faces = [p.body.faces for p in posed]
        starts = np.cumsum([0] + [len(x) for x in verts])
        normals = np.concatenate([vertex_normals(x, f) for x, f in zip(verts, faces, strict=True)])
        all_faces = np.concatenate([f + s for f, s in zip(faces, starts, strict=False)])
        shadow = floor_shadow(np.concatenate(verts), all_faces, light)
        regions = np.concatenate([s["regions"] for s in statics])
        surface = np.concatenate([p.body.vertices for p in posed])
        bones = [s["vertex_bones"] for s in statics]
        images, per_person = [], [[] for _ in posed]
        for c in cams:
            cam = self.rig.cameras[c]
            fr, owner = people_fragments(cam, verts, faces)
            albedo = np.zeros((*fr.shape, 3), dtype=np.float32)
            for k, look in enumerate(looks):
                mine = owner == k
                albedo[mine] = look.pixel_albedo(fr, regions, surface)[mine]
            img, _ = compose(self.room_plates[c], fr, shade(fr, normals, albedo, light, albedo_per="pixel"),
                             shadow_factor(shadow, self._static()["floor_maps"][c]), plate_gain=light.exposure)
            images.append(self._finish(i, c, img))
            for k, st in enumerate(statics):
                adjacency = np.hstack([st["adjacency"], np.zeros((st["adjacency"].shape[0], 1), dtype=bool)])
                seen = joint_visibility(cam, fr, posed[k].joints26[i], adjacency=adjacency,
                                        vertex_bones=extended_bones(bones, k, st["adjacency"].shape[1]))
                per_person[k].append((rasterize(cam, verts[k], faces[k]).mask, seen))
        others = tuple(PersonTruth(joints3d=posed[k].joints26[i], masks=tuple(m for m, _ in per_person[k]),
                                   joints2d=np.array([s[0] for _, s in per_person[k]]).reshape(-1, N_JOINTS, 2),
                                   depth=np.array([s[1] for _, s in per_person[k]]).reshape(-1, N_JOINTS),
                                   visible=np.array([s[2] for _, s in per_person[k]], dtype=bool).reshape(-1, N_JOINTS))
                       for k in range(1, len(posed)))
        return images, [m for m, _ in per_person[0]], [s for _, s in per_person[0]], others

    def frames(self, start: int = 0, stop: int | None = None, *, occupancy: bool = True) -> Iterator[SynthFrame]:
        """Frames ``start:stop`` one at a time (never all in memory)."""
        for i in range(start, self.n_frames if stop is None else min(stop, self.n_frames)):
            yield self.frame(i, occupancy=occupancy)


# ------------------------------------------------------------------------------------ building
def _rig(config: SynthConfig) -> tuple[Rig, dict[str, Any]]:
    seed = config.seed if config.rig_seed is None else config.rig_seed
    rng = stream(seed, "rig")
    size = config.size or (640, 360)
    m = RING.fullmatch(config.rig)
    info: dict[str, Any] = {"kind": config.rig, "seed": int(seed)}
    if m:
        return totalcapture_rig(rng, size, n=int(m[1]), distortion=config.distortion), info
    if config.rig == "h36m4":
        return h36m_rig(rng, size, distortion=config.distortion), info

    path = Path(config.rig)
    if not path.exists():
        raise CalibrationError(f"{path}: no such calibration file; give rig=ring8, h36m4 or an existing "
                               "calibration.toml")
    rig = read_calibration(path)
    if config.size is not None:
        cams = []
        for cam in rig:
            sx, sy = config.size[0] / cam.width, config.size[1] / cam.height
            if abs(sx - sy) > 0.01 * max(sx, sy):
                raise ParameterError(f"{path}: camera {cam.name!r} is {cam.width}x{cam.height}; size="
                                     f"{config.size[0]}x{config.size[1]} changes its aspect ratio; give "
                                     "a size of the same aspect or none")
            cams.append(cam.scaled(sx, sy))
        rig = Rig(cameras=tuple(cams), source=rig.source)
    for cam in rig:
        if not (16 <= cam.width <= 8192 and 16 <= cam.height <= 8192):
            raise CalibrationError(f"{path}: camera {cam.name!r} is {cam.width}x{cam.height} px, outside the 16-8192 "
                                   "px a synthetic capture renders; give size=WIDTHxHEIGHT of the same aspect")
    if len(rig) < 2:
        raise CalibrationError(f"{path} has {len(rig)} camera; a capture needs 2 or more to be of use (the PVH, the "
                               "triangulation and the network all need 2 views)")
    info.update(file=str(path), sha256=_sha256(path) if path.is_file() else None)
    return rig, info


def _check_room(rig: Rig) -> None:
    for cam in rig:
        c = cam.center
        if not (abs(c[0]) < ROOM_HALF_M and abs(c[1]) < ROOM_HALF_M and 0 < c[2] < ROOM_HEIGHT_M):
            raise CalibrationError(
                f"{rig.source}: camera {cam.name!r} at ({c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}) m is outside "
                f"the synthetic room (|x|, |y| < {ROOM_HALF_M:g} m, 0 < z < {ROOM_HEIGHT_M:g} m, Z up); "
                "give a calibration in metres with the floor at z = 0 and the cameras inside that room"
            )


def _room_seed(config: SynthConfig) -> int:
    return int(stream(config.seed if config.room_seed is None else config.room_seed, "room").integers(2**31))


def _render_room(rig: Rig, room_seed: int) -> tuple[np.ndarray, ...]:
    return tuple(room_plate(cam, room_seed) for cam in rig)


def room_plate(camera: Any, seed: int, *, step: int = 8) -> np.ndarray:
    """(H, W, 3) uint8 view of the textured room (:func:`~semvol_cli.synth.analytic.textured_background`).

    With lens distortion, the room is rendered for the same camera without distortion, on a
    canvas large enough for the distorted field of view, and resampled (bilinearly) through the
    distortion; the undistortion is solved exactly every ``step`` pixels and interpolated
    between (error far below 0.1 px).  That is 4 times faster than undistorting every pixel's ray
    and looks the same, up to the slight smoothing of one bilinear resampling.
    """
    import cv2

    if not camera.has_distortion or camera.fisheye:
        return textured_background(camera, seed, supersample=1)
    w, h = camera.size
    gu = np.arange(0, w - 1 + step, step, dtype=np.float64)
    gv = np.arange(0, h - 1 + step, step, dtype=np.float64)
    uu, vv = np.meshgrid(gu, gv)
    xy = camera.undistort_pixels(np.stack([uu, vv], axis=-1))
    k = camera.matrix
    coarse = np.stack([k[0, 0] * xy[..., 0] + k[0, 1] * xy[..., 1] + k[0, 2],
                       k[1, 1] * xy[..., 1] + k[1, 2]]).astype(np.float32)  # pinhole pixel per coarse node
    if not np.isfinite(coarse).all():
        return textured_background(camera, seed, supersample=1)
    x, y = np.meshgrid(np.arange(w, dtype=np.float32) / step, np.arange(h, dtype=np.float32) / step)
    mx, my = (cv2.remap(c, x, y, cv2.INTER_LINEAR) for c in coarse)
    ox, oy = np.floor(coarse[0].min()) - 2, np.floor(coarse[1].min()) - 2
    cw, ch = int(np.ceil(coarse[0].max() - ox)) + 3, int(np.ceil(coarse[1].max() - oy)) + 3
    if cw * ch > 4 * w * h:  # a very strong lens: render its rays directly
        return textured_background(camera, seed, supersample=1)
    kp = k.copy()
    kp[0, 2] -= ox
    kp[1, 2] -= oy
    pinhole = Camera(name=camera.name, size=(cw, ch), matrix=kp, rotation=camera.rotation,
                     translation=camera.translation)
    flat = textured_background(pinhole, seed, supersample=1)
    return cv2.remap(flat, mx - np.float32(ox), my - np.float32(oy), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def room_plates_for(config: SynthConfig) -> tuple[np.ndarray, ...]:
    """The unblurred room plates of ``config``'s rig and room (:attr:`SynthScene.room_plates`).

    Captures that share ``rig``, ``size``, ``distortion``, ``rig_seed`` and ``room_seed`` share
    them; rendering them is most of the set-up time of a capture (0.2 s per 640 x 360 camera).
    """
    rig, _ = _rig(config)
    _check_room(rig)
    return _render_room(rig, _room_seed(config))


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def build_scene(config: SynthConfig, *, clip: Any = None, room_plates: tuple[np.ndarray, ...] | None = None
                ) -> SynthScene:
    """Draw every choice of a take from ``config`` (motion, body, clothes, rig, room, lighting, noise).

    Parameters
    ----------
    config : SynthConfig
    clip : MotionClip, optional
        The motion already loaded at ``config.fps`` (otherwise read from ``config.motion``).
    room_plates : tuple of (H, W, 3) uint8 ndarray, optional
        :attr:`SynthScene.room_plates` of a scene with the same rig and room, when already
        rendered (the dataset builder reuses them).

    Raises
    ------
    MotionError
        If the BVH cannot be read.
    ParameterError
        If the frame selection is empty.
    CalibrationError
        If a calibration file does not fit the room.
    """
    seed = config.seed
    subject_seed = seed if config.subject_seed is None else config.subject_seed
    motion_path = Path(config.motion) if config.motion else DEFAULT_MOTION
    if clip is None:
        clip = load_motion(motion_path, scheme=config.scheme,
                           name_map=Path(config.name_map) if config.name_map else None, fps=config.fps)
    elif abs(float(clip.fps) - config.fps) > 1e-6:
        raise ParameterError(f"the clip plays at {clip.fps} fps but the config asks for {config.fps}")
    n_clip = int(clip.n_frames)
    count = config.frame_count(n_clip, source=str(motion_path))

    shape = dict(config.body_shape) if config.body_shape else random_shape(stream(subject_seed, "body"))
    body = BodyModel.default().shaped(**shape)
    posed_all = retarget(body, clip)
    posed = select_frames(posed_all, slice(config.start, config.start + count))
    rig, rig_info = _rig(config)
    _check_room(rig)
    place_rng = stream(seed, "placement")
    heading = float(place_rng.uniform(0.0, 2.0 * np.pi))
    target = rig.look_at_point()[:2]
    posed, centre, offset = place_take(posed, target, heading)

    appearance = random_appearance(stream(subject_seed, "appearance"), background_bgr=FLOOR_BGR)
    lighting = TakeLighting.draw(stream(seed, "lighting"), config.lighting_variation)
    room_seed = _room_seed(config)
    noise_rng = stream(seed, "noise")
    sigma = tuple(float(config.noise_sigma * noise_rng.uniform(0.6, 1.4)) for _ in rig)
    shot = tuple(float(noise_rng.uniform(0.0, 0.03)) if config.noise_sigma > 0 else 0.0 for _ in rig)
    if room_plates is None:
        room_plates = _render_room(rig, room_seed)
    elif len(room_plates) != len(rig) or any(
            p.shape != (c.height, c.width, 3) for p, c in zip(room_plates, rig, strict=True)):
        raise CaptureError("build_scene: the room plates given do not match the rig's cameras and sizes")
    src = clip.source
    record = {
        "generator": "semvol_cli.synth.scene", "version": 1, "seed": int(seed),
        "subject_seed": int(subject_seed), "config": config.to_dict(),
        "motion": {"file": Path(str(src.file)).name, "sha256": _sha256(src.file) if Path(str(src.file)).is_file()
                   else None, "scheme": src.scheme, "source_fps": float(src.source_fps),
                   "fps_reason": src.fps_reason, "dropped_tpose_frame": bool(src.dropped_tpose_frame),
                   "fps": config.fps, "clip_frames": n_clip, "start": int(config.start), "frames": int(count),
                   "leg_scale": float(posed.scale)},
        "placement": {"heading_deg": float(np.degrees(heading)), "hips_path_centre_m": centre.tolist(),
                      "offset_m": offset.tolist(), "target_m": target.tolist()},
        "body": shape,
        "appearance": appearance.to_dict(),
        "lighting": lighting.to_dict(),
        "rig": rig_info,
        "room": {"seed": room_seed, "plate_supersample": 1, "optics_blur_px": OPTICS_BLUR_PX},
        "noise": {"sigma": list(sigma), "shot": list(shot), "jpeg_quality": config.jpeg_quality},
        "occupancy": {"grid_size_m": config.grid.size_m, "resolution": config.grid.resolution,
                      "supersample": int(config.supersample), "centre": "Hips joint, lattice-snapped"},
        "visibility": {"tolerance_m": VISIBILITY_TOLERANCE_M,
                       "rule": "in the image and in front, and the z-buffer surface at the joint's pixel is "
                               "absent, within the tolerance in front of it, or of the joint's own bones"},
    }
    others: tuple[OtherPerson, ...] = ()
    if config.people > 1:
        others = (second_person(clip, subject=posed, subject_seed=subject_seed, start=int(config.start), count=count,
                                fps=config.fps, heading=heading, target_xy=target, background_bgr=FLOOR_BGR),)
        record["people"] = others[0].record
    log.info("scene: %s, %d frames at %g fps, %d cameras, body %.2f m, seed %d",
             motion_path.name, count, config.fps, len(rig), body.height, seed)
    return SynthScene(config=config, rig=rig, posed=posed, appearance=appearance, lighting=lighting,
                      room_plates=tuple(room_plates), room_seed=room_seed, noise_sigma=sigma,
                      noise_shot=shot, record=record, others=others)
