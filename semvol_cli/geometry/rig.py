"""A rig: the calibrated cameras of one capture, with view selection and plausibility checks."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from semvol_cli.errors import CalibrationError, ParameterError
from semvol_cli.geometry.camera import Camera

__all__ = ["Rig", "normalize_name"]

#: a camera farther than this from the world origin means the file is not in metres
MAX_PLAUSIBLE_DISTANCE_M = 200.0
#: two camera centres closer than this are the same camera twice, or a unit error
MIN_PLAUSIBLE_BASELINE_M = 0.01


def normalize_name(name: str) -> str:
    """Loose form of a camera name for matching (``"Cam_01"`` and ``"cam01"`` agree)."""
    return "".join(ch for ch in name.lower() if ch.isalnum())


@dataclass(frozen=True, kw_only=True, eq=False)
class Rig:
    """An ordered set of cameras with unique names.

    Parameters
    ----------
    cameras : tuple of Camera
    source : str
        Where the calibration came from (a file path), for messages.
    """

    cameras: tuple[Camera, ...]
    source: str = "<memory>"

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        if not self.cameras:
            raise CalibrationError(f"{self.source}: the calibration holds no camera")
        names = [c.name for c in self.cameras]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise CalibrationError(f"{self.source}: camera names repeat: {', '.join(dupes)}")

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self.cameras)

    def __getitem__(self, name: str) -> Camera:
        for cam in self.cameras:
            if cam.name == name:
                return cam
        raise KeyError(name)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cameras)

    @property
    def centers(self) -> np.ndarray:
        """(C, 3) camera centres in world metres."""
        return np.stack([c.center for c in self.cameras])

    def baselines(self) -> np.ndarray:
        """(C, C) distances between camera centres in metres."""
        c = self.centers
        return np.linalg.norm(c[:, None, :] - c[None, :, :], axis=-1)

    def check_plausible(self) -> None:
        """Refuse a calibration whose scale cannot be metres.

        Raises
        ------
        CalibrationError
            If a camera sits farther than 200 m from the origin (a file in millimetres read as
            metres), or two cameras are closer than 1 cm (the same camera twice, or a unit error).
        """
        dist = np.linalg.norm(self.centers, axis=1)
        far = int(np.argmax(dist))
        if dist[far] > MAX_PLAUSIBLE_DISTANCE_M:
            raise CalibrationError(
                f"{self.source}: camera {self.cameras[far].name!r} is {dist[far]:.0f} m from the "
                "origin; translations look like millimetres, but semvol expects metres "
                "(divide them by 1000)"
            )
        if len(self) > 1:
            b = self.baselines() + np.eye(len(self)) * 1e9
            i, j = np.unravel_index(int(np.argmin(b)), b.shape)
            if b[i, j] < MIN_PLAUSIBLE_BASELINE_M:
                raise CalibrationError(
                    f"{self.source}: cameras {self.cameras[i].name!r} and {self.cameras[j].name!r} "
                    f"are {b[i, j] * 1000:.1f} mm apart (inside each other); check the "
                    "translations and their unit (metres)"
                )

    def look_at_point(self) -> np.ndarray:
        """(3,) the world point closest, in least squares, to every optical axis."""
        a = np.zeros((3, 3))
        b = np.zeros(3)
        for cam in self.cameras:
            d = cam.optical_axis
            p = np.eye(3) - np.outer(d, d)
            a += p
            b += p @ cam.center
        if len(self) < 2 or np.linalg.cond(a) > 1e8:
            return self.centers.mean(axis=0)
        return np.linalg.solve(a, b)

    def ring_order(self) -> list[int]:
        """Indices of the cameras sorted by azimuth about the vertical axis through the rig centre.

        Neighbouring entries (cyclically) are neighbouring views.
        """
        centre = self.look_at_point()
        rel = self.centers - centre
        azimuth = np.arctan2(rel[:, 1], rel[:, 0])
        return [int(i) for i in np.argsort(azimuth, kind="stable")]

    def ring_angles_deg(self) -> list[float]:
        """Angles (degrees) between the optical axes of neighbouring views along :meth:`ring_order`
        (cyclically; none for one camera)."""
        order = self.ring_order()
        if len(order) <= 1:
            return []
        axes = [cam.optical_axis for cam in self.cameras]
        return [np.degrees(np.arccos(np.clip(axes[order[k]] @ axes[order[(k + 1) % len(order)]], -1, 1)))
                for k in range(len(order))]

    def subset(self, names: Sequence[str]) -> Rig:
        """The rig restricted to ``names``, in that order."""
        missing = [n for n in names if n not in self.names]
        if missing:
            raise ParameterError(
                f"no camera named {', '.join(map(repr, missing))}; "
                f"this rig has {', '.join(self.names)}"
            )
        return Rig(cameras=tuple(self[n] for n in names), source=self.source)

    def neighbours(self, count: int, start: str | None = None) -> Rig:
        """``count`` neighbouring views along the ring, starting at camera ``start``.

        Parameters
        ----------
        count : int
            How many views (1 to the number of cameras).
        start : str, optional
            Name of the first view; the first camera of the calibration by default.
        """
        if not 1 <= count <= len(self):
            raise ParameterError(f"count={count}: this rig has {len(self)} cameras (choose 1 to {len(self)})", "count")
        order = self.ring_order()
        first = 0 if start is None else self.names.index(self.subset([start]).names[0])
        pos = order.index(first)
        picked = [order[(pos + k) % len(order)] for k in range(count)]
        return Rig(cameras=tuple(self.cameras[i] for i in picked), source=self.source)
