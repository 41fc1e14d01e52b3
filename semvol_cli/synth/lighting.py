"""How a dressed body is lit and photographed: light, shading, floor shadows, sensor noise, JPEG.

Pure numpy plus cv2 (blur, remap, JPEG).  Colours are BGR floats in 0..255 as in OpenCV; world
frame as in CONTRACT §2 (metres, Z up, the floor at ``z = floor_z``, 0 by default).  How the body
is dressed (clothing, skin, hair) is :mod:`semvol_cli.synth.appearance`.

A frame is made in four steps: :func:`~semvol_cli.synth.raster.rasterize` the body; :func:`shade`
it (Lambert plus ambient, smooth vertex normals, albedo from
:meth:`~semvol_cli.synth.appearance.Appearance.pixel_albedo`); darken the clean plate with
:func:`soft_shadow` near the feet; :func:`compose` the two.  Then :func:`add_sensor_noise` and
optionally :func:`jpeg`.  Every random choice (:class:`Lighting`) is a frozen dataclass with
``to_dict()``/``from_dict()``, so a capture records how it was lit.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from semvol_cli.errors import ParameterError, ShapeError, check_shape
from semvol_cli.geometry.camera import Camera
from semvol_cli.synth.raster import Fragments, rasterize

__all__ = [
    "FloorShadow", "Lighting", "add_sensor_noise", "colour_temperature_gain", "compose",
    "floor_shadow", "jpeg", "random_lighting", "shade", "soft_shadow", "vertex_normals",
]


# ------------------------------------------------------------------------------------ lighting
# approximate sRGB of a black body (R, G, B), 2500 K to 8000 K in 500 K steps
_TEMPS = np.arange(2500.0, 8001.0, 500.0)
_BLACKBODY = np.array([(255, 161, 72), (255, 180, 107), (255, 196, 137), (255, 209, 163),
                       (255, 219, 186), (255, 228, 206), (255, 236, 224), (255, 243, 239),
                       (255, 249, 253), (245, 243, 255), (235, 238, 255), (227, 233, 255)], float)


def colour_temperature_gain(kelvin: float, *, white_balance: float = 0.6) -> np.ndarray:
    """BGR gain of a light of colour temperature ``kelvin`` as a camera records it.

    Parameters
    ----------
    kelvin : float
        2500 to 8000 K (clipped).
    white_balance : float
        How much of the tint the camera's white balance removes (0 none, 1 all).

    Returns
    -------
    (3,) ndarray
        BGR gains with mean 1; 6500 K is nearly neutral.
    """
    k = float(np.clip(kelvin, _TEMPS[0], _TEMPS[-1]))
    rgb = np.array([np.interp(k, _TEMPS, _BLACKBODY[:, c]) for c in range(3)]) / _BLACKBODY[8]
    g = rgb[::-1] ** (1.0 - white_balance)
    return g / g.mean()


@dataclass(frozen=True, kw_only=True)
class Lighting:
    """One directional key light plus ambient light, of one colour temperature.

    Parameters
    ----------
    direction : (float, float, float)
        Unit vector towards the light (world); its z must be positive (the light is above).
    intensity : float
        Lambert gain of the key light.
    ambient : float
        Gain of the ambient light.
    temperature_k : float
        Colour temperature in kelvin.
    exposure : float
        Overall gain of the frame relative to the clean plate (1: the plate's lighting); apply
        it to the plate too (``compose(..., plate_gain=lighting.exposure)``).
    """

    direction: tuple[float, float, float] = (0.3, -0.2, 0.93)
    intensity: float = 0.55
    ambient: float = 0.45
    temperature_k: float = 5500.0
    exposure: float = 1.0

    def __post_init__(self) -> None:
        d = np.asarray(self.direction, dtype=np.float64).reshape(-1)
        if d.size != 3 or not np.linalg.norm(d) > 0:
            raise ParameterError(f"lighting direction must be a non-zero 3-vector, got {d}")
        d = d / np.linalg.norm(d)
        if d[2] < 0.1:
            raise ParameterError("lighting direction must point upwards (z > 0.1): the light is above")
        object.__setattr__(self, "direction", tuple(float(v) for v in d))
        for name in ("intensity", "ambient", "temperature_k", "exposure"):
            value = float(getattr(self, name))
            if not value >= 0:
                raise ParameterError(f"lighting {name} must be non-negative, got {value}")
            object.__setattr__(self, name, value)

    @property
    def gain(self) -> np.ndarray:
        """(3,) BGR colour gain of the light, exposure included."""
        return colour_temperature_gain(self.temperature_k) * self.exposure

    def varied(self, rng: np.random.Generator, amount: float = 0.03) -> Lighting:
        """The same lighting slightly changed (flicker, clouds): for frame-to-frame variation."""
        d = np.array(self.direction) + rng.normal(0, amount, 3)
        d[2] = max(d[2], 0.2)
        return Lighting(direction=tuple(d), intensity=self.intensity * (1 + rng.normal(0, amount)),
                        ambient=self.ambient, temperature_k=self.temperature_k,
                        exposure=max(self.exposure * (1 + rng.normal(0, amount)), 0.0))

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON description that :meth:`from_dict` reads back exactly."""
        return {"direction": list(self.direction), "intensity": self.intensity,
                "ambient": self.ambient, "temperature_k": self.temperature_k,
                "exposure": self.exposure}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Lighting:
        """Inverse of :meth:`to_dict`."""
        return cls(**{k: (tuple(v) if k == "direction" else v) for k, v in data.items()})


def random_lighting(rng: np.random.Generator) -> Lighting:
    """A random key light (35 to 75 degrees up, any azimuth), ambient level, tint and exposure."""
    az, el = rng.uniform(0, 2 * np.pi), np.deg2rad(rng.uniform(35, 75))
    return Lighting(direction=(np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)),
                    intensity=rng.uniform(0.4, 0.75), ambient=rng.uniform(0.3, 0.55),
                    temperature_k=rng.uniform(3000, 7500), exposure=rng.uniform(0.88, 1.12))


# ------------------------------------------------------------------------------------ shading
def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) smooth unit vertex normals: area-weighted sums of the outward face normals."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # |fn| = 2 area
    idx = f.reshape(-1)
    n = np.stack([np.bincount(idx, np.repeat(fn[:, c], 3), minlength=v.shape[0])
                  for c in range(3)], axis=1)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)


def shade(fragments: Fragments, normals: np.ndarray, albedo: np.ndarray, lighting: Lighting, *,
          albedo_per: str | None = None) -> np.ndarray:
    """Lambert plus ambient shading of the covered pixels.

    Parameters
    ----------
    fragments : Fragments
    normals : (V, 3) ndarray
        Vertex normals (world), interpolated per pixel and renormalised (smooth shading).
    albedo : (V, 3), (F, 3) or (H, W, 3) ndarray
        BGR in 0..255 per vertex (interpolated), per face, or per pixel.
    lighting : Lighting
    albedo_per : {"vertex", "face", "pixel"}, optional
        Says what ``albedo`` holds when its shape alone does not (V == F); by shape otherwise.

    Returns
    -------
    (H, W, 3) float32 ndarray
        Shaded BGR (may exceed 255 before clipping), zeros where no triangle covers the pixel.
    """
    n_v = np.asarray(normals).shape[0]
    check_shape("normals", np.asarray(normals), (n_v, 3))
    a = np.asarray(albedo)  # converted after the covered pixels are picked: images are large
    h, w = fragments.shape
    pix = fragments.pixels()
    if albedo_per is None:
        albedo_per = ("pixel" if a.shape == (h, w, 3) else "vertex" if a.shape == (n_v, 3)
                      else "face" if a.shape == (fragments.faces.shape[0], 3) else "?")
    if albedo_per == "pixel":
        check_shape("albedo", a, (h, w, 3))
        col = a.reshape(-1, 3)[pix].astype(np.float64)
    elif albedo_per == "vertex":
        check_shape("albedo", a, (n_v, 3))
        col = fragments.interpolate(a, pix)
    elif albedo_per == "face":
        check_shape("albedo", a, (fragments.faces.shape[0], 3))
        col = a[fragments.face.reshape(-1)[pix]].astype(np.float64)
    else:
        raise ShapeError(f"albedo: expected (V, 3), (F, 3) or ({h}, {w}, 3), got {a.shape}")
    n = fragments.interpolate(normals, pix)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    lam = lighting.ambient + lighting.intensity * np.maximum(n @ np.array(lighting.direction), 0)
    out = np.zeros((h * w, 3), dtype=np.float32)
    out[pix] = col * lam[:, None] * lighting.gain
    return out.reshape(h, w, 3)


# ------------------------------------------------------------------------------------ shadows
@dataclass(frozen=True, kw_only=True, eq=False)
class FloorShadow:
    """Darkness of the floor under a body, on a grid of floor cells (one per frame).

    Parameters
    ----------
    darkness : (Ny, Nx) float32 ndarray
        0 (unshadowed) to below 1; cell ``[j, i]`` is centred on ``origin + (i, j) * cell_m``.
    origin : (float, float)
        World x, y of the centre of cell ``[0, 0]`` in metres.
    cell_m : float
        Cell side in metres.
    floor_z : float
        Height of the floor in metres.
    """

    darkness: np.ndarray
    origin: tuple[float, float]
    cell_m: float
    floor_z: float = 0.0

    def factor(self, camera: Camera, *, step: int | None = None) -> np.ndarray:
        """Brightness factor of the floor seen by ``camera``.

        Parameters
        ----------
        camera : Camera
        step : int, optional
            Pixels are traced back to the floor exactly every ``step`` pixels and interpolated
            bilinearly in between (1: every pixel); by default width / 160, 2 to 8.

        Returns
        -------
        (H, W) float32 ndarray
            In (0, 1]; 1 wherever the patch of floor of :attr:`darkness` is not seen.
        """
        if step is None:  # about 1 % of a shadow edge's contrast at any resolution
            step = int(np.clip(camera.width // 160, 2, 8))
        step = max(int(step), 1)
        out = np.ones((camera.height, camera.width), dtype=np.float32)
        if not np.any(self.darkness > 0):
            return out
        ny, nx = self.darkness.shape
        x0, y0 = self.origin
        x1, y1 = x0 + (nx - 1) * self.cell_m, y0 + (ny - 1) * self.cell_m
        s = np.linspace(0.0, 1.0, 17)
        xs, ys = x0 + s * (x1 - x0), y0 + s * (y1 - y0)
        one = np.ones(17)
        edge = np.concatenate([np.column_stack([xs, y0 * one]), np.column_stack([xs, y1 * one]),
                               np.column_stack([x0 * one, ys]), np.column_stack([x1 * one, ys])])
        edge = np.column_stack([edge, np.full(len(edge), self.floor_z)])  # the patch outline
        uv, depth = camera.project(edge)
        if np.all(depth <= 0):
            return out
        if np.any(depth <= 0):  # the patch reaches behind the camera: search the whole image
            c0, r0, c1, r1 = 0, 0, camera.width - 1, camera.height - 1
        else:
            c0, r0 = np.maximum(np.floor(uv.min(axis=0)).astype(int) - 1, 0)
            c1 = min(int(np.ceil(uv[:, 0].max())) + 1, camera.width - 1)
            r1 = min(int(np.ceil(uv[:, 1].max())) + 1, camera.height - 1)
            if c1 < c0 or r1 < r0:
                return out
        # floor coordinates of the pixels: exact on a grid every `step` pixels, bilinear between
        # (the pixel-to-floor map is smooth; undistorting every pixel would cost 10x more)
        nu, nv = -(-(c1 - c0 + 1) // step), -(-(r1 - r0 + 1) // step)
        half = (step - 1) / 2.0  # samples at the centres of step x step blocks, as cv2.resize
        u, v = np.meshgrid(c0 + half + step * np.arange(nu, dtype=np.float64),
                           r0 + half + step * np.arange(nv, dtype=np.float64))
        d = camera.pixel_rays(np.stack([u, v], axis=-1).reshape(-1, 2))
        c = camera.center
        down = d[:, 2] < -1e-9
        t = np.where(down, (self.floor_z - c[2]) / np.where(down, d[:, 2], -1.0), -1.0)
        mx = np.where(t > 0, (c[0] + t * d[:, 0] - x0) / self.cell_m, -1e4).astype(np.float32)
        my = np.where(t > 0, (c[1] + t * d[:, 1] - y0) / self.cell_m, -1e4).astype(np.float32)
        fine = [cv2.resize(m.reshape(nv, nu), (nu * step, nv * step),
                           interpolation=cv2.INTER_LINEAR)[:r1 - r0 + 1, :c1 - c0 + 1]
                for m in (mx, my)]
        dark = cv2.remap(self.darkness, fine[0], fine[1], cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        out[r0:r1 + 1, c0:c1 + 1] = 1.0 - dark
        return out


def floor_shadow(vertices: np.ndarray, faces: np.ndarray | None, lighting: Lighting, *,
                 floor_z: float = 0.0, max_height: float = 0.5, strength: float = 0.55,
                 cell_m: float = 0.01) -> FloorShadow:
    """Soft shadow of the low part of a body on the floor, cast by the key light.

    Parts below ``max_height`` are projected onto the floor along the light; the contact part
    (within a few centimetres of the floor) gives a dark, sharp shadow, the higher part a faint,
    wide one, so the shadow is darkest right under the feet and vanishes within some 20 cm.

    Parameters
    ----------
    vertices : (V, 3) ndarray
        World positions in metres (the posed body, or only its feet and lower legs).
    faces : (F, 3) int ndarray or None
        Triangles; with None the vertices are splatted as points.
    lighting : Lighting
        Its direction casts the shadow.
    floor_z, max_height, strength, cell_m : float
        Floor height, the height above it that still casts, the darkest darkening (0..1), and
        the grid cell, all in metres but ``strength``.

    Returns
    -------
    FloorShadow
    """
    v = np.asarray(vertices, dtype=np.float64)
    check_shape("vertices", v, (None, 3))
    if not 0 <= strength < 1:
        raise ParameterError(f"floor_shadow: strength must lie in [0, 1), got {strength}")
    d = np.array(lighting.direction)
    h = np.maximum(v[:, 2] - floor_z, 0.0)
    flat = v[:, :2] - (h / d[2])[:, None] * d[:2]
    low = h < max_height
    if faces is not None:
        f = np.asarray(faces, dtype=np.int64)
        check_shape("faces", f, (None, 3))
        f = f[low[f].any(axis=1)]
        used = np.unique(f)
    else:
        used = np.flatnonzero(low)
    sig_near, sig_far = 0.02, 0.08
    if used.size == 0:
        return FloorShadow(darkness=np.zeros((1, 1), np.float32), origin=(0.0, 0.0),
                           cell_m=cell_m, floor_z=floor_z)
    margin = 3 * sig_far + cell_m
    lo, hi = flat[used].min(axis=0) - margin, flat[used].max(axis=0) + margin
    n = np.ceil((hi - lo) / cell_m).astype(int) + 1
    if np.any(n > 1024):
        raise ParameterError("floor_shadow: the casting part spans more than 10 m; lower max_height")
    # a camera 1 km below the floor looking up sees the floor cells as pixels, and its z-buffer
    # keeps the lowest (darkest, sharpest) caster of each cell
    far = 1000.0
    k = np.array([[far / cell_m, 0, 0], [0, far / cell_m, 0], [0, 0, 1.0]])
    cam = Camera(name="floor", size=(int(n[0]), int(n[1])), matrix=k,
                 translation=np.array([-lo[0], -lo[1], far]))
    pts = np.column_stack([flat, h])
    if faces is not None:
        fr = rasterize(cam, pts, f, near=1.0, cull_backfaces=False)
        height = np.where(fr.mask, fr.depth - far, np.inf)
    else:
        ij = np.rint((flat[used] - lo) / cell_m).astype(int)
        height = np.full((int(n[1]), int(n[0])), np.inf)
        np.minimum.at(height, (ij[:, 1], ij[:, 0]), h[used])
    near_part = np.exp(-height / 0.05).astype(np.float32)
    far_part = (0.5 * np.exp(-height / 0.25)).astype(np.float32)
    near_part = cv2.GaussianBlur(near_part, (0, 0), sig_near / cell_m)
    far_part = cv2.GaussianBlur(far_part, (0, 0), sig_far / cell_m)
    dark = strength * (1.0 - (1.0 - near_part) * (1.0 - far_part))
    return FloorShadow(darkness=dark.astype(np.float32), origin=(float(lo[0]), float(lo[1])),
                       cell_m=float(cell_m), floor_z=float(floor_z))


def soft_shadow(camera: Camera, vertices: np.ndarray, faces: np.ndarray | None,
                lighting: Lighting, **options: float) -> np.ndarray:
    """(H, W) float32 darkening factor in (0, 1] of the floor near the feet seen by ``camera``.

    Shorthand for ``floor_shadow(vertices, faces, lighting, **options).factor(camera)``; build
    the :class:`FloorShadow` once per frame when several cameras see it.
    """
    return floor_shadow(vertices, faces, lighting, **options).factor(camera)


# ------------------------------------------------------------------------------------ the frame
def compose(background: np.ndarray, fragments: Fragments, shaded: np.ndarray,
            shadow: np.ndarray | None = None, *, plate_gain: Any = 1.0
            ) -> tuple[np.ndarray, np.ndarray]:
    """The frame: the shaded body over the (shadowed) clean plate.

    Parameters
    ----------
    background : (H, W, 3) uint8 ndarray
        Clean plate.
    fragments : Fragments
    shaded : (H, W, 3) ndarray
        From :func:`shade`; used where the mask is True.
    shadow : (H, W) ndarray, optional
        Brightness factor of the plate (:func:`soft_shadow`).
    plate_gain : float or (3,) array_like
        Lighting change of the plate since it was recorded (``lighting.exposure``).

    Returns
    -------
    frame : (H, W, 3) uint8 ndarray
    mask : (H, W) bool ndarray
        ``fragments.face >= 0``, exactly.
    """
    bg = np.asarray(background)
    h, w = fragments.shape
    check_shape("background", bg, (h, w, 3))
    check_shape("shaded", np.asarray(shaded), (h, w, 3))
    mask = fragments.face >= 0
    gain = np.broadcast_to(np.asarray(plate_gain, dtype=np.float32), (3,))
    if np.all(gain == 1.0):
        frame = bg.copy()
    else:  # a lookup table per channel: round(value * gain), the same arithmetic as below
        lut = np.clip(np.arange(256, dtype=np.float32)[:, None] * gain + 0.5, 0, 255)
        frame = cv2.LUT(np.ascontiguousarray(bg, dtype=np.uint8),
                        lut.astype(np.uint8).reshape(256, 1, 3))
    if shadow is not None:
        sh = np.asarray(shadow, dtype=np.float32)
        check_shape("shadow", sh, (h, w))
        dark = sh < 1.0
        rows, cols = np.flatnonzero(dark.any(axis=1)), np.flatnonzero(dark.any(axis=0))
        if rows.size:  # only the shadowed box is touched: shadows are small
            box = np.s_[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
            frame[box] = np.clip(bg[box] * (sh[box][..., None] * gain) + 0.5, 0, 255).astype(
                np.uint8)
    pix = fragments.pixels()
    flat = frame.reshape(-1, 3)
    flat[pix] = np.clip(np.asarray(shaded).reshape(-1, 3)[pix] + 0.5, 0, 255).astype(np.uint8)
    return frame, mask


def add_sensor_noise(image: np.ndarray, sigma: float, rng: np.random.Generator, *,
                     shot: float = 0.0) -> np.ndarray:
    """Gaussian read noise plus optional signal-dependent shot noise.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 ndarray
    sigma : float
        Read-noise standard deviation in grey levels.
    rng : numpy.random.Generator
    shot : float
        Shot-noise variance per grey level (variance ``sigma**2 + shot * value``).

    Returns
    -------
    uint8 ndarray, the shape of ``image``
    """
    img = np.asarray(image)
    if not sigma >= 0 or not shot >= 0:
        raise ParameterError(f"add_sensor_noise: sigma and shot must be >= 0, got {sigma}, {shot}")
    # standard normal values by inverse-CDF lookup of random 16-bit integers: 3x faster than
    # rng.standard_normal (the tails stop at 4.3 sigma, which a sensor's noise never misses)
    noise = _normal_quantiles()[rng.integers(0, 65536, size=img.shape, dtype=np.uint16)]
    if shot > 0:
        noise *= np.sqrt(sigma**2 + shot * img.astype(np.float32))
    else:
        noise *= np.float32(sigma)
    noise += img
    noise += 0.5
    return np.clip(noise, 0, 255, out=noise).astype(np.uint8)


@functools.cache
def _normal_quantiles() -> np.ndarray:
    """(65536,) float32 standard-normal quantiles at the probabilities (k + 0.5) / 65536."""
    x = np.linspace(-6.0, 6.0, 400_001)
    pdf = np.exp(-0.5 * x * x) / np.sqrt(2.0 * np.pi)
    cdf = np.concatenate([[0.0], np.cumsum((pdf[1:] + pdf[:-1]) * 0.5 * (x[1] - x[0]))])
    q = (np.arange(65536) + 0.5) / 65536.0
    table = np.interp(q, cdf / cdf[-1], x).astype(np.float32)
    table.setflags(write=False)
    return table


def jpeg(image: np.ndarray, quality: int = 85) -> np.ndarray:
    """JPEG round trip (encode, decode) of a uint8 image: block and ringing artefacts.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 ndarray
    quality : int
        1 (worst) to 100.

    Returns
    -------
    uint8 ndarray, the shape of ``image``
    """
    if not 1 <= int(quality) <= 100:
        raise ParameterError(f"jpeg: quality must lie in 1..100, got {quality}")
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ShapeError(f"jpeg: expected an (H, W[, 3]) uint8 image, got {img.dtype} {img.shape}")
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ShapeError(f"jpeg: OpenCV could not encode an image of shape {img.shape}")
    return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED).reshape(img.shape)
