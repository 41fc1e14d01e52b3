"""BVH forward kinematics, rotations as quaternions, true frame rates and resampling.

Pure numpy on parsed files (:class:`~semvol_cli.io.bvh.BvhFile`).  A BVH joint's rotation
channels are intrinsic Euler angles in degrees, composed in the order listed
(``Zrotation Xrotation Yrotation`` -> ``Rz @ Rx @ Ry``); position channels are added to the
OFFSET (or replace it).  FK: ``G_j = G_p @ L_j``, ``p_j = p_p + G_p @ t_j``.  Quaternions are
``(w, x, y, z)``.  :mod:`semvol_cli.synth.motion` maps the result onto the rig's bones.
"""

from __future__ import annotations

import re

import numpy as np

from semvol_cli.errors import ParameterError
from semvol_cli.io.bvh import BvhFile, NameMap

__all__ = [
    "forward_kinematics", "local_transforms", "matrix_from_quat", "quat_from_matrix", "quat_slerp",
    "resample_local", "resample_times", "tpose_frame0", "true_fps",
]

_AXIS = {"X": 0, "Y": 1, "Z": 2}


# --------------------------------------------------------------------------------------------
# rotations and quaternions


def _axis_rotations(axis: int, degrees: np.ndarray) -> np.ndarray:
    """(..., 3, 3) right-handed rotations about coordinate ``axis`` by ``degrees``."""
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    i, j, k = axis, (axis + 1) % 3, (axis + 2) % 3
    out[..., i, i] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., k, j] = s
    out[..., j, k] = -s
    return out


def quat_from_matrix(matrix: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(w, x, y, z)`` (..., 4) of rotation matrices (..., 3, 3), ``w >= 0``."""
    m = np.asarray(matrix, dtype=np.float64)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # four candidate (scaled) quaternions; pick the best-conditioned one per matrix
    cands = np.stack([
        np.stack([1 + m00 + m11 + m22, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                  m[..., 1, 0] - m[..., 0, 1]], -1),
        np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m00 - m11 - m22, m[..., 0, 1] + m[..., 1, 0],
                  m[..., 0, 2] + m[..., 2, 0]], -1),
        np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 - m00 + m11 - m22,
                  m[..., 1, 2] + m[..., 2, 1]], -1),
        np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0],
                  m[..., 1, 2] + m[..., 2, 1], 1 - m00 - m11 + m22], -1),
    ], -2)  # fmt: skip
    best = np.argmax(np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22,
                               1 - m00 - m11 + m22], -1), axis=-1)
    q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def matrix_from_quat(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions ``(w, x, y, z)`` (..., 4), normalised first."""
    q = np.asarray(quat, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)  # fmt: skip


def quat_slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (..., 4) at ``t`` (...), shortest arc.

    ``t = 0`` gives ``q0`` and ``t = 1`` gives ``q1`` (or ``-q1``, the same rotation) exactly.
    """
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    small = sin < 1e-9
    safe = np.where(small, 1.0, sin)
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(small, t, np.sin(t * theta) / safe)
    out = w0 * q0 + w1 * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


# --------------------------------------------------------------------------------------------
# forward kinematics


def local_transforms(bvh: BvhFile, motion: np.ndarray | None = None, *,
                     replace_offset: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Local rotation and translation of every joint, in file units.

    Parameters
    ----------
    bvh : BvhFile
        The hierarchy.
    motion : (F, C) ndarray, optional
        Channel values; ``bvh.motion`` by default.  ``np.zeros((1, C))`` gives the rest pose.
    replace_offset : bool
        Position channels replace the OFFSET instead of adding to it.

    Returns
    -------
    rotations : (F, J, 3, 3) ndarray
        ``L_j``: product of the joint's rotation channels in file order.
    translations : (F, J, 3) ndarray
        ``t_j``: OFFSET plus (or replaced by) the position channels, in the parent's frame.
    """
    m = bvh.motion if motion is None else np.asarray(motion, dtype=np.float64)
    frames, joints = m.shape[0], len(bvh.joints)
    rot = np.broadcast_to(np.eye(3), (frames, joints, 3, 3)).copy()
    trans = np.empty((frames, joints, 3))
    for i, joint in enumerate(bvh.joints):
        trans[:, i] = joint.offset
        replaced = False
        for k, channel in enumerate(joint.channels):
            values = m[:, joint.channel_start + k]
            axis = _AXIS[channel[0]]
            if channel.endswith("rotation"):
                rot[:, i] = rot[:, i] @ _axis_rotations(axis, values)
            else:
                if replace_offset and not replaced:
                    trans[:, i] = 0.0
                    replaced = True
                trans[:, i, axis] += values
    return rot, trans


def forward_kinematics(parents, rotations: np.ndarray,
                       translations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Global rotations and positions from local transforms.

    Parameters
    ----------
    parents : sequence of int
        Parent index of each joint, ``-1`` for a root; parents precede children.
    rotations : (F, J, 3, 3) ndarray
        Local rotations ``L_j``.
    translations : (F, J, 3) ndarray
        Local translations ``t_j`` (OFFSET plus position channels), in the parent's frame.

    Returns
    -------
    global_rotations : (F, J, 3, 3) ndarray
        ``G_j = G_parent @ L_j`` (``L_j`` for a root).
    positions : (F, J, 3) ndarray
        ``p_j = p_parent + G_parent @ t_j`` (``t_j`` for a root), same units as ``translations``.
    """
    g = np.empty_like(rotations)
    p = np.empty_like(translations)
    for j, parent in enumerate(parents):
        if parent < 0:
            g[:, j] = rotations[:, j]
            p[:, j] = translations[:, j]
        else:
            g[:, j] = g[:, parent] @ rotations[:, j]
            p[:, j] = p[:, parent] + np.einsum("fab,fb->fa", g[:, parent], translations[:, j])
    return g, p


# --------------------------------------------------------------------------------------------
# frame rates, T-pose frames, resampling


def true_fps(bvh: BvhFile, name_map: NameMap | None = None) -> tuple[float, str]:
    """The frame rate a file really plays at, and where that came from.

    ``1 / Frame Time``, snapped to the nearest whole number when within 1e-4 of it (headers
    write ``0.016667`` for 60 fps), unless the name map says the header is unreliable for CMU
    trials (``cmu_trial_fps``) and the file is named ``<subject>_<trial>.bvh`` with an entry in
    its trial table (the cgspeed salsa files 60_xx/61_xx: header 120, true 60).

    Returns
    -------
    fps : float
    reason : str
        ``"header"`` or ``"CMU trial table"``.
    """
    if name_map is not None and name_map.cmu_trial_fps:
        match = re.fullmatch(r"(\d+)_(\d+)", bvh.path.stem)
        if match:
            key = f"{int(match[1]):02d}_{int(match[2]):02d}"
            if key in name_map.trial_fps:
                return name_map.trial_fps[key], "CMU trial table"
    fps = bvh.header_fps
    nearest = round(fps)
    if nearest > 0 and abs(fps - nearest) <= 1e-4 * fps:
        fps = float(nearest)
    return fps, "header"


def tpose_frame0(bvh: BvhFile) -> bool:
    """Whether frame 0 is a synthetic T-pose (the cgspeed convention), judged from the data.

    True when the root's rotation channels are exactly zero in frame 0 but not in frame 1, and
    no rotation channel of frame 0 exceeds 30 degrees (a pose near the OFFSET skeleton).
    """
    if bvh.n_frames < 2:
        return False
    root = next(j for j in bvh.joints if j.parent < 0)
    root_cols = [root.channel_start + k for k, c in enumerate(root.channels)
                 if c.endswith("rotation")]
    rot_cols = [j.channel_start + k for j in bvh.joints for k, c in enumerate(j.channels)
                if c.endswith("rotation")]
    if not root_cols:
        return False
    m = bvh.motion
    return bool(np.all(m[0, root_cols] == 0.0) and np.any(m[1, root_cols] != 0.0)
                and np.all(np.abs(m[0, rot_cols]) <= 30.0))


def resample_times(n_frames: int, fps_in: float, fps_out: float) -> tuple[np.ndarray, np.ndarray,
                                                                          np.ndarray]:
    """Sample times of a resampled clip and where they fall in the original.

    The output covers the same span ``[0, (n_frames - 1) / fps_in]`` (the last sample at or
    before its end); a time that coincides with an input frame maps to it exactly.

    Returns
    -------
    times : (N,) ndarray
        Seconds from the first frame.
    index : (N,) int ndarray
        Input frame at or before each time.
    frac : (N,) ndarray
        Position in ``[0, 1)`` between ``index`` and ``index + 1``.
    """
    if not (fps_in > 0 and fps_out > 0):
        raise ParameterError(f"frame rates must be > 0, got {fps_in} -> {fps_out}")
    duration = (n_frames - 1) / fps_in
    count = int(np.floor(duration * fps_out + 1e-9)) + 1 if n_frames else 0
    times = np.arange(count) / fps_out
    x = times * fps_in
    index = np.floor(x + 1e-9).astype(np.int64)
    frac = np.where(np.abs(x - index) < 1e-9, 0.0, x - index)
    index = np.clip(index, 0, max(n_frames - 1, 0))
    return times, index, np.clip(frac, 0.0, 1.0)


def resample_local(rotations: np.ndarray, translations: np.ndarray, fps_in: float,
                   fps_out: float) -> tuple[np.ndarray, np.ndarray]:
    """Resample local transforms: rotations by quaternion slerp, translations linearly.

    Parameters
    ----------
    rotations : (F, J, 3, 3) ndarray
    translations : (F, J, 3) ndarray
    fps_in, fps_out : float
        Frame rates of the input and of the output.

    Returns
    -------
    (N, J, 3, 3) ndarray and (N, J, 3) ndarray
        With ``N`` from :func:`resample_times`; frames at coincident times are copied exactly.
    """
    _, index, frac = resample_times(rotations.shape[0], fps_in, fps_out)
    upper = np.minimum(index + 1, rotations.shape[0] - 1)
    q = quat_from_matrix(rotations)
    q_out = quat_slerp(q[index], q[upper], np.broadcast_to(frac[:, None], q[index].shape[:-1]))
    rot = matrix_from_quat(q_out)
    exact = frac == 0.0
    rot[exact] = rotations[index[exact]]
    f = frac[:, None, None]
    trans = (1.0 - f) * translations[index] + f * translations[upper]
    return rot, trans

