"""``write_label_store(..., sides=...)`` (pipeline/label.py): a detector that swaps the performer's left
and right limbs in some views, as an image-sided cpm does, gives the same store as the ground truth
once the sides are resolved -- keypoints, Eq. 1 labels and belief maps of the swapped views exchanged.

The capture is the 4-camera synthetic ``cap1`` of tests/conftest.py; the detector is its 2D
ground truth (the ``truth`` labeller) with chains swapped by :func:`swap_permutation`."""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import ConfigError
from semvol_cli.joints import JOINT_NAMES, SIDE_CHAINS
from semvol_cli.pipeline.label import LABEL_BLOCK, _swap_stored, swap_permutation, write_label_store
from semvol_cli.pipeline.labellers import GroundTruthDetector

J = {n: i for i, n in enumerate(JOINT_NAMES)}
LEGS, ARMS, BOTH = (True, False), (False, True), (True, True)
#: (camera, frame) -> chains swapped by the detector: single views (the first camera's too), both
#: chains at once, and a frame whose every view is swapped (only the body's handedness tells)
SWAPS = {("cam_02", 0): LEGS, ("cam_03", 1): LEGS, ("cam_01", 2): LEGS, ("cam_04", 3): ARMS, ("cam_02", 4): BOTH,
         **{(f"cam_0{c}", 5): LEGS for c in range(1, 5)}}


class SwappingTruth(GroundTruthDetector):
    """The ground truth with the chains of :data:`SWAPS` exchanged, reporting ``sides``."""

    def __init__(self, *, capture_root: Path, sides: str = "image") -> None:
        super().__init__(capture_root=capture_root)
        self.sides = sides

    def detect(self, frame, *, camera, index, matte=None):
        det = super().detect(frame, camera=camera, index=index, matte=matte)
        bits = SWAPS.get((camera, int(index)))
        return det if bits is None else replace(det, keypoints=det.keypoints[swap_permutation(np.array(bits))])


def _write(capture: Path, out: Path, backend, **options) -> dict:
    from semvol_cli.io.capture import load_capture
    from semvol_cli.io.stores import open_store, semvol_attrs

    with load_capture(capture) as cap:
        write_label_store(cap, None, out, backend=backend, **options)
    g = open_store(out, stage="labels")
    arrays = {k: g[k][:] for k in ("keypoints", "labels", "beliefs") if k in g}
    return arrays | {"cameras": semvol_attrs(g)["cameras"], "sides": semvol_attrs(g)["sides"]}


@pytest.fixture(scope="module")
def stores(captures, tmp_path_factory) -> dict[str, dict]:
    """The truth's store and the swapping detector's stores with ``sides`` auto and keep."""
    cap = captures[0]
    out = tmp_path_factory.mktemp("label_sides")
    return {
        "truth": _write(cap, out / "truth.zarr", GroundTruthDetector(capture_root=cap), beliefs=True),
        "auto": _write(cap, out / "auto.zarr", SwappingTruth(capture_root=cap), beliefs=True),
        "keep": _write(cap, out / "keep.zarr", SwappingTruth(capture_root=cap), beliefs=True, sides="keep"),
    }


def _swapped_mask(cameras: list[str], shape: tuple[int, int]) -> np.ndarray:
    mask = np.zeros(shape, bool)
    for (cam, t), _ in SWAPS.items():
        mask[t, cameras.index(cam)] = True
    return mask


def test_swap_permutation_exchanges_the_flagged_chains():
    np.testing.assert_array_equal(swap_permutation(np.array([False, False])), np.arange(len(JOINT_NAMES)))
    legs = swap_permutation(np.array(LEGS))
    np.testing.assert_array_equal(legs[list(SIDE_CHAINS["legs"][0])], SIDE_CHAINS["legs"][1])
    np.testing.assert_array_equal(legs[list(SIDE_CHAINS["legs"][1])], SIDE_CHAINS["legs"][0])
    np.testing.assert_array_equal(legs[list(SIDE_CHAINS["arms"][0])], SIDE_CHAINS["arms"][0])
    both = swap_permutation(np.array(BOTH))
    np.testing.assert_array_equal(both[both], np.arange(len(JOINT_NAMES)))
    with pytest.raises(ValueError):
        swap_permutation(np.array([True]))


def test_auto_resolves_an_image_sided_detector_into_the_truths_store(stores):
    truth, auto = stores["truth"], stores["auto"]
    assert truth["sides"] == {"detector": "body", "resolved": False}  # the truth labeller: performer's sides
    np.testing.assert_array_equal(auto["keypoints"], truth["keypoints"])
    np.testing.assert_array_equal(auto["labels"], truth["labels"])
    np.testing.assert_array_equal(auto["beliefs"], truth["beliefs"])
    side = auto["sides"]
    assert side["detector"] == "image" and side["resolved"] is True
    assert side["chains"] == list(SIDE_CHAINS)
    t_count, c_count = auto["keypoints"].shape[:2]
    n_legs = sum(bits[0] for bits in SWAPS.values())
    n_arms = sum(bits[1] for bits in SWAPS.values())
    assert side["swapped_view_frames"] == {"legs": round(n_legs / (t_count * c_count), 4),
                                           "arms": round(n_arms / (t_count * c_count), 4)}
    assert all(v > 0.1 for v in side["handedness_median_m"].values())


def test_the_left_knee_of_a_swapped_view_is_labelled_left_again(stores):
    """Where the detector put its LeftLeg, the truth has the right knee: after the resolution the
    label at the true left knee is LeftLeg (label value = joint index + 1) as in the truth's store."""
    truth, auto, keep = stores["truth"], stores["auto"], stores["keep"]
    cams = truth["cameras"]
    checked = 0
    for (cam, t), bits in SWAPS.items():
        if not bits[0]:
            continue
        c = cams.index(cam)
        kp = truth["keypoints"][t, c]
        lk, rk = kp[J["LeftLeg"], :2], kp[J["RightLeg"], :2]
        if np.linalg.norm(lk - rk) < 6:  # the knees overlap in this view
            continue
        x, y = np.round(lk).astype(int)
        assert truth["labels"][t, c, y, x] == J["LeftLeg"] + 1
        assert auto["labels"][t, c, y, x] == J["LeftLeg"] + 1
        assert keep["labels"][t, c, y, x] == J["RightLeg"] + 1
        checked += 1
    assert checked >= 3


def test_keep_keeps_the_detectors_swaps(stores):
    truth, keep = stores["truth"], stores["keep"]
    assert keep["sides"] == {"detector": "image", "resolved": False}
    mask = _swapped_mask(truth["cameras"], truth["keypoints"].shape[:2])
    for (cam, t), bits in SWAPS.items():
        c = truth["cameras"].index(cam)
        perm = swap_permutation(np.array(bits))
        np.testing.assert_array_equal(keep["keypoints"][t, c], truth["keypoints"][t, c][perm])
        np.testing.assert_array_equal(keep["beliefs"][t, c], truth["beliefs"][t, c][perm])
    np.testing.assert_array_equal(keep["keypoints"][~mask], truth["keypoints"][~mask])
    np.testing.assert_array_equal(keep["labels"][~mask], truth["labels"][~mask])
    for t, c in zip(*np.nonzero(mask), strict=True):
        assert not np.array_equal(keep["labels"][t, c], truth["labels"][t, c])


@pytest.mark.parametrize(("detector_sides", "mode", "resolved"),
                         [("body", "auto", False), ("body", "resolve", True), ("image", "resolve", True)])
def test_auto_resolves_image_sides_only_and_resolve_always(captures, tmp_path, stores, detector_sides, mode,
                                                           resolved):
    cap = captures[0]
    got = _write(cap, tmp_path / "labels.zarr", SwappingTruth(capture_root=cap, sides=detector_sides), sides=mode)
    assert got["sides"]["resolved"] is resolved and got["sides"]["detector"] == detector_sides
    want = stores["truth"] if resolved else stores["keep"]
    np.testing.assert_array_equal(got["keypoints"], want["keypoints"])
    np.testing.assert_array_equal(got["labels"], want["labels"])
    assert "beliefs" not in got


def test_an_unknown_sides_mode_is_a_config_error(captures, tmp_path):
    with pytest.raises(ConfigError, match="sides"):
        _write(captures[0], tmp_path / "labels.zarr", SwappingTruth(capture_root=captures[0]), sides="swap")
    assert not (tmp_path / "labels.zarr").exists()


def test_one_camera_warns_and_keeps_its_sides(captures, tmp_path, stores, caplog):
    cap = captures[0]
    with caplog.at_level(logging.WARNING, logger="semvol_cli.pipeline.label"):
        got = _write(cap, tmp_path / "labels.zarr", SwappingTruth(capture_root=cap), sides="resolve",
                     cameras=["cam_02"])
    assert any("one camera" in r.getMessage() and r.levelno == logging.WARNING for r in caplog.records)
    assert got["sides"] == {"detector": "image", "resolved": False}
    c = stores["keep"]["cameras"].index("cam_02")
    np.testing.assert_array_equal(got["keypoints"][:, 0], stores["keep"]["keypoints"][:, c])
    np.testing.assert_array_equal(got["labels"][:, 0], stores["keep"]["labels"][:, c])


def test_triangulate_resolves_the_sides_of_a_kept_store(stores, captures, tmp_path):
    """``semvol triangulate --resolve-sides`` on a store labelled with ``--sides keep``: the true 3D
    joints, where the swapped views alone give wrong knees and hands."""
    from semvol_cli.io.capture import load_capture
    from semvol_cli.io.joints_csv import read_joints_csv
    from semvol_cli.pipeline.triangulate import triangulate_label_store

    cap = captures[0]
    with load_capture(cap) as c:
        write_label_store(c, None, tmp_path / "keep.zarr", backend=SwappingTruth(capture_root=cap), sides="keep")
        rig = c.rig
    _, truth = read_joints_csv(cap / "joints3d.csv")
    errs = {}
    for flag in (False, True):
        out = tmp_path / f"tri_{flag}.csv"
        triangulate_label_store(rig, tmp_path / "keep.zarr", out, resolve_sides=flag)
        frames, joints = read_joints_csv(out)
        errs[flag] = np.nanmax(np.linalg.norm(joints - truth[frames], axis=-1))
    assert errs[True] < 1e-3 < 0.05 < errs[False]


def test_stored_sides_are_swapped_block_by_block_as_view_frame_by_view_frame():
    """_swap_stored reads and writes the labels LABEL_BLOCK frames at a time: the same labels and
    beliefs as exchanging each swapped view-frame alone, across block edges and in untouched blocks."""
    rng = np.random.default_rng(2)
    t_count = 2 * LABEL_BLOCK + 3
    swaps = rng.random((t_count, 3, 2)) < 0.3
    swaps[LABEL_BLOCK:2 * LABEL_BLOCK] = False  # a block with nothing to swap
    labels = rng.integers(0, len(JOINT_NAMES) + 1, (t_count, 3, 5, 6)).astype(np.uint8)
    beliefs = rng.random((t_count, 3, len(JOINT_NAMES), 2, 2)).astype(np.float16)
    want_lab, want_bel = labels.copy(), beliefs.copy()
    for t, c in zip(*np.nonzero(swaps.any(axis=2)), strict=True):
        perm = swap_permutation(swaps[t, c])
        want_lab[t, c] = np.where(labels[t, c] > 0, perm[np.maximum(labels[t, c], 1) - 1] + 1, 0)
        want_bel[t, c] = beliefs[t, c][perm]
    _swap_stored(swaps, labels, beliefs)
    np.testing.assert_array_equal(labels, want_lab)
    np.testing.assert_array_equal(beliefs, want_bel)
