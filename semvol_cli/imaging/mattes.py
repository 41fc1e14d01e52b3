"""Soft foreground occupancy mattes from a frame and a clean plate (paper Sec. 3.1).

Pure computation (numpy + cv2), no I/O.

The paper approximates pixel occupancy by "a thresholded L2 distance between the two images in
the HSV colour domain". Hue is an angle, so a plain L2 over (H, S, V) would call hue 2 deg and
hue 358 deg far apart, and the hue of a grey pixel is noise. Each pixel is therefore placed in
the HSV cylinder as the point

    f = (s cos h, s sin h, v),     s = S * min(1, V / dark_value),

where ``h`` is the hue angle, ``S`` and ``V`` are HSV saturation and value in [0, 1]. The
first two coordinates form a chroma vector: its angle is the hue and its length the saturation,
so hue differences count in proportion to saturation (grey pixels have none) and wrap around
360 deg. ``s`` fades saturation out below ``dark_value``, because the saturation of a nearly
black pixel is dominated by sensor noise. The distance between frame I and plate P is

    d = sqrt(|c_I - c_P|^2 + (w * (v_I - v_P))^2),

with ``w = value_weight``, times ``shadow_weight`` where the frame is darker than the plate (a
cast shadow darkens the floor but keeps its hue and, in HSV, its saturation). The soft occupancy
is a logistic of the distance, shifted so that an unchanged pixel is exactly 0:

    p = (sigma(z) - sigma(z0)) / (1 - sigma(z0)),   z = (d - threshold) / softness,
    z0 = -threshold / softness,

so that ``p`` rises from 0 at d = 0 through about 0.5 at ``d = threshold`` to 1.
See ``docs/mattes.md``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import cv2
import numpy as np

from semvol_cli.errors import ParameterError, ShapeError

__all__ = [
    "MatteConfig",
    "PlateFeatures",
    "ReducedMatte",
    "clean_matte",
    "dequantize_matte",
    "enlarge_matte",
    "hsv_distance",
    "hsv_features",
    "matte_scale",
    "matte_memory_bytes",
    "occupancy_from_distance",
    "prepare_plate",
    "quantize_matte",
    "soft_matte",
]


@dataclass(frozen=True, kw_only=True)
class MatteConfig:
    """Parameters of the soft occupancy matte.

    Parameters
    ----------
    threshold : float
        Distance in the HSV cylinder at which occupancy is about 0.5. Saturation and value are in
        [0, 1]; the largest possible distance is ``sqrt(4 + value_weight**2)``. Default 0.15 (a
        change of 15 % in value, or of 0.15 in chroma: 0.3 saturation at 30 deg of hue).
    softness : float
        Width of the logistic ramp in distance units (> 0). Default 0.03: p < 0.02 below
        ``threshold - 0.12`` and p > 0.98 above ``threshold + 0.12``.
    value_weight : float
        Weight of the value (brightness) difference against the chroma difference (>= 0).
        Values below 1 make the matte less sensitive to shadows and lighting changes, and also
        to dark clothes on a dark background. Default 1.
    shadow_weight : float
        Extra factor in [0, 1] on the value difference where the frame is *darker* than the plate
        (a shadow only darkens). 1 treats darkening and brightening alike. Default 0.7.
    dark_value : float
        Below this HSV value saturation (and so hue) is faded out linearly, since it is noise in
        nearly black pixels. In [0, 1); 0 disables the fade. Default 0.15.
    blur_sigma : float
        Gaussian blur (pixels, standard deviation) of frame and plate before the distance, to
        suppress sensor noise and compression blocks in very noisy footage. It grows the matte
        by about ``blur_sigma`` px at high-contrast edges (a blurred edge pixel mixes foreground
        and background colours and is far from both). Default 0 (off).
    clean_radius : int
        Radius in pixels of the grey-level opening then closing applied to the matte (removes
        specks and pinholes smaller than the disk, keeps soft edges). 0 disables. Default 2.
    min_area : int
        Foreground components (p >= 0.5, 8-connected) smaller than this many pixels are erased.
        0 disables. Default 0.
    max_hole_area : int
        Background regions enclosed by foreground and at most this many pixels are filled.
        0 disables. Default 0: gaps between an arm and the body are real background.
    """

    threshold: float = 0.15
    softness: float = 0.03
    value_weight: float = 1.0
    shadow_weight: float = 0.7
    dark_value: float = 0.15
    blur_sigma: float = 0.0
    clean_radius: int = 2
    min_area: int = 0
    max_hole_area: int = 0

    def __post_init__(self) -> None:
        def number(name: str, lo: float, hi: float = math.inf, *, lo_open: bool = False) -> None:
            value = getattr(self, name)
            is_number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not is_number or not math.isfinite(value):
                raise ParameterError(f"matte {name}: expected a finite number, got {value!r}")
            if value < lo or (lo_open and value == lo) or value > hi:
                left = "(" if lo_open else "["
                right = "]" if math.isfinite(hi) else ")"
                raise ParameterError(f"matte {name} = {value}: must be in {left}{lo}, {hi}{right}")
            object.__setattr__(self, name, float(value))

        def integer(name: str) -> None:
            value = getattr(self, name)
            ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
            if isinstance(value, float) and value.is_integer():
                ok, value = True, int(value)
            if not ok or value < 0:
                raise ParameterError(
                    f"matte {name} = {value!r}: must be a whole number of pixels >= 0"
                )
            object.__setattr__(self, name, int(value))

        number("threshold", 0.0, lo_open=True)
        number("softness", 0.0, lo_open=True)
        number("value_weight", 0.0)
        number("shadow_weight", 0.0, 1.0)
        number("dark_value", 0.0, 1.0)
        if self.dark_value >= 1.0:
            raise ParameterError(f"matte dark_value = {self.dark_value}: must be below 1")
        number("blur_sigma", 0.0)
        for name in ("clean_radius", "min_area", "max_hole_area"):
            integer(name)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MatteConfig:
        """Build from a mapping (a TOML table); unknown keys raise :class:`~semvol_cli.errors.ParameterError`."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ParameterError(
                f"unknown matte option(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            )
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping of every field (round-trips through :meth:`from_dict`)."""
        return asdict(self)


@dataclass(frozen=True, kw_only=True)
class PlateFeatures:
    """A clean plate converted once by :func:`prepare_plate`, for many frames of one camera.

    Attributes
    ----------
    features : (H, W, 3) float32 ndarray
        Chroma x, chroma y and value (see :func:`hsv_features`).
    blur_sigma, dark_value : float
        The settings it was computed with; :func:`soft_matte` refuses a config that differs.
    """

    features: np.ndarray
    blur_sigma: float
    dark_value: float

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return int(self.features.shape[1]), int(self.features.shape[0])


def _check_image(name: str, image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ShapeError(f"{name}: expected a (H, W, 3) BGR image, got shape {image.shape}")
    if image.dtype != np.uint8:
        raise ShapeError(f"{name}: expected dtype uint8, got {image.dtype}")
    return image


def hsv_features(image_bgr: np.ndarray, config: MatteConfig | None = None) -> np.ndarray:
    """Embed an image in the HSV cylinder: ``(s cos h, s sin h, v)`` per pixel.

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8 ndarray
        BGR image.
    config : MatteConfig, optional
        Uses ``blur_sigma`` and ``dark_value``.

    Returns
    -------
    (H, W, 3) float32 ndarray
        Chroma x and y in [-1, 1] and value in [0, 1].
    """
    config = config or MatteConfig()
    image = _check_image("image", image_bgr).astype(np.float32) * np.float32(1.0 / 255.0)
    if config.blur_sigma > 0:
        image = cv2.GaussianBlur(image, (0, 0), config.blur_sigma, borderType=cv2.BORDER_REFLECT)
    # float input: H in degrees [0, 360), S and V in [0, 1]
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    hue, sat, val = cv2.split(hsv)
    if config.dark_value > 0:
        sat = sat * np.minimum(val * np.float32(1.0 / config.dark_value), np.float32(1.0))
    cx, cy = cv2.polarToCart(sat, hue, angleInDegrees=True)
    return cv2.merge([cx, cy, val])


def prepare_plate(plate_bgr: np.ndarray, config: MatteConfig | None = None) -> PlateFeatures:
    """Convert a clean plate once, to matte many frames against it.

    Parameters
    ----------
    plate_bgr : (H, W, 3) uint8 ndarray
    config : MatteConfig, optional

    Returns
    -------
    PlateFeatures
    """
    config = config or MatteConfig()
    return PlateFeatures(features=hsv_features(plate_bgr, config), blur_sigma=config.blur_sigma,
                         dark_value=config.dark_value)


def hsv_distance(
    frame_features: np.ndarray, plate_features: np.ndarray, config: MatteConfig | None = None
) -> np.ndarray:
    """Distance in the HSV cylinder between frame and plate features.

    Parameters
    ----------
    frame_features, plate_features : (H, W, 3) float32 ndarray
        From :func:`hsv_features`.
    config : MatteConfig, optional
        Uses ``value_weight`` and ``shadow_weight``.

    Returns
    -------
    (H, W) float32 ndarray
        ``sqrt(|c_I - c_P|^2 + (w dv)^2)``, with ``w = value_weight`` (times ``shadow_weight``
        where ``dv = v_I - v_P < 0``).
    """
    config = config or MatteConfig()
    if frame_features.shape != plate_features.shape or frame_features.shape[-1:] != (3,):
        raise ShapeError(
            f"features: frame {frame_features.shape} and plate {plate_features.shape} "
            "must both be (H, W, 3)"
        )
    diff = frame_features - plate_features
    dv = diff[..., 2]
    weight = np.where(dv < 0, np.float32(config.value_weight * config.shadow_weight),
                      np.float32(config.value_weight))
    d2 = diff[..., 0] ** 2 + diff[..., 1] ** 2 + (weight * dv) ** 2
    return np.sqrt(d2, dtype=np.float32)


def occupancy_from_distance(distance: np.ndarray, config: MatteConfig | None = None) -> np.ndarray:
    """Soft occupancy: a logistic of the distance, exactly 0 at distance 0.

    Parameters
    ----------
    distance : (H, W) ndarray
        Non-negative distances from :func:`hsv_distance`.
    config : MatteConfig, optional
        Uses ``threshold`` and ``softness``.

    Returns
    -------
    (H, W) float32 ndarray in [0, 1]
    """
    config = config or MatteConfig()
    t, s = np.float32(config.threshold), np.float32(config.softness)

    def logistic(d: np.ndarray) -> np.ndarray:  # tanh form: no overflow
        return np.float32(0.5) * (np.float32(1.0) + np.tanh(np.float32(0.5) * ((d - t) / s)))

    sig0 = logistic(np.zeros((), np.float32))  # the same float32 arithmetic: p(0) is exactly 0
    p = (logistic(np.asarray(distance, np.float32)) - sig0) / (np.float32(1.0) - sig0)
    return np.clip(p, 0.0, 1.0).astype(np.float32, copy=False)


#: float32 (H, W) arrays alive while one frame is matted: its HSV features (3), their blurred copy (3), the
#: distance, the matte and the morphology's output and work image
_FRAME_PLANES = 10


def matte_memory_bytes(size: tuple[int, int], cameras: int, clean_radius: int) -> int:
    """Estimated peak memory of the ``mattes`` stage: every camera's clean-plate features (3 float32 planes)
    and its uint8 matte of the frame, one frame's work (:data:`_FRAME_PLANES` float32 planes), and the
    morphology's disk and its image padded by the radius on every side (twice).

    Parameters
    ----------
    size : (int, int)
        Width and height of the largest image, px.
    cameras : int
    clean_radius : int
        ``MatteConfig.clean_radius``, px.
    """
    w, h = (int(v) for v in size)
    r = max(0, int(clean_radius))
    padded = 2 * (w + 2 * r) * (h + 2 * r) * 4 if r else 0
    return int(cameras * w * h * (3 * 4 + 1) + _FRAME_PLANES * w * h * 4 + padded + (2 * r + 1) ** 2)


def _disk(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def clean_matte(matte: np.ndarray, config: MatteConfig | None = None) -> np.ndarray:
    """Morphological clean-up of a soft matte that keeps its soft edges.

    1. Grey-level opening then closing with a disk of ``clean_radius`` px: a flat min/max filter
       pair, which removes bright specks and dark pinholes narrower than the disk while leaving
       monotone edge ramps of larger regions unchanged (so the matte stays soft).
    2. ``min_area``: foreground components (p >= 0.5) smaller than that are set to 0, with their
       soft fringe.
    3. ``max_hole_area``: enclosed background regions (p < 0.5) no larger than that are set to 1.

    Parameters
    ----------
    matte : (H, W) float ndarray in [0, 1]
    config : MatteConfig, optional

    Returns
    -------
    (H, W) float32 ndarray in [0, 1]
    """
    config = config or MatteConfig()
    m = np.asarray(matte, dtype=np.float32)
    if m.ndim != 2:
        raise ShapeError(f"matte: expected shape (H, W), got {m.shape}")
    if config.clean_radius > 0:
        disk = _disk(config.clean_radius)
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, disk, borderType=cv2.BORDER_REPLICATE)
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, disk, borderType=cv2.BORDER_REPLICATE)
    if config.min_area > 0:
        fg = (m >= 0.5).astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
        small = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] < config.min_area)
        small = small[small > 0]
        if small.size:
            removed = np.isin(labels, small).astype(np.uint8)
            fringe = cv2.dilate(removed, _disk(max(1, config.clean_radius) + 1)).astype(bool)
            m = m.copy()
            m[fringe & ((m < 0.5) | removed.astype(bool))] = 0.0
    if config.max_hole_area > 0:
        bg = (m < 0.5).astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(bg, connectivity=4)
        border = set(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]).tolist())
        holes = [
            i for i in range(1, n)
            if stats[i, cv2.CC_STAT_AREA] <= config.max_hole_area and i not in border
        ]
        if holes:
            m = m.copy()
            m[np.isin(labels, holes)] = 1.0
    return np.clip(m, 0.0, 1.0).astype(np.float32, copy=False)


def soft_matte(
    frame_bgr: np.ndarray,
    plate: np.ndarray | PlateFeatures,
    config: MatteConfig | None = None,
) -> np.ndarray:
    """Soft foreground occupancy of a frame against its clean plate, then clean-up.

    Parameters
    ----------
    frame_bgr : (H, W, 3) uint8 ndarray
        BGR frame I.
    plate : (H, W, 3) uint8 ndarray or PlateFeatures
        BGR clean plate P of the same camera, or its :func:`prepare_plate` result.
    config : MatteConfig, optional

    Returns
    -------
    (H, W) float32 ndarray in [0, 1]
        Probability that each pixel shows the foreground.

    Raises
    ------
    ShapeError
        If frame and plate differ in size, or are not ``(H, W, 3) uint8``.
    ParameterError
        If ``plate`` was prepared with other ``blur_sigma``/``dark_value`` than ``config``.
    """
    config = config or MatteConfig()
    frame_bgr = _check_image("frame", frame_bgr)
    if isinstance(plate, PlateFeatures):
        if (plate.blur_sigma, plate.dark_value) != (config.blur_sigma, config.dark_value):
            raise ParameterError(
                "plate features were prepared with blur_sigma/dark_value "
                f"{plate.blur_sigma}/{plate.dark_value} but the config has "
                f"{config.blur_sigma}/{config.dark_value}; call prepare_plate with this config"
            )
        plate_size = plate.size
    else:
        plate = _check_image("plate", plate)
        plate_size = (plate.shape[1], plate.shape[0])
    frame_size = (frame_bgr.shape[1], frame_bgr.shape[0])
    if plate_size != frame_size:
        raise ShapeError(
            f"clean plate is {plate_size[0]}x{plate_size[1]} but the frame is "
            f"{frame_size[0]}x{frame_size[1]} (width x height); "
            "use a plate of the camera's frame size"
        )
    plate_feat = plate.features if isinstance(plate, PlateFeatures) else hsv_features(plate, config)
    d = hsv_distance(hsv_features(frame_bgr, config), plate_feat, config)
    return clean_matte(occupancy_from_distance(d, config), config)


def matte_scale(size: tuple[int, int], max_side: int) -> float:
    """The factor (at most 1) that brings the long side of a ``(width, height)`` image to ``max_side``
    pixels or fewer; 1 when ``max_side`` is 0 (full resolution) or the image is already that small."""
    if max_side < 0:
        raise ParameterError(f"matte max_side {max_side}: give 0 (full resolution) or a number of pixels")
    long_side = max(size)
    return 1.0 if max_side == 0 or long_side <= max_side else max_side / long_side


@dataclass(frozen=True, kw_only=True)
class ReducedMatte:
    """The matte of one camera computed at a reduced resolution and brought back to the frame's.

    A 32³ grid over 2.2 m has 69 mm voxels, which a camera of focal length f pixels sees across
    ``f * 0.069 / Z`` pixels at Z metres (tens of pixels for a 1080 x 1920 view a few metres away),
    so the matte's decisions need not be made per full-resolution pixel. The frame is reduced by
    ``scale`` (area averaging), matted against the plate reduced the same way with the pixel
    sizes of ``config`` (``clean_radius``, ``blur_sigma``, ``min_area``, ``max_hole_area``) scaled
    with it. :meth:`reduced` gives the soft matte at that size (what ``infer --matte-side`` stores,
    sampled with the camera scaled to it); calling it enlarges it back (bilinear) to the frame's
    size. ``scale == 1`` is exactly :func:`soft_matte`.

    Build one per camera with :meth:`prepare`; call it (or :meth:`reduced`) on each frame.
    """

    plate: PlateFeatures
    config: MatteConfig
    scale: float
    size: tuple[int, int]  # (width, height) of the full frame

    @classmethod
    def prepare(cls, plate_bgr: np.ndarray, config: MatteConfig, scale: float) -> ReducedMatte:
        """The reduced plate features and config of one camera (``plate_bgr`` at full resolution)."""
        plate_bgr = _check_image("plate", plate_bgr)
        size = (plate_bgr.shape[1], plate_bgr.shape[0])
        if scale < 1.0:
            small = _reduced_size(size, scale)
            plate_bgr = cv2.resize(plate_bgr, small, interpolation=cv2.INTER_AREA)
            r = config.clean_radius
            config = MatteConfig(**{**config.to_dict(), "clean_radius": max(1, round(r * scale)) if r else 0,
                                    "blur_sigma": config.blur_sigma * scale,
                                    "min_area": round(config.min_area * scale**2),
                                    "max_hole_area": round(config.max_hole_area * scale**2)})
        return cls(plate=prepare_plate(plate_bgr, config), config=config, scale=scale, size=size)

    @property
    def held_size(self) -> tuple[int, int]:
        """``(width, height)`` of the matte :meth:`reduced` returns (the frame's size at ``scale == 1``)."""
        return self.plate.size

    def reduced(self, frame_bgr: np.ndarray) -> np.ndarray:
        """``(h, w)`` float32 matte in [0, 1] of a full-resolution BGR frame at :attr:`held_size`, not
        enlarged: what a mattes store holds, sampled by the PVH with the camera scaled to it
        (:meth:`~semvol_cli.geometry.camera.Camera.scaled`)."""
        if self.scale >= 1.0:
            return soft_matte(frame_bgr, self.plate, self.config)
        frame_bgr = _check_image("frame", frame_bgr)
        small = cv2.resize(frame_bgr, self.plate.size, interpolation=cv2.INTER_AREA)
        return soft_matte(small, self.plate, self.config)

    def __call__(self, frame_bgr: np.ndarray) -> np.ndarray:
        """``(H, W)`` float32 matte in [0, 1] of a full-resolution BGR frame (:meth:`reduced`, enlarged back)."""
        m = self.reduced(frame_bgr)
        if self.scale >= 1.0:
            return m
        return enlarge_matte(m, (frame_bgr.shape[1], frame_bgr.shape[0]))


def enlarge_matte(matte: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """A float matte ``(h, w)`` brought to ``size`` ``(width, height)`` by bilinear interpolation (itself
    when it has that size already)."""
    if (matte.shape[1], matte.shape[0]) == tuple(size):
        return matte
    return cv2.resize(matte, tuple(size), interpolation=cv2.INTER_LINEAR)


def _reduced_size(size: tuple[int, int], scale: float) -> tuple[int, int]:
    return max(1, round(size[0] * scale)), max(1, round(size[1] * scale))


def quantize_matte(matte: np.ndarray) -> np.ndarray:
    """Store a matte as ``uint8``: ``round(255 p)``, clipped to [0, 255].

    Parameters
    ----------
    matte : (...) float ndarray in [0, 1]

    Returns
    -------
    (...) uint8 ndarray
        Quantisation error at most 1/510.
    """
    m = np.asarray(matte, dtype=np.float32)
    return np.clip(np.rint(m * 255.0), 0, 255).astype(np.uint8)


def dequantize_matte(quantized: np.ndarray) -> np.ndarray:
    """Inverse of :func:`quantize_matte`.

    Parameters
    ----------
    quantized : (...) uint8 ndarray

    Returns
    -------
    (...) float32 ndarray in [0, 1]
    """
    q = np.asarray(quantized)
    if q.dtype != np.uint8:
        raise ShapeError(f"quantized matte: expected dtype uint8, got {q.dtype}")
    return q.astype(np.float32) * np.float32(1.0 / 255.0)
