"""A body shape from the skeleton: capsules of the body model's girths around the estimated joints.

The refined volume of the network is a 32³ grid of ~7 cm voxels, trained mostly for the joints:
from 2 cameras its surface breaks into pieces and loses limbs (docs/results.md, "Body shape"). The
joints are the pipeline's best output (fused with the 2D detections), and a body's girth along each
bone is nearly fixed for a given stature. This module turns each frame's 26 joints into an
occupancy field of the union of capsules -- one per bone of the kinematic tree
(:data:`~semvol_cli.imaging.joint_sets.BONES26`), of the radius that the body model's own surface
has around that bone (:func:`bone_radii`), scaled by the performer's size (:func:`size_scale`) --
sampled on a grid as fine as asked (2 cm by default) around the skeleton. Meshed at 0.5 it is one
watertight piece with the limbs attached whenever the skeleton is whole.

Pure numpy: the body model's rest joints and vertices are passed in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semvol_cli.errors import ParameterError, check_shape
from semvol_cli.imaging.joint_sets import BONES26
from semvol_cli.joints import JOINT_NAMES, N_JOINTS
from semvol_cli.volume.grid import VoxelGrid

__all__ = ["BodyShapeConfig", "body_occupancy", "bone_radii", "capsule_distance", "size_scale"]

#: the joint chains whose summed bone lengths measure a performer's size (pose-independent)
SIZE_CHAINS: tuple[tuple[str, ...], ...] = (
    ("Hips", "LowerBack", "Spine1", "Neck", "Head", "HeadEnd"),
    ("LeftUpLeg", "LeftLeg", "LeftFoot"), ("RightUpLeg", "RightLeg", "RightFoot"),
    ("LeftArm", "LeftForeArm", "LeftHand"), ("RightArm", "RightForeArm", "RightHand"),
)
#: joints that end the kinematic tree: their capsule stops at the joint (its segment is shortened
#: by the radius) instead of reaching a radius beyond it (the top of the head, the toes, fingertips)
LEAF_JOINTS = tuple(JOINT_NAMES.index(n) for n in ("HeadEnd", "LeftToeEnd", "RightToeEnd", "LeftHandEnd",
                                                    "RightHandEnd"))
#: bounds of the size scale (a child to a tall adult against the body model)
SCALE_RANGE = (0.5, 1.6)
#: finest and coarsest voxel of the field, metres
VOXEL_RANGE_M = (0.005, 0.1)


@dataclass(frozen=True, kw_only=True)
class BodyShapeConfig:
    """How :func:`body_occupancy` samples the capsules.

    Parameters
    ----------
    voxel_m : float
        Voxel edge of the field, metres (2 cm by default; 5 mm to 10 cm).
    margin_m : float
        Space left around the capsules' extent, metres.
    softness : float
        Width of the occupancy's transition from 1 to 0 across the surface, in voxels (a logistic
        of the signed distance), so that marching cubes places the surface between voxels.
    """

    voxel_m: float = 0.02
    margin_m: float = 0.05
    softness: float = 0.5

    def __post_init__(self) -> None:
        lo, hi = VOXEL_RANGE_M
        if not (np.isfinite(self.voxel_m) and lo <= self.voxel_m <= hi):
            raise ParameterError(f"body shape voxel {self.voxel_m} m: give {lo:g} to {hi:g} m")
        if not (np.isfinite(self.margin_m) and 0 <= self.margin_m <= 1):
            raise ParameterError(f"body shape margin {self.margin_m} m: give 0 to 1 m")
        if not (np.isfinite(self.softness) and 0 < self.softness <= 4):
            raise ParameterError(f"body shape softness {self.softness}: give (0, 4] voxels")


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) distances from ``points`` (N, 3) to the segment ``a``-``b``."""
    ab = b - a
    t = np.clip((points - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def _box_segment_distance(axes: list[np.ndarray], a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(nz, ny, nx) distances from the points of a box of voxels to the segment ``a``-``b``.

    The same distance as :func:`_segment_distance` of the box's points (to 1e-12 m), computed from
    the box's separable coordinates by broadcasting: ``|p - a|^2 - 2 t (p - a).ab + t^2 |ab|^2`` with
    ``t`` the clipped projection, no (N, 3) array of points.

    Parameters
    ----------
    axes : [x (nx,), y (ny,), z (nz,)] ndarrays
        The box's voxel coordinates along each world axis, metres.
    a, b : (3,) ndarray
        The segment's ends, metres.
    """
    ab = b - a
    length2 = max(float(ab @ ab), 1e-12)
    dx, dy, dz = (axes[k] - a[k] for k in range(3))
    plane = (dy * ab[1])[:, None] + dx * ab[0]  # (ny, nx)
    proj = (dz * ab[2])[:, None, None] + plane  # (p - a).ab, (nz, ny, nx)
    t = np.clip(proj / length2, 0.0, 1.0)
    square = (dz * dz)[:, None, None] + ((dy * dy)[:, None] + dx * dx)
    proj *= 2.0
    proj -= t * length2
    proj *= t
    square -= proj
    np.maximum(square, 0.0, out=square)  # rounding below zero on the axis
    return np.sqrt(square, out=square)


def _capsules(joints: np.ndarray, radii: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """(start, end, radius) of each bone with both ends finite; a leaf bone ends a radius short."""
    out = []
    for (a, b), r in zip(BONES26, np.asarray(radii, dtype=np.float64), strict=True):
        pa, pb = joints[a], joints[b]
        if not (np.all(np.isfinite(pa)) and np.all(np.isfinite(pb))):
            continue
        if b in LEAF_JOINTS:
            length = float(np.linalg.norm(pb - pa))
            pb = pa + (pb - pa) * max(length - r, 0.0) / max(length, 1e-12)
        out.append((pa, pb, float(r)))
    return out


def bone_radii(rest_joints: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """The body's girth around each bone: the median distance from the bone of the surface vertices
    nearest to it.

    Parameters
    ----------
    rest_joints : (26, 3) ndarray
        The body model's joints (CONTRACT §4), metres.
    vertices : (V, 3) ndarray
        Its surface in the same pose, metres.

    Returns
    -------
    (len(BONES26),) ndarray
        Radii in metres, in the order of :data:`BONES26`; a bone no vertex is nearest to gets
        the median of the others.
    """
    rest_joints = np.asarray(rest_joints, dtype=np.float64)
    vertices = np.asarray(vertices, dtype=np.float64)
    check_shape("rest_joints", rest_joints, (N_JOINTS, 3))
    check_shape("vertices", vertices, (None, 3))
    d = np.stack([_segment_distance(vertices, rest_joints[a], rest_joints[b]) for a, b in BONES26], axis=1)
    nearest = d.argmin(axis=1)
    radii = np.array([np.median(d[nearest == i, i]) if np.any(nearest == i) else np.nan
                      for i in range(len(BONES26))])
    return np.where(np.isfinite(radii), radii, np.nanmedian(radii))


def _chain_length(joints: np.ndarray) -> np.ndarray:
    """(...,) summed bone lengths of :data:`SIZE_CHAINS` (NaN where a joint is missing)."""
    total = 0.0
    for chain in SIZE_CHAINS:
        idx = [JOINT_NAMES.index(n) for n in chain]
        total = total + np.linalg.norm(np.diff(joints[..., idx, :], axis=-2), axis=-1).sum(axis=-1)
    return total


def size_scale(joints: np.ndarray, rest_joints: np.ndarray) -> float:
    """How much larger the performer is than the body model: the median over frames of the ratio
    of their spine, leg and arm lengths (bone lengths do not change with the pose).

    Parameters
    ----------
    joints : (T, 26, 3) or (26, 3) ndarray
        Estimated joints, metres; NaN where missing.
    rest_joints : (26, 3) ndarray

    Returns
    -------
    float
        In :data:`SCALE_RANGE`; 1 when no frame has the chains whole.
    """
    joints = np.asarray(joints, dtype=np.float64)
    joints = joints[None] if joints.ndim == 2 else joints
    check_shape("joints", joints, (None, N_JOINTS, 3))
    ratio = _chain_length(joints) / float(_chain_length(np.asarray(rest_joints, dtype=np.float64)))
    ratio = ratio[np.isfinite(ratio)]
    return float(np.clip(np.median(ratio), *SCALE_RANGE)) if ratio.size else 1.0


def capsule_distance(points: np.ndarray, joints: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Signed distance (metres, negative inside) from ``points`` to the union of the bones' capsules.

    Parameters
    ----------
    points : (N, 3) ndarray
    joints : (26, 3) ndarray
        One frame's joints; a bone with a non-finite end is left out.
    radii : (len(BONES26),) ndarray

    Returns
    -------
    (N,) ndarray
        ``inf`` where every bone is left out.
    """
    points = np.asarray(points, dtype=np.float64)
    check_shape("points", points, (None, 3))
    check_shape("joints", joints, (N_JOINTS, 3))
    check_shape("radii", radii, (len(BONES26),))
    best = np.full(points.shape[0], np.inf)
    for a, b, r in _capsules(joints, radii):
        best = np.minimum(best, _segment_distance(points, a, b) - r)
    return best


def body_occupancy(joints: np.ndarray, radii: np.ndarray,
                   config: BodyShapeConfig | None = None) -> tuple[np.ndarray, VoxelGrid] | None:
    """One frame's capsule body as an occupancy field on a grid around it.

    Parameters
    ----------
    joints : (26, 3) ndarray
        World metres; NaN where missing.
    radii : (len(BONES26),) ndarray
        Per-bone radii, metres (:func:`bone_radii` times :func:`size_scale`).
    config : BodyShapeConfig, optional

    Returns
    -------
    (volume, grid) or None
        ``volume`` (nz, ny, nx) float32 in [0, 1] (0.5 on the surface) and its placement; None
        when no bone has both ends.
    """
    config = config or BodyShapeConfig()
    joints = np.asarray(joints, dtype=np.float64)
    check_shape("joints", joints, (N_JOINTS, 3))
    check_shape("radii", radii, (len(BONES26),))
    capsules = _capsules(joints, radii)
    if not capsules:
        return None
    ends = np.array([e for a, b, _ in capsules for e in (a, b)])
    pad = max(r for _, _, r in capsules) + config.margin_m + 2 * config.voxel_m
    lo, hi = ends.min(axis=0) - pad, ends.max(axis=0) + pad
    s = config.voxel_m
    n = np.ceil((hi - lo) / s).astype(int) + 1  # voxels along x, y, z
    grid = VoxelGrid(origin=lo, voxel_size=s, shape=(int(n[2]), int(n[1]), int(n[0])))
    dist = np.full((int(n[2]), int(n[1]), int(n[0])), np.inf, dtype=np.float32)
    reach = config.margin_m + 4 * config.softness * s  # beyond it the occupancy is 0 to float precision
    for a, b, r in capsules:
        # only the voxels of the bone's own box: each capsule touches a small part of the grid
        box_lo = np.clip(np.floor((np.minimum(a, b) - r - reach - lo) / s).astype(int), 0, n - 1)
        box_hi = np.clip(np.ceil((np.maximum(a, b) + r + reach - lo) / s).astype(int) + 1, 1, n)
        axes = [lo[k] + s * np.arange(box_lo[k], box_hi[k]) for k in range(3)]
        block = dist[box_lo[2]:box_hi[2], box_lo[1]:box_hi[1], box_lo[0]:box_hi[0]]
        np.minimum(block, _box_segment_distance(axes, a, b) - r, out=block)
    volume = 1.0 / (1.0 + np.exp(np.clip(dist / (config.softness * s), -50, 50)))
    return volume.astype(np.float32), grid
