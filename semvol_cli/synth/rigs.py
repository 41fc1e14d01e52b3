"""Synthetic camera rigs (pure numpy, no I/O).

World frame as in CONTRACT §2: metres, right-handed, Z up, floor at z = 0.  Cameras follow
:class:`~semvol_cli.geometry.camera.Camera`: ``x_cam = R x_world + t``, the camera looks along its
+z axis, image x to the right and image y down.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from semvol_cli.errors import ConfigError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.rig import Rig

__all__ = ["look_at_rotation", "ring_rig", "default_focal_px"]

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
    ConfigError
        If the camera would look straight up or down (no level orientation exists).
    """
    c = np.asarray(center, dtype=np.float64).reshape(3)
    forward = np.asarray(target, dtype=np.float64).reshape(3) - c
    norm = np.linalg.norm(forward)
    if norm < 1e-9:
        raise ConfigError("look_at: the camera centre and its target coincide; move the target")
    forward /= norm
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-6:
        raise ConfigError("look_at: a camera looking straight up or down has no level orientation")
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
    ConfigError
        If ``n``, ``radius``, ``size`` or ``focal_px`` are out of range.
    """
    if n < 1:
        raise ConfigError(f"ring_rig: n must be at least 1, got {n}")
    if radius <= 0:
        raise ConfigError(f"ring_rig: radius must be positive metres, got {radius}")
    width, image_height = (int(size[0]), int(size[1]))
    if width <= 0 or image_height <= 0:
        raise ConfigError(f"ring_rig: size must be two positive integers, got {size}")
    target = np.asarray(look_at, dtype=np.float64).reshape(3)
    if np.isscalar(height):
        heights = np.full(n, float(height))
    else:
        low, high = (float(height[0]), float(height[1]))
        heights = low + (high - low) * (np.arange(n) % 3) / 2.0
    f = default_focal_px(image_height, radius) if focal_px is None else float(focal_px)
    if f <= 0:
        raise ConfigError(f"ring_rig: focal_px must be positive, got {focal_px}")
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
