"""An analytic synthetic scene: a capsule person in a textured room, rendered by exact ray casting.

Pure numpy.  World frame as in CONTRACT §2: metres, right-handed, Z up, floor at z = 0.  Colours are
BGR in 0..255, like OpenCV images.

The body is a union of capsules (segment plus radius) and one axis-aligned ellipsoid (the head), so
its occupancy and its silhouettes are known exactly: :meth:`CapsuleBody.occupancy` is the inside
test, and the mask that :func:`render` returns is True exactly where the ray through a pixel centre
meets the body.  The room (:func:`textured_background`) is a box with a tiled floor and cluttered
walls, textured procedurally in world coordinates so that every camera sees the same room.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from semvol_cli.errors import ParameterError, ShapeError, check_shape
from semvol_cli.geometry.camera import Camera

__all__ = [
    "Capsule",
    "CapsuleBody",
    "Ellipsoid",
    "FLOOR_BGR",
    "intersect_rays",
    "render",
    "textured_background",
]

#: half the side of the square room, metres (walls at x, y = +-ROOM_HALF_M)
ROOM_HALF_M = 7.0
#: ceiling height, metres
ROOM_HEIGHT_M = 4.0
#: mean colour of the floor tiles (BGR); the lower legs are dressed close to it on purpose
FLOOR_BGR = (118.0, 134.0, 146.0)
#: direction towards the light (world), for Lambert shading of the body
_LIGHT = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
_AMBIENT, _DIFFUSE = 0.5, 0.55
_REST_HEIGHT_M = 1.75


def _vec3(name: str, value: Any) -> np.ndarray:
    a = np.array(value, dtype=np.float64).reshape(-1)
    check_shape(name, a, (3,))
    a.setflags(write=False)
    return a


def _colour(value: Any) -> tuple[int, int, int]:
    c = tuple(int(round(float(v))) for v in value)
    if len(c) != 3 or min(c) < 0 or max(c) > 255:
        raise ShapeError(f"colour: expected three BGR values in 0..255, got {value}")
    return c  # type: ignore[return-value]


@dataclass(frozen=True, kw_only=True, eq=False)
class Capsule:
    """The points within ``radius`` of the segment ``p0``-``p1``.

    Parameters
    ----------
    name : str
        Body part, e.g. ``"upper_arm_l"``.
    p0, p1 : (3,) ndarray
        Segment ends in world metres.
    radius : float
        Metres, positive.
    colour : (int, int, int)
        Unlit BGR colour.
    """

    name: str
    p0: np.ndarray
    p1: np.ndarray
    radius: float
    colour: tuple[int, int, int]

    def __post_init__(self) -> None:
        object.__setattr__(self, "p0", _vec3(f"{self.name}.p0", self.p0))
        object.__setattr__(self, "p1", _vec3(f"{self.name}.p1", self.p1))
        object.__setattr__(self, "radius", float(self.radius))
        object.__setattr__(self, "colour", _colour(self.colour))
        if not self.radius > 0:
            raise ShapeError(f"{self.name}: capsule radius must be positive, got {self.radius}")


@dataclass(frozen=True, kw_only=True, eq=False)
class Ellipsoid:
    """The axis-aligned ellipsoid ``sum(((x - centre) / radii)**2) <= 1``.

    Parameters
    ----------
    name : str
    centre : (3,) ndarray
        World metres.
    radii : (3,) ndarray
        Semi-axes along world x, y, z in metres, positive.
    colour : (int, int, int)
        Unlit BGR colour.
    """

    name: str
    centre: np.ndarray
    radii: np.ndarray
    colour: tuple[int, int, int]

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _vec3(f"{self.name}.centre", self.centre))
        object.__setattr__(self, "radii", _vec3(f"{self.name}.radii", self.radii))
        object.__setattr__(self, "colour", _colour(self.colour))
        if not np.all(self.radii > 0):
            raise ShapeError(f"{self.name}: ellipsoid radii must be positive, got {self.radii}")


# ------------------------------------------------------------------------------------ the person
_SKIN = (140, 172, 224)
_SHIRT = (45, 45, 170)
_SHORTS = (80, 50, 40)
_SHOES = (60, 60, 60)
#: trousers below the knee, close to the floor colour once shaded: a realistic matting failure
_TROUSERS = (186, 210, 228)


def _walking_parts(t: float, height: float) -> tuple[tuple[Capsule, ...], Ellipsoid]:
    """Capsules and head of the walking model at time ``t`` (seconds)."""
    s = height / _REST_HEIGHT_M
    # slow bounded drift across the floor and a slowly turning heading
    root = np.array([0.6 * np.sin(1.6 * (t - 0.18)), 0.15 * np.sin(0.8 * (t - 0.18)), 0.0])
    yaw = 0.3 + 0.1 * np.sin(0.9 * t)
    fwd = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    left = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    phase = 2.0 * np.pi * t / 1.1 - np.pi / 3.0

    def world(f: float, lat: float, z: float) -> np.ndarray:
        return root + s * (f * fwd + lat * left) + np.array([0.0, 0.0, s * z])

    def along(angle: float, out: float = 0.0) -> np.ndarray:
        """Unit body-frame (forward, left, up) direction swung ``angle`` rad forward from down."""
        d = np.array([np.sin(angle), out, -np.cos(angle)])
        return d / np.linalg.norm(d)

    caps: list[Capsule] = []

    def add(name: str, a: np.ndarray, b: np.ndarray, r: float, colour: tuple[int, int, int]):
        caps.append(Capsule(name=name, p0=world(*a), p1=world(*b), radius=r * s, colour=colour))

    swing = 0.42 * np.sin(phase)
    for side, sign in (("l", 1.0), ("r", -1.0)):
        hip_flex = sign * swing
        knee_flex = 0.08 + 0.6 * max(0.0, sign * np.cos(phase))
        hip = np.array([0.0, sign * 0.095, 0.92])
        knee = hip + 0.42 * along(hip_flex)
        ankle = knee + 0.415 * along(hip_flex - knee_flex)
        add(f"upper_leg_{side}", hip, knee, 0.075, _SHORTS)
        add(f"lower_leg_{side}", knee, ankle, 0.055, _TROUSERS)
        add(f"foot_{side}", ankle + [-0.055, 0.0, -0.04], ankle + [0.15, sign * 0.01, -0.04],
            0.04, _SHOES)
        arm = -0.7 * sign * swing
        elbow_flex = 0.25 + 0.6 * max(0.0, arm)
        shoulder = np.array([0.0, sign * 0.235, 1.42])
        elbow = shoulder + 0.29 * along(arm, sign * 0.06)
        wrist = elbow + 0.30 * along(arm + elbow_flex, sign * 0.04)
        add(f"upper_arm_{side}", shoulder, elbow, 0.047, _SHIRT)
        add(f"lower_arm_{side}", elbow, wrist, 0.038, _SKIN)
        add(f"torso_{side}", np.array([0.0, sign * 0.075, 0.93]),
            np.array([0.0, sign * 0.075, 1.36]), 0.115, _SHIRT)
    add("neck", np.array([0.01, 0.0, 1.42]), np.array([0.015, 0.0, 1.53]), 0.055, _SKIN)
    # the lowest foot rests 5 mm above the floor: the pelvis drops as the legs spread
    drop = np.array([0.0, 0.0, min(min(c.p0[2], c.p1[2]) - c.radius for c in caps) - 0.005 * s])
    caps = [Capsule(name=c.name, p0=c.p0 - drop, p1=c.p1 - drop, radius=c.radius,
                    colour=c.colour) for c in caps]
    head = Ellipsoid(name="head", centre=world(0.015, 0.0, 1.635) - drop,
                     radii=np.array([0.09, 0.09, 0.115]) * s, colour=_SKIN)
    return tuple(caps), head


@dataclass(frozen=True, kw_only=True, eq=False)
class CapsuleBody:
    """A person made of capsules and an ellipsoid head, one instant of a walking motion.

    Build one with :meth:`walking`; :meth:`posed` gives the same person at another time.

    Parameters
    ----------
    capsules : tuple of Capsule
        Torso halves, neck, upper and lower arms, upper and lower legs, feet.
    head : Ellipsoid
    height : float
        Standing height of the model in metres (top of the head at rest).
    time : float
        Time of the pose in seconds.
    """

    capsules: tuple[Capsule, ...]
    head: Ellipsoid
    height: float = _REST_HEIGHT_M
    time: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "capsules", tuple(self.capsules))

    # ---------------------------------------------------------------- construction
    @classmethod
    def walking(cls, t: float = 0.0, *, height: float = _REST_HEIGHT_M) -> CapsuleBody:
        """The walking-in-place model at time ``t``.

        Legs swing (+-24 degrees at the hip, knees bend in the swing phase, a 1.1 s stride), arms
        swing against the legs, and the whole body drifts on a bounded path across the floor
        (x = 0.6 sin(1.6 (t - 0.18)) m, so about 1 m/s as it crosses the origin at t = 0.18 s;
        about 0.35 m over the twelve frames of the example at 30 fps) while its heading turns
        slowly about 17 degrees from +x.  The lowest point stays 5 mm above the floor, so the
        pelvis drops as the legs spread.

        Parameters
        ----------
        t : float
            Time in seconds.
        height : float
            Standing height in metres; every length scales with it.
        """
        if not height > 0:
            raise ParameterError(f"height must be positive metres, got {height}")
        caps, head = _walking_parts(float(t), float(height))
        return cls(capsules=caps, head=head, height=float(height), time=float(t))

    def posed(self, t: float) -> CapsuleBody:
        """This person (same :attr:`height`) in the walking model at time ``t`` seconds."""
        return CapsuleBody.walking(t, height=self.height)

    # ---------------------------------------------------------------- queries
    @property
    def part_names(self) -> tuple[str, ...]:
        """Names of the parts, in the order of the part indices of :func:`intersect_rays`."""
        return tuple(c.name for c in self.capsules) + (self.head.name,)

    @property
    def part_colours(self) -> np.ndarray:
        """(P, 3) unlit BGR colours of the parts, float."""
        return np.array([c.colour for c in self.capsules] + [self.head.colour], dtype=np.float64)

    def bounds(self) -> np.ndarray:
        """(2, 3) exact axis-aligned bounding box ``[min, max]`` of the body in metres."""
        lo = [np.minimum(c.p0, c.p1) - c.radius for c in self.capsules]
        hi = [np.maximum(c.p0, c.p1) + c.radius for c in self.capsules]
        lo.append(self.head.centre - self.head.radii)
        hi.append(self.head.centre + self.head.radii)
        return np.stack([np.min(lo, axis=0), np.max(hi, axis=0)])

    def occupancy(self, points: np.ndarray) -> np.ndarray:
        """Exact inside test.

        Parameters
        ----------
        points : (..., 3) array_like
            World points in metres.

        Returns
        -------
        (...,) bool ndarray
            True where a point lies inside (or on) the body.
        """
        p = np.asarray(points, dtype=np.float64)
        if p.shape[-1:] != (3,):
            raise ShapeError(f"points: expected shape (..., 3), got {p.shape}")
        q = (p - self.head.centre) / self.head.radii
        inside = np.einsum("...i,...i->...", q, q) <= 1.0
        for c in self.capsules:
            ba = c.p1 - c.p0
            pa = p - c.p0
            h = np.clip((pa @ ba) / (ba @ ba), 0.0, 1.0)
            d = pa - h[..., None] * ba
            inside |= np.einsum("...i,...i->...", d, d) <= c.radius**2
        return inside

    # ---------------------------------------------------------------- serialisation
    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON description (lists of floats) that :meth:`from_dict` reads back exactly."""
        return {
            "height": self.height,
            "time": self.time,
            "capsules": [
                {"name": c.name, "p0": c.p0.tolist(), "p1": c.p1.tolist(), "radius": c.radius,
                 "colour_bgr": list(c.colour)}
                for c in self.capsules
            ],
            "head": {"name": self.head.name, "centre": self.head.centre.tolist(),
                     "radii": self.head.radii.tolist(), "colour_bgr": list(self.head.colour)},
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CapsuleBody:
        """Inverse of :meth:`to_dict`."""
        caps = tuple(
            Capsule(name=c["name"], p0=c["p0"], p1=c["p1"], radius=c["radius"],
                    colour=c["colour_bgr"])
            for c in data["capsules"]
        )
        h = data["head"]
        head = Ellipsoid(name=h["name"], centre=h["centre"], radii=h["radii"],
                         colour=h["colour_bgr"])
        return cls(capsules=caps, head=head, height=float(data.get("height", _REST_HEIGHT_M)),
                   time=float(data.get("time", 0.0)))


# ------------------------------------------------------------------------------------ ray casting
def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def _ray_sphere(o: np.ndarray, d: np.ndarray, centre: np.ndarray, r: float) -> np.ndarray:
    """(N,) nearest positive hit distance of unit rays with a sphere, inf on a miss."""
    oc = o - centre
    b = _dot(d, oc)
    h = b * b - (_dot(oc, oc) - r * r)
    t = -b - np.sqrt(np.maximum(h, 0.0))
    return np.where((h >= 0.0) & (t > 0.0), t, np.inf)


def _ray_capsule(o: np.ndarray, d: np.ndarray, c: Capsule) -> np.ndarray:
    """(N,) nearest positive hit of unit rays with a capsule, inf on a miss.

    The capsule is the union of a finite cylinder and two end spheres, so its first hit is the
    nearest of their first hits (the ray starts outside).
    """
    ba = c.p1 - c.p0
    baba = float(ba @ ba)
    oa = o - c.p0
    bard = d @ ba
    baoa = oa @ ba
    a = baba - bard * bard
    b = baba * _dot(d, oa) - baoa * bard
    cc = baba * _dot(oa, oa) - baoa * baoa - c.radius**2 * baba
    h = b * b - a * cc
    ok = (h >= 0.0) & (a > 1e-12 * baba)
    t = (-b - np.sqrt(np.maximum(h, 0.0))) / np.where(ok, a, 1.0)
    y = baoa + t * bard
    t_cyl = np.where(ok & (y > 0.0) & (y < baba) & (t > 0.0), t, np.inf)
    return np.minimum(t_cyl, np.minimum(_ray_sphere(o, d, c.p0, c.radius),
                                        _ray_sphere(o, d, c.p1, c.radius)))


def _ray_ellipsoid(o: np.ndarray, d: np.ndarray, e: Ellipsoid) -> np.ndarray:
    oq = (o - e.centre) / e.radii
    dq = d / e.radii
    a = _dot(dq, dq)
    b = _dot(dq, oq)
    h = b * b - a * (_dot(oq, oq) - 1.0)
    t = (-b - np.sqrt(np.maximum(h, 0.0))) / a
    return np.where((h >= 0.0) & (t > 0.0), t, np.inf)


def intersect_rays(
    body: CapsuleBody, origins: np.ndarray, directions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest intersections of rays with the body (exact; rays must start outside the body).

    Parameters
    ----------
    body : CapsuleBody
    origins : (3,) or (N, 3) ndarray
        Ray origins in world metres.
    directions : (N, 3) ndarray
        Ray directions (normalised here).

    Returns
    -------
    depth : (N,) ndarray
        Distance along the unit ray to the first hit in metres, inf on a miss.
    part : (N,) int ndarray
        Index into :attr:`CapsuleBody.part_names` of the part hit, -1 on a miss.
    normal : (N, 3) ndarray
        Outward unit surface normal at the hit (zeros on a miss).
    """
    d = np.asarray(directions, dtype=np.float64)
    check_shape("directions", d, (None, 3))
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    o = np.broadcast_to(np.asarray(origins, dtype=np.float64), d.shape)
    n = d.shape[0]
    # only rays through the bounding box can hit (slab test), which saves most of the work
    lo, hi = body.bounds()
    safe = np.where(np.abs(d) > 1e-30, d, 1e-30)
    t1, t2 = (lo - o) / safe, (hi - o) / safe
    near = np.max(np.minimum(t1, t2), axis=1)
    far = np.min(np.maximum(t1, t2), axis=1)
    cand = np.flatnonzero(far >= np.maximum(near, 0.0))
    depth = np.full(n, np.inf)
    part = np.full(n, -1)
    if cand.size:
        oc, dc = o[cand], d[cand]
        hits = [_ray_capsule(oc, dc, c) for c in body.capsules]
        hits = np.stack(hits + [_ray_ellipsoid(oc, dc, body.head)])
        best = np.argmin(hits, axis=0)
        depth[cand] = hits[best, np.arange(cand.size)]
        part[cand] = best
    missed = ~np.isfinite(depth)
    part = np.where(missed, -1, part)
    p = o + np.where(missed, 0.0, depth)[:, None] * d
    normal = np.zeros_like(d)
    for i, c in enumerate(body.capsules):
        sel = part == i
        if np.any(sel):
            ba = c.p1 - c.p0
            h = np.clip(((p[sel] - c.p0) @ ba) / (ba @ ba), 0.0, 1.0)
            normal[sel] = p[sel] - (c.p0 + h[:, None] * ba)
    sel = part == len(body.capsules)
    normal[sel] = (p[sel] - body.head.centre) / body.head.radii**2
    norm = np.linalg.norm(normal, axis=-1, keepdims=True)
    normal = np.divide(normal, norm, out=np.zeros_like(normal), where=norm > 0)
    return depth, part, normal


def _shade(body: CapsuleBody, part: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(N, 3) Lambert-shaded BGR of hits on ``part`` with ``normal``."""
    lam = _AMBIENT + _DIFFUSE * np.maximum(normal @ _LIGHT, 0.0)
    return body.part_colours[part] * lam[:, None]


def _floor_shadow(body: CapsuleBody, origin: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(N,) brightness factor in (0, 1] of the floor seen along rays: soft contact shadows."""
    factor = np.ones(d.shape[0])
    dz = d[:, 2]
    t = np.where(dz < -1e-9, -origin[2] / np.where(dz < -1e-9, dz, -1.0), np.inf)
    lo, hi = body.bounds()
    fin = np.isfinite(t)
    pts = origin[:2] + np.where(fin, t, 0.0)[:, None] * d[:, :2]
    near = fin & np.all((pts > lo[:2] - 1.0) & (pts < hi[:2] + 1.0), axis=1)
    if not np.any(near):
        return factor
    q = pts[near]
    light = np.ones(q.shape[0])
    for c in body.capsules:
        a, b = c.p0[:2], c.p1[:2]
        ab = b - a
        den = max(float(ab @ ab), 1e-12)
        h = np.clip(((q - a) @ ab) / den, 0.0, 1.0)
        dist = np.linalg.norm(q - (a + h[:, None] * ab), axis=1)
        lift = max(min(c.p0[2], c.p1[2]) - c.radius, 0.0)
        sigma = 0.03 + 0.3 * lift
        strength = 0.6 * np.exp(-lift / 0.25)
        out = np.maximum(dist - 0.6 * c.radius, 0.0)
        light *= 1.0 - strength * np.exp(-0.5 * (out / sigma) ** 2)
    factor[near] = np.maximum(light, 0.3)
    return factor


# ------------------------------------------------------------------------------------ the room
_M1, _M2, _M3 = np.uint64(0x9E3779B97F4A7C15), np.uint64(0xC2B2AE3D27D4EB4F), np.uint64(
    0x165667B19E3779F9)


def _hash01(i: np.ndarray, j: np.ndarray, seed: int, salt: int) -> np.ndarray:
    """Deterministic pseudo-random values in [0, 1) of integer lattice points (splitmix64)."""
    i = np.atleast_1d(np.asarray(i)).astype(np.int64).astype(np.uint64)
    j = np.atleast_1d(np.asarray(j)).astype(np.int64).astype(np.uint64)
    k = np.full(1, (int(seed) * 1_000_003 + int(salt)) & 0xFFFFFFFFFFFF, dtype=np.uint64)
    x = i * _M1 + j * _M2 + k * _M3
    x ^= x >> np.uint64(30)
    x *= np.uint64(0xBF58476D1CE4E5B9)
    x ^= x >> np.uint64(27)
    x *= np.uint64(0x94D049BB133111EB)
    x ^= x >> np.uint64(31)
    return (x >> np.uint64(11)).astype(np.float64) / float(2**53)


def _value_noise(u: np.ndarray, v: np.ndarray, seed: int, salt: int) -> np.ndarray:
    """Smooth value noise in [0, 1) with unit lattice spacing."""
    iu, iv = np.floor(u), np.floor(v)
    fu, fv = u - iu, v - iv
    fu, fv = fu * fu * (3 - 2 * fu), fv * fv * (3 - 2 * fv)
    n00, n10 = _hash01(iu, iv, seed, salt), _hash01(iu + 1, iv, seed, salt)
    n01, n11 = _hash01(iu, iv + 1, seed, salt), _hash01(iu + 1, iv + 1, seed, salt)
    return (n00 * (1 - fu) + n10 * fu) * (1 - fv) + (n01 * (1 - fu) + n11 * fu) * fv


_PALETTE = np.array([(40, 70, 110), (150, 95, 45), (70, 120, 60), (105, 105, 105),
                     (175, 200, 215), (35, 32, 30), (60, 60, 150), (190, 170, 120)], float)


def _floor_texture(x: np.ndarray, y: np.ndarray, seed: int) -> np.ndarray:
    tile = 0.6
    ix, iy = np.floor(x / tile), np.floor(y / tile)
    fx, fy = x / tile - ix, y / tile - iy
    col = np.array(FLOOR_BGR) + (_hash01(ix, iy, seed, 1) - 0.5)[:, None] * np.array([20, 22, 26])
    col = col * (1 + 0.12 * (_value_noise(x * 7, y * 7, seed, 2) - 0.5))[:, None]
    grout = np.minimum(np.minimum(fx, 1 - fx), np.minimum(fy, 1 - fy)) * tile < 0.009
    col[grout] = (78, 86, 92)
    light = 0.82 + 0.18 * np.exp(-(x * x + y * y) / 18.0)
    return col * light[:, None]


def _wall_texture(s: np.ndarray, z: np.ndarray, wall: np.ndarray, seed: int) -> np.ndarray:
    base = 185 + 35 * np.stack([_hash01(wall, 0, seed, 10 + k) for k in range(3)], axis=1)
    col = base * (1 + 0.08 * (_value_noise(s * 3, z * 3 + 17 * wall, seed, 11) - 0.5))[:, None]
    cell_w = 0.9
    cell = np.floor(s / cell_w)
    fs = s / cell_w - cell
    key = cell + 1000 * wall
    filled = _hash01(key, 0, seed, 12) < 0.6
    top = 0.4 + 1.8 * _hash01(key, 1, seed, 13)
    obj = filled & (fs > 0.06) & (fs < 0.94) & (z < top)
    pick = np.minimum((_hash01(key, 2, seed, 14) * len(_PALETTE)).astype(int), len(_PALETTE) - 1)
    shade = 0.85 + 0.3 * _value_noise(s * 9, z * 9, seed, 15)
    col = np.where(obj[:, None], _PALETTE[pick] * shade[:, None], col)
    shelf = obj & (np.abs(((z - 0.1) % 0.45) - 0.02) < 0.02)
    col[shelf] *= 0.45
    col[(z > 1.0) & (z < 1.05) & ~obj] *= 0.8
    col[z < 0.12] = (55, 58, 62)
    return col


def _room_colour(origin: np.ndarray, d: np.ndarray, seed: int) -> np.ndarray:
    """(N, 3) BGR of the room seen along unit rays ``d`` from ``origin`` inside the room."""
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = (np.sign(d[:, 0]) * ROOM_HALF_M - origin[0]) / d[:, 0]
        ty = (np.sign(d[:, 1]) * ROOM_HALF_M - origin[1]) / d[:, 1]
        tz = np.where(d[:, 2] < 0, -origin[2], ROOM_HEIGHT_M - origin[2]) / d[:, 2]
    ts = np.stack([tx, ty, tz])
    ts[~np.isfinite(ts) | (ts <= 0)] = np.inf
    which = np.argmin(ts, axis=0)
    t = ts[which, np.arange(d.shape[0])]
    p = origin + t[:, None] * d
    col = np.empty_like(d)
    floor = (which == 2) & (d[:, 2] < 0)
    ceiling = (which == 2) & ~floor
    col[floor] = _floor_texture(p[floor, 0], p[floor, 1], seed)
    col[ceiling] = 215 + 10 * _value_noise(p[ceiling, 0] * 2, p[ceiling, 1] * 2, seed, 20)[:, None]
    for axis in (0, 1):
        sel = which == axis
        wall = 2 * axis + (d[sel, axis] < 0)
        col[sel] = _wall_texture(p[sel, 1 - axis], p[sel, 2], wall, seed)
    return col


def _pixel_grid(camera: Camera) -> np.ndarray:
    """(H, W, 2) pixel-centre coordinates (x, y)."""
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64),
                       np.arange(camera.height, dtype=np.float64))
    return np.stack([u, v], axis=-1)


def textured_background(camera: Camera, seed: int = 0, *, supersample: int = 2) -> np.ndarray:
    """The empty room seen by ``camera``: a clean plate, consistent across cameras.

    Parameters
    ----------
    camera : Camera
        Must sit inside the room (|x|, |y| < 7 m, 0 < z < 4 m); lens distortion is honoured.
    seed : int
        Picks the tile variation, the wall clutter and the texture noise.
    supersample : int
        Rays per pixel along each axis (anti-aliasing).

    Returns
    -------
    (H, W, 3) uint8 ndarray
        BGR image, free of sensor noise and of the subject's shadow.
    """
    n = max(int(supersample), 1)
    offs = (np.arange(n) + 0.5) / n - 0.5
    ox, oy = np.meshgrid(offs, offs)
    sub = _pixel_grid(camera)[:, :, None, :] + np.stack([ox.ravel(), oy.ravel()], axis=-1)
    d = camera.pixel_rays(sub.reshape(-1, 2))
    col = _room_colour(camera.center, d, seed).reshape(camera.height, camera.width, n * n, 3)
    return np.clip(np.rint(col.mean(axis=2)), 0, 255).astype(np.uint8)


def _edges(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels whose 8-neighbourhood holds both values of ``mask``."""
    h, w = mask.shape
    m = np.pad(mask, 1, mode="edge")
    edge = np.zeros_like(mask)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            edge |= m[1 + dy:h + 1 + dy, 1 + dx:w + 1 + dx] != mask
    return edge


def render(
    camera: Camera,
    body: CapsuleBody,
    background_bgr: np.ndarray,
    *,
    noise_sigma: float = 2.0,
    seed: int | Sequence[int] | None = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Render the body in front of a clean plate by exact ray casting.

    Each pixel-centre ray (from :meth:`Camera.pixel_rays`, so lens distortion is honoured) is
    intersected with every part; the nearest hit is shaded (Lambert, one directional light).
    Pixels on the silhouette edge are anti-aliased with 2 x 2 sub-rays blended with the plate.
    Floor pixels near the body are darkened by a soft contact shadow, which the plate does not
    hold.  Gaussian sensor noise is added last.

    Parameters
    ----------
    camera : Camera
    body : CapsuleBody
    background_bgr : (H, W, 3) uint8 ndarray
        Clean plate of this camera, usually :func:`textured_background`.
    noise_sigma : float
        Standard deviation of the sensor noise in grey levels (0 for none).
    seed : int, sequence of int, or None
        Seed of the sensor noise (anything :func:`numpy.random.default_rng` takes).

    Returns
    -------
    image : (H, W, 3) uint8 ndarray
        BGR frame.
    mask : (H, W) bool ndarray
        True exactly where the ray through the pixel centre meets the body.
    """
    bg = np.asarray(background_bgr)
    check_shape("background_bgr", bg, (camera.height, camera.width, 3))
    grid = _pixel_grid(camera).reshape(-1, 2)
    origin = camera.center
    d = camera.pixel_rays(grid)
    _, part, normal = intersect_rays(body, origin, d)
    hit = part >= 0
    plate = bg.reshape(-1, 3).astype(np.float64) * _floor_shadow(body, origin, d)[:, None]
    colour = plate.copy()
    colour[hit] = _shade(body, part[hit], normal[hit])
    mask = hit.reshape(camera.height, camera.width)
    edge = np.flatnonzero(_edges(mask))
    if edge.size:
        offs = np.array([[-0.25, -0.25], [0.25, -0.25], [-0.25, 0.25], [0.25, 0.25]])
        sub = (grid[edge][:, None, :] + offs).reshape(-1, 2)
        _, spart, snormal = intersect_rays(body, origin, camera.pixel_rays(sub))
        scol = np.repeat(plate[edge], 4, axis=0)
        shit = spart >= 0
        scol[shit] = _shade(body, spart[shit], snormal[shit])
        colour[edge] = scol.reshape(-1, 4, 3).mean(axis=1)
    image = colour.reshape(camera.height, camera.width, 3)
    if noise_sigma > 0:
        image = image + np.random.default_rng(seed).normal(0.0, noise_sigma, image.shape)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8), mask
