"""Random camera rigs for training without rendering (pure numpy, no I/O).

A real capture can be a TotalCapture-like ring, a half ring (an arc) on one side of a stage, the
four corners of a room (Human3.6M), or whatever positions a crew found on the day. Training on
one ring teaches the network that ring; :func:`random_rig` draws a new layout for every sample
from :class:`RigRanges`:

* **layout**: ``ring`` (evenly spaced all round, a random phase), ``arc`` (spread over 90-200
  degrees), ``corners`` (4 cameras near the corners of a rectangular room) or ``irregular``
  (random azimuths with a minimum gap), each camera's azimuth and radius jittered;
* **radius** 2.5-7 m from the stage centre, **height** 0.5-3 m, a small random look-at point
  around the performer's chest;
* **horizontal field of view** 40-95 degrees, **image sizes** landscape or portrait between
  320 and 1920 pixels wide or tall.

Cameras are named ``cam_01`` ... in ring order (increasing azimuth), so that
:meth:`~semvol_cli.geometry.rig.Rig.neighbours` picks adjacent cameras as on a real ring.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semvol_cli.errors import ParameterError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.rig import Rig
from semvol_cli.synth.rigs import focal_from_fov, look_at_rotation, random_distortion

__all__ = ["IMAGE_SIZES", "LAYOUTS", "RigRanges", "random_rig"]

#: the layouts :func:`random_rig` draws from
LAYOUTS = ("ring", "arc", "corners", "irregular")

#: landscape image sizes (width, height); portrait ones are these turned
IMAGE_SIZES = ((320, 240), (640, 360), (640, 480), (960, 540), (1280, 720), (1920, 1080), (1440, 1080))


@dataclass(frozen=True, kw_only=True)
class RigRanges:
    """What :func:`random_rig` varies, and how far.

    Parameters
    ----------
    cameras : (int, int)
        Fewest and most cameras of a rig (2-12).
    radius_m : (float, float)
        Horizontal distance of a camera from the stage centre, metres.
    height_m : (float, float)
        Camera height above the floor, metres.
    fov_deg : (float, float)
        Horizontal field of view, degrees.
    portrait : float
        Probability that a rig's cameras are portrait (taller than wide).
    layouts : tuple of str
        Layouts to draw from (:data:`LAYOUTS`), equally likely.
    distortion : float
        Probability that a rig's cameras have mild lens distortion.
    """

    cameras: tuple[int, int] = (2, 12)
    radius_m: tuple[float, float] = (2.5, 7.0)
    height_m: tuple[float, float] = (0.5, 3.0)
    fov_deg: tuple[float, float] = (40.0, 95.0)
    portrait: float = 0.2
    layouts: tuple[str, ...] = LAYOUTS
    distortion: float = 0.3

    def __post_init__(self) -> None:
        lo, hi = self.cameras
        if not 2 <= lo <= hi <= 12:
            raise ParameterError(f"rig ranges: cameras {self.cameras} must be within 2-12, low <= high")
        for name, (a, b), limit in (("radius_m", self.radius_m, (1.0, 20.0)), ("height_m", self.height_m, (0.2, 6.0)),
                                    ("fov_deg", self.fov_deg, (10.0, 150.0))):
            if not limit[0] <= a <= b <= limit[1]:
                raise ParameterError(f"rig ranges: {name} {(a, b)} must be within {limit}, low <= high")
        bad = [k for k in self.layouts if k not in LAYOUTS]
        if bad or not self.layouts:
            raise ParameterError(f"rig ranges: unknown layout(s) {bad}; choose from {', '.join(LAYOUTS)}")


def _azimuths(layout: str, n: int, rng: np.random.Generator) -> np.ndarray:
    phase = rng.uniform(0, 2 * np.pi)
    if layout == "ring":
        az = phase + 2 * np.pi * np.arange(n) / n + rng.normal(0, np.deg2rad(4), n)
    elif layout == "arc":
        span = np.deg2rad(rng.uniform(90, 200))
        az = phase + np.linspace(0, span, n) + rng.normal(0, np.deg2rad(3), n)
    elif layout == "corners":
        base = np.array([45.0, 135.0, 225.0, 315.0])
        az = phase + np.deg2rad(np.resize(base, n) + rng.normal(0, 8, n) + 20 * (np.arange(n) // 4))
    else:  # irregular: random azimuths at least 360 / (3 n) degrees apart
        gap = 2 * np.pi / (3 * n)
        az = np.sort(rng.uniform(0, 2 * np.pi, n))
        for _ in range(20):
            d = np.diff(np.concatenate([az, az[:1] + 2 * np.pi]))
            if d.min() >= gap:
                break
            az = np.sort(rng.uniform(0, 2 * np.pi, n))
        az = az + phase
    return np.mod(az, 2 * np.pi)


def random_rig(rng: np.random.Generator, ranges: RigRanges | None = None, *, n_cameras: int | None = None,
               target: np.ndarray | None = None) -> tuple[Rig, str]:
    """A random calibrated rig around a stage centred on ``target``'s vertical axis.

    Parameters
    ----------
    rng : numpy.random.Generator
    ranges : RigRanges, optional
        What to vary (the defaults of :class:`RigRanges`).
    n_cameras : int, optional
        Number of cameras (by default drawn from ``ranges.cameras``).
    target : (3,) array_like, optional
        The point the cameras look at on average, metres (default ``(0, 0, 1)``).

    Returns
    -------
    rig : Rig
        Cameras named ``cam_01`` ... in increasing azimuth (ring order).
    layout : str
        The layout drawn (:data:`LAYOUTS`).
    """
    r = ranges or RigRanges()
    n = int(n_cameras if n_cameras is not None else rng.integers(r.cameras[0], r.cameras[1] + 1))
    if n < 1:
        raise ParameterError(f"random rig: {n} cameras; give at least 1")
    layout = str(rng.choice(r.layouts))
    if layout == "corners" and n > 8:
        layout = "ring"
    centre = np.array([0.0, 0.0, 1.0]) if target is None else np.asarray(target, dtype=np.float64).reshape(3)
    az = np.sort(_azimuths(layout, n, rng))
    base_radius = rng.uniform(*r.radius_m)
    radius = np.clip(base_radius * rng.uniform(0.85, 1.15, n), *r.radius_m)
    if layout == "corners":  # a rectangular room: the corners' distances differ with the aspect
        aspect = rng.uniform(0.7, 1.0)
        radius = np.clip(radius * np.where(np.cos(2 * az) > 0, 1.0, aspect), *r.radius_m)
    base_height = rng.uniform(*r.height_m)
    height = np.clip(base_height + rng.normal(0, 0.3, n), *r.height_m)
    portrait = rng.random() < r.portrait
    w, h = IMAGE_SIZES[int(rng.integers(len(IMAGE_SIZES)))]
    size = (h, w) if portrait else (w, h)
    fov = rng.uniform(*r.fov_deg)
    distort = rng.random() < r.distortion
    cams = []
    for i in range(n):
        c = centre[:2] + radius[i] * np.array([np.cos(az[i]), np.sin(az[i])])
        centre_i = np.array([c[0], c[1], height[i]])
        look = centre + rng.normal(0, 0.15, 3) * np.array([1.0, 1.0, 1.0])
        look[2] = np.clip(look[2], 0.7, 1.2)
        fov_i = float(np.clip(fov * rng.uniform(0.93, 1.07), *r.fov_deg))
        # the field of view is the long side's; a crew frames the whole performer (2.5 m of
        # stage height on the short side at this distance), so a narrow lens is widened to that
        f = min(focal_from_fov(max(size), fov_i), min(size) / 2.5 * float(np.linalg.norm(centre_i - look)))
        cx = (size[0] - 1) / 2 + rng.uniform(-0.01, 0.01) * size[0]
        cy = (size[1] - 1) / 2 + rng.uniform(-0.01, 0.01) * size[1]
        k = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
        rot = look_at_rotation(centre_i, look)
        dist = random_distortion(rng) if distort else np.zeros(5)
        cams.append(Camera(name=f"cam_{i + 1:02d}", size=size, matrix=k, distortions=dist, rotation=rot,
                           translation=-rot @ centre_i))
    return Rig(cameras=tuple(cams), source=f"random {layout} rig"), layout
