"""Identity switches of the people path on a rendered two-person take where the people cross in the
images and cover each other, and each person's MPJPE against the same person filmed alone.

    python benchmarks/people_identity.py --work /tmp/people_identity [--frames 40 --start 20 --seed 5]

Renders (or reuses) ``WORK/p2`` (``semvol synth capture --people 2``: 8 cameras, 320 x 180), ``WORK/p1``
(the same seed with ``--people 1``: the subject alone, bit for bit) and ``WORK/p2alone`` (the two-person
scene with the second person drawn as the only one, ``people_pvh._second_alone``).  It first says how
the people cross: the hips' distance over the take, and per camera the frames where the image order of
the two (mean x of their joints) flips and the share of each person's joints hidden.

The detections are each capture's true 2D joints (``ground_truth/joints2d``, ``joints2d_P2``: a joint
covered by either person hidden), as OpenPose files of every person with 4 or more visible joints in a
seeded random order per view and frame (the rule and layout of the capture's own
``ground_truth/keypoints``), with Gaussian pixel noise of ``--noise-px`` per axis.  The noise of a
person's joint in a view and frame is the same in the two-person files and in that person's files alone,
so the two runs differ only by the other person (hidden joints, association, tracking).

For each set of views (2 views 90 degrees apart, 4 views 90 degrees apart) it runs ``semvol triangulate
--keypoints DIR --calibration FILE`` with ``--people all``, ``--subject largest``, ``--subject centre``
and the default single-person path on each person alone, and prints per output:

* the person it is: the true person its joints are nearest in most frames;
* frames kept: frames with its joints and nearest its person, of the take's;
* identity switches: frames where its joints are nearer the other person's true joints than its own
  person's (the median over the joints it has: the hips may be hidden), 0 being issue 21's target, and
  changes of the nearest person along the take;
* MPJPE against its person's truth, that person's MPJPE alone (same noise, nobody else), and the ratio
  (issue 21's targets: 1.2x for the subject, 1.3x for each person of ``--people all``); the same on the
  joints both have (``shared``: a joint the other person hides is missing from the first, not an error).

``--stress`` runs the tracker alone (``find_people``, no rendering) on :func:`~semvol_cli.synth.people.crossing_walk`
takes where the people pass closer (0.4 m down to through each other), 2 and 4 cameras (:func:`stress`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from semvol_cli.io.calibration import read_calibration
from semvol_cli.io.joints2d_csv import read_joints2d_csv
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.joints import JOINT_NAMES, N_JOINTS
from semvol_cli.pipeline.synth import write_synth_capture
from semvol_cli.pipeline.triangulate import summary_path
from semvol_cli.pipeline.triangulate_people import find_people, person_path
from semvol_cli.synth.config import SynthConfig
from semvol_cli.synth.people import crossing_walk, detect_people
from semvol_cli.synth.rigs import ring_rig
from semvol_cli.testing import one_line_error, run_cli, write_openpose_take

sys.path.insert(0, str(Path(__file__).resolve().parent))
from people_pvh import _second_alone  # noqa: E402  (a benchmark script beside this one)

HIPS = JOINT_NAMES.index("Hips")
#: joints a detection needs to be written (the capture's own keypoint files' rule)
MIN_JOINTS = 4
#: the sets of views: 2 and 4 cameras of the ring, 90 degrees apart
VIEW_SETS = {2: [("cam_01", "cam_03"), ("cam_02", "cam_04"), ("cam_03", "cam_05"), ("cam_04", "cam_06"),
                 ("cam_05", "cam_07"), ("cam_06", "cam_08"), ("cam_07", "cam_01"), ("cam_08", "cam_02")],
             4: [("cam_01", "cam_03", "cam_05", "cam_07"), ("cam_02", "cam_04", "cam_06", "cam_08")]}


def person_2d(folder: Path, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(C, T, 26, 2) pixels and (C, T, 26) visibility of one person's ``ground_truth/joints2d*`` folder."""
    read = [read_joints2d_csv(folder / f"{n}.csv") for n in names]
    return np.stack([r[1] for r in read]), np.stack([r[2] for r in read])


def detections(people: list[tuple[np.ndarray, np.ndarray]], noise: np.ndarray, seed: int) -> list[list[np.ndarray]]:
    """``T`` frames of ``C`` views' ``(P, 26, 3)`` detections of ``people`` ((uv, visible) of
    :func:`person_2d`, each with its (C, T, 26, 2) ``noise``), shuffled per view and frame."""
    rng = np.random.default_rng(seed)
    c_count, t_count = people[0][1].shape[:2]
    out = []
    for t in range(t_count):
        views = []
        for c in range(c_count):
            found = []
            for (uv, vis), jitter in zip(people, noise, strict=True):
                kp = np.concatenate([uv[c, t] + jitter[c, t], np.ones((N_JOINTS, 1))], axis=-1)
                kp[~vis[c, t]] = [np.nan, np.nan, 0.0]
                if vis[c, t].sum() >= MIN_JOINTS:
                    found.append(kp)
            order = rng.permutation(len(found))
            views.append(np.stack([found[i] for i in order]) if found else np.zeros((0, N_JOINTS, 3)))
        out.append(views)
    return out


def crossing(truth: np.ndarray, people: list[tuple[np.ndarray, np.ndarray]], names: list[str]) -> dict:
    """How the two people cross: hips distance (m) and per camera the image-order flips and hidden shares."""
    hips = np.linalg.norm(truth[0, :, HIPS] - truth[1, :, HIPS], axis=-1)
    per_cam = {}
    for c, name in enumerate(names):
        x = [np.nanmean(np.where(vis[c][..., None], uv[c], np.nan)[..., 0], axis=1) for uv, vis in people]
        order = np.sign(x[0] - x[1])
        flips = np.flatnonzero(np.diff(order[np.isfinite(order)]) != 0)
        per_cam[name] = {"order_flips": int(flips.size), "min_dx_px": round(float(np.nanmin(np.abs(x[0] - x[1]))), 1),
                         "hidden": [round(1 - float(vis[c].mean()), 2) for _, vis in people]}
    return {"hips_m": {"ends": [round(float(hips[0]), 2), round(float(hips[-1]), 2)],
                       "closest": round(float(hips.min()), 2), "at_frame": int(hips.argmin())}, "cameras": per_cam}


def _mpjpe(joints: np.ndarray, truth: np.ndarray) -> float:
    return float(np.nanmean(np.linalg.norm(joints - truth, axis=-1))) * 1000.0


def _pose_distances(joints: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(N, T) the median over the joints ``joints`` (T, 26, 3) has of their distance to each true person's
    (N, T, 26, 3) same joints, metres; NaN in a frame without joints."""
    d = np.linalg.norm(joints[None] - truth, axis=-1)  # (N, T, 26)
    out = np.full(d.shape[:2], np.nan)
    for n, t in zip(*np.nonzero(np.isfinite(d).any(axis=-1)), strict=True):
        out[n, t] = np.median(d[n, t][np.isfinite(d[n, t])])
    return out


def identity(joints: np.ndarray, truth: np.ndarray) -> dict:
    """Which true person ``joints`` (T, 26, 3) is, and its frames kept and switched, against ``truth``
    (N, T, 26, 3): a frame is the person's whose joints its joints are nearest (median over the joints
    it has, :func:`_pose_distances`)."""
    d = _pose_distances(joints, truth)
    seen = np.isfinite(d).all(axis=0)
    nearest = np.argmin(np.nan_to_num(d, nan=np.inf), axis=0)
    own = int(np.bincount(nearest[seen], minlength=truth.shape[0]).argmax()) if seen.any() else -1
    return {"person": own + 1, "frames_kept": int((seen & (nearest == own)).sum()), "frames": int(seen.size),
            "switched_frames": int((seen & (nearest != own)).sum()),
            "changes": int(np.count_nonzero(np.diff(nearest[seen])))}


def _triangulate(keypoints: Path, calibration: Path, out: Path, views: tuple[str, ...], *options: str
                 ) -> tuple[list[Path], str | None]:
    r = run_cli("triangulate", "--keypoints", keypoints, "--calibration", calibration, "-o", out,
                "--views", ",".join(views), "--overwrite", *options)
    if r.exit_code != 0:
        return [], one_line_error(r)
    if "--people" in options:  # the people of this run (not the files an earlier run may have left)
        first = json.loads(summary_path(person_path(out, 1)).read_text(encoding="utf-8"))
        return [person_path(out, pid) for pid in first["person"]["people"]], None
    return [out], None


def score(csv: Path, truth: np.ndarray, alone: list[np.ndarray]) -> dict:
    """:func:`identity` of ``csv``, its MPJPE to its person's truth, that person's MPJPE alone (``alone``:
    each person's (T, 26, 3) joints triangulated alone) and the ratio; also both on the joints the two
    have (``shared``: a joint hidden by the other person is missing from the first)."""
    joints = read_joints_csv(csv)[1]
    row = identity(joints, truth)
    summary = json.loads(summary_path(csv).read_text(encoding="utf-8"))
    row["ambiguous_frames"] = len(summary.get("person", {}).get("ambiguous_frames", []))
    own = row["person"] - 1
    got, ref = _mpjpe(joints, truth[own]), _mpjpe(alone[own], truth[own])
    both = np.isfinite(joints).all(axis=-1) & np.isfinite(alone[own]).all(axis=-1)
    shared = [_mpjpe(np.where(both[..., None], j, np.nan), truth[own]) for j in (joints, alone[own])]
    return {**row, "mpjpe_mm": round(got, 1), "alone_mm": round(ref, 1), "ratio": round(got / ref, 3),
            "shared_mm": [round(v, 1) for v in shared], "shared_ratio": round(shared[0] / shared[1], 3)}


def run_views(work: Path, calibration: Path, truth: np.ndarray, views: tuple[str, ...]) -> dict:
    """Every output of one set of views (module notes)."""
    tag = "+".join(v.replace("cam_", "") for v in views)
    alone, rows = [], {}
    for n in range(truth.shape[0]):
        (path,), _ = _triangulate(work / f"alone{n + 1}", calibration, work / "tri" / f"alone{n + 1}_{tag}.csv", views)
        alone.append(read_joints_csv(path)[1])
        rows[f"alone {n + 1}"] = identity(alone[-1], truth[n:n + 1])["frames_kept"]
    paths, err = _triangulate(work / "two", calibration, work / "tri" / f"all_{tag}.csv", views, "--people", "all")
    rows["people all"] = [score(p, truth, alone) for p in paths] if err is None else err
    for rule in ("largest", "centre"):
        paths, err = _triangulate(work / "two", calibration, work / "tri" / f"{rule}_{tag}.csv", views,
                                  "--subject", rule)
        rows[f"subject {rule}"] = score(paths[0], truth, alone) if err is None else err
    return rows


def stress(separations: tuple[float, ...] = (0.4, 0.3, 0.2, 0.1, 0.0), seeds: tuple[int, ...] = (0, 1),
           noise_px: float = 2.0) -> dict:
    """The tracker on :func:`~semvol_cli.synth.people.crossing_walk` (two people passing ``separation``
    metres apart, hips to hips; 0: through each other), 2 and 4 cameras 4 m away, 640 x 480: per case the
    people found and per person (true person, frames kept of 60, switched frames, ambiguous frames)."""
    out = {}
    for cams in (2, 4):
        rig = ring_rig(cams, radius=4.0, size=(640, 480))
        for sep in separations:
            truth = crossing_walk(60, separation_m=sep)
            for seed in seeds:
                tracks = find_people(rig, detect_people(rig, truth, seed=seed, noise_px=noise_px).detections)
                rows = [identity(tracks.joints[:, i], truth.transpose(1, 0, 2, 3)) for i in range(len(tracks.ids))]
                out[f"{cams} views, {sep:g} m, seed {seed}"] = [
                    (r["person"], r["frames_kept"], r["switched_frames"], int(tracks.ambiguous[:, i].sum()))
                    for i, r in enumerate(rows)]
    return out


def _render(work: Path, args: argparse.Namespace) -> None:
    config = {"seed": args.seed, "rig": "ring8", "size": (320, 180), "start": args.start, "max_frames": args.frames}
    if not (work / "p2" / "capture.toml").exists():
        write_synth_capture(SynthConfig(people=2, **config), work / "p2")
    if not (work / "p1" / "capture.toml").exists():
        write_synth_capture(SynthConfig(people=1, **config), work / "p1")
    if not (work / "p2alone" / "capture.toml").exists():
        _second_alone(SynthConfig(people=2, **config), work / "p2alone")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/people_identity"))
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--start", type=int, default=20)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--noise-px", type=float, default=1.0, help="Gaussian pixel noise per axis of the detections")
    ap.add_argument("--cams", default="2,4", help="The view counts to run (2, 4)")
    ap.add_argument("--stress", action="store_true", help="Only the tracker on crossing_walk at smaller separations")
    args = ap.parse_args()
    if args.stress:
        print(json.dumps(stress(), indent=1))
        return
    work = args.work
    _render(work, args)
    two = work / "p2"
    names = list(read_calibration(two / "calibration.toml").names)
    people = [person_2d(two / "ground_truth" / "joints2d", names),
              person_2d(two / "ground_truth" / "joints2d_P2", names)]
    alone = [person_2d(work / "p1" / "ground_truth" / "joints2d", names),
             person_2d(work / "p2alone" / "ground_truth" / "joints2d", names)]
    truth = np.stack([read_joints_csv(two / "joints3d.csv")[1], read_joints_csv(two / "joints3d_P2.csv")[1]])
    noise = np.random.default_rng(args.seed).normal(0.0, args.noise_px, (2, *people[0][0].shape))
    write_openpose_take(work / "two", names, detections(people, noise, args.seed))
    for n in range(2):
        write_openpose_take(work / f"alone{n + 1}", names, detections([alone[n]], noise[n:n + 1], args.seed))
    report = {"crossing": crossing(truth, people, names), "noise_px": args.noise_px}
    for count in (int(c) for c in args.cams.split(",")):
        report[f"{count} views"] = {"+".join(v): run_views(work, two / "calibration.toml", truth, v)
                                    for v in VIEW_SETS[count]}
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
