"""``semvol label`` and ``semvol triangulate``: a synthetic 8-camera geometry check, bad inputs,
and the real Pose2Sim demo checked against Pose2Sim's own triangulation (its TRC)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.joints import JOINT_NAMES, N_JOINTS
from semvol_cli.testing import one_line_error
from semvol_cli.testing import run_cli as run

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
DEMO = SHARED / "pose2sim-demo"
SINGLE = DEMO / "Demo_SinglePerson"
TRIAL = DEMO / "S00_Demo_Session" / "S00_P00_SingleParticipant" / "S00_P00_T01_BalancingTrial"
POSE = TRIAL / "pose"
TRC = TRIAL / "pose-3d" / "S00_P00_T01_BalancingTrial_0-100.trc"
FRAMES = 3
SIZE = (320, 180)






def posed_joints() -> np.ndarray:
    """(FRAMES, 26, 3): the rest pose turned and moved a little each frame, metres."""
    from semvol_cli.synth.body import BodyModel

    rest = BodyModel.default().rest_joints26
    out = []
    for t in range(FRAMES):
        a = 0.4 * t
        rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        out.append(rest @ rot.T + [0.1 * t, -0.05 * t, 0.0])
    return np.stack(out)


@pytest.fixture(scope="module")
def synth(tmp_path_factory) -> Path:
    """8 ring cameras (with lens distortion), blank frames, exact projections of known joints
    as semvol26 OpenPose files in pose/<cam>_json/."""
    import cv2

    from semvol_cli.io.calibration import write_calibration
    from semvol_cli.io.joints_csv import write_joints_csv
    from semvol_cli.io.keypoints import write_openpose_json
    from semvol_cli.synth.rigs import ring_rig

    root = tmp_path_factory.mktemp("synth") / "capture"
    root.mkdir()
    rig = ring_rig(8, size=SIZE, distortion=(-0.05, 0.01, 0.0, 0.0, 0.0))
    write_calibration(rig, root / "calibration.toml")
    joints = posed_joints()
    write_joints_csv(root / "joints3d.csv", np.arange(FRAMES), joints)
    blank = np.full((SIZE[1], SIZE[0], 3), 90, dtype=np.uint8)
    for cam in rig:
        (root / "images" / cam.name).mkdir(parents=True)
        (root / "pose" / f"{cam.name}_json").mkdir(parents=True)
        for t in range(FRAMES):
            cv2.imwrite(str(root / "images" / cam.name / f"{t:04d}.png"), blank)
            px, depth = cam.project(joints[t])
            assert np.all(depth > 0) and cam.in_image(px).all()
            people = np.concatenate([px, np.ones((N_JOINTS, 1))], axis=1)[None]
            write_openpose_json(root / "pose" / f"{cam.name}_json" / f"{cam.name}.{t:04d}.json",
                                people, keypoint_format="semvol26")
    return root


@pytest.fixture(scope="module")
def synth_labels(synth, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth_out")
    r = run("label", synth, "-o", out / "labels.zarr", "--beliefs", "--preview", out / "preview")
    assert r.exit_code == 0, r.output
    return out


def test_label_store_layout(synth, synth_labels):
    import zarr

    from semvol_cli.io.calibration import read_calibration

    g = zarr.open_group(str(synth_labels / "labels.zarr"), mode="r")
    block = g.attrs["semvol"]
    assert block["stage"] == "labels" and block["complete"]
    assert block["joint_names"] == list(JOINT_NAMES)
    assert block["detector"]["keypoint_format"] == "semvol26"
    assert block["image_sizes"] == [list(SIZE)] * 8
    labels = g["labels"]
    assert labels.shape == (FRAMES, 8, SIZE[1], SIZE[0]) and labels.dtype == np.uint8
    assert labels.chunks == (1, 1, SIZE[1], SIZE[0])
    assert tuple(labels.metadata.dimension_names) == ("t", "camera", "y", "x")
    lab = labels[:]
    assert set(np.unique(lab)) == set(range(N_JOINTS + 1))
    kp = g["keypoints"][:]
    assert kp.shape == (FRAMES, 8, N_JOINTS, 3) and kp.dtype == np.float32
    rig = read_calibration(synth / "calibration.toml")
    joints = posed_joints()
    for c, cam in enumerate(rig):
        np.testing.assert_allclose(kp[:, c, :, :2], cam.project(joints)[0], atol=1e-3)
    beliefs = g["beliefs"]
    assert beliefs.shape == (FRAMES, 8, N_JOINTS, 144, 256) and beliefs.dtype == np.float16
    assert block["belief_scale"] == pytest.approx(0.8)
    assert float(beliefs[0, 0].max()) == pytest.approx(1.0, abs=0.01)
    np.testing.assert_array_equal(g["frame_index"][:], np.arange(FRAMES))
    np.testing.assert_array_equal(g["people"][:], 1)
    previews = sorted((synth_labels / "preview").rglob("*.png"))
    assert len(previews) == FRAMES * 8 and previews[0].name == "000000.png"


@pytest.mark.parametrize("views", [None, ["--cams", "2"], ["--views", "cam_01,cam_05"]])
def test_triangulation_of_exact_projections_is_sub_millimetre(synth, synth_labels, tmp_path, views):
    from semvol_cli.io.joints_csv import read_joints_csv

    out = tmp_path / "joints.csv"
    r = run("triangulate", synth, "--labels", synth_labels / "labels.zarr", "-o", out, *(views or []))
    assert r.exit_code == 0, r.output
    frames, est = read_joints_csv(out)
    np.testing.assert_array_equal(frames, np.arange(FRAMES))
    _, truth = read_joints_csv(synth / "joints3d.csv")
    err = np.linalg.norm(est - truth, axis=-1)
    assert err.max() < 1e-3  # measured: 0.5 micrometre with 8, 4 or 2 views (the CSV rounds to 1)
    summary = json.loads((tmp_path / "joints.csv.json").read_text())
    assert summary["method"] == ("dlt" if views else "ransac")
    assert summary["overall"]["joint_frames"] == FRAMES * N_JOINTS
    assert summary["overall"]["median_px"] < 0.01
    assert set(summary["per_joint"]) == set(JOINT_NAMES)
    assert summary["per_joint"]["Hips"]["views_mean"] == (2 if views else 8)


class BeliefBackend:
    """A stand-in for a CNN backend: belief maps (half resolution) of the true projections."""

    name = "test-beliefs"
    needs_frames = True

    def __init__(self, rig):
        self.rig, self.seen = rig, []

    def prepare(self, *, cameras, sizes, frames):
        self.seen.append(("prepare", tuple(cameras), tuple(frames)))

    def detect(self, frame, *, camera, index, matte=None):
        from semvol_cli.detectors import Detection
        from semvol_cli.imaging.joint_maps import belief_maps

        assert frame.shape == (SIZE[1], SIZE[0], 3) and matte.shape == frame.shape[:2]
        px = self.rig[camera].project(posed_joints()[index])[0]
        kp = np.concatenate([px, np.full((N_JOINTS, 1), 0.9)], axis=1)
        return Detection(beliefs=belief_maps(kp, SIZE, sigma_px=3.0, scale=0.5), people=-1)

    def describe(self):
        return {"name": self.name}


def test_a_belief_map_backend_with_mattes(synth, tmp_path):
    from semvol_cli.detectors import DETECTORS, register_detector
    from semvol_cli.io.capture import load_capture
    from semvol_cli.io.stores import create_store, open_store
    from semvol_cli.pipeline.label import write_label_store

    mattes = tmp_path / "mattes.zarr"
    with load_capture(synth) as cap:
        names = list(cap.names)
        with create_store(mattes, stage="mattes", overwrite=False,
                          attrs={"cameras": names, "image_sizes": [list(SIZE)] * 8}) as g:
            m = np.zeros((FRAMES, 8, SIZE[1], SIZE[0]), dtype=np.uint8)
            m[..., : SIZE[0] // 2] = 255  # only the left half is foreground
            g.create_array("matte", data=m)
            g.create_array("frame_index", data=np.arange(FRAMES))
        backend = BeliefBackend(cap.rig)
        register_detector("test-beliefs", lambda: backend)
        try:
            write_label_store(cap, mattes, tmp_path / "labels.zarr", backend="test-beliefs",
                              beliefs=True)
        finally:
            DETECTORS.pop("test-beliefs")
        rig = cap.rig
    assert backend.seen == [("prepare", tuple(names), tuple(range(FRAMES)))]
    g = open_store(tmp_path / "labels.zarr", stage="labels")
    kp = g["keypoints"][:]
    for c, cam in enumerate(rig):
        # keypoints from the peaks of half-resolution maps: within a pixel
        assert np.abs(kp[:, c, :, :2] - cam.project(posed_joints())[0]).max() < 1.0
    # confidence = the peak's value, sampled up to half a map pixel off the true peak
    assert np.all((kp[..., 2] > 0.8) & (kp[..., 2] <= 0.9 + 1e-6))
    labels = g["labels"][:]
    assert labels[..., : SIZE[0] // 2].any() and not labels[..., SIZE[0] // 2:].any()
    assert g["beliefs"].shape == (FRAMES, 8, N_JOINTS, 144, 256)
    np.testing.assert_array_equal(g["people"][:], -1)


# ------------------------------------------------------------------------------ bad inputs
@pytest.fixture()
def synth_copy(synth, tmp_path) -> Path:
    dst = tmp_path / "capture"
    shutil.copytree(synth, dst)
    return dst


def test_missing_camera_detections(synth_copy, tmp_path):
    shutil.rmtree(synth_copy / "pose" / "cam_03_json")
    text = one_line_error(run("label", synth_copy, "-o", tmp_path / "l.zarr"))
    assert "cam_03" in text and "no detections" in text
    assert not (tmp_path / "l.zarr").exists()


def test_missing_frame(synth_copy, tmp_path):
    (synth_copy / "pose" / "cam_02_json" / "cam_02.0001.json").unlink()
    text = one_line_error(run("label", synth_copy, "-o", tmp_path / "l.zarr"))
    assert "cam_02" in text and "frame(s) 1" in text and "--frames" in text
    # the frames that exist label fine
    r = run("label", synth_copy, "-o", tmp_path / "l.zarr", "--frames", "2:3")
    assert r.exit_code == 0, r.output


def test_broken_json(synth_copy, tmp_path):
    (synth_copy / "pose" / "cam_02_json" / "cam_02.0000.json").write_text('{"people": [')
    text = one_line_error(run("label", synth_copy, "-o", tmp_path / "l.zarr"))
    assert "cam_02.0000.json" in text and "not valid JSON" in text


def test_bad_options(synth, synth_labels, tmp_path):
    assert "unknown detector" in one_line_error(
        run("label", synth, "-o", tmp_path / "l.zarr", "--detector", "nope"))
    assert "semvol26" in one_line_error(
        run("label", synth, "-o", tmp_path / "l.zarr", "--keypoint-format", "bogus"))
    text = one_line_error(run("label", synth, "-o", tmp_path / "l.zarr", "--keypoint-format", "body25"))
    assert "26 keypoints" in text and "--keypoint-format" in text
    assert "exists" in one_line_error(run("label", synth, "-o", synth_labels / "labels.zarr"))
    labels = synth_labels / "labels.zarr"
    assert "at least 2 views" in one_line_error(
        run("triangulate", synth, "--labels", labels, "-o", tmp_path / "j.csv", "--views", "cam_01"))
    assert "not both" in one_line_error(run("triangulate", synth, "--labels", labels, "-o",
                                            tmp_path / "j.csv", "--views", "cam_01,cam_02", "--cams", "2"))
    assert "does not exist" in one_line_error(
        run("triangulate", synth, "--labels", tmp_path / "none.zarr", "-o", tmp_path / "j.csv"))
    # a view the calibration does not have is refused before the labels are read
    assert "no camera named 'x'" in one_line_error(
        run("triangulate", synth, "--labels", labels, "-o", tmp_path / "j.csv", "--views", "cam_01,x"))


def test_a_belief_scale_out_of_range_or_beyond_memory_is_refused_before_work(synth, tmp_path, monkeypatch):
    from semvol_cli import resources
    from semvol_cli.errors import ConfigError
    from semvol_cli.pipeline.label import check_belief_memory
    from semvol_cli.resources import MemoryBudget

    for value in ("10", "1000", "0", "-0.5", "nan"):
        msg = one_line_error(run("label", synth, "-o", tmp_path / "l.zarr", "--beliefs", "--belief-scale", value))
        assert f"--belief-scale {value}: choose a scale > 0 and <= 1" in msg and not (tmp_path / "l.zarr").exists()
    # one frame of 8 cameras at 320x180, scale 1: 26 maps x 57600 px x (2 B x 8 + 4 B x 2) = 35.9 MB
    check_belief_memory(1.0, SIZE, 8, budget=MemoryBudget(limit=36_000_000, source="test"))
    small = MemoryBudget(limit=18_000_000, source="--max-memory 0.0168")
    with pytest.raises(ConfigError, match=r"--belief-scale 1: the belief maps of one frame of 8 camera\(s\) at "
                                          r"320x180 px needs about 0.03 GiB, more than the 0.02 GiB this run may take "
                                          r"\(--max-memory 0.0168\); choose --belief-scale 0.707 or less"):
        check_belief_memory(1.0, SIZE, 8, budget=small)
    check_belief_memory(0.707, SIZE, 8, budget=small)
    # the CLI, before any frame: --max-memory, and by default a share of the available memory
    msg = one_line_error(run("label", synth, "-o", tmp_path / "l.zarr", "--beliefs", "--belief-scale", "1",
                             "--max-memory", "0.0168"))
    assert "choose --belief-scale 0.708 or less or raise --max-memory" in msg and not (tmp_path / "l.zarr").exists()
    monkeypatch.setattr(resources, "available_memory_bytes", lambda: 30_000_000)  # 60 %: 18 MB
    msg = one_line_error(run("label", synth, "-o", tmp_path / "l.zarr", "--beliefs", "--belief-scale", "1"))
    assert "(60 % of the 0.0 GiB available; --max-memory GIB sets it); choose --belief-scale 0.707 or less" in msg


def test_detections_of_another_size(synth_copy, tmp_path):
    from semvol_cli.io.keypoints import read_frame_file, write_openpose_json

    path = synth_copy / "pose" / "cam_04_json" / "cam_04.0000.json"
    people, _ = read_frame_file(path)
    people[..., :2] *= 3  # as if detected on a 3x larger video
    write_openpose_json(path, people, keypoint_format="semvol26")
    text = one_line_error(run("label", synth_copy, "-o", tmp_path / "l.zarr"))
    assert "cam_04.0000.json" in text and "outside the 320x180 frames" in text


# ------------------------------------------------------------------------------ real data
def read_trc(path: Path) -> tuple[list[str], np.ndarray]:
    """Marker names and (frames, markers, 3) in the calibration's Z-up world (TRC is Y-up)."""
    lines = path.read_text().splitlines()
    names = [n for n in lines[3].split("\t")[2:] if n.strip()]
    rows = [ln.split("\t") for ln in lines[5:] if ln.strip()]
    data = np.array([[float(v) for v in r[2:2 + 3 * len(names)]] for r in rows])
    return names, data.reshape(len(rows), len(names), 3)[:, :, [2, 0, 1]]


#: our joints measured directly by BODY_25B, and Pose2Sim's marker of the same keypoint
SAME_KEYPOINT = {"LeftUpLeg": "LHip", "RightUpLeg": "RHip", "LeftLeg": "LKnee", "RightLeg": "RKnee",
                 "LeftFoot": "LAnkle", "RightFoot": "RAnkle", "LeftArm": "LShoulder",
                 "RightArm": "RShoulder", "LeftForeArm": "LElbow", "RightForeArm": "RElbow",
                 "LeftHand": "LWrist", "RightHand": "RWrist", "Head": "Neck", "HeadEnd": "Head"}


@pytest.fixture(scope="module")
def pose2sim(tmp_path_factory) -> Path:
    if not (SINGLE.is_dir() and POSE.is_dir() and TRC.is_file()):
        pytest.skip("shared Pose2Sim demo data not available")
    out = tmp_path_factory.mktemp("p2s_labels")
    r = run("label", SINGLE, "--keypoints", POSE, "--frames", "0:100:25", "-o", out / "labels.zarr",
            "--preview", out / "preview")
    assert r.exit_code == 0, r.output
    r = run("triangulate", SINGLE, "--labels", out / "labels.zarr", "-o", out / "joints.csv")
    assert r.exit_code == 0, r.output
    return out


@pytest.mark.slow
def test_pose2sim_labels(pose2sim):
    import zarr

    g = zarr.open_group(str(pose2sim / "labels.zarr"), mode="r")
    block = g.attrs["semvol"]
    assert block["detector"]["keypoint_format"] == "body25b"
    assert block["cameras"] == ["cam01", "cam02", "cam03", "cam04"]
    # cam01 and cam02 see a bystander in every frame: dropped, and said so
    assert block["people"]["cam01"]["dropped"] >= 4 and block["people"]["cam03"]["dropped"] == 0
    assert np.all(g["people"][:, :2] >= 2)
    np.testing.assert_array_equal(g["frame_index"][:], [0, 25, 50, 75])
    lab = g["labels"][1, 0, :1920, :1080]
    # the labels cover the body: a few percent of the portrait frame, every joint present
    assert 0.02 < np.mean(lab > 0) < 0.25
    assert len(set(np.unique(lab)) - {0}) == N_JOINTS
    assert len(list((pose2sim / "preview" / "cam01").glob("*.png"))) == 4


@pytest.mark.slow
def test_pose2sim_triangulation_agrees_with_pose2sim(pose2sim):
    from semvol_cli.io.joints_csv import read_joints_csv

    summary = json.loads((pose2sim / "joints.csv.json").read_text())
    # measured: median 5.3 px, 90th percentile 10.3 px over the views RANSAC keeps
    assert summary["overall"]["median_px"] < 8.0
    assert summary["overall"]["joint_frames"] >= 0.95 * 4 * N_JOINTS
    frames, joints = read_joints_csv(pose2sim / "joints.csv")
    names, trc = read_trc(TRC)
    gaps = np.concatenate([
        np.linalg.norm(joints[:, JOINT_NAMES.index(ours)] - trc[frames, names.index(theirs)], axis=1)
        for ours, theirs in SAME_KEYPOINT.items()])
    # measured on all 100 frames: median 2.4 cm, 90th percentile 5.8 cm (Pose2Sim picks its views
    # differently and uses its own /64 distortion; with its calibration a third agree to < 1 mm)
    assert np.nanmedian(gaps) < 0.04 and np.nanpercentile(gaps, 90) < 0.10
    assert np.isfinite(gaps).mean() > 0.95


def test_auto_detector_runs_cpm_without_detections(synth, tmp_path):
    """Without --detector, a capture with no detections beside it is labelled by the built-in cpm."""
    from semvol_cli.io.stores import open_store, semvol_attrs

    bare = tmp_path / "bare"
    shutil.copytree(synth, bare, ignore=shutil.ignore_patterns("pose", "keypoints"))
    r = run("label", bare, "-o", tmp_path / "l.zarr", "--frames", "0:2")
    assert r.exit_code == 0, r.output
    assert "cpm" in str(semvol_attrs(open_store(tmp_path / "l.zarr", stage="labels")))
