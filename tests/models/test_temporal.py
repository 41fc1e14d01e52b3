"""The joint LSTM, the causal sliding window, and grid offsets."""

from __future__ import annotations

import pytest
import torch

from semvol_cli.errors import ShapeError
from semvol_cli.models import PRESETS, JointLSTM, shift_to_reference, smooth_sequence


@pytest.mark.parametrize("name", ["cpu", "paper"])
def test_shapes_and_identity_at_initialisation(name):
    cfg = PRESETS[name]
    m = JointLSTM(cfg)
    assert m.lstm.num_layers == 2 and m.lstm.hidden_size == cfg.lstm_hidden
    x = torch.rand(3, cfg.window, 78)
    y = m(x)
    assert y.shape == (3, 5, 78)
    torch.testing.assert_close(y, x)  # zero-initialised residual read-out
    assert m(x.reshape(3, 5, 26, 3)).shape == (3, 5, 26, 3)
    with pytest.raises(ShapeError):
        m(torch.rand(3, 5, 77))


def _trained_like(tiny_config):
    m = JointLSTM(tiny_config()).eval()
    torch.nn.init.normal_(m.readout.weight, std=0.1)  # a non-trivial, deterministic model
    return m


def test_sliding_window_is_causal_and_matches_explicit_windows(tiny_config):
    torch.manual_seed(0)
    m = _trained_like(tiny_config)
    seq = torch.rand(12, 26, 3)
    out = smooth_sequence(m, seq)
    assert out.shape == seq.shape
    with torch.no_grad():
        first = m(seq[None, :5])[0]
        torch.testing.assert_close(out[:5], first)
        for t in range(5, 12):
            torch.testing.assert_close(out[t], m(seq[None, t - 4 : t + 1])[0, -1])
    # changing the future leaves the past alone
    later = seq.clone()
    later[9:] += 1.0
    torch.testing.assert_close(smooth_sequence(m, later)[:9], out[:9])
    assert not torch.allclose(smooth_sequence(m, later)[9:], out[9:])
    # a sequence shorter than the window is one window
    short = smooth_sequence(m, seq[:3])
    with torch.no_grad():
        torch.testing.assert_close(short, m(seq[None, :3])[0])
    assert smooth_sequence(m, seq[:0]).shape == (0, 26, 3)


def test_offsets_make_the_result_independent_of_per_frame_grids(tiny_config):
    torch.manual_seed(1)
    m = _trained_like(tiny_config)
    world = 0.3 * torch.rand(10, 26, 3)  # joints in one common frame (normalised units)
    centres = torch.cumsum(0.05 * torch.randn(10, 3), 0)  # the grid follows the subject
    per_frame = world - centres[:, None]
    out = smooth_sequence(m, per_frame, offsets=centres)
    with torch.no_grad():
        # every window is expressed in the grid of its last frame ...
        for t in range(4, 10):
            win = world[None, t - 4 : t + 1] - centres[t]
            torch.testing.assert_close(out[t], m(win)[0, -1])
        # ... and the first window's outputs go back to their own frames' grids
        first = m(world[None, :5] - centres[4])[0] + centres[4] - centres[:5, None]
        torch.testing.assert_close(out[:5], first)
    # without offsets the per-frame jumps of the grid would reach the LSTM
    assert not torch.allclose(smooth_sequence(m, per_frame)[6], out[6])


def test_shift_to_reference():
    j = torch.zeros(1, 3, 26, 3)
    off = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0], [3.0, 1, 0]]])
    s = shift_to_reference(j, off)
    torch.testing.assert_close(s[0, :, 0], torch.tensor([[-3.0, -1, 0], [-2.0, -1, 0], [0.0, 0, 0]]))
    torch.testing.assert_close(shift_to_reference(j, off, ref=0)[0, 2, 0], torch.tensor([3.0, 1, 0]))
    with pytest.raises(ShapeError):
        shift_to_reference(j, off[:, :2])
