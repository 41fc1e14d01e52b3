"""Pinhole cameras with OpenCV lens distortion (pure numpy, no I/O).

Conventions (CONTRACT §2): world frame in metres, right-handed, Z up; extrinsics map world to
camera, ``x_cam = R @ x_world + t``; the camera looks along its +z axis, image x to the right and
image y down; pixel (0, 0) is the centre of the top-left pixel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from semvol_cli.errors import CalibrationError, check_shape

__all__ = ["Camera", "held_camera", "rodrigues", "rodrigues_vector"]


def rodrigues(rvec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a Rodrigues (axis-angle) vector.

    Parameters
    ----------
    rvec : (3,) array_like
        Axis times angle in radians.

    Returns
    -------
    (3, 3) ndarray
    """
    r = np.asarray(rvec, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(r))
    if theta < 1e-12:
        return np.eye(3)
    k = r / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(theta) * kx + (1.0 - np.cos(theta)) * (kx @ kx)


def rodrigues_vector(rotation: np.ndarray) -> np.ndarray:
    """Rodrigues vector of a rotation matrix (inverse of :func:`rodrigues`).

    Parameters
    ----------
    rotation : (3, 3) array_like

    Returns
    -------
    (3,) ndarray
    """
    r = np.asarray(rotation, dtype=np.float64)
    check_shape("rotation", r, (3, 3))
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    cos = float(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))
    # atan2 of (sin, cos) is well conditioned at 0 and 180 degrees, unlike arccos
    theta = float(np.arctan2(np.linalg.norm(w) / 2.0, cos))
    if theta < 1e-7:
        return w / 2.0  # sin(theta) k ~ theta k
    if np.pi - theta < 1e-3:
        # near 180 degrees sin(theta) vanishes: the axis from the symmetric part
        # (R + R^T) / 2 - cos(theta) I = (1 - cos(theta)) k k^T, its sign from the antisymmetric one
        m = (r + r.T) / 2.0 - cos * np.eye(3)
        axis = m[np.argmax(np.diag(m))]
        axis = axis / np.linalg.norm(axis)
        if axis @ w < 0:
            axis = -axis
        return axis * theta
    return w / np.linalg.norm(w) * theta


@dataclass(frozen=True, kw_only=True, eq=False)
class Camera:
    """One calibrated camera.

    Parameters
    ----------
    name : str
        Identifies the camera; frames are found under this name.
    size : (int, int)
        Image width and height in pixels.
    matrix : (3, 3) ndarray
        Intrinsic matrix K in pixels.
    distortions : (5,) ndarray
        OpenCV ``k1, k2, p1, p2, k3`` (pinhole) or ``k1, k2, k3, k4, 0`` (fisheye).
    rotation : (3, 3) ndarray
        World-to-camera rotation R.
    translation : (3,) ndarray
        World-to-camera translation t in metres.
    fisheye : bool
        OpenCV's equidistant fisheye model instead of the pinhole model.
    """

    name: str
    size: tuple[int, int]
    matrix: np.ndarray
    distortions: np.ndarray = field(default_factory=lambda: np.zeros(5))
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    fisheye: bool = False

    def __post_init__(self) -> None:
        k = np.asarray(self.matrix, dtype=np.float64)
        d = np.asarray(self.distortions, dtype=np.float64).reshape(-1)
        r = np.asarray(self.rotation, dtype=np.float64)
        t = np.asarray(self.translation, dtype=np.float64).reshape(-1)
        where = f"camera {self.name!r}"
        if k.shape != (3, 3):
            raise CalibrationError(f"{where}: intrinsic matrix must be 3x3, got shape {k.shape}")
        if d.size > 5:
            raise CalibrationError(f"{where}: at most 5 distortion coefficients, got {d.size}")
        d = np.concatenate([d, np.zeros(5 - d.size)])
        if r.shape == (3,):
            r = rodrigues(r)
        if r.shape != (3, 3):
            raise CalibrationError(
                f"{where}: rotation must be a Rodrigues 3-vector or a 3x3 matrix"
            )
        if t.shape != (3,):
            raise CalibrationError(f"{where}: translation must have 3 values, got {t.size}")
        for label, arr in (("matrix", k), ("distortions", d), ("rotation", r), ("translation", t)):
            if not np.all(np.isfinite(arr)):
                raise CalibrationError(f"{where}: {label} contains NaN or infinite values")
        if len(self.size) != 2 or min(self.size) <= 0:
            raise CalibrationError(
                f"{where}: image size must be two positive integers, got {self.size}"
            )
        if k[0, 0] <= 0 or k[1, 1] <= 0 or abs(k[2, 2] - 1.0) > 1e-9 or np.any(k[2, :2] != 0):
            raise CalibrationError(
                f"{where}: intrinsic matrix is singular or not of the form "
                "[[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0"
            )
        if abs(np.linalg.det(r) - 1.0) > 1e-3 or np.abs(r @ r.T - np.eye(3)).max() > 1e-3:
            raise CalibrationError(
                f"{where}: rotation is not a proper rotation matrix (det {np.linalg.det(r):.4f})"
            )
        object.__setattr__(self, "matrix", k)
        object.__setattr__(self, "distortions", d)
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "size", (int(self.size[0]), int(self.size[1])))

    # ----------------------------------------------------------------- derived properties
    @property
    def width(self) -> int:
        return self.size[0]

    @property
    def height(self) -> int:
        return self.size[1]

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre (centre of projection) in world metres."""
        return -self.rotation.T @ self.translation

    @property
    def optical_axis(self) -> np.ndarray:
        """(3,) unit viewing direction in world coordinates."""
        return self.rotation[2].copy()

    @property
    def rvec(self) -> np.ndarray:
        """(3,) Rodrigues vector of :attr:`rotation`."""
        return rodrigues_vector(self.rotation)

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.distortions != 0))

    def projection_matrix(self) -> np.ndarray:
        """(3, 4) pinhole projection matrix ``K [R | t]`` (no distortion)."""
        return self.matrix @ np.hstack([self.rotation, self.translation[:, None]])

    def scaled(self, sx: float, sy: float | None = None) -> Camera:
        """The same camera for images resized by ``sx`` (and ``sy``) in pixels."""
        sy = sx if sy is None else sy
        k = self.matrix.copy()
        k[0] *= sx
        k[1] *= sy
        # pixel centres: x' + 0.5 = s (x + 0.5)
        k[0, 2] += 0.5 * sx - 0.5
        k[1, 2] += 0.5 * sy - 0.5
        size = (round(self.width * sx), round(self.height * sy))
        return Camera(name=self.name, size=size, matrix=k, distortions=self.distortions,
                      rotation=self.rotation, translation=self.translation, fisheye=self.fisheye)

    def renamed(self, name: str) -> Camera:
        return Camera(name=name, size=self.size, matrix=self.matrix, distortions=self.distortions,
                      rotation=self.rotation, translation=self.translation, fisheye=self.fisheye)

    # ----------------------------------------------------------------- projection
    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """Points in camera coordinates.

        Parameters
        ----------
        points : (..., 3) ndarray
            World points in metres.

        Returns
        -------
        (..., 3) ndarray
        """
        p = np.asarray(points, dtype=np.float64)
        if p.shape[-1:] != (3,):
            raise CalibrationError(f"points: expected shape (..., 3), got {p.shape}")
        return p @ self.rotation.T + self.translation

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Apply lens distortion to normalised image coordinates.

        Parameters
        ----------
        xy : (..., 2) ndarray
            Undistorted normalised coordinates ``(X/Z, Y/Z)``.

        Returns
        -------
        (..., 2) ndarray
            Distorted normalised coordinates.
        """
        xy = np.asarray(xy, dtype=np.float64)
        x, y = xy[..., 0], xy[..., 1]
        if self.fisheye:
            k1, k2, k3, k4 = self.distortions[:4]
            r = np.sqrt(x * x + y * y)
            theta = np.arctan(r)
            t2 = theta * theta
            theta_d = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
            scale = np.where(r > 1e-12, theta_d / np.maximum(r, 1e-12), 1.0)
            return np.stack([x * scale, y * scale], axis=-1)
        k1, k2, p1, p2, k3 = self.distortions
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def normalized_to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """Distort normalised coordinates and map them through K.

        Parameters
        ----------
        xy : (..., 2) ndarray
            Undistorted normalised coordinates.

        Returns
        -------
        (..., 2) ndarray
            Pixel coordinates.
        """
        d = self.distort(xy)
        k = self.matrix
        u = k[0, 0] * d[..., 0] + k[0, 1] * d[..., 1] + k[0, 2]
        v = k[1, 1] * d[..., 1] + k[1, 2]
        return np.stack([u, v], axis=-1)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points to pixels, with lens distortion.

        Parameters
        ----------
        points : (..., 3) ndarray
            World points in metres.

        Returns
        -------
        pixels : (..., 2) ndarray
            Pixel coordinates (x right, y down).
        depth : (...,) ndarray
            Depth along the optical axis in metres; points with depth <= 0 are behind the camera
            and their pixels are meaningless.
        """
        pc = self.world_to_camera(points)
        z = pc[..., 2]
        safe = np.where(np.abs(z) > 1e-12, z, 1e-12)
        xy = pc[..., :2] / safe[..., None]
        return self.normalized_to_pixels(xy), z

    def undistort_pixels(self, pixels: np.ndarray, iterations: int = 20) -> np.ndarray:
        """Undistorted normalised coordinates of pixels (inverse of :meth:`normalized_to_pixels`).

        Parameters
        ----------
        pixels : (..., 2) ndarray
            Pixel coordinates.
        iterations : int
            Largest number of (damped) Newton iterations of the distortion inversion; it stops
            early once every point has converged to ~1e-15.

        Returns
        -------
        (..., 2) ndarray
        """
        uv = np.asarray(pixels, dtype=np.float64)
        k = self.matrix
        yd = (uv[..., 1] - k[1, 2]) / k[1, 1]
        xd = (uv[..., 0] - k[0, 2] - k[0, 1] * yd) / k[0, 0]
        target = np.stack([xd, yd], axis=-1)
        if not self.has_distortion:
            return target
        # Newton's method with a central-difference Jacobian; a plain fixed-point iteration
        # converges only linearly (and not at all where the lens stretches by more than 2x).
        shape = target.shape
        target = target.reshape(-1, 2)
        xy = target.copy()
        res = self.distort(xy) - target
        err = np.linalg.norm(res, axis=-1)
        tol = 1e-15 * np.maximum(1.0, np.linalg.norm(target, axis=-1))
        active = np.flatnonzero(err > tol)  # NaN compares False: NaN pixels stay NaN
        h = 1e-6
        ex, ey = np.array([h, 0.0]), np.array([0.0, h])
        for _ in range(iterations):
            if active.size == 0:
                break
            p, r, e = xy[active], res[active], err[active]
            jx = (self.distort(p + ex) - self.distort(p - ex)) / (2 * h)
            jy = (self.distort(p + ey) - self.distort(p - ey)) / (2 * h)
            det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
            bad = ~(np.abs(det) > 1e-12)
            det = np.where(bad, 1.0, det)
            step = np.stack([(jy[:, 1] * r[:, 0] - jy[:, 0] * r[:, 1]) / det,
                             (jx[:, 0] * r[:, 1] - jx[:, 1] * r[:, 0]) / det], axis=-1)
            step[bad] = r[bad]
            cand = p - step
            cres = self.distort(cand) - target[active]
            cerr = np.linalg.norm(cres, axis=-1)
            for _ in range(8):  # backtrack where the full step does not reduce the residual
                worse = np.flatnonzero(~(cerr < e))
                if worse.size == 0:
                    break
                step[worse] *= 0.5
                cand[worse] = p[worse] - step[worse]
                cres[worse] = self.distort(cand[worse]) - target[active[worse]]
                cerr[worse] = np.linalg.norm(cres[worse], axis=-1)
            better = cerr < e
            idx = active[better]
            xy[idx], res[idx], err[idx] = cand[better], cres[better], cerr[better]
            active = idx[err[idx] > tol[idx]]
        return xy.reshape(shape)

    def pixel_rays(self, pixels: np.ndarray) -> np.ndarray:
        """Unit world directions of the rays through pixels.

        Parameters
        ----------
        pixels : (..., 2) ndarray

        Returns
        -------
        (..., 3) ndarray
        """
        xy = self.undistort_pixels(pixels)
        d = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
        d = d @ self.rotation  # R^T d, row-vector form
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def keypoint_rays(self, pixels: np.ndarray) -> np.ndarray:
        """:meth:`pixel_rays` of detections some of which are missing.

        Parameters
        ----------
        pixels : (..., 2) ndarray
            NaN rows for missing keypoints.

        Returns
        -------
        (..., 3) ndarray
            Unit world directions; NaN where the pixel is not finite.
        """
        px = np.asarray(pixels, dtype=np.float64)
        flat = px.reshape(-1, 2)
        out = np.full((flat.shape[0], 3), np.nan)
        ok = np.isfinite(flat).all(axis=1)
        if ok.any():
            out[ok] = self.pixel_rays(flat[ok])
        return out.reshape(px.shape[:-1] + (3,))

    def in_image(self, pixels: np.ndarray, depth: np.ndarray | None = None) -> np.ndarray:
        """Boolean mask of pixels inside the image (and in front of the camera)."""
        uv = np.asarray(pixels)
        ok = (uv[..., 0] >= -0.5) & (uv[..., 0] <= self.width - 0.5)
        ok &= (uv[..., 1] >= -0.5) & (uv[..., 1] <= self.height - 0.5)
        if depth is not None:
            ok &= depth > 0
        return ok


def held_camera(camera: Camera, size: tuple[int, int]) -> Camera:
    """``camera`` for its images resized to ``size`` ``(width, height)`` pixels (:meth:`Camera.scaled` by
    the ratio of each side, as OpenCV resizes them), or itself at its own size: the camera of a matte
    stored at a reduced resolution (``infer --matte-side``)."""
    w, h = int(size[0]), int(size[1])
    if (w, h) == tuple(camera.size):
        return camera
    return camera.scaled(w / camera.width, h / camera.height)
