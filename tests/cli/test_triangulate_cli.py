"""``semvol triangulate --keypoints DIR --calibration FILE``: detection files and a calibration, no frames;
the clean-up options on the command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.io.calibration import read_calibration, write_calibration
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.keypoints import write_openpose_json
from semvol_cli.joints import JOINT_NAMES, N_JOINTS
from semvol_cli.synth.body import BodyModel
from semvol_cli.synth.rigs import ring_rig
from semvol_cli.testing import one_line_error, write_dlc_csv
from semvol_cli.testing import run_cli as run

T = 40


@pytest.fixture(scope="module")
def take(tmp_path_factory) -> tuple[Path, np.ndarray]:
    """OpenPose JSON (semvol26) per camera folder, as Pose2Sim lays them out, and a calibration.toml."""
    root = tmp_path_factory.mktemp("kp_take")
    rig = ring_rig(4, radius=3.5, size=(640, 480))
    write_calibration(rig, root / "calibration.toml")
    rng = np.random.default_rng(1)
    sway = 0.2 * np.sin(2 * np.pi * np.arange(T) / 30.0)
    truth = BodyModel.default().rest_joints26[None] + np.stack([sway, 0 * sway, 0 * sway], -1)[:, None]
    for cam in rig:
        folder = root / "pose" / f"{cam.name}_json"
        folder.mkdir(parents=True)
        uv, _ = cam.project(truth.reshape(-1, 3))
        kp = np.concatenate([uv.reshape(T, N_JOINTS, 2) + rng.normal(0, 1.0, (T, N_JOINTS, 2)),
                             np.full((T, N_JOINTS, 1), 0.9)], -1)
        for f in range(T):
            write_openpose_json(folder / f"{cam.name}.{f:04d}.json", kp[f][None], keypoint_format="semvol26")
    return root, truth


def test_keypoints_and_calibration_without_frames(take, tmp_path):
    root, truth = take
    out = tmp_path / "j.csv"
    r = run("triangulate", "--keypoints", root / "pose", "--calibration", root / "calibration.toml", "-o", out)
    assert r.exit_code == 0, r.output
    frames, joints = read_joints_csv(out)
    np.testing.assert_array_equal(frames, np.arange(T))
    assert np.nanmean(np.linalg.norm(joints - truth, axis=-1)) < 0.01
    summary = json.loads(out.with_name("j.csv.json").read_text())
    assert summary["keypoint_format"] == "semvol26" and summary["cleanup"]["rejected_outside_volume"] == 0


def test_filter_options_are_applied_and_logged(take, tmp_path):
    root, truth = take
    out = tmp_path / "f.csv"
    r = run("triangulate", "--keypoints", root / "pose", "--calibration", root / "calibration.toml", "-o", out,
            "--views", "cam_01,cam_02", "--filter", "butterworth", "--cutoff", "4", "--fps", "30",
            "--fill-gaps", "5", "--bone-factor", "1.5", "--max-error-px", "8")
    assert r.exit_code == 0, r.output
    cleanup = json.loads(out.with_name("f.csv.json").read_text())["cleanup"]
    assert cleanup["config"]["filter"] == "butterworth" and cleanup["jitter_mm"] < cleanup["jitter_before_mm"]


@pytest.mark.parametrize("args, words", [
    ((), "--labels STORE"),
    (("--keypoints", "K", "--labels", "L"), "one of the two"),
    (("--keypoints", "K"), "--calibration FILE"),
])
def test_what_to_triangulate_is_asked_for_in_one_line(args, words, tmp_path):
    assert words in one_line_error(run("triangulate", *args, "-o", tmp_path / "x.csv"))


def test_a_filter_without_a_frame_rate_is_refused(take, tmp_path):
    root, _ = take
    msg = one_line_error(run("triangulate", "--keypoints", root / "pose", "--calibration", root / "calibration.toml",
                             "-o", tmp_path / "x.csv", "--filter", "butterworth"))
    assert "--fps" in msg


@pytest.mark.parametrize("suffix", ["trc", "c3d", "bvh"])
def test_other_formats_are_written_beside_the_csv(take, tmp_path, suffix):
    root, _ = take
    out = tmp_path / f"j.{suffix}"
    r = run("triangulate", "--keypoints", root / "pose", "--calibration", root / "calibration.toml", "-o", out,
            "--markers", "body25b", "--fps", "30")
    assert r.exit_code == 0, r.output
    assert out.is_file() and (tmp_path / "j.csv").is_file()
    if suffix == "trc":
        names = [n for n in out.read_text().splitlines()[3].split("\t")[2:] if n.strip()]
        assert names[:3] == ["RHip", "RKnee", "RAnkle"] and "Neck" in names and len(names) == 14


def test_deeplabcut_csv_per_camera(take, tmp_path):
    """A DeepLabCut CSV per camera (body parts named as the 26 joints), read like the OpenPose folders."""
    root, truth = take
    rig = read_calibration(root / "calibration.toml")
    dlc = tmp_path / "dlc"
    dlc.mkdir()
    for cam in rig:
        uv, _ = cam.project(truth.reshape(-1, 3))
        write_dlc_csv(dlc / f"{cam.name}DLC_resnet50_takeshuffle1_5000.csv", uv.reshape(T, 1, N_JOINTS, 2),
                      np.full((T, 1, N_JOINTS), 0.9), JOINT_NAMES)
    out = tmp_path / "dlc.csv"
    r = run("triangulate", "--keypoints", dlc, "--calibration", root / "calibration.toml", "-o", out)
    assert r.exit_code == 0, r.output
    _, joints = read_joints_csv(out)
    assert np.nanmax(np.linalg.norm(joints - truth, axis=-1)) < 1e-3
