"""``benchmarks/people_pose2sim.py``: several people on the real Pose2Sim take with two participants
(OpenPose detections of 4 cameras, 100 frames; skipped where ``../shared/pose2sim-demo`` is absent),
against Pose2Sim's own multi-person triangulation of the same detections; and its comparison on a
synthetic case with a known answer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from semvol_cli.io.calibration import read_calibration
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.pipeline.triangulate_people import triangulate_people_files

DEMO = Path(__file__).resolve().parents[2].parent / "shared" / "pose2sim-demo"
TAKE = DEMO / "S00_Demo_Session" / "S00_P01_MultiParticipants" / "S00_P01_T02_Participants1-2"


def test_compare_matches_people_and_counts_switches(people_script):
    t = np.arange(10.0)
    a = np.stack([t, 0 * t, 0 * t], -1)[:, None]  # (T, 1, 3) one marker
    ref = np.stack([a, a + [0.0, 1.0, 0.0]], axis=1)  # P1 on y = 0, P2 on y = 1
    ours = [ref[:, 1] + 0.01, np.concatenate([ref[:5, 0], ref[5:, 1]])]  # the second switches at frame 5
    rows = people_script.compare(ours, ref)
    assert [(r["pose2sim"], r["switches"], r["other"]) for r in rows] == [("P2", 0, 0), ("P1", 1, 5)]
    assert rows[0]["mpjpe_mm"] == pytest.approx(10 * np.sqrt(3))
    blend = np.concatenate([ref[:, 0], ref[:, 1]], axis=1)  # (T, 2, 3): one marker of each person
    assert people_script.blended_frames(blend, np.repeat(ref, 2, axis=2), min_markers=1) == 10


@pytest.mark.slow
@pytest.mark.skipif(not TAKE.is_dir(), reason="shared Pose2Sim demo not available")
def test_both_participants_of_the_real_take_without_identity_switches(people_script, tmp_path):
    rig = read_calibration(DEMO / "S00_Demo_Session" / "S00_Calibration" / "Calib.qca.txt")
    results = triangulate_people_files(rig, TAKE / "pose", tmp_path / "j.csv", people="all")
    assert len(results) == 2  # the bystander behind the cameras is outside the capture volume
    shared, ref = people_script.reference(DEMO)
    ours = [people_script.on_markers(read_joints_csv(r.path)[1], shared) for r in results]
    rows = people_script.compare(ours, ref)
    assert sorted(r["pose2sim"] for r in rows) == ["P1", "P2"]
    for row in rows:  # measured 2026-12-23: P1 19.4 mm, P2 26.9 mm; 100 frames each, 0 switches
        assert row["frames"] == 100 and row["switches"] == 0 and row["other"] == 0
        assert row["mpjpe_mm"] < 35.0
