"""``examples/own_capture_pose2sim.sh``: the real-capture walkthrough runs end to end on the Pose2Sim
demo (skipped without ``../shared``), and its joints agree with the 4-view triangulation it writes."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.joints import JOINT_NAMES

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT.parent / "shared" / "pose2sim-demo"
SCRIPT = ROOT / "examples" / "own_capture_pose2sim.sh"
#: the 14 joints BODY_25B measures directly (docs/results_real.md); the others are derived
MEASURED = ("Head", "HeadEnd", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot",
            "LeftArm", "LeftForeArm", "LeftHand", "RightArm", "RightForeArm", "RightHand")


@pytest.mark.slow
@pytest.mark.skipif(not (DEMO / "Demo_SinglePerson").is_dir() or shutil.which("bash") is None,
                    reason="needs ../shared/pose2sim-demo and bash")
def test_the_walkthrough_runs_on_the_real_demo_and_agrees_with_the_triangulation(tmp_path):
    out = tmp_path / "out"
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    r = subprocess.run(["bash", str(SCRIPT), str(DEMO), str(out), "0:6"], capture_output=True, text=True, env=env,
                       timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    for name in ("openpose.zarr", "triangulated_4views.csv", "triangulated_4views_filtered.trc", "result.zarr",
                 "joints.trc", "joints.csv"):
        assert (out / name).exists(), name
    assert len(list((out / "meshes").glob("*.obj"))) == 6
    frames, ours = read_joints_csv(out / "joints.csv")
    tri_frames, tri = read_joints_csv(out / "triangulated_4views.csv")
    assert list(frames) == list(range(6)) and ours.shape == (6, 26, 3) and np.isfinite(ours).all()
    idx = [JOINT_NAMES.index(n) for n in MEASURED]
    rows = [list(tri_frames).index(f) for f in frames]
    err = np.linalg.norm(ours[:, idx] - tri[rows][:, idx], axis=-1)
    # cam01+cam02 fused with their OpenPose detections: 51.0 mm from the 4-view triangulation over
    # the 100 frames (docs/results_real.md); the network alone about 80 mm
    assert np.nanmean(err) < 0.1, np.nanmean(err)
    # step 6: the held-out check agrees with the figure above and names the 2 unseen cameras
    import json

    s = json.loads((out / "evaluate_2d" / "metrics.json").read_text())["stores"][0]
    assert s["input_views"] == ["cam01", "cam02"] and s["held_out_views"] == ["cam03", "cam04"]
    assert sorted(s["scored_joints"]) == sorted(MEASURED)
    assert abs(s["estimates"]["joints"]["agreement"]["mpjpe_mm"] - 1000 * np.nanmean(err)) < 0.5
    held = s["estimates"]["joints"]["reprojection"]["held_out"]
    assert held["n"] > 0 and held["median_px"] < 60
