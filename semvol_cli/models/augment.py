"""Joint normalisation and the random rotation about the vertical axis (paper Sec. 4).

Normalised grid coordinates
---------------------------
The network's joints are ``(x, y, z)`` relative to the centre of the per-frame cube, in units of
half the cube edge::

    p_norm = (p_world - centre) / (size / 2),   centre = origin + voxel_size * (n - 1) / 2,
                                                size   = n * voxel_size

with ``origin`` the world centre of voxel ``[0, 0, 0]`` (``docs/pvh.md``). Z is up. The cube spans
[-1, 1] on each axis, edge to edge, so voxel index ``i`` has its centre at ``(2 i + 1) / n - 1``:
exactly the ``align_corners=False`` convention of :func:`torch.nn.functional.grid_sample`. A
volume is ``(B, C, D, H, W)`` with ``D = z``, ``H = y``, ``W = x`` (the store's ``(z, y, x)``);
grid_sample's last coordinate order ``(x, y, z)`` is then the joints' order.

Rotation
--------
A rotation by ``θ`` about the vertical axis through the cube centre (counter-clockwise seen from
above: +x turns towards +y) maps a joint ``p`` to ``R_θ p`` and a volume ``V`` to
``V'(p) = V(R_θ^-1 p)``. Multiples of 90° are exact (:func:`torch.rot90` over ``(W, H)``); other
angles resample trilinearly (:func:`torch.nn.functional.affine_grid` / ``grid_sample``), with the
corners that come from outside the cube empty. The same angle is applied to the input volume,
the target volume and the joints of a sample.

Translation
-----------
At inference the cube is centred on the hull of the few views, which lies 0.1-0.3 m from where
the all-view hull puts it (phantom volume pulls the centroid), while training pairs share the
all-view grids. :func:`shift_volume` / :func:`shift_joints` move a sample's input, target and
joints together by whole voxels (exact, no resampling), so that the network sees the body at
varied places in the cube.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from semvol_cli.errors import ParameterError, ShapeError

__all__ = ["denormalize_joints", "normalize_joints", "quarter_turn_average", "random_shifts",
           "random_vertical_rotation", "rotate_joints", "rotate_volume", "shift_joints", "shift_volume"]

_EXACT_TOL = 1e-9


def _grid_frame(origin: torch.Tensor, voxel_size, resolution: int) -> tuple[torch.Tensor, torch.Tensor]:
    vs = torch.as_tensor(voxel_size, dtype=origin.dtype, device=origin.device)
    centre = origin + (vs[..., None] if vs.dim() else vs) * (resolution - 1) / 2.0
    half = vs * resolution / 2.0
    return centre, half


def normalize_joints(joints: torch.Tensor, origin: torch.Tensor, voxel_size: float | torch.Tensor,
                     resolution: int) -> torch.Tensor:
    """World joints (metres) -> normalised grid coordinates.

    Parameters
    ----------
    joints : (..., J, 3) tensor
        World ``(x, y, z)`` in metres.
    origin : (..., 3) tensor
        World centre of voxel ``[0, 0, 0]`` of each frame's grid (the PVH store's ``origin``).
    voxel_size : float or (...,) tensor
        Voxel edge in metres.
    resolution : int
        Voxels per edge of the cube.

    Returns
    -------
    (..., J, 3) tensor
        ``(p - centre) / (size / 2)``.
    """
    centre, half = _grid_frame(origin, voxel_size, resolution)
    if half.dim():
        half = half[..., None, None]
    return (joints - centre[..., None, :]) / half


def denormalize_joints(joints: torch.Tensor, origin: torch.Tensor, voxel_size: float | torch.Tensor,
                       resolution: int) -> torch.Tensor:
    """Inverse of :func:`normalize_joints`: normalised ``(..., J, 3)`` -> world metres."""
    centre, half = _grid_frame(origin, voxel_size, resolution)
    if half.dim():
        half = half[..., None, None]
    return joints * half + centre[..., None, :]


def _angles(angles, batch: int, ref: torch.Tensor) -> torch.Tensor:
    a = torch.as_tensor(angles, dtype=torch.float64).reshape(-1)
    if a.numel() == 1:
        a = a.expand(batch)
    if a.numel() != batch:
        raise ShapeError(f"rotation angles: expected {batch} (one per sample) or 1, got {a.numel()}")
    return a.to(ref.device)


def rotate_joints(joints: torch.Tensor, angles) -> torch.Tensor:
    """Rotate joints about the vertical axis through the cube centre.

    Parameters
    ----------
    joints : (B, J, 3) tensor
        Normalised grid coordinates ``(x, y, z)``.
    angles : float or (B,) tensor
        Radians, counter-clockwise seen from above.

    Returns
    -------
    (B, J, 3) tensor
    """
    if joints.dim() != 3 or joints.shape[-1] != 3:
        raise ShapeError(f"rotate_joints: expected joints (B, J, 3), got {tuple(joints.shape)}")
    a = _angles(angles, joints.shape[0], joints)
    c = torch.cos(a).to(joints.dtype)[:, None]
    s = torch.sin(a).to(joints.dtype)[:, None]
    x, y, z = joints.unbind(-1)
    return torch.stack([c * x - s * y, s * x + c * y, z], dim=-1)


def rotate_volume(volume: torch.Tensor, angles) -> torch.Tensor:
    """Rotate cubic volumes about their vertical (z, ``D``) axis through the centre.

    Parameters
    ----------
    volume : (B, C, D, H, W) tensor
        ``D = H = W``; axes ``(z, y, x)``.
    angles : float or (B,) tensor
        Radians, counter-clockwise seen from above (the sense of :func:`rotate_joints`).

    Returns
    -------
    (B, C, D, H, W) tensor
        Exact (a permutation of voxels) where the angle is a multiple of 90°, trilinearly
        resampled elsewhere (zeros from outside the cube).
    """
    if volume.dim() != 5 or not (volume.shape[2] == volume.shape[3] == volume.shape[4]):
        raise ShapeError(f"rotate_volume: expected a cubic volume (B, C, n, n, n), got {tuple(volume.shape)}")
    b = volume.shape[0]
    a = _angles(angles, b, volume)
    quarter = torch.round(a / (math.pi / 2))
    exact = (a - quarter * (math.pi / 2)).abs() < _EXACT_TOL
    out = torch.empty_like(volume)
    for k in range(4):
        sel = torch.nonzero(exact & (torch.remainder(quarter, 4) == k)).flatten()
        if sel.numel():
            # dims (W, H) = (x, y): rot90 turns +x towards +y
            out[sel] = torch.rot90(volume[sel], k, dims=(-1, -2))
    rest = torch.nonzero(~exact).flatten()
    if rest.numel():
        ar = a[rest]
        c, s = torch.cos(ar), torch.sin(ar)
        theta = torch.zeros(rest.numel(), 3, 4, dtype=torch.float64, device=volume.device)
        # output point p' samples the input at R^-1 p' (grid order x, y, z)
        theta[:, 0, 0], theta[:, 0, 1] = c, s
        theta[:, 1, 0], theta[:, 1, 1] = -s, c
        theta[:, 2, 2] = 1.0
        sub = volume[rest]
        grid = F.affine_grid(theta.to(sub.dtype), list(sub.shape), align_corners=False)
        out[rest] = F.grid_sample(sub, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    return out


def random_vertical_rotation(inputs: torch.Tensor, target: torch.Tensor | None, joints: torch.Tensor | None, *,
                             generator: torch.Generator | None = None, quarter_turns: bool = False,
                             ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None, torch.Tensor]:
    """Rotate each sample by its own random angle, the same for its input, target and joints.

    Parameters
    ----------
    inputs : (B, C_in, n, n, n) tensor
        Low camera count PVH.
    target : (B, C_out, n, n, n) tensor or None
        High camera count PVH.
    joints : (B, J, 3) tensor or None
        Ground-truth joints, normalised grid coordinates.
    generator : torch.Generator, optional
        Source of the angles (CPU generator).
    quarter_turns : bool
        Draw only multiples of 90° (exact, no resampling); otherwise uniform in [0, 2π).

    Returns
    -------
    inputs, target, joints : tensors (or None), rotated
    angles : (B,) float64 tensor
        Radians.
    """
    b = inputs.shape[0]
    if quarter_turns:
        angles = torch.randint(0, 4, (b,), generator=generator).to(torch.float64) * (math.pi / 2)
    else:
        angles = torch.rand(b, generator=generator, dtype=torch.float64) * (2 * math.pi)
    if target is not None and target.shape[0] != b:
        raise ShapeError(f"random_vertical_rotation: target batch {target.shape[0]} != input batch {b}")
    if joints is not None and joints.shape[0] != b:
        raise ShapeError(f"random_vertical_rotation: joints batch {joints.shape[0]} != input batch {b}")
    return (rotate_volume(inputs, angles),
            None if target is None else rotate_volume(target, angles),
            None if joints is None else rotate_joints(joints, angles),
            angles)


def shift_volume(volume: torch.Tensor, shifts: torch.Tensor) -> torch.Tensor:
    """Translate each sample's volume by whole voxels, filling what enters with zeros.

    Parameters
    ----------
    volume : (B, C, n, n, n) tensor
        ``(z, y, x)`` voxel order (module notes).
    shifts : (B, 3) integer tensor
        Voxels along ``(x, y, z)``: the content at index ``i`` moves to ``i + shift``.

    Returns
    -------
    (B, C, n, n, n) tensor
    """
    if volume.dim() != 5 or shifts.shape != (volume.shape[0], 3):
        raise ShapeError(f"shift_volume: volume (B, C, n, n, n) and shifts (B, 3), got {tuple(volume.shape)} and "
                         f"{tuple(shifts.shape)}")
    out = torch.zeros_like(volume)
    n = volume.shape[2:]  # (D, H, W) = (z, y, x)
    for b, s in enumerate(shifts.tolist()):
        dst, src = [], []
        for size, d in zip(n, (s[2], s[1], s[0]), strict=True):  # z, y, x
            d = max(-size, min(size, int(d)))
            dst.append(slice(max(d, 0), size + min(d, 0)))
            src.append(slice(max(-d, 0), size - max(d, 0)))
        out[b][(slice(None), *dst)] = volume[b][(slice(None), *src)]
    return out


def shift_joints(joints: torch.Tensor, shifts: torch.Tensor, resolution: int) -> torch.Tensor:
    """Normalised joints moved with :func:`shift_volume` (one voxel = ``2 / resolution``).

    Parameters
    ----------
    joints : (B, J, 3) tensor
    shifts : (B, 3) integer tensor
        Voxels along ``(x, y, z)``.
    resolution : int
    """
    if joints.dim() != 3 or shifts.shape != (joints.shape[0], 3):
        raise ShapeError(f"shift_joints: joints (B, J, 3) and shifts (B, 3), got {tuple(joints.shape)} and "
                         f"{tuple(shifts.shape)}")
    return joints + (2.0 / resolution) * shifts.to(joints.dtype)[:, None, :]


def random_shifts(batch: int, max_voxels: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """``(batch, 3)`` integer voxel shifts, uniform in ``[-max_voxels, max_voxels]`` per axis."""
    return torch.randint(-max_voxels, max_voxels + 1, (batch, 3), generator=generator)


def check_quarter_turns(turns, *, name: str = "turns") -> int:
    """``turns`` as an int if it is 1 to 4, else a :class:`~semvol_cli.errors.ParameterError` naming ``name``."""
    try:
        value = int(turns)
    except (TypeError, ValueError):
        value = 0
    if value != turns or not 1 <= value <= 4:
        raise ParameterError(f"{name} {turns}: give 1 to 4 quarter turns")
    return value


def quarter_turn_average(generator, x: torch.Tensor, turns: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Test-time augmentation: the generator's output averaged over quarter turns about the vertical.

    The input is turned by ``0, 90, … (turns − 1) × 90°`` (exact voxel permutations,
    :func:`rotate_volume`), each output volume and set of joints is turned back, and the
    ``turns`` results are averaged. The network was trained on inputs at every angle about the
    vertical, so each turn is an equally valid view of the same body.

    Parameters
    ----------
    generator : callable
        ``generator(x)`` returns an object with ``volume`` ``(B, C_out, n, n, n)`` and ``joints``
        ``(B, J, 3)`` in normalised grid coordinates (:class:`~semvol_cli.models.Generator`).
    x : (B, C_in, n, n, n) tensor
    turns : int
        1 to 4 (1: the generator as it is).

    Returns
    -------
    volume : (B, C_out, n, n, n) tensor
    joints : (B, J, 3) tensor
    """
    turns = check_quarter_turns(turns)
    volume = joints = None
    for k in range(turns):
        angle = k * math.pi / 2
        o = generator(rotate_volume(x, angle) if k else x)
        v = rotate_volume(o.volume, -angle) if k else o.volume
        j = rotate_joints(o.joints, -angle) if k else o.joints
        volume = v if volume is None else volume + v
        joints = j if joints is None else joints + j
    return volume / turns, joints / turns
