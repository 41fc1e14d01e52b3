"""Cubic voxel grids in world metres (pure numpy).

Index convention: a volume array is ``(z, y, x)``; voxel ``[k, j, i]`` has its centre at
``origin + voxel_size * (i, j, k)`` in world ``(x, y, z)`` metres, so ``origin`` is the centre of
voxel ``[0, 0, 0]``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from semvol_cli.errors import ParameterError, check_shape

__all__ = ["GridConfig", "VoxelGrid"]


@dataclass(frozen=True, kw_only=True)
class GridConfig:
    """Size and resolution of the per-frame cube around the subject.

    Parameters
    ----------
    size_m : float
        Edge length of the cube in metres (2.2 m holds a standing adult with margin).
    resolution : int
        Voxels along each edge (64 by default; the paper's network input is about 32).
    """

    size_m: float = 2.2
    resolution: int = 64

    def __post_init__(self) -> None:
        if not (0.05 <= self.size_m <= 50.0):
            raise ParameterError(f"grid size {self.size_m} m is outside 0.05-50 m")
        if not (2 <= self.resolution <= 512):
            raise ParameterError(f"grid resolution {self.resolution} is outside 2-512 voxels")

    @property
    def voxel_size(self) -> float:
        """Edge of one voxel in metres."""
        return self.size_m / self.resolution

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.resolution,) * 3

    def grid_at(self, centre: np.ndarray, *, snap: bool = True) -> VoxelGrid:
        """The grid whose cube is centred on ``centre`` (3,) world metres.

        With ``snap`` the origin is rounded to the world lattice of the voxel size (the cube moves
        by at most half a voxel): voxels of successive frames then coincide in space, and the PVH
        can reuse cached projections.
        """
        c = np.asarray(centre, dtype=np.float64).reshape(3)
        half = (self.resolution - 1) / 2.0 * self.voxel_size
        origin = c - half
        if snap:
            origin = np.round(origin / self.voxel_size) * self.voxel_size
        return VoxelGrid(origin=origin, voxel_size=self.voxel_size, shape=self.shape)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GridConfig:
        return cls(size_m=float(data["size_m"]), resolution=int(data["resolution"]))


@dataclass(frozen=True, kw_only=True)
class VoxelGrid:
    """An axis-aligned grid of cubic voxels.

    Parameters
    ----------
    origin : (3,) ndarray
        World ``(x, y, z)`` of the centre of voxel ``[0, 0, 0]``, metres.
    voxel_size : float
        Voxel edge in metres.
    shape : (int, int, int)
        ``(nz, ny, nx)``.
    """

    origin: np.ndarray
    voxel_size: float
    shape: tuple[int, int, int]

    def __post_init__(self) -> None:
        o = np.asarray(self.origin, dtype=np.float64).reshape(-1)
        check_shape("origin", o, (3,))
        if not np.all(np.isfinite(o)):
            raise ParameterError("grid origin must be finite")
        if self.voxel_size <= 0:
            raise ParameterError(f"voxel size must be positive, got {self.voxel_size}")
        object.__setattr__(self, "origin", o)
        object.__setattr__(self, "shape", tuple(int(s) for s in self.shape))

    @property
    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World coordinates of voxel centres along x (nx,), y (ny,) and z (nz,)."""
        nz, ny, nx = self.shape
        s = self.voxel_size
        return (self.origin[0] + s * np.arange(nx), self.origin[1] + s * np.arange(ny),
                self.origin[2] + s * np.arange(nz))

    @property
    def centre(self) -> np.ndarray:
        """(3,) world centre of the cube."""
        nz, ny, nx = self.shape
        return self.origin + self.voxel_size * (np.array([nx, ny, nz]) - 1) / 2.0

    def points(self) -> np.ndarray:
        """(nz, ny, nx, 3) world centres of all voxels."""
        x, y, z = self.axes
        zz, yy, xx = np.meshgrid(z, y, x, indexing="ij")
        return np.stack([xx, yy, zz], axis=-1)

    def world_to_index(self, points: np.ndarray) -> np.ndarray:
        """Continuous ``(i, j, k)`` = ``(x, y, z)`` voxel indices of world points (..., 3)."""
        return (np.asarray(points, dtype=np.float64) - self.origin) / self.voxel_size
