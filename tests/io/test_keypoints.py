"""Keypoint files (OpenPose, MMPose/RTMPose, COCO) and detection folders."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import KeypointError, SemvolError
from semvol_cli.io.detections import open_detections
from semvol_cli.io.keypoints import (
    detect_json_style,
    list_openpose_frames,
    read_frame_file,
    read_instances_json,
    read_openpose_json,
    read_take_file,
    write_openpose_json,
)

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
BALANCING = (SHARED / "pose2sim-demo/S00_Demo_Session/S00_P00_SingleParticipant/"
             "S00_P00_T01_BalancingTrial/pose")


def person(values):
    return {"person_id": [-1], "pose_keypoints_2d": values, "face_keypoints_2d": [],
            "hand_left_keypoints_2d": [1.0, 2.0, 0.5]}


def write(path: Path, people) -> Path:
    path.write_text(json.dumps({"version": 1.3, "people": people}))
    return path


def test_reads_people_and_missing_points(tmp_path):
    path = write(tmp_path / "f.json", [person([10.0, 20.0, 0.9, 0, 0, 0, 30.5, 40.5, 0.2]),
                                       person([]),
                                       person([1.0, 2.0, 0.5, 3.0, 4.0, 0.6, 5.0, 6.0, 0.7])])
    kp = read_openpose_json(path)
    assert kp.shape == (3, 3, 3)
    np.testing.assert_array_equal(kp[0, 0], [10.0, 20.0, 0.9])
    np.testing.assert_array_equal(kp[0, 2], [30.5, 40.5, 0.2])
    assert np.all(np.isnan(kp[0, 1, :2])) and kp[0, 1, 2] == 0.0
    assert np.all(np.isnan(kp[1, :, :2])) and np.all(kp[1, :, 2] == 0.0)
    np.testing.assert_array_equal(kp[2, :, 2], [0.5, 0.6, 0.7])
    hands = read_openpose_json(path, key="hand_left_keypoints_2d")
    assert hands.shape == (3, 1, 3)


def test_no_people(tmp_path):
    path = write(tmp_path / "e.json", [])
    assert read_openpose_json(path).shape == (0, 0, 3)
    assert read_openpose_json(path, keypoints=25).shape == (0, 25, 3)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('{"version": 1.3, "people": [', "not valid JSON"),
        ('{"version": 1.3}', "no 'people' list"),
        ("[1, 2]", "no 'people' list"),
        ('{"people": [{"pose_keypoints_2d": [1, 2]}]}', "2 values"),
        ('{"people": [{"pose_keypoints_2d": [1, 2, "a"]}]}', "non-numbers"),
        ('{"people": [{"pose_keypoints_2d": [1, 2, 3]}, '
         '{"pose_keypoints_2d": [1, 2, 3, 4, 5, 6]}]}', "mixes skeletons"),
        ('{"people": [{"pose_keypoints_2d": 5}]}', "no 'pose_keypoints_2d' list"),
    ],
)
def test_bad_files(tmp_path, text, needle):
    path = tmp_path / "broken.json"
    path.write_text(text)
    with pytest.raises(KeypointError) as info:
        read_openpose_json(path)
    assert isinstance(info.value, SemvolError) and isinstance(info.value, ValueError)
    msg = str(info.value)
    assert "broken.json" in msg and needle in msg and "\n" not in msg


def test_expected_keypoint_count(tmp_path):
    path = write(tmp_path / "f.json", [person([1.0, 2.0, 0.5] * 3)])
    with pytest.raises(KeypointError, match="3 x 25"):
        read_openpose_json(path, keypoints=25)


def test_list_frames_in_numeric_order(tmp_path):
    for name in ("cam01.0010.json", "cam01.0002.json", "cam01.0001.json", "notes.txt"):
        (tmp_path / name).write_text("{}")
    assert [p.name for p in list_openpose_frames(tmp_path)] == [
        "cam01.0001.json", "cam01.0002.json", "cam01.0010.json"]
    (tmp_path / "x_000000000002_keypoints.json").write_text("{}")
    with pytest.raises(KeypointError, match="both frame 2"):
        list_openpose_frames(tmp_path)
    with pytest.raises(KeypointError, match="no such"):
        list_openpose_frames(tmp_path / "missing")


@pytest.mark.skipif(not BALANCING.is_dir(), reason="shared Pose2Sim demo data not available")
def test_real_openpose_files():
    frames = list_openpose_frames(BALANCING / "cam01_json")
    assert len(frames) == 100 and frames[0].name == "cam01.0000.json"
    kp = read_openpose_json(frames[0])
    assert kp.shape[1:] == (25, 3) and kp.shape[0] >= 1
    seen = kp[..., 2] > 0
    assert np.all(np.isfinite(kp[seen][:, :2])) and np.all(np.isnan(kp[~seen][:, :2]))
    assert np.all((kp[seen][:, 0] >= 0) & (kp[seen][:, 0] < 1088))


# ============================================================================ MMPose / COCO
def coco17(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.uniform(0, 600, (17, 2)), rng.uniform(0.1, 1, (17, 1))], axis=1)


def test_mmpose_instances_in_every_layout(tmp_path):
    a, b = coco17(0), coco17(1)
    nested = [{"keypoints": a[:, :2].tolist(), "keypoint_scores": a[:, 2].tolist(),
               "bbox": [[1.0, 2.0, 300.0, 400.0]], "bbox_score": 0.9},
              {"keypoints": b.tolist(), "bbox": [0, 0, 10, 10], "score": 0.5}]
    layouts = {"list": nested, "instances": {"instances": nested},
               "predictions": {"predictions": [nested]}}
    for name, doc in layouts.items():
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(doc))
        kp = read_instances_json(path, keypoints=17)
        assert kp.shape == (2, 17, 3), name
        np.testing.assert_allclose(kp[0], a)
        np.testing.assert_allclose(kp[1], b)
        people, declared = read_frame_file(path)
        assert people.shape == (2, 17, 3) and declared is None
    flat = tmp_path / "flat.json"
    flat.write_text(json.dumps([{"keypoints": a.ravel().tolist()}]))
    np.testing.assert_allclose(read_instances_json(flat)[0], a)
    # (K, 2) without scores: confidence 1; zero scores: missing
    c = a.copy()
    c[3, 2] = 0.0
    two = tmp_path / "two.json"
    two.write_text(json.dumps([{"keypoints": a[:, :2].tolist()},
                               {"keypoints": c[:, :2].tolist(), "keypoint_scores": c[:, 2].tolist()}]))
    kp = read_instances_json(two)
    assert np.all(kp[0, :, 2] == 1.0)
    assert np.isnan(kp[1, 3, :2]).all() and kp[1, 3, 2] == 0
    empty = tmp_path / "empty.json"
    empty.write_text("[]")
    assert read_instances_json(empty, keypoints=17).shape == (0, 17, 3)


def test_whole_take_files(tmp_path):
    a, b = coco17(2), coco17(3)
    inst = lambda k: {"keypoints": k[:, :2].tolist(), "keypoint_scores": k[:, 2].tolist()}  # noqa: E731
    video = tmp_path / "results_cam01.json"
    video.write_text(json.dumps({"meta_info": {"dataset_name": "coco"}, "instance_info": [
        {"frame_id": 1, "instances": [inst(a)]}, {"frame_id": 2, "instances": [inst(a), inst(b)]},
        {"frame_id": 3, "instances": []}]}))
    take = read_take_file(video, keypoints=17)
    assert sorted(take) == [0, 1, 2]  # MMPose counts frames from 1
    assert take[1].shape == (2, 17, 3) and take[2].shape == (0, 17, 3)
    np.testing.assert_allclose(take[0][0], a)
    results = tmp_path / "cam02.json"
    results.write_text(json.dumps([
        {"image_id": 0, "category_id": 1, "keypoints": a.ravel().tolist(), "score": 0.9},
        {"image_id": 5, "category_id": 1, "keypoints": b.ravel().tolist(), "score": 0.8},
        {"image_id": 5, "category_id": 2, "keypoints": a.ravel().tolist(), "score": 0.8}]))
    take = read_take_file(results)
    assert sorted(take) == [0, 5] and take[5].shape == (1, 17, 3)
    np.testing.assert_allclose(take[5][0], b)
    ann = tmp_path / "cam03.json"
    flags = a.copy()
    flags[:, 2] = 2
    flags[4, 2] = 0
    ann.write_text(json.dumps({"images": [{"id": 11, "file_name": "cam03/frame_0007.png"}],
                               "annotations": [{"image_id": 11, "category_id": 1,
                                                "keypoints": flags.ravel().tolist()}]}))
    take = read_take_file(ann)
    assert list(take) == [7]
    assert take[7][0, 0, 2] == 1.0 and take[7][0, 4, 2] == 0.0
    assert detect_json_style({"people": []}) == "openpose"
    assert detect_json_style([]) == "mmpose"
    assert detect_json_style({"x": 1}) == "unknown"


@pytest.mark.parametrize(
    ("reader", "text", "needle"),
    [
        ("instances", "[{", "not valid JSON"),
        ("instances", '[{"bbox": [1, 2, 3, 4]}]', "without 'keypoints'"),
        ("instances", '[{"keypoints": [[1, 2], [3, "a"]]}]', "must be numbers"),
        ("instances", '[{"keypoints": [1, 2, 3, 4]}]', "not a multiple of 3"),
        ("instances", '[{"keypoints": [[1, 2]], "keypoint_scores": [0.1, 0.2]}]', "2 keypoint_scores"),
        ("instances", '{"meta": 1}', "neither an OpenPose"),
        ("frame", '{"instance_info": []}', "holds a whole take"),
        ("frame", '{"a": 1}', "neither OpenPose"),
        ("take", '{"people": []}', "not a whole-take"),
        ("take", '[{"image_id": "x", "keypoints": [1, 2, 1]}]', "not a frame index"),
        ("take", '{"instance_info": [{"frame_id": 1}]}', "integer 'frame_id'"),
    ],
)
def test_broken_mmpose_and_coco_files(tmp_path, reader, text, needle):
    path = tmp_path / "broken.json"
    path.write_text(text)
    read = {"instances": read_instances_json, "frame": read_frame_file, "take": read_take_file}[reader]
    with pytest.raises(KeypointError) as info:
        read(path)
    msg = str(info.value)
    assert "broken.json" in msg and needle in msg and "\n" not in msg


def test_openpose_writer_round_trip(tmp_path):
    people = np.random.default_rng(4).uniform(1, 100, (2, 26, 3))
    people[..., 2] = 0.7
    people[0, 3] = (np.nan, np.nan, 0.0)
    path = tmp_path / "cam.0003.json"
    write_openpose_json(path, people, keypoint_format="semvol26")
    back, declared = read_frame_file(path)
    assert declared == "semvol26"
    np.testing.assert_allclose(back, people, equal_nan=True)


# ============================================================================ detection folders
def test_detection_folder_layouts(tmp_path):
    pose = tmp_path / "pose"
    (pose / "cam01_json").mkdir(parents=True)
    for f in range(3):
        write(pose / "cam01_json" / f"cam01.{f:04d}.json", [person([1.0, 2.0, 0.5] * 25)])
    (pose / "results_cam_02.json").write_text(json.dumps({"instance_info": [
        {"frame_id": i + 1, "instances": [{"keypoints": coco17(i).tolist()}]} for i in range(3)]}))
    (pose / "notes.txt").write_text("ignored")
    dets = open_detections(pose, ["cam01", "cam02"])
    assert dets["cam01"].frames == {0, 1, 2} and dets["cam02"].frames == {0, 1, 2}
    assert dets["cam01"].read(2)[0].shape == (1, 25, 3)
    assert dets["cam02"].read(0)[0].shape == (1, 17, 3)
    dets["cam01"].check_covers(range(3))
    with pytest.raises(KeypointError, match=r"frame\(s\) 3, 4"):
        dets["cam01"].check_covers(range(5))
    with pytest.raises(KeypointError, match="no detections for frame 7"):
        dets["cam01"].read(7)
    # a Pose2Sim trial folder: its pose/ subfolder is searched
    assert set(open_detections(tmp_path, ["cam01", "cam02"])) == {"cam01", "cam02"}
    with pytest.raises(KeypointError, match=r"camera\(s\) cam03"):
        open_detections(pose, ["cam01", "cam03"])
    with pytest.raises(KeypointError, match="no such detections folder"):
        open_detections(tmp_path / "nowhere", ["cam01"])
    (pose / "cam01").mkdir()
    (pose / "cam01" / "0000.json").write_text("[]")
    assert open_detections(pose, ["cam01"])["cam01"].source.name == "cam01"  # exact name first


@pytest.mark.skipif(not BALANCING.is_dir(), reason="shared Pose2Sim demo data not available")
def test_real_body25b_detections():
    from semvol_cli.imaging.joint_sets import guess_joint_set, to_joints26

    dets = open_detections(BALANCING, ["cam01", "cam02", "cam03", "cam04"])
    samples = []
    for cam, det in dets.items():
        assert det.frames == frozenset(range(100)), cam
        assert det.source.name == f"{cam}_json"
        samples += [det.read(f)[0] for f in (0, 50, 99)]
    assert guess_joint_set(samples) == "body25b"
    people = to_joints26(samples[0], "body25b")
    assert people.shape[1:] == (26, 3)
    assert np.count_nonzero(people[0, :, 2] > 0) == 26  # BODY_25B gives every joint
