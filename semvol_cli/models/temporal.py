"""Temporal consistency of the joints (paper Sec. 3.6): an LSTM over T consecutive pose vectors.

:class:`JointLSTM` reads the raw per-frame pose vectors from the generator's bottleneck,
``(B, T, 78)``, through ``lstm_layers`` LSTM layers of ``lstm_hidden`` cells (2 x 1024 in the
paper) and a linear read-out, and returns smoothed pose vectors of the same shape. The read-out
predicts a *residual*: ``smoothed = raw + Linear(h_t)``, with the read-out initialised to zero, so
an untrained LSTM is the identity and training only has to learn the correction (the paper's
LSTM "combines the previous memory and the new input vector"; a residual keeps the raw estimate
as the starting point instead of having to relearn it through tanh gates). Both the raw and the
smoothed joints are kept by the caller.

Coordinates: the per-frame grid follows the subject, so per-frame normalised joints of different
frames are in different frames of reference. :func:`shift_to_reference` (used by
:func:`smooth_sequence` when ``offsets`` are given) expresses a window in the grid of its last
frame before the LSTM sees it.
"""

from __future__ import annotations

import torch
from torch import nn

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.models.config import ModelConfig

__all__ = ["JointLSTM", "shift_to_reference", "smooth_sequence"]


class JointLSTM(nn.Module):
    """Smooth ``(B, T, 3 * n_joints)`` pose vectors with a residual LSTM.

    Parameters
    ----------
    config : ModelConfig
        Uses ``n_joints``, ``lstm_hidden`` and ``lstm_layers``.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        d = config.joint_dim
        self.lstm = nn.LSTM(d, config.lstm_hidden, num_layers=config.lstm_layers, batch_first=True)
        self.readout = nn.Linear(config.lstm_hidden, d)
        nn.init.zeros_(self.readout.weight)
        nn.init.zeros_(self.readout.bias)

    def forward(self, joints: torch.Tensor) -> torch.Tensor:
        """``joints`` (B, T, 78) or (B, T, 26, 3) -> smoothed, same shape."""
        d = self.config.joint_dim
        shape = joints.shape
        if joints.dim() == 4 and tuple(shape[2:]) == (self.config.n_joints, 3):
            flat = joints.reshape(shape[0], shape[1], d)
        elif joints.dim() == 3 and shape[2] == d:
            flat = joints
        else:
            raise ShapeError(f"joint sequence: expected shape (B, T, {d}) or (B, T, {self.config.n_joints}, 3), "
                             f"got {tuple(shape)}")
        h, _ = self.lstm(flat)
        return (flat + self.readout(h)).reshape(shape)


def shift_to_reference(joints: torch.Tensor, offsets: torch.Tensor, ref: int = -1) -> torch.Tensor:
    """Express a window of per-frame normalised joints in the grid of frame ``ref``.

    Parameters
    ----------
    joints : (B, T, n_joints, 3) tensor
        Normalised joints, each frame relative to its own grid.
    offsets : (B, T, 3) tensor
        Each frame's grid centre in a common frame, in the same normalised units (world centre
        divided by half the cube edge).
    ref : int
        Frame of the window whose grid is the reference (the last, by default).

    Returns
    -------
    (B, T, n_joints, 3) tensor
        ``joints + offsets[:, t] - offsets[:, ref]``; subtract the same shift to go back.
    """
    if joints.dim() != 4 or joints.shape[-1] != 3 or tuple(offsets.shape) != (*joints.shape[:2], 3):
        raise ShapeError(f"shift_to_reference: expected joints (B, T, J, 3) and offsets (B, T, 3), got "
                         f"{tuple(joints.shape)} and {tuple(offsets.shape)}")
    d = offsets - offsets[:, ref].unsqueeze(1)
    return joints + d[:, :, None, :]


@torch.no_grad()
def smooth_sequence(model: JointLSTM, joints: torch.Tensor, *, window: int | None = None,
                    offsets: torch.Tensor | None = None) -> torch.Tensor:
    """Causal sliding-window smoothing of a whole sequence (stride 1, as the paper tests).

    The first ``window`` frames are predicted together from the first window; every later frame
    ``t`` is the last output of the window ``[t - window + 1, t]``. No frame sees the future.

    Parameters
    ----------
    model : JointLSTM
    joints : (N, n_joints, 3) tensor
        Raw per-frame joints (normalised grid coordinates).
    window : int, optional
        ``T``; ``model.config.window`` by default.
    offsets : (N, 3) tensor, optional
        Grid centres in a common frame (see :func:`shift_to_reference`); without them all frames
        are taken to share one grid.

    Returns
    -------
    (N, n_joints, 3) tensor
        Smoothed joints, each frame in its own grid.
    """
    cfg = model.config
    t_win = cfg.window if window is None else int(window)
    if t_win < 1:
        raise ParameterError(f"smooth_sequence: window must be >= 1, got {t_win}")
    if joints.dim() != 3 or tuple(joints.shape[1:]) != (cfg.n_joints, 3):
        raise ShapeError(f"smooth_sequence: expected joints (N, {cfg.n_joints}, 3), got {tuple(joints.shape)}")
    n = joints.shape[0]
    if offsets is None:
        offsets = torch.zeros(n, 3, dtype=joints.dtype, device=joints.device)
    elif tuple(offsets.shape) != (n, 3):
        raise ShapeError(f"smooth_sequence: expected offsets ({n}, 3), got {tuple(offsets.shape)}")
    if n == 0:
        return joints.clone()
    t_win = min(t_win, n)
    # windows (W, T, J, 3), W = n - T + 1
    win = joints.unfold(0, t_win, 1).permute(0, 3, 1, 2)
    off = offsets.unfold(0, t_win, 1).permute(0, 2, 1)
    shift = (off - off[:, -1:])[:, :, None, :]
    out = model(win + shift) - shift
    return torch.cat([out[0], out[1:, -1]], dim=0)
