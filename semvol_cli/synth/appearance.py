"""How a rasterized body is dressed: clothing, skin and hair, with procedural textures.

Pure numpy.  Colours are BGR floats in 0..255 as in OpenCV; world
frame as in CONTRACT §2 (metres, Z up, the floor at ``z = floor_z``, 0 by default).

Everything random is drawn from a :class:`numpy.random.Generator` the caller passes, and every
drawn choice is a frozen dataclass with ``to_dict()``/``from_dict()``, so a capture can record
exactly how it was dressed and be rendered again bit for bit.  How it is lit, shaded and
photographed is :mod:`semvol_cli.synth.lighting`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from semvol_cli.errors import ParameterError, ShapeError, check_shape
from semvol_cli.synth.analytic import FLOOR_BGR
from semvol_cli.synth.raster import Fragments

__all__ = ["Appearance", "REGIONS", "TEXTURES", "Texture", "random_appearance"]

#: body regions, in the order of the integer region labels the caller gives per vertex
REGIONS = ("skin", "top", "trousers", "shoes", "hair")
#: procedural texture kinds
TEXTURES = ("plain", "stripes", "checks", "noise")


def _bgr(name: str, value: Any) -> tuple[float, float, float]:
    c = tuple(float(v) for v in np.asarray(value, dtype=np.float64).reshape(-1))
    if len(c) != 3 or not all(0.0 <= v <= 255.0 for v in c):
        raise ParameterError(f"{name}: expected three BGR values in 0..255, got {value}")
    return c  # type: ignore[return-value]


# ------------------------------------------------------------------------------------ noise
_M = (np.uint64(0x9E3779B97F4A7C15), np.uint64(0xC2B2AE3D27D4EB4F), np.uint64(0x165667B19E3779F9))


def _hash3(i: np.ndarray, j: np.ndarray, k: np.ndarray, seed: int) -> np.ndarray:
    """Deterministic values in [0, 1) of integer lattice points (a splitmix64 finaliser)."""
    x = (i.astype(np.int64).astype(np.uint64) * _M[0] + j.astype(np.int64).astype(np.uint64)
         * _M[1] + k.astype(np.int64).astype(np.uint64) * _M[2]
         + np.uint64((int(seed) * 0x632BE59BD9B4E019) & 0xFFFFFFFFFFFFFFFF))
    x ^= x >> np.uint64(30)
    x *= np.uint64(0xBF58476D1CE4E5B9)
    x ^= x >> np.uint64(27)
    x *= np.uint64(0x94D049BB133111EB)
    x ^= x >> np.uint64(31)
    return (x >> np.uint64(11)).astype(np.float64) / float(2**53)


def _value_noise3(p: np.ndarray, seed: int) -> np.ndarray:
    """(N,) smooth value noise in [0, 1) of points (N, 3) with unit lattice spacing."""
    base = np.floor(p)
    f = p - base
    f = f * f * (3.0 - 2.0 * f)
    i, j, k = base[:, 0], base[:, 1], base[:, 2]
    out = np.zeros(p.shape[0])
    for di in (0, 1):
        wi = f[:, 0] if di else 1.0 - f[:, 0]
        for dj in (0, 1):
            wj = f[:, 1] if dj else 1.0 - f[:, 1]
            for dk in (0, 1):
                wk = f[:, 2] if dk else 1.0 - f[:, 2]
                out += wi * wj * wk * _hash3(i + di, j + dj, k + dk, seed)
    return out


# ------------------------------------------------------------------------------------ clothing
@dataclass(frozen=True, kw_only=True)
class Texture:
    """A procedural solid texture, evaluated at surface points in metres.

    Parameters
    ----------
    kind : str
        One of :data:`TEXTURES`: ``plain``; ``stripes`` (bands across ``axis``, half of each
        period in ``colour2``); ``checks`` (a 3D checkerboard of cubes of side ``period_m / 2``);
        ``noise`` (mottling between ``colour`` and ``colour2``).
    colour, colour2 : (float, float, float)
        BGR in 0..255.
    period_m : float
        Period of the stripes or checks, or feature size of the noise, in metres.
    axis : (float, float, float)
        Unit direction across the stripes (surface coordinates, usually rest-pose world).
    grain : float
        Relative brightness variation of a fine fabric or skin noise on top (0 for none).
    seed : int
        Seed of the noise.
    """

    kind: str = "plain"
    colour: tuple[float, float, float] = (128.0, 128.0, 128.0)
    colour2: tuple[float, float, float] = (128.0, 128.0, 128.0)
    period_m: float = 0.06
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    grain: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in TEXTURES:
            raise ParameterError(f"texture kind {self.kind!r} is unknown; use one of {TEXTURES}")
        object.__setattr__(self, "colour", _bgr("texture colour", self.colour))
        object.__setattr__(self, "colour2", _bgr("texture colour2", self.colour2))
        a = np.asarray(self.axis, dtype=np.float64).reshape(-1)
        if a.size != 3 or not np.linalg.norm(a) > 0:
            raise ParameterError(f"texture axis must be a non-zero 3-vector, got {self.axis}")
        object.__setattr__(self, "axis", tuple(float(v) for v in a / np.linalg.norm(a)))
        object.__setattr__(self, "period_m", float(self.period_m))
        object.__setattr__(self, "grain", float(self.grain))
        object.__setattr__(self, "seed", int(self.seed))
        if not self.period_m > 0 or not 0 <= self.grain < 1:
            raise ParameterError("texture period_m must be positive and grain in [0, 1)")

    def evaluate(self, points: np.ndarray) -> np.ndarray:
        """Albedo at surface points.

        Parameters
        ----------
        points : (N, 3) ndarray
            Surface coordinates in metres (rest-pose positions, so the pattern moves with the
            cloth).

        Returns
        -------
        (N, 3) float64 ndarray
            BGR in 0..255.
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        c1, c2 = np.array(self.colour), np.array(self.colour2)
        if self.kind == "stripes":
            t = ((p @ np.array(self.axis)) / self.period_m) % 1.0
            mix = (t >= 0.5).astype(np.float64)
        elif self.kind == "checks":
            cells = np.floor(p / (0.5 * self.period_m)).sum(axis=1)
            mix = (cells % 2.0).astype(np.float64)
        elif self.kind == "noise":
            mix = np.clip(1.6 * (_value_noise3(p / self.period_m, self.seed) - 0.5) + 0.5, 0, 1)
        else:
            mix = np.zeros(p.shape[0])
        col = c1 + mix[:, None] * (c2 - c1)
        if self.grain > 0:
            g = _value_noise3(p / 0.004, self.seed + 1) - 0.5
            col = col * (1.0 + 2.0 * self.grain * g)[:, None]
        return np.clip(col, 0.0, 255.0)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON description that :meth:`from_dict` reads back exactly."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Texture:
        """Inverse of :meth:`to_dict`."""
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in data.items()})


@dataclass(frozen=True, kw_only=True)
class Appearance:
    """How the subject is dressed: one :class:`Texture` per region of :data:`REGIONS`.

    Parameters
    ----------
    skin, top, trousers, shoes, hair : Texture
    matches_background : tuple of str
        Regions dressed in the background colour on purpose (recorded; a matting stress test).
    sleeves, legs : {"long", "short"}
        Cut of the top and the trousers, used by :meth:`clothing_regions`.
    """

    skin: Texture = field(default_factory=Texture)
    top: Texture = field(default_factory=Texture)
    trousers: Texture = field(default_factory=Texture)
    shoes: Texture = field(default_factory=Texture)
    hair: Texture = field(default_factory=Texture)
    matches_background: tuple[str, ...] = ()
    sleeves: str = "long"
    legs: str = "long"

    def __post_init__(self) -> None:
        object.__setattr__(self, "matches_background", tuple(self.matches_background))
        if self.sleeves not in ("long", "short") or self.legs not in ("long", "short"):
            raise ParameterError(f"sleeves and legs must be 'long' or 'short', got {self.sleeves!r}, "
                                 f"{self.legs!r}")
        bad = set(self.matches_background) - set(REGIONS)
        if bad:
            raise ParameterError(f"matches_background: unknown regions {sorted(bad)}; use {REGIONS}")

    @property
    def textures(self) -> tuple[Texture, ...]:
        """The textures in the order of :data:`REGIONS`."""
        return tuple(getattr(self, r) for r in REGIONS)

    def albedo(self, regions: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Albedo at points of known region.

        Parameters
        ----------
        regions : (N,) int ndarray
            Region label of each point, an index into :data:`REGIONS`.
        points : (N, 3) ndarray
            Surface coordinates in metres.

        Returns
        -------
        (N, 3) float64 ndarray
            BGR in 0..255.
        """
        reg = np.asarray(regions).reshape(-1)
        p = np.asarray(points, dtype=np.float64)
        check_shape("points", p, (reg.size, 3))
        if reg.size and (reg.min() < 0 or reg.max() >= len(REGIONS)):
            raise ShapeError(f"regions: labels must lie in 0..{len(REGIONS) - 1} ({REGIONS})")
        out = np.empty((reg.size, 3))
        for r, tex in enumerate(self.textures):
            sel = reg == r
            if np.any(sel):
                out[sel] = tex.evaluate(p[sel])
        return out

    def clothing_regions(self, body_regions: np.ndarray, names: tuple[str, ...], *,
                         vertices: np.ndarray | None = None,
                         facing: tuple[float, float, float] = (0.0, -1.0, 0.0)) -> np.ndarray:
        """Clothing region labels (:data:`REGIONS`) from anatomical ones.

        Parameters
        ----------
        body_regions : (V,) int ndarray
            Anatomical label per vertex, an index into ``names``.
        names : tuple of str
            Anatomical region names, e.g. ``semvol_cli.io.body.REGION_NAMES``: head, neck, torso,
            pelvis, upper_arm, forearm, hand, thigh, shin, foot (others count as skin).
        vertices : (V, 3) ndarray, optional
            Rest-pose positions (metres, Z up); with them the top and back of the head become
            hair.
        facing : (3,) float
            Direction the rest-pose face looks to (the packaged body faces -y).

        Returns
        -------
        (V,) int64 ndarray
        """
        cut = {"torso": "top", "upper_arm": "top", "pelvis": "trousers", "thigh": "trousers",
               "foot": "shoes", "forearm": "top" if self.sleeves == "long" else "skin",
               "shin": "trousers" if self.legs == "long" else "skin"}
        table = np.array([REGIONS.index(cut.get(n, "skin")) for n in names] or [0])
        labels = table[np.asarray(body_regions, dtype=np.int64)]
        if vertices is not None and "head" in names:
            v = np.asarray(vertices, dtype=np.float64)
            check_shape("vertices", v, (labels.size, 3))
            head = np.asarray(body_regions) == names.index("head")
            if np.any(head):
                top = v[head, 2].max()
                ahead = (v - v[head].mean(axis=0)) @ np.asarray(facing, dtype=np.float64)
                hair = head & ((v[:, 2] > top - 0.05) | ((ahead < 0.0) & (v[:, 2] > top - 0.17)))
                labels[hair] = REGIONS.index("hair")
        return labels

    def pixel_albedo(self, fragments: Fragments, regions: np.ndarray,
                     surface: np.ndarray) -> np.ndarray:
        """Albedo image: textures evaluated at every covered pixel (sharp patterns).

        Parameters
        ----------
        fragments : Fragments
        regions : (V,) int ndarray
            Region label per mesh vertex; a pixel takes the label of its triangle's vertex with
            the largest barycentric weight.
        surface : (V, 3) ndarray
            Surface coordinates per vertex in metres (rest pose), interpolated per pixel.

        Returns
        -------
        (H, W, 3) float32 ndarray
            BGR in 0..255, zeros where no triangle covers the pixel.
        """
        reg = np.asarray(regions).reshape(-1)
        check_shape("surface", np.asarray(surface), (reg.size, 3))
        pix = fragments.pixels()
        tri = fragments.faces[fragments.face.reshape(-1)[pix]]
        corner = np.argmax(fragments.bary.reshape(-1, 3)[pix], axis=1)
        pixel_regions = reg[tri[np.arange(pix.size), corner]]
        out = np.zeros((fragments.face.size, 3), dtype=np.float32)
        out[pix] = self.albedo(pixel_regions, fragments.interpolate(surface, pix))
        return out.reshape(*fragments.shape, 3)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON description that :meth:`from_dict` reads back exactly."""
        d: dict[str, Any] = {r: getattr(self, r).to_dict() for r in REGIONS}
        d["matches_background"] = list(self.matches_background)
        d["sleeves"], d["legs"] = self.sleeves, self.legs
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Appearance:
        """Inverse of :meth:`to_dict`."""
        return cls(**{r: Texture.from_dict(data[r]) for r in REGIONS},
                   matches_background=tuple(data.get("matches_background", ())),
                   sleeves=data.get("sleeves", "long"), legs=data.get("legs", "long"))


# skin tones from light to deep (BGR); a tone is drawn between two neighbours
_SKIN = np.array([(190, 210, 245), (150, 185, 230), (115, 150, 200), (80, 110, 160),
                  (55, 75, 115), (40, 52, 80)], float)
_CLOTH = np.array([(40, 35, 30), (235, 235, 235), (120, 120, 120), (110, 60, 30), (140, 90, 50),
                   (45, 45, 170), (40, 40, 110), (60, 110, 60), (110, 170, 200), (70, 140, 190),
                   (150, 110, 160), (60, 180, 220), (95, 80, 70), (200, 160, 120)], float)
_HAIR = np.array([(20, 22, 25), (30, 45, 70), (60, 95, 140), (120, 170, 200), (150, 150, 155)],
                 float)


def _pick(rng: np.random.Generator, palette: np.ndarray, jitter: float) -> np.ndarray:
    c = palette[rng.integers(len(palette))] * (1 + rng.normal(0, jitter, 3))
    return np.clip(c, 0, 255)


def _cloth_texture(rng, colour, kinds, probs, seed) -> Texture:
    kind = str(rng.choice(kinds, p=probs))
    second = _pick(rng, _CLOTH, 0.05) if kind in ("stripes", "checks") else colour * rng.uniform(
        0.6, 0.85)
    axis = (0.0, 0.0, 1.0) if rng.random() < 0.75 else (1.0, 0.0, 0.0)
    return Texture(kind=kind, colour=colour, colour2=second, period_m=rng.uniform(0.03, 0.12),
                   axis=axis, grain=rng.uniform(0.02, 0.08), seed=seed)


def random_appearance(
    rng: np.random.Generator,
    *,
    background_bgr: Any = FLOOR_BGR,
    match_probability: float = 0.3,
    shading_level: float = 0.85,
) -> Appearance:
    """A random outfit and skin tone.

    Parameters
    ----------
    rng : numpy.random.Generator
        The only source of randomness: the same generator state gives the same appearance.
    background_bgr : (3,) array_like, optional
        Colour of the background the subject stands on (default the analytic room's floor).
        Each of top, trousers and shoes independently, with ``match_probability``, is dressed in
        it (divided by ``shading_level`` so that it matches once lit): foreground and background
        then differ in texture and shading only.  None disables this.
    match_probability : float
        Chance per clothing region of matching the background.
    shading_level : float
        Typical Lambert factor of the lit body, used to match the background after shading.

    Returns
    -------
    Appearance
    """
    seeds = rng.integers(0, 2**31, 5)
    tone = rng.uniform(0, len(_SKIN) - 1)
    lo = int(np.floor(tone))
    skin_c = _SKIN[lo] + (tone - lo) * (_SKIN[min(lo + 1, len(_SKIN) - 1)] - _SKIN[lo])
    skin = Texture(kind="noise", colour=skin_c, colour2=skin_c * 0.93, period_m=0.05,
                   grain=0.02, seed=int(seeds[0]))
    hair_c = _pick(rng, _HAIR, 0.08)
    hair = Texture(kind="noise", colour=hair_c, colour2=hair_c * 0.7, period_m=0.01, grain=0.1,
                   seed=int(seeds[1]))
    kinds = ["plain", "stripes", "checks", "noise"]
    top = _cloth_texture(rng, _pick(rng, _CLOTH, 0.08), kinds, [0.4, 0.25, 0.15, 0.2],
                         int(seeds[2]))
    trousers = _cloth_texture(rng, _pick(rng, _CLOTH, 0.08), kinds, [0.5, 0.1, 0.1, 0.3],
                              int(seeds[3]))
    shoes = _cloth_texture(rng, _pick(rng, _CLOTH, 0.05), kinds, [0.8, 0.0, 0.0, 0.2],
                           int(seeds[4]))
    outfit = {"top": top, "trousers": trousers, "shoes": shoes}
    sleeves = "short" if rng.random() < 0.35 else "long"
    legs = "short" if rng.random() < 0.2 else "long"
    matched = []
    draws = rng.random(3)
    if background_bgr is not None:
        bg = np.clip(np.asarray(_bgr("background_bgr", background_bgr)) / shading_level, 0, 255)
        for (name, tex), u in zip(outfit.items(), draws, strict=True):
            if u < match_probability:
                matched.append(name)
                outfit[name] = Texture(kind="plain", colour=bg, colour2=bg, grain=tex.grain,
                                       seed=tex.seed)
    return Appearance(skin=skin, hair=hair, matches_background=tuple(matched), sleeves=sleeves,
                      legs=legs, **outfit)
