"""Several people on the real Pose2Sim take with two participants, and on synthetic two-person takes.

Real take: ``S00_Demo_Session/S00_P01_MultiParticipants/S00_P01_T02_Participants1-2`` of the Pose2Sim
demo (perfanalytics/pose2sim, BSD 3-Clause; ../shared/pose2sim-demo/SOURCES.md): OpenPose BODY_25B
detections of 4 cameras, 100 frames at 60 fps, 2 to 4 people per view (the two participants, a
bystander behind the cameras and duplicate boxes), no videos; Pose2Sim's own multi-person
triangulation of the same detections is ``pose-3d/*_P1_0-100.trc`` and ``*_P2_0-100.trc``.  This runs
``semvol triangulate --keypoints pose --calibration FILE --people all`` (as a function) and prints per
person, on the 14 markers both have (``semvol_cli.markers``, body25b):

* the Pose2Sim person it is (the nearest, matched one to one), the frames it is seen in;
* its MPJPE to that Pose2Sim person (mean and median over markers and frames, mm);
* identity switches: frames where the Pose2Sim person nearest to it changes (0 is the target);

and, for today's default (one subject picked in each view on its own), the frames whose joints are
nearest to one participant for some markers and to the other for others (a blend of two people).

Synthetic: two people passing 0.4 m apart (``semvol_cli.synth.people``), 4 and 2 cameras, 1 px noise,
people hidden behind each other: each person's MPJPE with ``--people all`` against the same person
filmed alone (the issue's target: within 1.3x; the chosen subject within 1.2x), and the frames where
today's default blends the two.

Run::

    python benchmarks/people_pose2sim.py [DEMO_DIR]   # default ../shared/pose2sim-demo
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from semvol_cli.io.calibration import read_calibration
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.trc import read_trc
from semvol_cli.markers import markers_from_joints
from semvol_cli.pipeline.triangulate_files import triangulate_keypoint_files
from semvol_cli.pipeline.triangulate_people import triangulate_people_files
from semvol_cli.synth.people import crossing_walk, detect_people
from semvol_cli.synth.rigs import ring_rig
from semvol_cli.testing import write_openpose_take

TAKE = "S00_Demo_Session/S00_P01_MultiParticipants/S00_P01_T02_Participants1-2"
CALIBRATIONS = ("Calib.qca.txt", "Calib_qualisys.toml")  # the raw qca, and Pose2Sim's conversion of it


def reference(demo: Path) -> tuple[list[str], np.ndarray]:
    """The markers both have and Pose2Sim's (T, 2, M, 3) P1, P2 on them (metres, Z up)."""
    ours = list(markers_from_joints(np.zeros((1, 26, 3)), "body25b")[0])
    people = []
    for tag in ("P1", "P2"):
        names, _, points = read_trc(next((demo / TAKE / "pose-3d").glob(f"*_{tag}_0-100.trc")))
        shared = [n for n in ours if n in names]
        people.append(points[:, [names.index(n) for n in shared]])
    return shared, np.stack(people, axis=1)


def on_markers(joints: np.ndarray, shared: list[str]) -> np.ndarray:
    """(T, M, 3) the shared body25b markers of (T, 26, 3) joints."""
    names, markers = markers_from_joints(joints, "body25b")
    return markers[:, [list(names).index(n) for n in shared]]


def _row_medians(x: np.ndarray) -> np.ndarray:
    """(T,) the median of each row's finite values; NaN for a row without any (and no warning)."""
    return np.array([np.median(r[np.isfinite(r)]) if np.isfinite(r).any() else np.nan for r in x])


def compare(ours: list[np.ndarray], ref: np.ndarray) -> list[dict]:
    """Per person of ``ours`` ((T, M, 3) each): its Pose2Sim person, MPJPE, frames seen, switches."""
    d = np.array([[np.nanmean(np.linalg.norm(o - ref[:, k], axis=-1)) for k in range(ref.shape[1])] for o in ours])
    rows, cols = linear_sum_assignment(np.nan_to_num(d, nan=1e9))
    out = []
    for i, k in zip(rows, cols, strict=True):
        err = 1000 * np.linalg.norm(ours[i] - ref[:, k], axis=-1)
        per_frame = np.stack([_row_medians(np.linalg.norm(ours[i] - ref[:, j], axis=-1)) for j in range(ref.shape[1])])
        seen = np.isfinite(per_frame).all(axis=0)
        nearest = np.argmin(per_frame[:, seen], axis=0)
        out.append({"person": int(i) + 1, "pose2sim": f"P{k + 1}", "frames": int(seen.sum()),
                    "mpjpe_mm": float(np.nanmean(err)), "median_mm": float(np.nanmedian(err)),
                    "switches": int(np.count_nonzero(np.diff(nearest))), "other": int(np.count_nonzero(nearest != k))})
    return out


def blended_frames(markers: np.ndarray, ref: np.ndarray, *, min_markers: int = 2) -> int:
    """Frames where at least ``min_markers`` markers are nearest to one participant and as many to the other."""
    d = np.stack([np.linalg.norm(markers - ref[:, k], axis=-1) for k in range(2)])  # (2, T, M)
    nearer = np.where(np.isfinite(d).all(axis=0), np.argmin(np.nan_to_num(d, nan=1e9), axis=0), -1)
    both = ((nearer == 0).sum(axis=1) >= min_markers) & ((nearer == 1).sum(axis=1) >= min_markers)
    return int(np.count_nonzero(both))


def real_take(demo: Path, work: Path) -> None:
    shared, ref = reference(demo)
    print(f"Pose2Sim take {TAKE}: 100 frames, 4 cameras, {len(shared)} markers shared with Pose2Sim's P1/P2")
    for calib in CALIBRATIONS:
        rig = read_calibration(demo / "S00_Demo_Session" / "S00_Calibration" / calib)
        results = triangulate_people_files(rig, demo / TAKE / "pose", work / f"people_{calib}.csv", people="all")
        ours = [on_markers(read_joints_csv(r.path)[1], shared) for r in results]
        print(f"  {calib}: {len(results)} people written")
        for row in compare(ours, ref):
            print(f"    person {row['person']} = Pose2Sim {row['pose2sim']}: seen in {row['frames']} frames, MPJPE "
                  f"{row['mpjpe_mm']:.1f} mm (median {row['median_mm']:.1f}), identity switches {row['switches']}, "
                  f"frames nearer the other {row['other']}")
        default = triangulate_keypoint_files(rig, demo / TAKE / "pose", work / f"default_{calib}.csv")
        markers = on_markers(read_joints_csv(default.path)[1], shared)
        d = [1000 * np.nanmean(np.linalg.norm(markers - ref[:, k], axis=-1)) for k in range(2)]
        print(f"    today's default (one subject per view): {blended_frames(markers, ref)} of 100 frames blend "
              f"both participants; {d[0]:.0f} / {d[1]:.0f} mm from P1 / P2")


def view_subsets(demo: Path, work: Path) -> None:
    """``--people all`` from 2 and 3 neighbouring cameras (the raw qca calibration)."""
    shared, ref = reference(demo)
    rig = read_calibration(demo / "S00_Demo_Session" / "S00_Calibration" / CALIBRATIONS[0])
    names = list(rig.names)
    subsets = [[names[i], names[(i + 1) % 4]] for i in range(4)] + [names[:3], names[1:]]
    for views in subsets:
        results = triangulate_people_files(rig, demo / TAKE / "pose", work / "subset.csv", views=views,
                                           people="all", overwrite=True)
        rows = compare([on_markers(read_joints_csv(r.path)[1], shared) for r in results], ref)
        default = triangulate_keypoint_files(rig.subset(views), demo / TAKE / "pose", work / "subset_default.csv",
                                             overwrite=True)
        blends = blended_frames(on_markers(read_joints_csv(default.path)[1], shared), ref)
        print(f"  {'+'.join(views)}: {len(results)} people; " + "; ".join(
            f"Pose2Sim {r['pose2sim']} {r['mpjpe_mm']:.1f} mm in {r['frames']} frames, {r['switches']} switches"
            for r in sorted(rows, key=lambda r: r["pose2sim"])) + f"; today's default blends {blends} frames")


def synthetic(work: Path) -> None:
    truth = crossing_walk(60, separation_m=0.4)
    for cams in (4, 2):
        rig = ring_rig(cams, radius=4.0, size=(640, 480))
        both = detect_people(rig, truth, seed=11)
        write_openpose_take(work / f"syn{cams}", rig.names, both.detections)
        results = triangulate_people_files(rig, work / f"syn{cams}", work / f"syn{cams}.csv", people="all")
        (subject,) = triangulate_people_files(rig, work / f"syn{cams}", work / f"sub{cams}.csv", subject="largest")
        default = triangulate_keypoint_files(rig, work / f"syn{cams}", work / f"default{cams}.csv")
        blends = blended_frames(read_joints_csv(default.path)[1], truth)
        print(f"  synthetic, {cams} cameras, today's default: {blends} of {truth.shape[0]} frames blend both people")
        for n, result in enumerate(results):
            write_openpose_take(work / f"alone{cams}_{n}", rig.names,
                                detect_people(rig, truth[:, [n]], seed=11).detections)
            alone = triangulate_keypoint_files(rig, work / f"alone{cams}_{n}", work / f"alone{cams}_{n}.csv")
            ref = 1000 * np.nanmean(np.linalg.norm(read_joints_csv(alone.path)[1] - truth[:, n], axis=-1))
            got = 1000 * np.nanmean(np.linalg.norm(read_joints_csv(result.path)[1] - truth[:, n], axis=-1))
            line = f"  synthetic, {cams} cameras, person {n + 1}: --people all {got:.1f} mm, alone {ref:.1f} mm " \
                   f"({got / ref:.2f}x)"
            if n == 0:
                sub = 1000 * np.nanmean(np.linalg.norm(read_joints_csv(subject.path)[1] - truth[:, 0], axis=-1))
                line += f"; --subject largest {sub:.1f} mm ({sub / ref:.2f}x)"
            print(line)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("demo", type=Path, nargs="?", default=Path("../shared/pose2sim-demo"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        real_take(args.demo, Path(tmp))
        view_subsets(args.demo, Path(tmp))
        synthetic(Path(tmp))


if __name__ == "__main__":
    main()
