"""``pipeline.triangulate_request``: ``TriangulationOptions`` checked when made, and ``run_triangulation``
applying them to detection files of a known body (the command's flags: ``tests/cli/test_triangulate_cli.py``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from semvol_cli.errors import ConfigError, ParameterError, word_options
from semvol_cli.io.calibration import write_calibration
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.keypoints import write_openpose_json
from semvol_cli.joints import N_JOINTS
from semvol_cli.pipeline.joint_cleanup import CleanupConfig
from semvol_cli.pipeline.triangulate_request import TriangulationOptions, run_triangulation
from semvol_cli.synth.body import BodyModel
from semvol_cli.synth.rigs import ring_rig


def test_defaults_and_frozen():
    opt = TriangulationOptions()
    assert (opt.min_conf, opt.threshold_px, opt.keypoint_format, opt.markers) == (0.3, 15.0, "auto", "semvol26")
    assert opt.people is None and opt.subject is None and not opt.resolve_sides
    assert opt.cleanup(25.0) == CleanupConfig(fps=25.0) and opt.cleanup(None) == CleanupConfig()
    with pytest.raises(AttributeError):
        opt.min_conf = 0.5
    with pytest.raises(TypeError):
        TriangulationOptions("auto")  # keyword-only


@pytest.mark.parametrize(("kwargs", "message", "flag"), [
    ({"min_conf": math.nan}, "min_conf=nan: give a confidence in [0, 1]", "--min-conf nan"),
    ({"min_conf": 1.5}, "min_conf=1.5: give a confidence in [0, 1]", "--min-conf 1.5"),
    ({"threshold_px": 0.0}, "threshold_px=0.0: give a reprojection error in pixels > 0", "--threshold-px 0.0"),
    ({"threshold_px": -5.0}, "threshold_px=-5.0: give", "--threshold-px -5.0"),
    ({"cleanup": CleanupConfig()}, "cleanup=CleanupConfig(", None),
])
def test_bad_options_name_the_parameter_and_the_cli_words_the_flag(kwargs, message, flag):
    with pytest.raises(ParameterError) as info:
        TriangulationOptions(**kwargs)
    text = str(info.value)
    assert text.startswith(message) and "--" not in text and info.value.parameter == next(iter(kwargs))
    if flag is not None:
        assert word_options(text).startswith(flag)


@pytest.fixture(scope="module")
def detections(tmp_path_factory):
    """OpenPose JSON of a still body seen exactly (no noise) by 3 cameras over 4 frames, and the calibration."""
    root = tmp_path_factory.mktemp("tri_request")
    rig = ring_rig(3, radius=3.5, size=(640, 480))
    write_calibration(rig, root / "calibration.toml")
    truth = BodyModel.default().rest_joints26
    for cam in rig:
        uv, _ = cam.project(truth)
        kp = np.concatenate([uv, np.full((N_JOINTS, 1), 0.9)], -1)
        for f in range(4):
            write_openpose_json(root / "pose" / cam.name / f"{cam.name}.{f:04d}.json", kp[None],
                                keypoint_format="semvol26")
    return root, truth


def test_the_options_pick_the_views_and_frames_and_the_joints_are_the_body(detections, tmp_path):
    root, truth = detections
    out = tmp_path / "j.csv"
    options = TriangulationOptions(views="cam_01,cam_03", frames="1:3", min_conf=0.5)
    (result,) = run_triangulation(capture=None, output=out, keypoints=root / "pose",
                                  calibration=root / "calibration.toml", options=options)
    frames, joints = read_joints_csv(out)
    np.testing.assert_array_equal(frames, [1, 2])
    np.testing.assert_allclose(joints, np.broadcast_to(truth, joints.shape), atol=1e-4)
    assert result.path == out and list(result.summary["views"]) == ["cam_01", "cam_03"]
    assert result.summary["min_conf"] == 0.5
    with pytest.raises(ConfigError, match="give the 2D joints"):
        run_triangulation(capture=None, output=tmp_path / "k.csv", calibration=root / "calibration.toml")
    assert not (tmp_path / "k.csv").exists()
