"""pipeline/fuse.py: the fusion of a labels store's detections with the network's joints."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
import zarr

from semvol_cli.io.capture import load_capture
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.stores import record_manifest
from semvol_cli.pipeline.fuse import LOW_AGREEMENT_SHARE, frame_step, fuse_with_labels
from semvol_cli.pipeline.label import write_label_store
from semvol_cli.pipeline.labellers import make_labeller

EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
VIEWS = ["cam_01", "cam_02"]


def _truth_labels(tmp_path: Path) -> tuple[Path, np.ndarray, np.ndarray]:
    """A labels store of the example's 2 views from its true 2D joints, and the true 3D joints."""
    out = tmp_path / "labels.zarr"
    with load_capture(EXAMPLE, frames=slice(0, 12)) as cap:
        write_label_store(cap, None, out, backend=make_labeller("truth", capture_root=EXAMPLE), cameras=VIEWS)
        frames = np.asarray(list(cap.frames))
    f_gt, gt = read_joints_csv(EXAMPLE / "joints3d.csv")
    index = {int(f): i for i, f in enumerate(f_gt)}
    return out, frames, gt[[index[int(f)] for f in frames]]


def _warnings(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING and r.name.endswith("fuse")]


def test_detections_that_disagree_across_the_views_are_flagged_and_logged(tmp_path, caplog):
    labels, frames, truth = _truth_labels(tmp_path)
    with load_capture(EXAMPLE, frames=slice(0, 1)) as cap:
        rig = cap.rig
    rng = np.random.default_rng(0)
    prior = truth + rng.normal(0, 0.1, truth.shape)  # a network 10 cm off per axis
    with caplog.at_level(logging.WARNING, logger="semvol_cli.pipeline.fuse"):
        good = fuse_with_labels(prior, frames, labels=labels, rig=rig, views=VIEWS)
    share = sum(v for k, v in good.record["agreeing_rays_per_joint_share"].items() if int(k) >= 2)
    assert share > 0.9 and good.record["low_agreement"] is False and not _warnings(caplog)
    err = np.linalg.norm(good.joints - truth, axis=-1).mean()
    assert err < 0.3 * np.linalg.norm(prior - truth, axis=-1).mean()  # the true detections win

    # one view's detections moved 60-120 px in random directions: a detector that fails on the footage
    g = zarr.open_group(str(labels), mode="r+")
    kp = np.asarray(g["keypoints"][:])
    angle = rng.uniform(0, 2 * np.pi, kp.shape[:1] + kp.shape[2:3])
    radius = rng.uniform(60, 120, angle.shape)
    kp[:, 1, :, 0] += radius * np.cos(angle)
    kp[:, 1, :, 1] += radius * np.sin(angle)
    g["keypoints"][:] = kp
    record_manifest(Path(labels))  # its chunks were rewritten: not a damaged copy
    with caplog.at_level(logging.WARNING, logger="semvol_cli.pipeline.fuse"):
        bad = fuse_with_labels(prior, frames, labels=labels, rig=rig, views=VIEWS)
    share = sum(v for k, v in bad.record["agreeing_rays_per_joint_share"].items() if int(k) >= 2)
    assert share < LOW_AGREEMENT_SHARE and bad.record["low_agreement"] is True
    (msg,) = _warnings(caplog)
    assert str(labels) in msg and "--labels" in msg and "semvol label --keypoints" in msg


def test_a_strided_take_is_smoothed_over_the_same_seconds(tmp_path):
    labels, frames, truth = _truth_labels(tmp_path)
    with load_capture(EXAMPLE, frames=slice(0, 1)) as cap:
        rig, fps = cap.rig, cap.fps
    every = fuse_with_labels(truth, frames, labels=labels, rig=rig, views=VIEWS, fps=fps).record
    third = fuse_with_labels(truth[::3], frames[::3], labels=labels, rig=rig, views=VIEWS, fps=fps).record
    assert every["frame_step"] == 1 and third["frame_step"] == 3
    assert every["sigma_frames"] == round(0.067 * fps, 4)
    assert third["sigma_frames"] * 3 == pytest.approx(every["sigma_frames"])
    assert frame_step(np.array([5, 6, 8, 9, 10])) == 1 and frame_step(np.array([7])) == 1


def test_the_network_decides_the_legs_sides_where_every_view_has_them_exchanged(tmp_path):
    """Both views' legs swapped (the 3D handedness wrong, as a detector gets crossed legs): the default
    (the network decides the arms only) keeps the wrong legs, ``side_chains=("arms", "legs")`` undoes it."""
    from semvol_cli.geometry.fusion import FusionConfig
    from semvol_cli.joints import SIDE_CHAINS

    labels, frames, truth = _truth_labels(tmp_path)
    with load_capture(EXAMPLE, frames=slice(0, 1)) as cap:
        rig = cap.rig
    g = zarr.open_group(str(labels), mode="r+")
    kp = np.asarray(g["keypoints"][:])
    left, right = (list(c) for c in SIDE_CHAINS["legs"])
    kp[:, :, left + right] = kp[:, :, right + left]
    g["keypoints"][:] = kp
    attrs = dict(g.attrs["semvol"])
    attrs["sides"] = dict(attrs.get("sides") or {}) | {"detector": "image"}  # image-ordered, as the cpm's
    g.attrs["semvol"] = attrs
    record_manifest(Path(labels))
    prior = truth + np.random.default_rng(1).normal(0, 0.02, truth.shape)  # a network 2 cm off per axis
    legs = left + right
    apart = np.linalg.norm(truth[:, left] - truth[:, right], axis=-1).mean() * 1000

    def leg_error_mm(config):
        res = fuse_with_labels(prior, frames, labels=labels, rig=rig, views=VIEWS, config=config)
        return 1000 * np.linalg.norm(res.joints[:, legs] - truth[:, legs], axis=-1).mean(), res.record

    kept, record = leg_error_mm(FusionConfig())
    assert record["sides"]["decided"] == ["arms"]
    fixed, record = leg_error_mm(FusionConfig(side_chains=("arms", "legs")))
    assert record["sides"]["decided"] == ["arms", "legs"] and record["sides"]["applied"]
    assert apart > 100 and kept > 0.3 * apart  # the fusion with the wrong legs lands between the legs or beyond
    assert fixed < 25.0 and fixed < 0.25 * kept, (fixed, kept)


def test_sided_rays_undo_a_views_exchanged_arms_where_the_labellers_sides_are_image_ordered(tmp_path):
    """The rays the refiner and the fusion read: one view's arms exchanged come back where the store's
    detector orders its sides by the image (the cpm's), and are left as they are where it names the body's."""
    from semvol_cli.joints import SIDE_CHAINS
    from semvol_cli.pipeline.fuse import detection_rays, sided_rays

    labels, frames, truth = _truth_labels(tmp_path)
    with load_capture(EXAMPLE, frames=slice(0, 1)) as cap:
        rig = cap.rig
    exact = detection_rays(labels, rig=rig, views=VIEWS, frames=frames)
    g = zarr.open_group(str(labels), mode="r+")
    kp = np.asarray(g["keypoints"][:])
    left, right = (list(c) for c in SIDE_CHAINS["arms"])
    kp[:, 1, left + right] = kp[:, 1, right + left]  # cam_02's arms exchanged
    g["keypoints"][:] = kp
    prior = truth + np.random.default_rng(2).normal(0, 0.02, truth.shape)
    for detector, undone in (("body", False), ("image", True)):
        attrs = dict(g.attrs["semvol"])
        attrs["sides"] = dict(attrs.get("sides") or {}) | {"detector": detector}
        g.attrs["semvol"] = attrs
        record_manifest(Path(labels))
        rays = detection_rays(labels, rig=rig, views=VIEWS, frames=frames)
        out, record = sided_rays(rays, prior, rig=rig)
        assert record["applied"] is undone
        if undone:
            assert record["frames_changed"][list(SIDE_CHAINS).index("arms")] == len(frames)
            np.testing.assert_allclose(out.keypoints, exact.keypoints)
            np.testing.assert_allclose(out.directions, exact.directions, atol=1e-12)
        else:
            assert out is rays
