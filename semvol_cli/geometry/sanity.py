"""Does a calibration look at its capture volume? A check for the convention mistakes that read
without error and give a wrong result (CONTRACT §2: ``x_cam = R x_world + t``, world -> camera).

The *target* is where the cameras look together: the median of the points where pairs of optical
axes pass closest to each other, counting only the pairs for which that point lies in front of both
cameras. Every camera must see the target in front of it (positive depth) and inside its image (with
a margin), and the floor under the target in front of it. A camera that fails is tried again with
the two common mistakes undone, and the one that makes it pass is named:

* its rotation and translation are camera -> world (a pose) instead of world -> camera;
* its translation is the camera centre instead of ``t = -R C``.

Pure computation: no I/O, no CLI words.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import PurePath

import numpy as np

from semvol_cli.errors import CalibrationError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.rig import Rig

__all__ = ["CameraCheck", "RigCheck", "axis_crossings", "check_rig", "require_sane_rig", "rig_target"]

#: the target may project this fraction of the image size outside its borders
IMAGE_MARGIN = 0.25
#: two optical axes closer to parallel than this (sin² of their angle, 10 degrees) do not meet at a point
_PARALLEL = float(np.sin(np.radians(10.0)) ** 2)
_UP = {"x": 0, "y": 1, "z": 2}
_UNKNOWN = "check its rotation, translation and intrinsics;"
#: the convention mistakes :func:`check_rig` recognises, asked of one camera and of all
_MISTAKES = (("is its rotation camera-to-world?", "are the rotations camera-to-world?"),
             ("is its translation the camera centre rather than t = -R C?",
              "are the translations the camera centres rather than t = -R C?"))
#: cameras whose horizontal directions from the target differ by less than this (sin of 10 degrees) are on one line
_SIN_ONE_PLANE = float(np.sin(np.radians(10.0)))


@dataclass(frozen=True, kw_only=True)
class CameraCheck:
    """How one camera sees the target.

    Attributes
    ----------
    name : str
    pixel : (2,) ndarray
        The target's pixel (meaningless when ``depth <= 0``).
    depth : float
        The target's depth along the optical axis, metres (negative: behind the camera).
    floor_depth : float
        The depth of the floor point under the target, metres.
    problem : str or None
        What is wrong, in words ("the capture volume is behind it"); None when the camera passes.
    cause : str or None
        The likely convention mistake, as a question, when undoing one makes the camera pass.
    """

    name: str
    pixel: np.ndarray
    depth: float
    floor_depth: float
    problem: str | None = None
    cause: str | None = None

    @property
    def ok(self) -> bool:
        return self.problem is None


@dataclass(frozen=True, kw_only=True)
class RigCheck:
    """The result of :func:`check_rig`.

    Attributes
    ----------
    source : str
        The calibration file, for messages.
    target : (3,) ndarray or None
        Where the cameras look together, world metres; None for a rig of one camera (nothing to
        compare it with: the check passes).
    cameras : tuple of CameraCheck
    layout : str or None
        What is wrong with the rig as a whole ("the cameras all lie on one vertical plane through the
        capture volume"), None when nothing is.
    cause : str or None
        The convention mistake that, undone for every camera, makes the whole rig pass.
    """

    source: str
    target: np.ndarray | None
    cameras: tuple[CameraCheck, ...]
    layout: str | None = None
    cause: str | None = None

    @property
    def ok(self) -> bool:
        return self.layout is None and all(c.ok for c in self.cameras)

    @property
    def failed(self) -> tuple[CameraCheck, ...]:
        return tuple(c for c in self.cameras if not c.ok)

    def message(self) -> str | None:
        """One line naming the failing cameras and the likely mistake; None when the rig passes."""
        if self.ok:
            return None
        fix = f"fix {PurePath(self.source).name} (CONTRACT §2: world -> camera, x_cam = R x_world + t)"
        bad = self.failed
        plural = dict(_MISTAKES)
        cause = plural[self.cause] if self.cause is not None else None
        if not bad:
            return f"{self.source}: {self.layout}: {cause or 'check the rotations and translations;'} {fix}"
        if len(bad) == 1:
            return f"{self.source}: {bad[0].name} {bad[0].problem}: {bad[0].cause or _UNKNOWN} {fix}"
        names = ", ".join(c.name for c in bad[:3]) + (f" and {len(bad) - 3} more" if len(bad) > 3 else "")
        return f"{self.source}: {names}: each {bad[0].problem}: {cause or bad[0].cause or _UNKNOWN} {fix}"


def _in_front(cam: Camera, point: np.ndarray) -> bool:
    return float(cam.optical_axis @ (point - cam.center)) > 0


def _crossing(a: Camera, b: Camera) -> np.ndarray | None:
    """Where the optical axes of two cameras meet: the midpoint of their closest approach (for two
    cameras facing each other, the midpoint of the centres), if it lies in front of both."""
    da, db = a.optical_axis, b.optical_axis
    cos = float(da @ db)
    denom = 1.0 - cos * cos
    if denom < _PARALLEL:
        point = (a.center + b.center) / 2 if cos < 0 else None  # facing each other, or side by side
    else:
        w = a.center - b.center
        d, e = float(da @ w), float(db @ w)
        s, u = (cos * e - d) / denom, (e - cos * d) / denom
        point = (a.center + s * da + b.center + u * db) / 2 if s > 0 and u > 0 else None
    return point if point is not None and _in_front(a, point) and _in_front(b, point) else None


def axis_crossings(cameras: Sequence[Camera]) -> list[np.ndarray]:
    """The (3,) points where pairs of the cameras' optical axes meet in front of both (:func:`_crossing`);
    empty when no pair converges (cameras side by side, looking the same way)."""
    cams = list(cameras)
    return [p for i, a in enumerate(cams) for b in cams[i + 1:] if (p := _crossing(a, b)) is not None]


def rig_target(cameras: Sequence[Camera]) -> np.ndarray | None:
    """(3,) where the cameras look together, world metres: the median of the pairwise meeting points
    of their optical axes that lie in front of both cameras of the pair (:func:`_crossing`); when no
    pair meets (cameras side by side), a point ahead of them all, as far as they are spread (at least
    a metre); None for fewer than two cameras."""
    cams = list(cameras)
    if len(cams) < 2:
        return None
    points = axis_crossings(cams)
    if points:
        return np.median(np.stack(points), axis=0)
    centres = np.stack([c.center for c in cams])
    ahead = np.mean([c.optical_axis for c in cams], axis=0)
    spread = max(1.0, float(np.linalg.norm(centres - centres.mean(axis=0), axis=1).max()))
    return centres.mean(axis=0) + ahead * spread


def _problem(cam: Camera, target: np.ndarray, floor: np.ndarray) -> tuple[str | None, np.ndarray, float, float]:
    """What is wrong with how ``cam`` sees ``target`` and ``floor`` (None: nothing), the target's pixel
    and the two depths."""
    pixels, depths = cam.project(np.stack([target, floor]))
    depth, floor_depth = float(depths[0]), float(depths[1])
    pixel = pixels[0]
    if depth <= 0:
        return "looks away from the others (the capture volume is behind it)", pixel, depth, floor_depth
    if floor_depth <= 0:
        return "looks away from the floor the others see (the floor under the capture volume is behind it)", \
            pixel, depth, floor_depth
    mx, my = IMAGE_MARGIN * cam.width, IMAGE_MARGIN * cam.height
    if not (-mx <= pixel[0] <= cam.width + mx and -my <= pixel[1] <= cam.height + my):
        return (f"does not see the capture volume (it falls at pixel ({pixel[0]:.0f}, {pixel[1]:.0f}), outside its "
                f"{cam.width}x{cam.height} image)"), pixel, depth, floor_depth
    return None, pixel, depth, floor_depth


def _alternatives(cam: Camera) -> list[tuple[str, Camera]]:
    """``cam`` with one common convention mistake undone each, and the mistake as a question."""
    r, t = cam.rotation, cam.translation
    fields = dict(name=cam.name, size=cam.size, matrix=cam.matrix, distortions=cam.distortions, fisheye=cam.fisheye)
    return [(_MISTAKES[0][0], Camera(rotation=r.T, translation=-r.T @ t, **fields)),
            (_MISTAKES[1][0], Camera(rotation=r, translation=-r @ t, **fields))]


def _floor(target: np.ndarray, up_axis: str) -> np.ndarray:
    """The floor point under ``target``: up coordinate 0, or half a metre below a target under it."""
    floor = np.array(target, dtype=np.float64)
    up = _UP[up_axis]
    floor[up] = min(0.0, floor[up] - 0.5)
    return floor


def _one_plane(cams: Sequence[Camera], target: np.ndarray, up_axis: str) -> str | None:
    """Whether three or more cameras all lie on one vertical plane through the target (a line seen
    from above): the capture volume's depth along that line is then unseen, and a rig whose
    rotations are camera -> world lands there."""
    if len(cams) < 3:
        return None
    up = np.eye(3)[_UP[up_axis]]
    flat = [d - (d @ up) * up for d in (c.center - target for c in cams)]
    flat = [d / np.linalg.norm(d) for d in flat if np.linalg.norm(d) > 0.01]
    if len(flat) < 3 or any(np.linalg.norm(np.cross(a, b)) > _SIN_ONE_PLANE for a in flat for b in flat):
        return None
    return "the cameras all lie on one vertical plane through the capture volume (on one line, seen from above)"


def _consensus(cams: Sequence[Camera], up_axis: str) -> tuple[np.ndarray | None, list[tuple]]:
    """The target and how each camera sees it; when some cameras fail and at least two pass, the
    target is taken from those that pass (a camera that looks away must not pull it)."""
    target = rig_target(cams)
    if target is None:
        return None, []
    looks = [_problem(cam, target, _floor(target, up_axis)) for cam in cams]
    good = [c for c, (problem, *_) in zip(cams, looks, strict=True) if problem is None]
    if 2 <= len(good) < len(cams) and (again := rig_target(good)) is not None:
        target = again
        looks = [_problem(cam, target, _floor(target, up_axis)) for cam in cams]
    return target, looks


def _passes(cams: Sequence[Camera], up_axis: str) -> bool:
    target, looks = _consensus(cams, up_axis)
    return target is not None and all(p is None for p, *_ in looks) and _one_plane(cams, target, up_axis) is None


def check_rig(rig: Rig, *, up_axis: str = "z") -> RigCheck:
    """Check that every camera of ``rig`` looks at the capture volume (module docstring).

    Parameters
    ----------
    rig : Rig
    up_axis : str
        World axis pointing up (``"x"``, ``"y"`` or ``"z"``); the floor is where it is 0.

    Returns
    -------
    RigCheck
    """
    cams = list(rig.cameras)
    target, looks = _consensus(cams, up_axis)
    if target is None:
        return RigCheck(source=rig.source, target=None, cameras=())
    layout = _one_plane(cams, target, up_axis)
    bad = [i for i, (problem, *_) in enumerate(looks) if problem is not None]
    cause = None
    if layout is not None or 2 * len(bad) >= len(cams):  # most cameras: the whole file may be of the other convention
        cause = next((question for k, (question, _) in enumerate(_alternatives(cams[0]))
                      if _passes([_alternatives(c)[k][1] for c in cams], up_axis)), None)
    causes: dict[int, str] = {}
    for i in bad if cause is None else ():
        others = cams[:i] + cams[i + 1:]
        causes[i] = next((question for question, alt in _alternatives(cams[i]) if _passes([alt, *others], up_axis)),
                         None)
    checks = tuple(CameraCheck(name=cam.name, pixel=pixel, depth=depth, floor_depth=floor_depth, problem=problem,
                               cause=causes.get(i))
                   for i, (cam, (problem, pixel, depth, floor_depth)) in enumerate(zip(cams, looks, strict=True)))
    return RigCheck(source=rig.source, target=target, cameras=checks, layout=layout, cause=cause)


def require_sane_rig(rig: Rig, *, up_axis: str = "z") -> RigCheck:
    """:func:`check_rig`, raising when a camera fails.

    Raises
    ------
    CalibrationError
        One line naming the camera, the likely convention mistake and the file to fix.
    """
    result = check_rig(rig, up_axis=up_axis)
    message = result.message()
    if message is not None:
        raise CalibrationError(message)
    return result
