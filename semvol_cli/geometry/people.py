"""Several people seen by several cameras: which detection of each view is which person (pure numpy).

One frame's input is, per camera, the people it detected: a ``(P_c, 26, 3)`` array of ``x, y``
pixels and confidence per person (NaN, NaN, 0 where a joint is missing), in any order and with
any count per view (a person may be missing in a view, a view may hold a bystander or a false
detection).  :func:`associate_frame` groups them into 3D people:

1. **Pairs of views.**  For two detections in two views, every joint confident in both gives two
   rays (from each camera centre through the joint's pixel); their distance (the shortest segment
   between the two lines, infinite when they meet behind a camera) is small for the same person and
   mostly large for two (but two views at right angles can see one person's rays pass a few
   centimetres from another's: hence the groups over all views, 2., and the check in 3D, 3.).  The
   pair's distance is the median over those joints, the smaller of the
   detections as given and with the second's left and right exchanged (detectors swap sides on
   back views), so that a few wrong joints or swapped limbs do not count
   (:func:`pair_distances`, metres: independent of the image resolution).
2. **Groups.**  Every detection starts as its own group; the two groups nearest to each other
   (the mean distance over their pairs of detections, average linkage) are merged while that
   distance is below ``max_ray_m`` and the two groups hold no view in common (one detection per
   view and person) (:func:`group_detections`).
3. **Check in 3D.**  Each group of at least 2 views is triangulated (per joint, RANSAC over its
   views, :func:`~semvol_cli.geometry.triangulation.triangulate_ransac`); a view whose median
   reprojection error, taken to metres at the joints' depth (``px x depth / focal``, so that it does
   not depend on the image size), exceeds ``max_error_m`` leaves the group, which is triangulated
   again (a detection of another person is off by the distance between the two; a detection of
   this person off by some centimetres, from the calibration or the detector, stays: the final
   triangulation's RANSAC weighs its joints one by one).
   Groups left with fewer than 2 views or ``min_joints`` joints are no person (a bystander seen by
   one camera, a false detection).  Two groups whose 3D joints lie within ``max_ray_m`` of each
   other (median) are one person: split in two, or detected twice in a view (OpenPose does).  The
   larger group keeps its detections and takes the other's in the views it lacks.

The result per frame is a list of :class:`PersonCandidate` (the member detection of each view,
the 3D joints, the 2D size), which :mod:`~semvol_cli.geometry.people_tracking` follows over time.

Two views alone cannot always tell which detection of one view is which of the other: two people of
about the same height seen by two cameras at about their mid-height give crossed pairs whose rays
meet as well as the true pairs' (a "ghost" person of one person's detection in one view and the
other's in the other view).  :func:`frame_hypotheses` gives, for 2 views, every pairing of the
frame's detections whose pairs all meet within ``max_ray_m`` and how well it meets (the sum of its
pairs' ray distances), for the tracking to choose the one that meets best and continues over the
take (:func:`~semvol_cli.geometry.people_tracking.choose_hypotheses`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from semvol_cli.errors import ParameterError, ShapeError, check_shape
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.triangulation import reprojection_errors, triangulate_ransac
from semvol_cli.imaging.joint_maps import size_score
from semvol_cli.joints import MIRROR, N_JOINTS

__all__ = ["AssociationConfig", "Hypothesis", "PersonCandidate", "associate_frame", "detection_size",
           "frame_hypotheses", "group_detections",
           "pair_distances", "pose_distance"]


@dataclass(frozen=True, kw_only=True)
class AssociationConfig:
    """Settings of the cross-view association.

    Attributes
    ----------
    min_conf : float
        Joints below this confidence are ignored.
    max_ray_m : float
        Largest median ray distance (metres) between two detections of one person; also the 3D
        distance (median over the joints) below which two groups are one person.
    min_joints : int
        Joints confident in both detections needed to compare them, and joints a person needs in 3D.
    max_error_m : float
        Largest median reprojection error of a view kept in a person, in metres at the joints' depth.
    threshold_px : float
        RANSAC inlier threshold of the triangulation (pixels).
    """

    min_conf: float = 0.3
    max_ray_m: float = 0.2
    min_joints: int = 4
    max_error_m: float = 0.15
    threshold_px: float = 15.0

    def __post_init__(self) -> None:
        if not 0 <= self.min_conf <= 1:
            raise ParameterError(f"min_conf must be in [0, 1], got {self.min_conf}")
        for name in ("max_ray_m", "max_error_m", "threshold_px"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"{name} must be positive, got {getattr(self, name)}")
        if self.min_joints < 1:
            raise ParameterError(f"min_joints must be at least 1, got {self.min_joints}")


@dataclass(frozen=True, kw_only=True, eq=False)
class PersonCandidate:
    """One person of one frame, as associated over the views.

    Attributes
    ----------
    members : dict of int to int
        View index -> index of this person's detection in that view.
    joints : (26, 3) ndarray
        World positions, metres; NaN where not triangulated.
    error_px : dict of int to float
        Median reprojection error of each member view, pixels.
    size : float
        Sum over the member views of :func:`detection_size` (how large and complete the person is in
        the images).
    """

    members: dict[int, int]
    joints: np.ndarray
    error_px: dict[int, float]
    size: float


@dataclass(frozen=True, kw_only=True, eq=False)
class Hypothesis:
    """One way of pairing a frame's detections into people (:func:`frame_hypotheses`).

    Attributes
    ----------
    people : list of PersonCandidate
        Largest first.
    ray_m : float
        The sum over its people of the median ray distance of their two views' detections, metres (how
        well the pairing meets); 0 beyond 2 views.
    """

    people: list[PersonCandidate]
    ray_m: float


def _confident(people: np.ndarray, min_conf: float) -> np.ndarray:
    return (people[..., 2] >= min_conf) & (people[..., 2] > 0) & np.isfinite(people[..., :2]).all(axis=-1)


def detection_size(person: np.ndarray, *, min_conf: float = 0.3) -> float:
    """:func:`~semvol_cli.imaging.joint_maps.size_score` of a detection's confident joints, px (the
    rule that picks the subject among several people in one image, ``select_person``)."""
    return size_score(person, _confident(person, min_conf))


def _line_distances(oa: np.ndarray, da: np.ndarray, ob: np.ndarray, db: np.ndarray) -> np.ndarray:
    """Distances between the rays ``oa + s da`` and ``ob + u db`` (s, u > 0), broadcast over
    ``da``/``db`` of shape (..., 3); infinite where the nearest points lie behind a camera."""
    w0 = oa - ob
    b = np.sum(da * db, axis=-1)
    d = da @ w0
    e = db @ w0
    denom = 1.0 - b * b
    parallel = denom < 1e-9
    safe = np.where(parallel, 1.0, denom)
    s = np.where(parallel, 0.0, (b * e - d) / safe)
    u = np.where(parallel, e, (e - b * d) / safe)
    gap = w0 + s[..., None] * da - u[..., None] * db
    dist = np.linalg.norm(gap, axis=-1)
    return np.where((s < 0) | (u < 0), np.inf, dist)


def pair_distances(cam_a: Camera, people_a: np.ndarray, cam_b: Camera, people_b: np.ndarray, *,
                   min_conf: float = 0.3, min_joints: int = 4) -> np.ndarray:
    """Median ray distance between every detection of one view and every detection of another.

    Parameters
    ----------
    cam_a, cam_b : Camera
    people_a : (Pa, 26, 3) ndarray
        ``x, y`` pixels and confidence of the people of ``cam_a``.
    people_b : (Pb, 26, 3) ndarray
    min_conf : float
    min_joints : int
        Joints confident in both detections needed for a distance.

    Returns
    -------
    (Pa, Pb) ndarray
        Metres: the median over the joints confident in both of the distance between their rays,
        the smaller of it for ``people_b`` as given and with left and right exchanged; NaN where
        fewer than ``min_joints`` joints are confident in both.
    """
    people_a = np.asarray(people_a, dtype=np.float64)
    people_b = np.asarray(people_b, dtype=np.float64)
    check_shape("people_a", people_a, (None, N_JOINTS, 3))
    check_shape("people_b", people_b, (None, N_JOINTS, 3))
    ra, rb = cam_a.keypoint_rays(people_a[..., :2]), cam_b.keypoint_rays(people_b[..., :2])
    oka, okb = _confident(people_a, min_conf), _confident(people_b, min_conf)
    best = np.full((people_a.shape[0], people_b.shape[0]), np.nan)
    for order in (np.arange(N_JOINTS), np.asarray(MIRROR)):
        both = oka[:, None, :] & okb[None, :, order]
        dist = _line_distances(cam_a.center, ra[:, None], cam_b.center, rb[None][:, :, order])
        dist = np.where(both, dist, np.nan)
        enough = both.sum(axis=-1) >= min_joints
        med = np.full(best.shape, np.nan)
        if enough.any():
            med[enough] = np.nanmedian(dist[enough], axis=-1)
        best = np.fmin(best, med)
    return best


def pose_distance(a: np.ndarray, b: np.ndarray, *, min_joints: int = 1) -> float:
    """Median distance between the joints two 3D poses both have, metres (the smaller of it with
    ``b`` as given and with its sides exchanged); NaN when fewer than ``min_joints`` are shared.

    Parameters
    ----------
    a, b : (26, 3) ndarray
    """
    best = np.nan
    for order in (np.arange(N_JOINTS), np.asarray(MIRROR)):
        d = np.linalg.norm(a - b[order], axis=-1)
        d = d[np.isfinite(d)]
        if d.size >= min_joints:
            best = float(np.fmin(best, np.median(d)))
    return best


def _distance_matrix(cameras: Sequence[Camera], people: Sequence[np.ndarray],
                     config: AssociationConfig) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Every detection as (view, index), and their (N, N) pair distances (inf within a view, NaN
    where not comparable)."""
    dets = [(v, i) for v, p in enumerate(people) for i in range(p.shape[0])]
    n = len(dets)
    dist = np.full((n, n), np.nan)
    start = np.cumsum([0] + [p.shape[0] for p in people])
    for va in range(len(people)):
        sa = slice(start[va], start[va + 1])
        dist[sa, sa] = np.inf
        for vb in range(va + 1, len(people)):
            sb = slice(start[vb], start[vb + 1])
            if people[va].shape[0] and people[vb].shape[0]:
                d = pair_distances(cameras[va], people[va], cameras[vb], people[vb], min_conf=config.min_conf,
                                   min_joints=config.min_joints)
                dist[sa, sb] = d
                dist[sb, sa] = d.T
    return dets, dist


def group_detections(cameras: Sequence[Camera], people: Sequence[np.ndarray],
                     config: AssociationConfig | None = None) -> list[dict[int, int]]:
    """Group one frame's detections into people by average-linkage clustering of their ray distances,
    at most one detection per view in a group.

    Parameters
    ----------
    cameras : sequence of Camera
        ``C`` cameras.
    people : sequence of (P_c, 26, 3) ndarray
        Each camera's detections.
    config : AssociationConfig, optional

    Returns
    -------
    list of dict of int to int
        Per group, view index -> detection index; singletons included, larger groups first.
    """
    config = config or AssociationConfig()
    dets, dist = _distance_matrix(cameras, people, config)
    groups = [[k] for k in range(len(dets))]
    while len(groups) > 1:
        best, pair = config.max_ray_m, None
        for a in range(len(groups)):
            for b in range(a + 1, len(groups)):
                block = dist[np.ix_(groups[a], groups[b])]
                if np.isinf(block).any() or not np.isfinite(block).any():
                    continue
                link = float(np.nanmean(block))
                if link < best:
                    best, pair = link, (a, b)
        if pair is None:
            break
        a, b = pair
        groups[a] = groups[a] + groups.pop(b)
    out = [{dets[k][0]: dets[k][1] for k in g} for g in groups]
    return sorted(out, key=lambda g: (-len(g), sorted(g.items())))


def _member_pixels(people: Sequence[np.ndarray], members: dict[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(C, 26, 2) pixels and (C, 26) confidences of a group's detections (NaN / 0 in other views)."""
    c = len(people)
    pixels = np.full((c, N_JOINTS, 2), np.nan)
    conf = np.zeros((c, N_JOINTS))
    for v, i in members.items():
        pixels[v] = people[v][i, :, :2]
        conf[v] = np.nan_to_num(people[v][i, :, 2])
    return pixels, conf


def _median(values: np.ndarray) -> float:
    """The median of the finite values, inf when there are none."""
    v = values[np.isfinite(values)]
    return float(np.median(v)) if v.size else np.inf


def _triangulate_group(cameras: Sequence[Camera], people: Sequence[np.ndarray], members: dict[int, int],
                       config: AssociationConfig) -> PersonCandidate | None:
    """Triangulate a group, dropping views that do not fit, until it holds; None when it is no person."""
    members = dict(members)
    while len(members) >= 2:
        pixels, conf = _member_pixels(people, members)
        weights = np.where((conf >= config.min_conf) & (conf > 0), conf, 0.0)
        joints, _ = triangulate_ransac(list(cameras), pixels, weights, threshold_px=config.threshold_px)
        err = np.where(weights > 0, reprojection_errors(list(cameras), joints, pixels), np.nan)
        medians = {v: _median(err[v]) for v in members}
        metres = {v: _median(err[v] * cameras[v].world_to_camera(joints)[:, 2] / np.mean(np.diag(
            cameras[v].matrix)[:2])) for v in members}
        worst = max(metres, key=lambda v: metres[v])
        if metres[worst] <= config.max_error_m:
            if np.isfinite(joints).all(axis=1).sum() < config.min_joints:
                return None
            size = sum(detection_size(people[v][i], min_conf=config.min_conf) for v, i in members.items())
            return PersonCandidate(members=members, joints=joints, error_px=medians, size=size)
        del members[worst]
    return None


def _merge_close(cameras: Sequence[Camera], people: Sequence[np.ndarray], found: list[PersonCandidate],
                 config: AssociationConfig) -> list[PersonCandidate]:
    """One candidate of two whose 3D joints agree within ``max_ray_m``: one person whose views did not
    link, or whom a view detected twice.  The larger keeps its detections and takes the other's in the
    views it lacks; the rest of the smaller (a duplicate) goes."""
    found = list(found)
    merged = True
    while merged:
        merged = False
        for a, b in combinations(range(len(found)), 2):
            if not pose_distance(found[a].joints, found[b].joints, min_joints=config.min_joints) < config.max_ray_m:
                continue
            big, small = sorted((a, b), key=lambda k: (-len(found[k].members), -found[k].size))
            both = _triangulate_group(cameras, people, {**found[small].members, **found[big].members}, config)
            if both is not None and len(both.members) >= len(found[big].members):
                found[big] = both
            found.pop(small)
            merged = True
            break
    return found


def associate_frame(cameras: Sequence[Camera], people: Sequence[np.ndarray],
                    config: AssociationConfig | None = None) -> list[PersonCandidate]:
    """The 3D people of one frame from every view's detections.

    Parameters
    ----------
    cameras : sequence of Camera
        ``C`` cameras.
    people : sequence of (P_c, 26, 3) ndarray
        Each camera's detections, ``x, y`` pixels and confidence, in any order.
    config : AssociationConfig, optional

    Returns
    -------
    list of PersonCandidate
        The people seen (and agreeing) in at least 2 views, largest :attr:`PersonCandidate.size`
        first; each detection belongs to at most one of them.
    """
    config = config or AssociationConfig()
    cams = list(cameras)
    if len(people) != len(cams):
        raise ShapeError(f"associate_frame: {len(people)} views of detections for {len(cams)} cameras")
    people = [np.asarray(p, dtype=np.float64).reshape(-1, N_JOINTS, 3) for p in people]
    found = []
    for members in group_detections(cams, people, config):
        if len(members) >= 2:
            cand = _triangulate_group(cams, people, members, config)
            if cand is not None:
                found.append(cand)
    found = _merge_close(cams, people, found, config)
    return sorted(found, key=lambda c: -c.size)


def _matchings(ok: np.ndarray, least: int, most: int) -> list[list[tuple[int, int]]] | None:
    """Every set of disjoint (row, column) pairs of the True entries of ``ok`` with at least ``least``
    pairs, largest first; None when there are more than ``most``."""
    found: list[list[tuple[int, int]]] = []

    def grow(row: int, used: frozenset[int], pairs: list[tuple[int, int]]) -> bool:
        if row == ok.shape[0]:
            if len(pairs) >= least:
                found.append(pairs)
            return len(found) <= most
        if len(pairs) + ok.shape[0] - row < least:
            return True
        for col in np.flatnonzero(ok[row]):
            if int(col) not in used and not grow(row + 1, used | {int(col)}, [*pairs, (row, int(col))]):
                return False
        return grow(row + 1, used, pairs)

    if not grow(0, frozenset(), []):
        return None
    return sorted(found, key=len, reverse=True)


def frame_hypotheses(cameras: Sequence[Camera], people: Sequence[np.ndarray], config: AssociationConfig | None = None,
                     *, most: int = 16) -> list[Hypothesis]:
    """The ways one frame's detections may be people (module notes): :func:`associate_frame`'s first,
    then, for 2 views, every other one-to-one pairing of the two views' detections whose pairs' ray
    distances are all below ``max_ray_m``, with at least as many pairs, each triangulated as
    :func:`associate_frame` does.

    Parameters
    ----------
    cameras : sequence of Camera
        ``C`` cameras; for ``C != 2`` the result is :func:`associate_frame`'s alone.
    people : sequence of (P_c, 26, 3) ndarray
        Each camera's detections, ``x, y`` pixels and confidence, in any order.
    config : AssociationConfig, optional
    most : int
        More pairings than this: :func:`associate_frame`'s alone.

    Returns
    -------
    list of Hypothesis
        :func:`associate_frame`'s first.
    """
    config = config or AssociationConfig()
    first = associate_frame(cameras, people, config)
    cams = list(cameras)
    if len(cams) != 2:
        return [Hypothesis(people=first, ray_m=0.0)]
    people = [np.asarray(p, dtype=np.float64).reshape(-1, N_JOINTS, 3) for p in people]
    dist = pair_distances(cams[0], people[0], cams[1], people[1], min_conf=config.min_conf,
                          min_joints=config.min_joints)

    def ray(found: Sequence[PersonCandidate]) -> float:
        return float(sum(np.nan_to_num(dist[c.members[0], c.members[1]], nan=config.max_ray_m) for c in found))

    out = [Hypothesis(people=first, ray_m=ray(first))]
    matchings = _matchings(np.nan_to_num(dist, nan=np.inf) < config.max_ray_m, max(len(first), 1), most)
    if matchings is None:
        return out
    seen = {frozenset((c.members[0], c.members[1]) for c in first)}
    for pairs in matchings:
        if frozenset(pairs) in seen:
            continue
        seen.add(frozenset(pairs))
        found = [_triangulate_group(cams, people, {0: a, 1: b}, config) for a, b in pairs]
        if all(c is not None for c in found) and len(found) >= len(first):
            found = sorted(_merge_close(cams, people, found, config), key=lambda c: -c.size)
            out.append(Hypothesis(people=found, ray_m=ray(found)))
    return out
