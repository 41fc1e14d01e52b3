"""``semvol label --subject`` (semvol_cli.pipeline.label_subject): keypoint files of two people who
pass each other, shuffled in every view; the labels store holds one person's detections only, the
same person in every frame, through the crossing."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
import zarr

from semvol_cli.errors import ConfigError
from semvol_cli.io.calibration import write_calibration
from semvol_cli.io.capture import load_capture
from semvol_cli.pipeline.label import LabelConfig, write_label_store
from semvol_cli.synth.people import crossing_walk, detect_people
from semvol_cli.synth.rigs import ring_rig
from semvol_cli.testing import one_line_error, run_cli, write_openpose_take

cv2 = pytest.importorskip("cv2")

T = 10
RIG = ring_rig(4, radius=4.0, size=(320, 240))


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    root = tmp_path_factory.mktemp("label_people") / "capture"
    truth = crossing_walk(T, separation_m=0.4)
    both = detect_people(RIG, truth, seed=3, drop=[(t, 1, 0) for t in range(4, 7)])
    write_openpose_take(root / "pose", RIG.names, both.detections)
    write_calibration(RIG, root / "calibration.toml")
    blank = np.full((240, 320, 3), 90, dtype=np.uint8)
    for cam in RIG:
        (root / "images" / cam.name).mkdir(parents=True)
        for t in range(T):
            cv2.imwrite(str(root / "images" / cam.name / f"{t:04d}.png"), blank)
    return root, both


def _label(root: Path, out: Path, **options) -> zarr.Group:
    with load_capture(root) as cap:
        write_label_store(cap, None, out, backend="keypoints", **options)
    return zarr.open_group(str(out), mode="r")


@pytest.mark.parametrize(("subject", "person"), [("largest", 0), ("2", 1)])
def test_the_subject_is_the_same_person_in_every_view_and_frame(take, tmp_path, subject, person):
    root, both = take
    g = _label(root, tmp_path / "labels.zarr", subject=subject)
    kp = g["keypoints"][:]
    for t in range(T):
        for v in range(len(RIG)):
            mine = np.flatnonzero(both.identity[t][v] == person)
            if mine.size:  # exactly that person's detection (shuffled among the others in the file)
                np.testing.assert_allclose(kp[t, v], both.detections[t][v][mine[0]], rtol=1e-6, atol=1e-4)
            else:  # the person is not in this view: nothing, never the other person
                assert not (kp[t, v, :, 2] > 0).any()
    assert g["people"][:].max() == 2
    block = g.attrs["semvol"]["detector"]["person"]
    assert block["id"] == person + 1 and block["people"] == [1, 2] and block["ambiguous_frames"] == []
    assert block["subject"] == subject and block["frames_seen"] == T


def test_without_subject_several_people_are_a_warning(take, tmp_path, caplog):
    root, _ = take
    with caplog.at_level(logging.WARNING):
        _label(root, tmp_path / "labels.zarr")
    assert any("several people" in r.message and "--subject" in r.message for r in caplog.records)


def test_subject_needs_keypoint_files_and_a_rule(take, tmp_path):
    root, _ = take
    with pytest.raises(ConfigError, match="largest, centre or a person's ID"):
        LabelConfig(subject="tallest")
    r = run_cli("label", root, "-o", tmp_path / "l.zarr", "--detector", "cpm", "--subject", "largest")
    assert r.exit_code == 1 and "--detector keypoints" in one_line_error(r)
    r = run_cli("label", root, "-o", tmp_path / "l.zarr", "--keypoints", root / "pose", "--subject", "centre")
    assert "as near the centre as each other" in one_line_error(r)  # the crossing is symmetric: no blend
    assert not (tmp_path / "l.zarr").exists()
    r = run_cli("label", root, "-o", tmp_path / "l.zarr", "--keypoints", root / "pose", "--subject", "1")
    assert r.exit_code == 0, r.output
