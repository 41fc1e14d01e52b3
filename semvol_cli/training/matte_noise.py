"""A matte-error model: what a real soft matte does to a true silhouette (pure numpy + OpenCV).

The clean-plate matte of ``semvol mattes`` is a probability per pixel, not a mask: its edges
are soft, the background sits a little above 0 (sensor noise, light changes; the synthetic
captures' median background is about 0.08), the body has holes where clothing matches the
plate, a shadow on the floor reads as foreground, a limb can vanish against a wall of its
colour, and the plate can hold things that moved (a chair, a bystander). :func:`corrupt_matte`
draws each of those from :class:`MatteNoise` for one view. Sizes are relative to the person's
height in the image, so that the model holds at any resolution.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from semvol_cli.errors import ConfigError, ShapeError

__all__ = ["MatteNoise", "corrupt_matte"]


@dataclass(frozen=True, kw_only=True)
class MatteNoise:
    """Ranges and probabilities of the matte errors (per view).

    Parameters
    ----------
    edge_blur : (float, float)
        Gaussian sigma of the soft edge, as a fraction of the person's height in pixels.
    foreground : (float, float)
        Matte value inside the body.
    background : (float, float)
        Mean matte value of the background.
    background_noise : (float, float)
        Standard deviation of a smooth background noise field (before clipping to [0, 1]).
    holes : float
        Probability of 1-3 holes in the body (clothing that matches the plate).
    lost_limb : float
        Probability that a hand or foot and part of its limb vanishes.
    shadow : float
        Probability of a floor shadow under the feet.
    blobs : float
        Probability of 1-2 foreground blobs in the background (things that moved).
    no_plate : float
        Probability of a matte estimated without a clean plate (a temporal median): stronger
        background noise and holes, and the plate's ghost of the performer (the silhouette moved
        by ``ghost_shift`` of the person's height: the body is lost where it overlaps the ghost,
        the ghost is foreground where the body is not).
    camouflage : float
        Probability that parts of the body match the plate (skin or clothing of the background's
        colour): smooth patches covering ``camouflage_share`` of the body fall to a low matte.
    camouflage_share : (float, float)
        Range of the share of the body in those patches.
    ghost_shift : (float, float)
        Range of the ghost's offset, as a fraction of the person's height.
    """

    edge_blur: tuple[float, float] = (0.002, 0.012)
    foreground: tuple[float, float] = (0.8, 1.0)
    background: tuple[float, float] = (0.0, 0.15)
    background_noise: tuple[float, float] = (0.0, 0.08)
    holes: float = 0.4
    lost_limb: float = 0.08
    shadow: float = 0.35
    blobs: float = 0.25
    no_plate: float = 0.15
    camouflage: float = 0.3
    camouflage_share: tuple[float, float] = (0.05, 0.4)
    ghost_shift: tuple[float, float] = (0.02, 0.2)

    def __post_init__(self) -> None:
        for name in ("holes", "lost_limb", "shadow", "blobs", "no_plate", "camouflage"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"matte noise: {name} is a probability, got {getattr(self, name)}")
        for name in ("edge_blur", "foreground", "background", "background_noise", "camouflage_share", "ghost_shift"):
            a, b = getattr(self, name)
            if not 0.0 <= a <= b <= 1.0:
                raise ConfigError(f"matte noise: {name} {(a, b)} must be within [0, 1], low <= high")

    @classmethod
    def clean(cls) -> MatteNoise:
        """No error at all: the matte is the silhouette (for tests and upper bounds)."""
        z = (0.0, 0.0)
        return cls(edge_blur=z, foreground=(1.0, 1.0), background=z, background_noise=z, holes=0.0,
                   lost_limb=0.0, shadow=0.0, blobs=0.0, no_plate=0.0, camouflage=0.0)


def _smooth_noise(shape: tuple[int, int], rng: np.random.Generator, cells: int = 6) -> np.ndarray:
    h, w = shape
    coarse = rng.standard_normal((cells, cells)).astype(np.float32)
    return cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)


def _ellipse(img: np.ndarray, centre, axes, value: float, angle: float = 0.0) -> None:
    c = (int(round(centre[0] * 8)), int(round(centre[1] * 8)))
    a = (max(1, int(round(axes[0] * 8))), max(1, int(round(axes[1] * 8))))
    cv2.ellipse(img, c, a, angle, 0, 360, float(value), thickness=-1, lineType=cv2.LINE_8, shift=3)


def _smooth_patches(body: np.ndarray, share: float, rng: np.random.Generator, person_px: float) -> np.ndarray:
    """(H, W) bool: smooth patches covering about ``share`` of ``body`` (bool), a limb's size across."""
    h, w = body.shape
    cells = int(np.clip(max(h, w) / max(0.12 * person_px, 2.0), 3, 64))
    field = _smooth_noise((h, w), rng, cells=cells)
    inside = field[body]
    if inside.size == 0:
        return np.zeros_like(body)
    return body & (field <= np.quantile(inside, share))


def _plate_ghost(m: np.ndarray, rng: np.random.Generator, noise: MatteNoise, s: float) -> np.ndarray:
    """``m`` with an estimated plate's ghost of the performer: the silhouette moved, lost where it
    overlaps the body (the plate holds the person there too), foreground where it does not."""
    h, w = m.shape
    d = rng.uniform(*noise.ghost_shift) * s
    a = rng.uniform(0, 2 * np.pi)
    scale = rng.uniform(0.95, 1.05)
    ys, xs = np.nonzero(m > 0.5)
    c = (float(xs.mean()), float(ys.mean())) if len(xs) else (w / 2, h / 2)
    warp = cv2.getRotationMatrix2D(c, rng.uniform(-8, 8), scale)
    warp[:, 2] += (d * np.cos(a), d * np.sin(a))
    ghost = cv2.warpAffine(m, warp, (w, h), flags=cv2.INTER_LINEAR, borderValue=0.0)
    both = np.minimum(m, ghost)
    lost = both * rng.uniform(0.4, 1.0) * (_smooth_noise((h, w), rng) > rng.uniform(-1.0, 0.5))
    return np.clip(np.maximum(m - lost, (ghost - m) * rng.uniform(0.5, 1.0)), 0.0, 1.0)


def corrupt_matte(mask: np.ndarray, rng: np.random.Generator, noise: MatteNoise, *, person_px: float,
                  keypoints: np.ndarray | None = None, extra: np.ndarray | None = None) -> np.ndarray:
    """A soft matte with realistic errors from a true silhouette.

    Parameters
    ----------
    mask : (H, W) ndarray
        True silhouette, 0/1.
    rng : numpy.random.Generator
    noise : MatteNoise
    person_px : float
        The person's height in this image, pixels (sets the size of every error).
    keypoints : (26, 2 or 3) ndarray, optional
        True 2D joints (CONTRACT §4 order), pixels: where a lost limb and the floor shadow go.
    extra : (H, W) ndarray, optional
        Another silhouette to add (a bystander), 0/1.

    Returns
    -------
    (H, W) float32 ndarray
        Foreground probability in [0, 1].
    """
    m = np.asarray(mask, dtype=np.float32)
    if m.ndim != 2:
        raise ShapeError(f"corrupt_matte: expected a (H, W) mask, got {m.shape}")
    h, w = m.shape
    s = max(float(person_px), 4.0)
    no_plate = rng.random() < noise.no_plate
    if extra is not None:
        m = np.maximum(m, np.asarray(extra, dtype=np.float32))
    kp = None if keypoints is None else np.asarray(keypoints, dtype=np.float64)[:, :2]
    if kp is not None and rng.random() < noise.lost_limb:
        j = int(rng.choice([19, 24, 8, 13, 18, 23]))  # a wrist, an ankle or an elbow
        if np.isfinite(kp[j]).all():
            cv2.circle(m, (int(kp[j, 0]), int(kp[j, 1])), max(1, int(rng.uniform(0.04, 0.09) * s)), 0.0, -1)
    if rng.random() < noise.holes or no_plate:
        ys, xs = np.nonzero(m > 0.5)
        for _ in range(int(rng.integers(1, 4)) if len(ys) else 0):
            i = int(rng.integers(len(ys)))
            hole = np.zeros_like(m)
            _ellipse(hole, (xs[i], ys[i]), rng.uniform(0.015, 0.07, 2) * s, 1.0, rng.uniform(0, 180))
            m *= 1.0 - hole * rng.uniform(0.5, 1.0)
    if noise.camouflage > 0 and rng.random() < noise.camouflage:
        patches = _smooth_patches(m > 0.5, rng.uniform(*noise.camouflage_share), rng, s)
        m = np.where(patches, m * rng.uniform(0.0, 0.4), m).astype(np.float32)
    if no_plate:
        m = _plate_ghost(m, rng, noise, s).astype(np.float32)
    if kp is not None and rng.random() < noise.shadow:
        feet = kp[[8, 9, 13, 14]]
        feet = feet[np.isfinite(feet).all(axis=1)]
        if len(feet):
            c = feet.mean(axis=0) + np.array([rng.normal(0, 0.05), 0.02]) * s
            shadow = np.zeros_like(m)
            _ellipse(shadow, c, (rng.uniform(0.12, 0.35) * s, rng.uniform(0.02, 0.06) * s), rng.uniform(0.3, 0.8))
            m = np.maximum(m, shadow)
    if rng.random() < noise.blobs:
        for _ in range(int(rng.integers(1, 3))):
            blob = np.zeros_like(m)
            _ellipse(blob, (rng.uniform(0, w), rng.uniform(0, h)), rng.uniform(0.03, 0.2, 2) * s,
                     rng.uniform(0.5, 1.0), rng.uniform(0, 180))
            m = np.maximum(m, blob)
    sigma = rng.uniform(*noise.edge_blur) * s
    if sigma > 0.3:
        m = cv2.GaussianBlur(m, (0, 0), sigma)
    fg = rng.uniform(*noise.foreground)
    bg = rng.uniform(*noise.background) * (1.5 if no_plate else 1.0)
    out = bg + (fg - bg) * m
    amp = rng.uniform(*noise.background_noise) * (2.0 if no_plate else 1.0)
    if amp > 0:
        out += amp * _smooth_noise((h, w), rng) * (1.0 - m)
    return np.clip(out, 0.0, 1.0).astype(np.float32)
