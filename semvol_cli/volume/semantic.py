"""Semantic channels of the PVH (Sec. 3.1-3.2): joint labels lifted into the volume.

The occupancy channel is the PVH of the mattes (:class:`~semvol_cli.volume.pvh.PVHBuilder`, its
fast path unchanged). The semantic channels are gated by it, so they are evaluated only at the
voxels the occupancy keeps (exact: a carved voxel is 0 in every semantic channel, see below), by
projecting those voxels into every view again (cached block lookups) and sampling each view's
semantic planes (:mod:`semvol_cli.imaging.semantic`) there.

Forms (``SemanticConfig.form``):

``parts``
    One channel per joint group, sampled bilinearly from planes ``s_g,c = smoothed indicator x
    matte_c``. Combined across the C views by

    * ``product``: ``p_g = prod_c s_g,c`` -- the voxel is in group g if every view sees g there
      (with ``--combine paper``, Eq. 4's ``prod_c 1 / (1 + exp(-s_g,c))`` instead);
    * ``mean``: ``p_g = O * sum_c s_g,c / sum_c m_c`` -- the occupancy O times the average of the
      views' indicators, each view weighted by its matte m_c at the voxel (the views that see
      the voxel as foreground; those that project it outside their image sample 0 and drop out).

    Both are at most the occupancy: the product because ``s_g,c <= m_c`` pixel by pixel, the mean
    because ``sum_c s_g,c <= sum_c m_c``; with the mean the channels even sum to at most O.
``dual``
    One channel, the paper's: the joint label as a code ``label / 26`` (0 background), sampled by
    nearest neighbour (a bilinear sample of a categorical code would invent labels at
    boundaries) from the matte-gated label image, and combined by vote:

    * ``product``: the label every view gives (unanimous), else 0;
    * ``mean``: the label more than half of the views give (majority), else 0.

    A view that projects the voxel outside its image votes background, or with
    ``--outside ignore`` does not vote. The label is defined on the hull: 0 where the occupancy
    is 0 (a majority can label a voxel that one view carves).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.geometry.camera import Camera
from semvol_cli.imaging.semantic import gate_labels, group_lookup, part_planes
from semvol_cli.joints import JOINT_GROUPS, JOINT_NAMES, N_JOINTS
from semvol_cli.volume.grid import VoxelGrid
from semvol_cli.volume.pvh import (
    Combine,
    Outside,
    PVHBuilder,
    PVHConfig,
    reference_pvh,
    reference_samples,
)

__all__ = [
    "DEFAULT_SEMANTIC",
    "DEFAULT_SEMANTIC_COMBINE",
    "FOOTPRINT_SIGMA",
    "SemanticCombine",
    "SemanticConfig",
    "SemanticForm",
    "SemanticPVHBuilder",
    "combine_codes",
    "combine_parts",
    "reference_semantic_pvh",
    "voxel_footprint_px",
]


class SemanticForm(StrEnum):
    """Which semantic channels follow the occupancy channel.

    ``none``: occupancy only. ``dual``: the paper's one label channel. ``parts``: one channel
    per joint group.
    """

    NONE = "none"
    DUAL = "dual"
    PARTS = "parts"


class SemanticCombine(StrEnum):
    """How the views' semantic evidence is combined (see the module docstring).

    ``product``: parts multiply, the dual label needs every view to agree. ``mean``: parts are
    the occupancy times the matte-weighted mean of the views' indicators, the dual label needs a
    majority.
    """

    PRODUCT = "product"
    MEAN = "mean"


#: ``semvol build-pvh --semantic`` default (to be decided by the measurement in docs/pvh.md;
#: the option's help in semvol_cli/cli/build_pvh.py names it too)
DEFAULT_SEMANTIC = SemanticForm.NONE
#: ``semvol build-pvh --semantic-combine`` default (docs/pvh.md, "Semantic channels"; named in
#: the option's help too)
DEFAULT_SEMANTIC_COMBINE = SemanticCombine.MEAN
#: sigma of the part planes' Gaussian as a fraction of a voxel's footprint in the image: the
#: sigma of a box filter as wide as the footprint (1 / sqrt(12))
FOOTPRINT_SIGMA = 1.0 / math.sqrt(12.0)


@dataclass(frozen=True, kw_only=True)
class SemanticConfig:
    """Options of the semantic channels.

    Parameters
    ----------
    form : SemanticForm
    combine : SemanticCombine
    groups : tuple of (name, tuple of joint names)
        The parts form's channels, a partition of (some of) the 26 joints.
    blur : float
        Gaussian sigma of the part planes as a fraction of a voxel's footprint in each view
        (0: no smoothing).
    """

    form: SemanticForm = DEFAULT_SEMANTIC
    combine: SemanticCombine = DEFAULT_SEMANTIC_COMBINE
    groups: tuple[tuple[str, tuple[str, ...]], ...] = JOINT_GROUPS
    blur: float = FOOTPRINT_SIGMA

    def __post_init__(self) -> None:
        object.__setattr__(self, "form", SemanticForm(self.form))
        object.__setattr__(self, "combine", SemanticCombine(self.combine))
        groups = tuple((str(n), tuple(str(j) for j in js)) for n, js in self.groups)
        object.__setattr__(self, "groups", groups)
        if not groups:
            raise ParameterError("the parts form needs at least one joint group")
        group_lookup(groups)
        if not (np.isfinite(self.blur) and 0 <= self.blur <= 4):
            raise ParameterError(f"semantic blur {self.blur} (a fraction of the voxel footprint) is outside 0-4")

    def channel_names(self) -> list[str]:
        """Names of the semantic channels (after ``occupancy``)."""
        if self.form is SemanticForm.PARTS:
            return [f"part:{name}" for name, _ in self.groups]
        if self.form is SemanticForm.DUAL:
            return ["label"]
        return []

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"form": self.form.value, "combine": self.combine.value}
        if self.form is SemanticForm.PARTS:
            d |= {"rule": ("product of the views' planes" if self.combine is SemanticCombine.PRODUCT
                           else "occupancy x matte-weighted mean of the views' indicators"),
                  "groups": {name: list(js) for name, js in self.groups},
                  "plane": "Gaussian-smoothed group indicator x matte", "sampling": "bilinear",
                  "blur_footprint": self.blur}
        elif self.form is SemanticForm.DUAL:
            d |= {"rule": ("unanimous vote" if self.combine is SemanticCombine.PRODUCT
                           else "majority vote (more than half of the views)"),
                  "label_code": f"label / {N_JOINTS}: 0 background, (j + 1) / {N_JOINTS} = joint j "
                                "of joint_names", "joint_names": list(JOINT_NAMES),
                  "plane": "labels where the matte >= 0.5", "sampling": "nearest"}
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SemanticConfig:
        groups = data.get("groups")
        return cls(form=SemanticForm(data.get("form", "none")),
                   combine=SemanticCombine(data.get("combine", DEFAULT_SEMANTIC_COMBINE.value)),
                   groups=tuple((n, tuple(js)) for n, js in groups.items()) if groups else JOINT_GROUPS,
                   blur=float(data.get("blur_footprint", FOOTPRINT_SIGMA)))


def voxel_footprint_px(camera: Camera, grid: VoxelGrid) -> float:
    """Width in pixels of one voxel at the grid's centre seen by ``camera`` (0 if behind it)."""
    depth = float(camera.rotation[2] @ grid.centre + camera.translation[2])
    if depth <= 1e-6:
        return 0.0
    f = 0.5 * (camera.matrix[0, 0] + camera.matrix[1, 1])
    return float(f * grid.voxel_size / depth)


def _logistic(v: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-v))


def combine_parts(values: np.ndarray, mattes: np.ndarray, occupancy: np.ndarray,
                  combine: SemanticCombine, *, valid: np.ndarray | None = None,
                  paper: bool = False) -> np.ndarray:
    """Combine per-view part samples along axis 0.

    Parameters
    ----------
    values : (C, G, M) ndarray
        Samples of the part planes, in [0, 1].
    mattes : (C, M) ndarray
        Samples of the mattes at the same points (used by ``mean``).
    occupancy : (M,) ndarray
        The combined occupancy (``mean`` is gated by it).
    combine : SemanticCombine
    valid : (C, M) bool ndarray, optional
        Where a view has evidence (``product`` leaves the others out).
    paper : bool
        ``product`` of Eq. 4's logistics instead of the values.

    Returns
    -------
    (G, M) float32 ndarray
    """
    v = np.asarray(values, dtype=np.float64)
    if combine is SemanticCombine.PRODUCT:
        f = _logistic(v) if paper else v
        if valid is not None:
            f = np.where(np.asarray(valid)[:, None, :], f, 1.0)
        return np.prod(f, axis=0).astype(np.float32)
    den = np.asarray(mattes, dtype=np.float64).sum(axis=0)
    num = v.sum(axis=0)
    frac = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
    return (np.asarray(occupancy, dtype=np.float64) * np.minimum(frac, 1.0)).astype(np.float32)


def combine_codes(codes: np.ndarray, combine: SemanticCombine, *,
                  valid: np.ndarray | None = None) -> np.ndarray:
    """Vote of the views' labels along axis 0.

    Parameters
    ----------
    codes : (C, M) uint8 ndarray
        Each view's label at each point (0 background).
    combine : SemanticCombine
        ``product``: the label where every voting view gives it; ``mean``: the label that more
        than half of the voting views give.
    valid : (C, M) bool ndarray, optional
        Which views vote (all by default).

    Returns
    -------
    (M,) uint8 ndarray
        The winning label, 0 where there is none.
    """
    c = np.asarray(codes)
    if c.ndim != 2:
        raise ShapeError(f"codes: expected (C, M), got {c.shape}")
    ok = np.ones(c.shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    voters = ok.sum(axis=0)
    if combine is SemanticCombine.PRODUCT:
        lo = np.where(ok, c, 255).min(axis=0)
        hi = np.where(ok, c, 0).max(axis=0)
        return np.where((voters > 0) & (lo == hi), lo, 0).astype(np.uint8)
    out = np.zeros(c.shape[1], dtype=np.uint8)
    for k in np.unique(c[ok]):
        if k == 0:
            continue
        votes = ((c == k) & ok).sum(axis=0)
        out[2 * votes > voters] = k  # at most one label has a strict majority
    return out


class SemanticPVHBuilder:
    """Multi-channel PVH: occupancy, then the semantic channels of a fixed camera set.

    Parameters
    ----------
    cameras : sequence of Camera
    config : PVHConfig, optional
        Occupancy combination and outside policy (shared by the semantic channels).
    semantic : SemanticConfig
    """

    def __init__(self, cameras: Sequence[Camera], config: PVHConfig | None = None,
                 semantic: SemanticConfig | None = None) -> None:
        self.occupancy = PVHBuilder(cameras, config)
        self.config = self.occupancy.config
        self.semantic = semantic or SemanticConfig()
        self.cameras = self.occupancy.cameras
        self._lut = group_lookup(self.semantic.groups)

    @property
    def channel_names(self) -> list[str]:
        return ["occupancy", *self.semantic.channel_names()]

    def sigmas_px(self, grid: VoxelGrid) -> list[float]:
        """Per camera, the part planes' Gaussian sigma for ``grid`` (pixels)."""
        return [self.semantic.blur * voxel_footprint_px(c, grid) for c in self.cameras]

    def planes(self, grid: VoxelGrid, mattes: Sequence[np.ndarray],
               labels: Sequence[np.ndarray]) -> list[list[np.ndarray]]:
        """Each view's semantic planes (:mod:`semvol_cli.imaging.semantic`) for ``grid``.

        Parameters
        ----------
        grid : VoxelGrid
            Sets the smoothing of the part planes (a voxel's footprint at its centre).
        mattes, labels : sequence of (H, W) ndarray
            One matte (uint8 or float) and one label image (uint8) per camera.

        Returns
        -------
        list (per camera) of list of (H, W) ndarray
            G part planes, or the one gated label plane; empty lists for ``none``.
        """
        form = self.semantic.form
        if form is SemanticForm.NONE:
            return [[] for _ in self.cameras]
        if len(labels) != len(self.cameras):
            raise ShapeError(f"expected {len(self.cameras)} label images (one per camera), got {len(labels)}")
        if form is SemanticForm.DUAL:
            return [[gate_labels(lab, m)] for lab, m in zip(labels, mattes, strict=True)]
        return [part_planes(lab, m, groups=self.semantic.groups, sigma_px=s, lut=self._lut)
                for lab, m, s in zip(labels, mattes, self.sigmas_px(grid), strict=True)]

    def build(self, grid: VoxelGrid, mattes: Sequence[np.ndarray],
              labels: Sequence[np.ndarray] | None = None) -> np.ndarray:
        """The PVH of one frame from mattes and label images.

        Parameters
        ----------
        grid : VoxelGrid
        mattes : sequence of (H, W) ndarray
            One matte per camera (uint8 x 255 or float32 in [0, 1]).
        labels : sequence of (H, W) uint8 ndarray, optional
            One Eq. 1 label image per camera (needed unless the form is ``none``).

        Returns
        -------
        (1 + F, nz, ny, nx) float32 ndarray
            Channels as :attr:`channel_names`.
        """
        if self.semantic.form is not SemanticForm.NONE and labels is None:
            raise ShapeError(f"the {self.semantic.form.value} form needs one label image per camera")
        return self.build_from_planes(grid, mattes, self.planes(grid, mattes, labels or []))

    def build_from_planes(self, grid: VoxelGrid, mattes: Sequence[np.ndarray],
                          planes: Sequence[Sequence[np.ndarray]]) -> np.ndarray:
        """The PVH of one frame from mattes and ready semantic planes (see :meth:`planes`)."""
        mattes = [np.ascontiguousarray(m if m.dtype == np.uint8 else m.astype(np.float32)) for m in mattes]
        for m in mattes:
            if m.ndim != 2:
                raise ShapeError(f"matte: expected (H, W), got {m.shape}")
        occ = self.occupancy.build(grid, mattes)
        form = self.semantic.form
        if form is SemanticForm.NONE:
            return occ
        nf = len(self.semantic.channel_names())
        for cam, pl in zip(self.cameras, planes, strict=True):
            if len(pl) != nf or any(p.shape != (cam.height, cam.width) for p in pl):
                raise ShapeError(f"camera {cam.name!r}: expected {nf} semantic planes of "
                                 f"{cam.width}x{cam.height}, got {[p.shape for p in pl]}")
        flat = occ[0].reshape(-1)
        # the semantic channels are 0 wherever the occupancy is (module docstring): evaluate them
        # at the occupied voxels only; Eq. 4 as printed never reaches 0, so there: everywhere
        paper = self.config.combine is Combine.PAPER
        alive = np.arange(flat.size) if paper else np.flatnonzero(flat)
        result = np.zeros((1 + nf,) + grid.shape, dtype=np.float32)
        result[0] = occ[0]
        out = result[1:].reshape(nf, -1)
        if alive.size:
            if form is SemanticForm.PARTS:
                out[:, alive] = self._parts(grid, alive, mattes, planes, flat[alive], paper)
            else:
                out[0, alive] = self._codes(grid, alive, planes).astype(np.float32) / N_JOINTS
        return result

    def _parts(self, grid, alive, mattes, planes, occ, paper) -> np.ndarray:
        m = alive.size
        product = self.semantic.combine is SemanticCombine.PRODUCT
        ignore = self.config.outside is Outside.IGNORE
        acc = np.ones((len(planes[0]), m), dtype=np.float32) if product else None
        num = np.zeros((len(planes[0]), m), dtype=np.float32)
        den = np.zeros(m, dtype=np.float32)
        for sampler, matte, pl in zip(self.occupancy.samplers, mattes, planes, strict=True):
            pix = sampler.pixel_map_at(grid, alive)
            val = sampler.sample(pl, pix).reshape(len(pl), -1)[:, :m]
            if product:
                if paper:
                    val = _logistic(val).astype(np.float32)
                if ignore:
                    val[:, ~sampler.inside(pix).reshape(-1)[:m]] = 1.0
                acc *= val
            else:
                num += val
                den += sampler.sample([matte], pix).reshape(-1)[:m]
        if product:
            return acc
        frac = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
        return occ * np.minimum(frac, 1.0)

    def _codes(self, grid, alive, planes) -> np.ndarray:
        m = alive.size
        ignore = self.config.outside is Outside.IGNORE
        codes = np.empty((len(self.cameras), m), dtype=np.uint8)
        valid = np.ones((len(self.cameras), m), dtype=bool) if ignore else None
        for c, (sampler, pl) in enumerate(zip(self.occupancy.samplers, planes, strict=True)):
            pix = sampler.pixel_map_at(grid, alive)
            codes[c] = sampler.sample_nearest(pl[0], pix).reshape(-1)[:m]
            if valid is not None:
                valid[c] = sampler.inside(pix).reshape(-1)[:m]
        return combine_codes(codes, self.semantic.combine, valid=valid)


def reference_semantic_pvh(cameras: Sequence[Camera], mattes: Sequence[np.ndarray],
                           planes: Sequence[Sequence[np.ndarray]], grid: VoxelGrid,
                           config: PVHConfig | None = None,
                           semantic: SemanticConfig | None = None) -> np.ndarray:
    """Straightforward dense version of :meth:`SemanticPVHBuilder.build_from_planes`.

    Every voxel is projected with the full camera model into every view and sampled by explicit
    interpolation, no voxel is skipped, and the dual vote is counted voxel by voxel. Slow: the
    yardstick of the tests.
    """
    config = config or PVHConfig()
    semantic = semantic or SemanticConfig()
    occ = reference_pvh(cameras, mattes, grid, config)
    if semantic.form is SemanticForm.NONE:
        return occ
    pts = grid.points().reshape(-1, 3)
    ignore = config.outside is Outside.IGNORE
    samples, inside, msamples = [], [], []
    for cam, matte, pl in zip(cameras, mattes, planes, strict=True):
        if semantic.form is SemanticForm.PARTS:
            s, ins = reference_samples(cam, np.stack(pl, axis=-1), pts)
            msamples.append(reference_samples(cam, matte, pts)[0][0])
        else:
            s, ins = reference_samples(cam, pl[0], pts, nearest=True)
        samples.append(s)
        inside.append(ins)
    if semantic.form is SemanticForm.PARTS:
        out = combine_parts(np.stack(samples), np.stack(msamples), occ[0].reshape(-1), semantic.combine,
                            valid=np.stack(inside) if ignore else None,
                            paper=config.combine is Combine.PAPER)
        return np.concatenate([occ, out.reshape((-1,) + grid.shape)])
    votes = np.stack(samples)[:, 0].astype(np.int64)  # (C, N)
    ok = np.stack(inside) if ignore else np.ones(votes.shape, dtype=bool)
    label = np.zeros(votes.shape[1], dtype=np.float32)
    for i in range(votes.shape[1]):
        cast = [int(v) for v, o in zip(votes[:, i], ok[:, i], strict=True) if o]
        if not cast:
            continue
        (best, n), = Counter(cast).most_common(1)
        unanimous = n == len(cast)
        if best and (unanimous if semantic.combine is SemanticCombine.PRODUCT else 2 * n > len(cast)):
            label[i] = best / N_JOINTS
    label[occ[0].reshape(-1) == 0] = 0.0  # defined on the hull only
    return np.concatenate([occ, label.reshape((1,) + grid.shape)])
