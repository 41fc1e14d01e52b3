"""``benchmarks/pose2sim_agreement.py``: its metrics on synthetic cameras, and its run on 3 frames of the
real Pose2Sim demo (skipped where ``../shared/pose2sim-demo`` is absent; about 40 s on the 2-core machine at a
load of 4, most of it decoding the HD videos and inpainting the clean plates' pixels the performer always covers)."""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from semvol_cli.geometry.rig import Rig
from semvol_cli.joints import JOINT_NAMES
from semvol_cli.testing import camera_ring

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT.parent / "shared" / "pose2sim-demo"
CAPTURE = DEMO / "Demo_SinglePerson"
POSE = DEMO / "S00_Demo_Session" / "S00_P00_SingleParticipant" / "S00_P00_T01_BalancingTrial" / "pose"
FRAMES = range(0, 100, 40)
MEASURED = ["Head", "HeadEnd", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot",
            "LeftArm", "LeftForeArm", "LeftHand", "RightArm", "RightForeArm", "RightHand"]

_skip = pytest.mark.skipif(not (CAPTURE.is_dir() and POSE.is_dir()), reason="shared Pose2Sim demo not available")


def needs_demo(test):
    """Skipped without ``../shared/pose2sim-demo``; marked slow (the module's demo run takes about 40 s)."""
    return pytest.mark.slow(_skip(test))


@pytest.fixture(scope="module")
def script(pose2sim_script) -> ModuleType:
    """The script imported as a module (it is not part of the package; conftest.py)."""
    return pose2sim_script


def test_measured_joints_of_body25b(script):
    idx = script.measured_joints("body25b")
    assert sorted(JOINT_NAMES[j] for j in idx) == sorted(MEASURED)
    # COCO-17 has no feet and no head top: fewer joints are measured
    assert {JOINT_NAMES[j] for j in script.measured_joints("coco17")} == set(MEASURED) - {"HeadEnd", "Head"}


def test_reprojection_stats_are_zero_on_exact_projections_and_the_pixel_offset_otherwise(script):
    rng = np.random.default_rng(0)
    rig = Rig(cameras=tuple(camera_ring(3)))
    names = list(rig.names)
    pts = rng.uniform([-0.4, -0.4, 0.2], [0.4, 0.4, 1.6], size=(4, 26, 3))
    kp = np.zeros((4, 3, 26, 3))
    for c, cam in enumerate(rig):
        kp[:, c, :, :2] = cam.project(pts)[0]
    kp[..., 2] = 0.9
    kp[0, 1, 5, 2] = 0.3  # at the threshold: not scored
    exact = script.reprojection_stats(rig, names, pts, kp, joints=[4, 5, 6])
    assert exact["all"]["n"] == 4 * 3 * 3 - 1
    assert exact["all"]["median_px"] == 0.0 and exact[names[1]]["n"] == 11
    shifted = kp.copy()
    shifted[:, 2, :, 0] += 3.0
    shifted[:, 2, :, 1] += 4.0
    stats = script.reprojection_stats(rig, names, pts, shifted, joints=range(26))
    assert stats[names[2]]["median_px"] == pytest.approx(5.0, abs=0.01)
    assert stats[names[0]]["p90_px"] == 0.0
    assert stats[names[2]]["within"] == 1.0 and exact["all"]["within"] == 1.0
    shifted[:, 0, :, 0] += 15.5  # beyond the 15 px of the share
    stats = script.reprojection_stats(rig, names, pts, shifted, joints=range(26))
    assert stats[names[0]]["within"] == 0.0 and stats["all"]["within"] == pytest.approx(2 / 3, abs=0.01)
    missing = pts.copy()
    missing[1] = np.nan  # a frame without our joints is not counted
    assert script.reprojection_stats(rig, names, missing, kp, joints=range(26))["all"]["n"] == 3 * 3 * 26 - 1


def test_agreement_of_an_offset_and_a_rotated_pose(script):
    rng = np.random.default_rng(1)
    ref = rng.uniform(-0.5, 0.5, size=(5, 26, 3))
    a = script.agreement_mm(ref + [0.1, 0.0, 0.0], ref, joints=[0, 1, 2, 3])
    assert a["mpjpe_mm"] == pytest.approx(100.0) and a["median_mm"] == pytest.approx(100.0)
    assert a["offset_mm"] == pytest.approx([100.0, 0.0, 0.0])
    assert a["pa_mpjpe_mm"] == pytest.approx(0.0, abs=1e-6)
    assert a["frames"] == 5 and a["pairs"] == 20
    c, s = np.cos(0.3), np.sin(0.3)
    rot = ref @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T
    rot[2, 0] = np.nan  # one missing joint
    b = script.agreement_mm(rot, ref, joints=range(26))
    assert b["mpjpe_mm"] > 50 and b["pa_mpjpe_mm"] == pytest.approx(0.0, abs=1e-6)
    assert b["pairs"] == 5 * 26 - 1 and b["per_joint_mm"]["Hips"] > 0


# ---------------------------------------------------------------------------------- the real demo
@pytest.fixture(scope="module")
def demo_run(script, tmp_path_factory):
    from semvol_cli.io.capture import load_capture
    from semvol_cli.pipeline.infer import build_capture_pvh, load_trained

    out = tmp_path_factory.mktemp("p2s_agreement")
    loaded = load_trained(None, device="cpu")
    with load_capture(CAPTURE, frames=FRAMES) as cap:
        results = script.run(cap, out, loaded=loaded, starts=["cam01"], keypoints_dir=POSE)
        again = script.run(cap, out, loaded=loaded, starts=["cam01"], keypoints_dir=POSE)
        # what `semvol infer CAPTURE --cams 2` builds (mattes of the 2 views only), same capture: same plates
        direct = build_capture_pvh(cap, ["cam01", "cam02"], out / "direct", loaded=loaded)
    return out, results, again, direct


@needs_demo
def test_report_files(demo_run):
    out, results, again, _ = demo_run
    import cv2

    assert json.loads((out / "results.json").read_text()) == json.loads(json.dumps(again))  # the last run's
    text = (out / "results.md").read_text()
    assert "cam01+cam02" in text and "triangulation, 4 views" in text
    for name in ("cam01", "cam02", "cam03", "cam04", "montage"):
        img = cv2.imread(str(out / f"overlay_{name}.png"))
        assert img is not None and img.shape[0] > 300
    assert results["frames"] == list(FRAMES)
    assert sorted(results["measured_joints"]) == sorted(MEASURED)
    assert set(results["view_sets"]) == {"cam01+cam02", "cam01+cam02+cam03+cam04"}


@needs_demo
def test_the_triangulation_reprojects_better_than_the_model(demo_run):
    _, results, _, _ = demo_run
    floor = results["triangulation"]["reprojection"]["all"]
    assert floor["n"] > 3 * 4 * 10  # confident detections of the measured joints
    assert floor["median_px"] < 20.0
    for name, s in results["view_sets"].items():
        ours = s["reprojection"]["all"]
        assert s["present"] == len(FRAMES), name
        assert ours["n"] >= floor["n"], name  # every frame has all our joints
        assert ours["median_px"] > floor["median_px"], name
        a = s["agreement"]
        assert a["frames"] == len(FRAMES) and 0 < a["pa_mpjpe_mm"] <= a["mpjpe_mm"] * 1.01


@needs_demo
def test_a_rerun_comes_from_the_cache(demo_run):
    _, results, again, _ = demo_run
    assert set(results["seconds"]) > {"labels", "mattes", "triangulation", "total"}
    assert set(again["seconds"]) == {"total"}
    assert again["view_sets"] == results["view_sets"]


@needs_demo
def test_shared_mattes_give_the_pvh_that_infer_builds(demo_run):
    import zarr

    out, _, _, direct = demo_run
    made = sorted((out / "cache" / "frames_0-100-40").glob("pvh_*cam01-cam02.zarr"))
    assert len(made) == 1, made  # named by the model's semantic form and labeller, if any
    ours = zarr.open_group(str(made[0]), mode="r")
    theirs = zarr.open_group(str(direct), mode="r")
    np.testing.assert_array_equal(ours["frame_index"][:], theirs["frame_index"][:])
    np.testing.assert_allclose(ours["origin"][:], theirs["origin"][:], atol=1e-9)
    np.testing.assert_allclose(ours["pvh"][:], theirs["pvh"][:], atol=1e-6)
