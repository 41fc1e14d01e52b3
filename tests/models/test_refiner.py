"""The joint refiner: its ray evidence against the analytic Gaussian, a read-out that finds the crossing
of two exact rays to a fraction of its spacing, a tiny model that learns to beat the estimate it is
given, and its weights file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from semvol_cli.errors import ModelFileError, ParameterError, ShapeError
from semvol_cli.io.refiner_file import load_refiner, save_refiner
from semvol_cli.joints import JOINT_NAMES
from semvol_cli.models.refiner import (
    EVIDENCE_CHANNELS,
    JointRefiner,
    RefinerConfig,
    RefinerStage,
    grid_ray_evidence,
    mirror_index,
    pooled,
    ray_evidence,
    refine_sequence,
)
from semvol_cli.training.refine_train import RefineTrainOptions, train_refiner

MOTION = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "motion"


def _ray_to(camera: np.ndarray, target: np.ndarray) -> np.ndarray:
    d = target - camera
    return d / np.linalg.norm(d)


def test_evidence_is_the_gaussian_of_the_distance_to_the_ray():
    centre = torch.tensor([[[0.0, -4.0, 1.0]]])  # (B=1, V=1, 3)
    direction = torch.tensor([[[[0.0, 1.0, 0.0]]]])  # (1, 1, J=1, 3): along +y
    d = torch.tensor([0.0, 0.03, 0.1])
    pts = torch.stack([d, torch.zeros(3), torch.ones(3)], -1)[None, None]  # off the ray by d along x
    pts = torch.cat([pts, torch.tensor([[[[0.0, -5.0, 1.0]]]])], dim=2)  # and one behind the camera
    ev = ray_evidence(pts, centre, direction, torch.tensor([[[0.8]]]), sigma_m=0.05)
    expect = 0.8 * torch.exp(-d ** 2 / (2 * 0.05 ** 2))
    torch.testing.assert_close(ev[0, 0, 0, :3], expect)
    assert ev[0, 0, 0, 3] == 0


def test_the_grid_form_of_the_evidence_is_the_evidence_at_the_grids_points():
    """What the stages compute (no (B, V, J, P, 3) intermediates) against the definition, in float64
    exactly and in float32 as closely as the definition itself comes to float64."""
    g = torch.Generator().manual_seed(0)
    b, v, j = 3, 3, 26
    centre = torch.randn(b, j, 3, generator=g, dtype=torch.float64) * 0.5 + torch.tensor([0.0, 0.0, 1.0],
                                                                                          dtype=torch.float64)
    ax = (torch.arange(7, dtype=torch.float64) - 3.0) * 0.015
    zz, yy, xx = torch.meshgrid(ax, ax, ax, indexing="ij")
    offsets = torch.stack([xx, yy, zz], -1).reshape(-1, 3)
    cams = torch.tensor([[5.0, 0.0, 1.5], [0.0, 6.0, 2.0], [-4.0, -4.0, 1.0]], dtype=torch.float64).expand(b, -1, -1)
    d = centre[:, None] + torch.randn(b, v, j, 3, generator=g, dtype=torch.float64) * 0.015 - cams[:, :, None]
    d = d / d.norm(dim=-1, keepdim=True)
    d[0, 1, 4] = -d[0, 1, 4]  # a ray pointing away: its joint's grid is behind that camera
    conf = torch.rand(b, v, j, generator=g, dtype=torch.float64)
    exact = ray_evidence(centre[:, :, None] + offsets, cams, d, conf, sigma_m=0.0225)
    torch.testing.assert_close(grid_ray_evidence(centre, offsets, cams, d, conf, sigma_m=0.0225), exact,
                               rtol=0, atol=1e-12)
    assert exact[0, 1, 4].max() == 0 and exact.max() > 0.5
    f32 = [x.float() for x in (centre, offsets, cams, d, conf)]
    new = grid_ray_evidence(*f32, sigma_m=0.0225).double()
    old = ray_evidence(f32[0][:, :, None] + f32[1], *f32[2:], sigma_m=0.0225).double()
    assert (new - exact).abs().max() < 3 * (old - exact).abs().max() + 1e-6


def test_pooled_views_are_largest_second_and_mean_of_the_detecting():
    ev = torch.tensor([0.2, 0.9, 0.0, 0.5]).reshape(1, 4, 1, 1)
    detected = torch.tensor([True, True, False, True]).reshape(1, 4, 1)
    top, second, mean = pooled(ev, detected)[0, :, 0, 0]
    assert (float(top), float(second)) == (pytest.approx(0.9), pytest.approx(0.5))
    assert float(mean) == pytest.approx((0.2 + 0.9 + 0.5) / 3)
    one = pooled(ev[:, :1], detected[:, :1])[0, :, 0, 0]
    assert float(one[1]) == 0.0  # one view: no second


def test_mirror_index_exchanges_the_sides():
    m = mirror_index()
    assert [m[i] for i in m] == list(range(26))
    assert JOINT_NAMES[m[JOINT_NAMES.index("LeftHand")]] == "RightHand"
    assert m[JOINT_NAMES.index("Head")] == JOINT_NAMES.index("Head")


def _crossing_reader(spacing: float) -> JointRefiner:
    """A one-stage refiner whose score is a multiple of the second-largest view's evidence (two views:
    their product-like minimum), by hand-set weights; its answer is the soft-argmax of that score."""
    stage = RefinerStage(points=7, spacing_m=spacing, sigma_m=1.5 * spacing)
    model = JointRefiner(RefinerConfig(stages=(stage,), channels=1, embed=0, count_channel=False))
    convs = [m for m in model.stages[0].body if isinstance(m, torch.nn.Conv3d)]
    with torch.no_grad():
        for conv in convs:
            conv.weight.zero_()
            conv.bias.zero_()
        convs[0].weight[0, 1] = 1.0  # the second-largest evidence
        for conv in convs[1:3]:
            conv.weight[0, 0, 1, 1, 1] = 1.0  # identity 3³ kernels
        convs[3].weight[0, 0] = 10.0  # softmax weights about as wide as the evidence
    return model


def test_the_read_out_finds_the_crossing_of_two_exact_rays_off_the_grid():
    spacing = 0.03
    model = _crossing_reader(spacing)
    rng = np.random.default_rng(0)
    cams = np.array([[4.0, 0.0, 1.5], [0.0, 4.0, 1.2]])
    truth = rng.uniform(-0.5, 0.5, (3, 26, 3)) + [0, 0, 1.0]
    estimate = truth + rng.uniform(-0.04, 0.04, truth.shape)  # off the truth by up to 1.3 spacings per axis
    directions = np.stack([np.stack([[_ray_to(c, p) for p in frame] for c in cams]) for frame in truth])
    conf = np.ones((3, 2, 26))
    refined = refine_sequence(model, estimate, cams, directions, conf)
    err = np.linalg.norm(refined - truth, axis=-1)
    assert np.median(err) < 0.1 * spacing  # a tenth of the grid's spacing (an argmax: up to 0.87)
    assert err.mean() < 0.5 * np.linalg.norm(estimate - truth, axis=-1).mean()
    # without detections the answer is the estimate (the evidence is flat)
    np.testing.assert_allclose(refine_sequence(model, estimate, cams, directions, 0 * conf), estimate, atol=1e-5)


def test_refine_sequence_keeps_frames_without_an_estimate_and_checks_shapes():
    model = JointRefiner(RefinerConfig(stages=(RefinerStage(points=3, spacing_m=0.05, sigma_m=0.05),), channels=2))
    joints = np.zeros((2, 26, 3))
    joints[1, 4] = np.nan
    cams, dirs, conf = np.zeros((2, 3)), np.zeros((2, 2, 26, 3)), np.zeros((2, 2, 26))
    out = refine_sequence(model, joints, cams, dirs, conf)
    assert np.isnan(out[1, 4]).all() and np.isfinite(out[0]).all()
    with pytest.raises(ShapeError, match="directions"):
        refine_sequence(model, joints, cams, dirs[:, :1], conf)
    with pytest.raises(ParameterError, match="odd"):
        RefinerStage(points=4, spacing_m=0.05, sigma_m=0.05)


def test_a_tiny_refiner_learns_to_beat_its_estimate_and_resumes(tmp_path):
    config = RefinerConfig(stages=(RefinerStage(points=5, spacing_m=0.06, sigma_m=0.06),), channels=8, embed=2)
    opts = RefineTrainOptions(out=tmp_path / "run", mocap=(MOTION,), minutes=10, max_steps=80, batch=4, window=2,
                              lr=3e-3, val_windows=8, val_every=40, config=config, checkpoint_minutes=100)
    path = train_refiner(opts)
    model, meta = load_refiner(path)
    last = meta["last"]
    assert meta["steps"] == 80 and last["step"] == 80
    assert last["val2_mm"] < 0.85 * last["val2_given_mm"] and last["val4_mm"] < 0.85 * last["val4_given_mm"]
    steps = meta["steps"]
    again = train_refiner(RefineTrainOptions(**(opts.__dict__ | {"resume": True, "max_steps": 85})))
    assert load_refiner(again)[1]["steps"] == 85 > steps
    assert (tmp_path / "run" / "history.csv").read_text().count("\n") >= 2


def test_weights_files_round_trip_and_foreign_files_are_refused(tmp_path):
    model = JointRefiner(RefinerConfig(channels=4))
    save_refiner(tmp_path / "r.pt", model, meta={"note": "x"})
    back, meta = load_refiner(tmp_path / "r.pt")
    assert meta == {"note": "x"} and back.config == model.config
    for a, b in zip(model.state_dict().values(), back.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)
    torch.save({"kind": "semvol-model"}, tmp_path / "other.pt")
    with pytest.raises(ModelFileError, match="not a semvol refiner"):
        load_refiner(tmp_path / "other.pt")
    with pytest.raises(ModelFileError, match="no such file"):
        load_refiner(tmp_path / "missing.pt")
    assert EVIDENCE_CHANNELS == 7
