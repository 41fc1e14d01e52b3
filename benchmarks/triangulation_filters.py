"""Triangulation clean-up on the real Pose2Sim take: jitter and agreement, unfiltered vs filtered.

Reads the take's OpenPose detections and calibration as ``semvol triangulate --keypoints DIR
--calibration FILE`` does (no frames), triangulates from all 4 cameras and from each pair of
neighbouring cameras, and prints for each clean-up

* the jitter: median over joints and frames of the second difference ``|x[t+1] - 2 x[t] + x[t-1]|``, mm;
* the distance to the unfiltered 4-view triangulation (mean over joints and frames, mm);
* the distance to Pose2Sim's own Butterworth-filtered triangulation of the same detections
  (``pose-3d/*_filt_butterworth.trc``) on the 14 markers both have (semvol_cli.markers, body25b);

and, for Pose2Sim's files, their jitter and the distance between their filtered and unfiltered output;
last, how far the joints of the BVH skeleton fitted to the filtered 4-view joints (fixed bone lengths,
semvol_cli.geometry.skeleton_fit) are from those joints.

Run::

    python benchmarks/triangulation_filters.py [DEMO_DIR]   # default ../shared/pose2sim-demo
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from semvol_cli.geometry.joint_filters import fill_gaps, jitter
from semvol_cli.geometry.skeleton_fit import fit_skeleton, forward_kinematics
from semvol_cli.io.calibration import read_calibration
from semvol_cli.io.trc import read_trc
from semvol_cli.markers import markers_from_joints
from semvol_cli.pipeline.joint_cleanup import CleanupConfig, clean_joints
from semvol_cli.pipeline.triangulate import triangulate_keypoints
from semvol_cli.pipeline.triangulate_files import read_keypoint_files
from semvol_cli.synth.body import BodyModel

TRIAL = "S00_Demo_Session/S00_P00_SingleParticipant/S00_P00_T01_BalancingTrial"
FPS = 60.0  # the take's (Pose2Sim's Config.toml)
CLEANUPS = {
    "unfiltered": CleanupConfig(),
    "butterworth 6 Hz": CleanupConfig(filter="butterworth", cutoff_hz=6.0, fps=FPS),
    "bounds + gaps + butterworth": CleanupConfig(max_error_px=15.0, bone_factor=1.5, fill_gaps=10,
                                                 interpolation="cubic", filter="butterworth", fps=FPS),
    "one-euro (1 Hz, beta 0.5)": CleanupConfig(filter="one-euro", fps=FPS),
}


def _mm(a: np.ndarray, b: np.ndarray) -> float:
    return 1000 * float(np.nanmean(np.linalg.norm(a - b, axis=-1)))


def _common(names: list[str], markers: np.ndarray, theirs: list[str]) -> np.ndarray:
    return markers[:, [names.index(n) for n in theirs]]


def _bvh_gap(raw4: np.ndarray, err4: np.ndarray, rig) -> None:
    j4, _ = clean_joints(raw4, err4, list(rig), CLEANUPS["bounds + gaps + butterworth"])
    held, _ = fill_gaps(j4, None, hold_edges=True)
    fk = forward_kinematics(fit_skeleton(held, BodyModel.default().rest_joints26))[:, :26]
    d = 1000 * np.linalg.norm(fk - held, axis=-1)
    print(f"BVH skeleton fitted to the filtered 4-view joints: its joints {np.nanmean(d):.1f} mm from them "
          f"(median {np.nanmedian(d):.1f}, hips-to-hands chains with fixed bone lengths)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("demo", type=Path, nargs="?", default=Path("../shared/pose2sim-demo"))
    args = ap.parse_args()
    trial = args.demo / TRIAL
    rig = read_calibration(args.demo / "S00_Demo_Session/S00_Calibration/Calib.qca.txt")
    kp, frames, _ = read_keypoint_files(rig, trial / "pose")
    p2s_names, _, p2s_filt = read_trc(next((trial / "pose-3d").glob("*_filt_butterworth.trc")))
    _, _, p2s_raw = read_trc(next(p for p in (trial / "pose-3d").glob("*.trc") if "filt" not in p.name))
    ours = list(markers_from_joints(np.zeros((1, 26, 3)), "body25b")[0])
    shared = [n for n in ours if n in p2s_names]
    p2s_f, p2s_r = (_common(p2s_names, x, shared) for x in (p2s_filt, p2s_raw))
    print(f"Pose2Sim take: {len(frames)} frames at {FPS:g} fps, 4 cameras; {len(shared)} markers shared with "
          "Pose2Sim's output")
    print(f"Pose2Sim's own: jitter unfiltered {1000 * jitter(p2s_r):.2f} mm, "
          f"Butterworth {1000 * jitter(p2s_f):.2f} mm; "
          f"filtered vs unfiltered {_mm(p2s_f, p2s_r):.2f} mm")
    raw4, err4, _ = triangulate_keypoints(rig, kp)
    ref4 = None
    for label, config in CLEANUPS.items():
        j4, rep = clean_joints(raw4, err4, list(rig), config)
        ref4 = j4 if ref4 is None else ref4
        m4 = _common(list(ours), markers_from_joints(j4, "body25b")[1], shared)
        print(f"4 views, {label}: jitter {1000 * jitter(j4):.2f} mm (14 markers {1000 * jitter(m4):.2f}), "
              f"{_mm(j4, ref4):.2f} mm from the unfiltered 4-view, {_mm(m4, p2s_f):.2f} mm from Pose2Sim's filtered; "
              f"rejected {rep['rejected_reprojection']}+{rep['rejected_outside_volume']}+"
              f"{rep['rejected_bone_length']}, filled {rep['filled']}")
    _bvh_gap(raw4, err4, rig)
    names = list(rig.names)
    for i, a in enumerate(names):
        pair = [a, names[(i + 1) % len(names)]]
        cols = [names.index(n) for n in pair]
        sub = rig.subset(pair)
        raw2, err2, _ = triangulate_keypoints(sub, kp[:, cols])
        row = []
        for label in ("unfiltered", "butterworth 6 Hz"):
            j2, _ = clean_joints(raw2, err2, list(sub), CLEANUPS[label])
            row.append(f"{label} {_mm(j2, ref4):.1f} mm (jitter {1000 * jitter(j2):.1f})")
        print(f"2 views {'+'.join(pair)} vs the unfiltered 4-view: " + ", ".join(row))


if __name__ == "__main__":
    main()
