"""Streamed samples: deterministic, shaped, and consistent with the truth they were made from."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import ConfigError, MotionError
from semvol_cli.training.detector_noise import DetectorNoise
from semvol_cli.training.matte_noise import MatteNoise
from semvol_cli.training.motion_library import BONE_MIRROR, MotionLibrary, held_out_subject
from semvol_cli.training.stream import SampleMaker, StreamConfig

MOTION = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "motion"


@pytest.fixture(scope="module")
def library() -> MotionLibrary:
    return MotionLibrary([MOTION])


def _config(**kw) -> StreamConfig:
    return StreamConfig(**{"grid": 16, "window": 3} | kw)


def test_a_sample_is_a_function_of_seed_and_index(library):
    maker = SampleMaker(_config(), library, seed=5)
    a, b = maker.sample(3), maker.sample(3)
    for f in ("inputs", "target", "joints", "offsets"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert a.info == b.info
    c = SampleMaker(_config(), library, seed=6).sample(3)
    assert not np.array_equal(a.joints, c.joints)
    assert not np.array_equal(a.inputs, maker.sample(4).inputs)


def test_shapes_and_the_truth_inside_the_hull(library):
    maker = SampleMaker(_config(matte=MatteNoise.clean(), detector=DetectorNoise.clean(), cams=(4,),
                                bystander=0.0), library, seed=1)
    for i in range(3):
        s = maker.sample(i)
        assert s.inputs.shape == (3, 11, 16, 16, 16) and s.target.shape == (3, 1, 16, 16, 16)
        assert s.joints.shape == (3, 26, 3) and s.offsets.shape == (3, 3)
        occ, true = s.inputs[:, 0], s.target[:, 0]
        assert true.sum() > 30
        # clean mattes: the visual hull holds (almost) all of the body, and every joint is in the cube
        assert (occ[true > 0.5] > 0.5).mean() > 0.9
        assert np.abs(s.joints).max() < 1.0
        np.testing.assert_allclose(s.offsets[-1], 0.0)
        # the joints' world positions and the normalised ones agree through each frame's grid
        half = 2.2 / 2
        centre = s.origins + 2.2 / 16 * 15 / 2
        np.testing.assert_allclose(s.joints * half + centre[:, None], s.joints_world, atol=1e-5)
        # the semantic channels live where the occupancy does
        assert (s.inputs[:, 1:].sum(axis=1)[occ < 1e-6] == 0).all()


def test_mirroring_swaps_the_sides_of_the_rig_bones():
    from semvol_cli.synth.body import BONE_NAMES

    assert BONE_NAMES[BONE_MIRROR[BONE_NAMES.index("LeftArm")]] == "RightArm"
    assert BONE_NAMES[BONE_MIRROR[BONE_NAMES.index("LHipJoint")]] == "RHipJoint"
    assert BONE_MIRROR[BONE_NAMES.index("Spine")] == BONE_NAMES.index("Spine")
    assert (BONE_MIRROR[BONE_MIRROR] == np.arange(len(BONE_NAMES))).all()


def test_the_split_holds_out_whole_performers():
    assert held_out_subject("61") and held_out_subject("135") and not held_out_subject("2")


def test_bad_config_refused(library):
    with pytest.raises(ConfigError, match="window"):
        StreamConfig(window=0)
    with pytest.raises(MotionError, match="no test clip"):
        SampleMaker(_config(split="test"), library)


def test_leg_swap_index_swaps_each_leg_from_its_start_down():
    from semvol_cli.joints import JOINT_NAMES
    from semvol_cli.training.stream import leg_swap_index

    idx = leg_swap_index("Leg")
    named = {JOINT_NAMES[i]: JOINT_NAMES[j] for i, j in enumerate(idx) if i != j}
    assert named == {f"{a}{p}": f"{b}{p}" for a, b in (("Left", "Right"), ("Right", "Left"))
                     for p in ("Leg", "Foot", "ToeBase", "ToeEnd")}
    assert (leg_swap_index("UpLeg")[leg_swap_index("UpLeg")] == np.arange(26)).all()
    with pytest.raises(ConfigError, match="start='Arm'"):
        leg_swap_index("Arm")
    with pytest.raises(ConfigError, match="leg_swap"):
        StreamConfig(leg_swap=1.5)


@pytest.mark.parametrize("swap", [0.0, 1.0])
def test_swapped_legs_put_each_foot_channel_on_the_other_foot(library, swap):
    """With ``leg_swap`` the labels of every view agree on the wrong leg; the target joints stay true."""
    cfg = _config(grid=32, window=2, matte=MatteNoise.clean(), detector=DetectorNoise.clean(), cams=(4,),
                  bystander=0.0, leg_swap=swap)
    maker = SampleMaker(cfg, library, seed=2)
    left_ch, right_ch = cfg.channels.index("part:left_shin_foot"), cfg.channels.index("part:right_shin_foot")
    votes = []
    for i in range(4):
        s = maker.sample(i)
        assert (s.info["legs_swapped_from"] is not None) == bool(swap)
        g = cfg.grid
        axis = (np.arange(g) + 0.5) / g * 2 - 1  # normalised voxel centres
        zz, yy, xx = np.meshgrid(axis, axis, axis, indexing="ij")
        for t in range(cfg.window):
            w = s.inputs[t, left_ch]
            centroid = np.array([(w * xx).sum(), (w * yy).sum(), (w * zz).sum()]) / w.sum()
            d_left = np.linalg.norm(centroid - s.joints[t, 8])  # LeftFoot (true)
            d_right = np.linalg.norm(centroid - s.joints[t, 13])  # RightFoot (true)
            if abs(d_left - d_right) > 0.03:
                votes.append(d_right < d_left)
        assert s.inputs[:, right_ch].sum() > 0
    assert len(votes) >= 4
    assert np.mean(votes) == (1.0 if swap else 0.0)


def test_leg_swap_from_weights_choose_where_the_swap_starts(library):
    cfg = _config(grid=16, window=1, cams=(2,), bystander=0.0, leg_swap=1.0, leg_swap_from=(0.0, 1.0, 0.0))
    maker = SampleMaker(cfg, library, seed=3)
    assert {maker.sample(i).info["legs_swapped_from"] for i in range(3)} == {"Leg"}
    with pytest.raises(ConfigError, match="leg_swap_from"):
        StreamConfig(leg_swap_from=(0.0, 0.0, 0.0))


def test_from_dict_gives_back_the_recorded_config_and_overrides_parts():
    import json

    cfg = StreamConfig(cams=(2, 2, 4), leg_swap=0.2, leg_swap_from=(0.0, 0.5, 0.5))
    back = StreamConfig.from_dict(json.loads(json.dumps(cfg.describe())))
    assert back == cfg and back.describe() == cfg.describe()
    part = StreamConfig.from_dict({"cams": [2, 3], "rig": {"cameras": [2, 6]}, "detector": {"swap_view": 0.1}},
                                  base=cfg)
    assert part.cams == (2, 3) and part.rig.cameras == (2, 6) and part.rig.radius_m == cfg.rig.radius_m
    assert part.detector.swap_view == 0.1 and part.leg_swap == 0.2
    with pytest.raises(ConfigError, match="unknown field.*camz"):
        StreamConfig.from_dict({"camz": [2]})
    with pytest.raises(ConfigError, match="rig fields"):
        StreamConfig.from_dict({"rig": {"lens": 1}})


def test_a_mocap_folder_without_a_readable_clip_is_a_motion_error(tmp_path):
    (tmp_path / "broken.bvh").write_text("HIERARCHY\nnot a skeleton\n", encoding="utf-8")
    with pytest.raises(MotionError, match="no readable BVH clip found"):
        MotionLibrary([tmp_path])
    with pytest.raises(ConfigError, match="not a folder of BVH files"):  # the option is wrong, not a clip
        MotionLibrary([tmp_path / "absent"])
