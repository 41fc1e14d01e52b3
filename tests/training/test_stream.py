"""Streamed samples: deterministic, shaped, and consistent with the truth they were made from."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import ConfigError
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
    with pytest.raises(ConfigError, match="no test clip"):
        SampleMaker(_config(split="test"), library)
