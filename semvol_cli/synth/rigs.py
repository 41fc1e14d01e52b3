"""Synthetic camera rigs (pure numpy, no I/O).

World frame as in CONTRACT §2: metres, right-handed, Z up, floor at z = 0.  Cameras follow
:class:`~semvol_cli.geometry.camera.Camera`: ``x_cam = R x_world + t``, the camera looks along its
+z axis, image x to the right and image y down.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from semvol_cli.errors import ParameterError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.rig import Rig

__all__ = [
    "RIG_KINDS",
    "default_focal_px",
    "focal_from_fov",
    "h36m_rig",
    "look_at_rotation",
    "random_distortion",
    "ring_rig",
    "totalcapture_rig",
]

#: the built-in studio layouts of :func:`totalcapture_rig` and :func:`h36m_rig`
RIG_KINDS = ("ring8", "h36m4")

#: height of the person that :func:`default_focal_px` frames, in metres
_FRAMED_HEIGHT_M = 1.8
#: fraction of the image height that person fills at the ring radius
_FRAMED_FRACTION = 0.65


def look_at_rotation(center: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World-to-camera rotation of a level camera at ``center`` looking at ``target``.

    Parameters
    ----------
    center : (3,) array_like
        Camera centre in world metres.
    target : (3,) array_like
        World point that lands on the principal point.

    Returns
    -------
    (3, 3) ndarray
        Rows are the camera x (right), y (down) and z (forward) axes in world coordinates; the
        image x axis is horizontal (no roll) and image y points downwards in the world.

    Raises
    ------
    ParameterError
        If the camera would look straight up or down (no level orientation exists).
    """
    c = np.asarray(center, dtype=np.float64).reshape(3)
    forward = np.asarray(target, dtype=np.float64).reshape(3) - c
    norm = np.linalg.norm(forward)
    if norm < 1e-9:
        raise ParameterError("look_at: the camera centre and its target coincide; move the target")
    forward /= norm
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-6:
        raise ParameterError("look_at: a camera looking straight up or down has no level orientation")
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward])


def default_focal_px(image_height: int, radius: float) -> float:
    """Focal length in pixels at which a 1.8 m person at ``radius`` fills 65 % of the image height.

    Parameters
    ----------
    image_height : int
        Image height in pixels.
    radius : float
        Distance from the camera to the person in metres.

    Returns
    -------
    float
    """
    return _FRAMED_FRACTION * image_height * radius / _FRAMED_HEIGHT_M


def ring_rig(
    n: int = 8,
    *,
    radius: float = 4.0,
    height: float | tuple[float, float] = (1.5, 2.5),
    look_at: Sequence[float] = (0.0, 0.0, 1.0),
    size: tuple[int, int] = (320, 180),
    focal_px: float | None = None,
    distortion: Sequence[float] | None = None,
    azimuth_offset_deg: float = 0.0,
) -> Rig:
    """A TotalCapture-like ring of cameras around the origin, all looking in.

    Camera ``cam_01`` sits on the +x axis (plus ``azimuth_offset_deg``); the others follow
    counter-clockwise seen from above, evenly spaced in azimuth.

    Parameters
    ----------
    n : int
        Number of cameras (at least 1).
    radius : float
        Horizontal distance of every camera centre from the vertical axis through ``look_at``, in
        metres.
    height : float or (float, float)
        Camera height above the floor in metres: one value for all cameras, or ``(low, high)`` to
        cycle through low, middle and high heights around the ring.
    look_at : (3,) sequence of float
        World point on every optical axis (it lands on the principal point), in metres.
    size : (int, int)
        Image width and height in pixels (landscape when width > height).
    focal_px : float, optional
        Focal length ``fx = fy`` in pixels; by default :func:`default_focal_px`, at which a 1.8 m
        person at ``radius`` fills about 65 % of the image height.
    distortion : sequence of float, optional
        OpenCV ``k1, k2, p1, p2[, k3]`` shared by every camera; none by default.
    azimuth_offset_deg : float
        Azimuth of ``cam_01`` about the vertical axis, in degrees from +x.

    Returns
    -------
    Rig
        Cameras ``cam_01``, ``cam_02``, ... with proper rotations (orthonormal, det +1).

    Raises
    ------
    ParameterError
        If ``n``, ``radius``, ``size`` or ``focal_px`` are out of range.
    """
    if n < 1:
        raise ParameterError(f"ring_rig: n must be at least 1, got {n}")
    if radius <= 0:
        raise ParameterError(f"ring_rig: radius must be positive metres, got {radius}")
    width, image_height = (int(size[0]), int(size[1]))
    if width <= 0 or image_height <= 0:
        raise ParameterError(f"ring_rig: size must be two positive integers, got {size}")
    target = np.asarray(look_at, dtype=np.float64).reshape(3)
    if np.isscalar(height):
        heights = np.full(n, float(height))
    else:
        low, high = (float(height[0]), float(height[1]))
        heights = low + (high - low) * (np.arange(n) % 3) / 2.0
    f = default_focal_px(image_height, radius) if focal_px is None else float(focal_px)
    if f <= 0:
        raise ParameterError(f"ring_rig: focal_px must be positive, got {focal_px}")
    k = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (image_height - 1) / 2.0], [0.0, 0.0, 1.0]])
    dist = np.zeros(5) if distortion is None else np.asarray(distortion, dtype=np.float64)
    cameras = []
    for i in range(n):
        az = np.deg2rad(azimuth_offset_deg) + 2.0 * np.pi * i / n
        center = np.array(
            [target[0] + radius * np.cos(az), target[1] + radius * np.sin(az), heights[i]]
        )
        r = look_at_rotation(center, target)
        cameras.append(
            Camera(
                name=f"cam_{i + 1:02d}",
                size=(width, image_height),
                matrix=k,
                distortions=dist,
                rotation=r,
                translation=-r @ center,
            )
        )
    return Rig(cameras=tuple(cameras), source="<ring_rig>")


# ------------------------------------------------------------------------------------ studios
def focal_from_fov(width: int, fov_deg: float) -> float:
    """Focal length in pixels of a pinhole camera ``width`` pixels wide with horizontal FOV ``fov_deg``.

    ``f = (width / 2) / tan(fov / 2)``; e.g. 502 px for 65 degrees at 640 px.
    """
    if not 1.0 <= fov_deg <= 170.0:
        raise ParameterError(f"horizontal field of view {fov_deg} deg is outside 1-170 deg")
    return 0.5 * width / np.tan(np.deg2rad(fov_deg) / 2.0)


def random_distortion(rng: np.random.Generator) -> np.ndarray:
    """Mild radial-tangential lens distortion of a studio camera (OpenCV ``k1, k2, p1, p2, k3``).

    ``k1`` in [-0.15, -0.03] (barrel: up to about 7 % at the corners of a 65-degree lens),
    ``k2`` in ``[k1**2 / 2, k1**2 / 2 + 0.03]``, ``p1, p2`` in +-0.001, ``k3 = 0``.  With
    ``k2 > 0.45 k1**2`` the radial map ``r (1 + k1 r^2 + k2 r^4)`` increases for every ``r``, so a
    point far outside the field of view never folds back into the image (which would make the
    rasterizer draw phantom triangles).
    """
    k1 = rng.uniform(-0.15, -0.03)
    k2 = 0.5 * k1 * k1 + rng.uniform(0.0, 0.03)
    return np.array([k1, k2, rng.uniform(-1e-3, 1e-3), rng.uniform(-1e-3, 1e-3), 0.0])


def _rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is not None and (not isinstance(rng, (int, np.integer)) or rng < 0):
        raise ParameterError(f"rig seed must be a non-negative integer or a numpy Generator, got {rng!r}")
    return np.random.default_rng(rng)


def _size(size: Sequence[int], where: str) -> tuple[int, int]:
    try:
        w, h = (int(size[0]), int(size[1]))
    except (TypeError, ValueError, IndexError):
        raise ParameterError(f"{where}: size must be (width, height) in pixels, got {size!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise ParameterError(f"{where}: size {w}x{h} is outside 16-8192 pixels per side")
    return w, h


def _studio_camera(name: str, center: np.ndarray, target: np.ndarray, size: tuple[int, int],
                   fov_deg: float, rng: np.random.Generator, distortion: Any) -> Camera:
    w, h = size
    f = focal_from_fov(w, fov_deg)
    aspect = 1.0 + rng.uniform(-2e-3, 2e-3)  # pixels are nearly, not exactly, square
    cx = (w - 1) / 2.0 + rng.uniform(-0.01, 0.01) * w
    cy = (h - 1) / 2.0 + rng.uniform(-0.01, 0.01) * h
    k = np.array([[f, 0.0, cx], [0.0, f * aspect, cy], [0.0, 0.0, 1.0]])
    if distortion is True:
        dist = random_distortion(rng)
    elif distortion is False or distortion is None:
        dist = np.zeros(5)
    else:
        dist = np.asarray(distortion, dtype=np.float64).reshape(-1)
    r = look_at_rotation(center, target)
    return Camera(name=name, size=size, matrix=k, distortions=dist, rotation=r,
                  translation=-r @ center)


def totalcapture_rig(
    rng: np.random.Generator | int | None = 0,
    size: Sequence[int] = (640, 360),
    *,
    n: int = 8,
    distortion: bool | Sequence[float] = True,
    radius: tuple[float, float] = (3.0, 5.0),
    height: tuple[float, float] = (1.5, 2.5),
    fov_deg: tuple[float, float] = (60.0, 70.0),
    look_at: Sequence[float] = (0.0, 0.0, 1.0),
) -> Rig:
    """A TotalCapture-like studio: ``n`` cameras on a rough ring, all looking in.

    TotalCapture (Trumble et al. 2017) has 8 HD cameras around a 4 x 6 m capture area, about
    2 m up.  Here camera ``i`` sits at azimuth ``360 i / n`` degrees from +x plus a random offset
    of the whole ring and +-8 degrees of jitter, at a horizontal distance drawn in ``radius`` from
    the vertical axis through ``look_at``, at a height drawn in ``height``; it looks at
    ``look_at`` moved by up to 0.15 m horizontally and 0.1 m vertically.  The focal length gives
    a horizontal field of view drawn in ``fov_deg`` (60-70 degrees: ``f`` = 457-554 px at
    640 px), pixels are square to 0.2 %, and the principal point is within 1 % of the image
    centre.  With ``distortion=True`` each camera draws its own mild lens distortion
    (:func:`random_distortion`).

    Parameters
    ----------
    rng : numpy.random.Generator or int or None
        The only source of randomness (a seed is turned into a generator); the same seed gives the
        same rig.
    size : (int, int)
        Image width and height in pixels.
    n : int
        Number of cameras.
    distortion : bool or sequence of float
        True: random mild distortion per camera; False: none; a sequence: these OpenCV
        coefficients for every camera.
    radius, height, fov_deg : (float, float)
        Ranges of the horizontal distance (m), height above the floor (m) and horizontal field of
        view (degrees).
    look_at : (3,) sequence of float
        Centre of the capture area in world metres (Z up).

    Returns
    -------
    Rig
        Cameras ``cam_01`` ... counter-clockwise seen from above.
    """
    g = _rng(rng)
    if not 1 <= n <= 64:
        raise ParameterError(f"totalcapture_rig: n must lie in 1-64 cameras, got {n}")
    if not 0 < radius[0] <= radius[1] or not 0 < height[0] <= height[1]:
        raise ParameterError(f"totalcapture_rig: radius {radius} and height {height} must be positive ranges")
    wh = _size(size, "totalcapture_rig")
    centre = np.asarray(look_at, dtype=np.float64).reshape(3)
    offset = g.uniform(0.0, 2.0 * np.pi)
    cameras = []
    for i in range(n):
        az = offset + 2.0 * np.pi * i / n + np.deg2rad(g.uniform(-8.0, 8.0))
        rad, z = g.uniform(*radius), g.uniform(*height)
        center = np.array([centre[0] + rad * np.cos(az), centre[1] + rad * np.sin(az), z])
        target = centre + np.array([g.uniform(-0.15, 0.15), g.uniform(-0.15, 0.15),
                                    g.uniform(-0.1, 0.1)])
        cameras.append(_studio_camera(f"cam_{i + 1:02d}", center, target, wh,
                                      g.uniform(*fov_deg), g, distortion))
    return Rig(cameras=tuple(cameras), source="<totalcapture_rig>")


def h36m_rig(
    rng: np.random.Generator | int | None = 0,
    size: Sequence[int] = (640, 360),
    *,
    distortion: bool | Sequence[float] = True,
    room_m: float = 6.0,
    height: tuple[float, float] = (1.5, 1.8),
    fov_deg: tuple[float, float] = (50.0, 58.0),
    look_at: Sequence[float] = (0.0, 0.0, 1.0),
) -> Rig:
    """A Human3.6M-like studio: 4 cameras in the corners of a square room, looking at its centre.

    Human3.6M (Ionescu et al. 2014) has 4 cameras near the corners of a room of about 6 x 6 m,
    1.5-1.8 m up, with narrower lenses than TotalCapture (about 50 degrees horizontally at its
    1000 px width).  Here camera ``i`` sits in corner ``i`` (counter-clockwise from +x +y), 0.2-0.4
    m in from both walls of a ``room_m`` square centred on ``look_at``, at a height drawn in
    ``height``, looking at ``look_at`` moved by up to 0.15 m; field of view in ``fov_deg``;
    distortion, aspect and principal point as in :func:`totalcapture_rig`.

    Parameters
    ----------
    rng : numpy.random.Generator or int or None
        Source of randomness (or its seed).
    size : (int, int)
        Image width and height in pixels.
    distortion : bool or sequence of float
        As for :func:`totalcapture_rig`.
    room_m : float
        Side of the square room in metres.
    height, fov_deg : (float, float)
        Ranges of the camera height (m) and horizontal field of view (degrees).
    look_at : (3,) sequence of float
        Centre of the room at the height the cameras aim at, world metres.

    Returns
    -------
    Rig
        Cameras ``cam_01`` ... ``cam_04``.
    """
    g = _rng(rng)
    if not 2.0 <= room_m <= 13.0:
        raise ParameterError(f"h36m_rig: room_m {room_m} m is outside 2-13 m")
    wh = _size(size, "h36m_rig")
    centre = np.asarray(look_at, dtype=np.float64).reshape(3)
    cameras = []
    for i, (sx, sy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        inset = g.uniform(0.2, 0.4, 2)
        center = np.array([centre[0] + sx * (room_m / 2 - inset[0]),
                           centre[1] + sy * (room_m / 2 - inset[1]), g.uniform(*height)])
        target = centre + np.array([g.uniform(-0.15, 0.15), g.uniform(-0.15, 0.15), 0.0])
        cameras.append(_studio_camera(f"cam_{i + 1:02d}", center, target, wh,
                                      g.uniform(*fov_deg), g, distortion))
    return Rig(cameras=tuple(cameras), source="<h36m_rig>")
