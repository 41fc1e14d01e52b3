"""Free body-part names onto HALPE-26 / semvol26 (semvol_cli.imaging.bodypart_names)."""

import pytest

from semvol_cli.errors import KeypointError
from semvol_cli.imaging.bodypart_names import map_bodyparts
from semvol_cli.imaging.joint_sets import JOINT_SETS

HALPE = JOINT_SETS["halpe26"].keypoints


@pytest.mark.parametrize("name, keypoint", [
    ("left_shoulder", "LShoulder"), ("LShoulder", "LShoulder"), ("shoulder_l", "LShoulder"),
    ("Shoulder.R", "RShoulder"), ("RightKnee", "RKnee"), ("r_ankle", "RAnkle"), ("nose", "Nose"),
    ("left_foot_index", "LBigToe"), ("right heel", "RHeel"), ("pelvis", "MidHip"), ("head_top", "HeadTop"),
    ("l_hand", "LWrist"), ("neck", "Neck"),
])
def test_names_map_by_what_they_name(name, keypoint):
    target, index, unmapped = map_bodyparts([name, "left_eye", "right_eye", "left_ear", "right_ear"])
    assert target == "halpe26" and HALPE[index[0]] == keypoint and not unmapped


def test_unknown_parts_are_left_out_and_too_few_refused():
    target, index, unmapped = map_bodyparts(["tail_base", "left_hip", "right_hip", "left_knee", "right_knee"])
    assert index[0] == -1 and unmapped == ["tail_base"]
    with pytest.raises(KeypointError, match="only 1"):
        map_bodyparts(["snout", "tail", "left_ear"])
    with pytest.raises(KeypointError, match="several body parts"):
        map_bodyparts(["left_wrist", "left_hand", "right_hip", "left_knee", "right_knee"])


def test_contract_joint_names_read_as_semvol26():
    target, index, _ = map_bodyparts(["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "tail"])
    assert target == "semvol26" and list(index) == [0, 6, 7, 8, -1]
