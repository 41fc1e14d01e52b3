"""`semvol infer` of the subject of a rendered two-person take, with and without the other person
cleared from the mattes (``PeopleExclusion``), and of the same subject rendered alone.

    python benchmarks/people_pvh.py --frames 24 --start 30 --seed 5 --work /tmp/people_pvh

Renders (or reuses) ``WORK/p2`` (``synth capture --people 2``) and ``WORK/p1`` (the same seed: the
same subject, alone); triangulates ``WORK/p2``'s keypoint files with ``--people all`` and takes the
person nearer the subject's ground truth as the subject, the other as the other person (their
triangulated joints, not the truth, feed the exclusion); then runs ``semvol infer --cams N`` on each
(``--subject-joints``/``--other-joints``: the other person cleared from infer's own mattes and
painted over by the clean plate in the frames its labeller sees) and prints the MPJPE of the fused
joints and of the network's (``joints_lstm``) against ``joints3d.csv``.  ``--joints-noise-mm S``
adds seeded Gaussian noise of S mm per axis to every joint of both people's triangulated joints
before they feed the exclusion (the triangulation of real detections is not exact), their results
kept apart as ``r2m<S>_VIEW.zarr``.

``--people-all`` scores every person instead (issue 21's ``--people all`` target: each within 1.3x
of that person alone): ``semvol infer --people-joints`` of both triangulated CSVs writes
``r2all_VIEW_P1.zarr`` and ``_P2.zarr``, each scored against the truth of the person its CSV is
nearest (``joints3d.csv`` or ``joints3d_P2.csv``); the subject alone is ``r1_VIEW.zarr`` as above,
and the second person alone ``r2alone_VIEW.zarr`` of ``WORK/p2alone``: the two-person scene with
the second person drawn as the subject and the first left out (:func:`_second_alone`; its
``joints3d.csv`` is the take's ``joints3d_P2.csv``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import zarr

from semvol_cli.io.calibration import read_calibration
from semvol_cli.io.joints_csv import read_joints_csv, write_joints_csv
from semvol_cli.pipeline import synth as synth_pipeline
from semvol_cli.pipeline.pvh_people import people_outputs
from semvol_cli.pipeline.synth import write_synth_capture
from semvol_cli.pipeline.triangulate_people import triangulate_people_files
from semvol_cli.synth.config import SynthConfig
from semvol_cli.testing import run_cli


def _mpjpe(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.nanmean(np.linalg.norm(a - b, axis=-1))) * 1000.0


def _infer(cap: Path, out: Path, cams: int, start_view: str, exclude: tuple[Path, ...], reuse: bool
           ) -> dict[str, float]:
    if not (reuse and out.exists()):
        people = [a for p in exclude[1:] for a in ("--other-joints", p)]
        people = ["--subject-joints", exclude[0], *people] if exclude else []
        r = run_cli("infer", cap, "-o", out, "--cams", cams, "--start-view", start_view, "--overwrite", *people)
        if r.exit_code != 0:
            raise SystemExit(r.output)
    return _score(out, cap / "joints3d.csv")


def _score(store: Path, truth_csv: Path) -> dict[str, float]:
    g = zarr.open_group(str(store), mode="r")
    truth = read_joints_csv(truth_csv)[1]
    return {k: round(_mpjpe(np.asarray(g[k][:]), truth), 1) for k in ("joints", "joints_lstm") if k in g}


def _every_person(cap: Path, out: Path, cams: int, start_view: str, people: list[Path], reuse: bool
                  ) -> dict[str, dict[str, float]]:
    """``infer --people-joints`` of every person; each store scored against its person's truth."""
    stores = people_outputs(out, people)
    if not (reuse and all(s.exists() for s in stores)):
        given = [a for p in people for a in ("--people-joints", p)]
        r = run_cli("infer", cap, "-o", out, "--cams", cams, "--start-view", start_view, "--overwrite", *given)
        if r.exit_code != 0:
            raise SystemExit(r.output)
    truths = [cap / "joints3d.csv", cap / "joints3d_P2.csv"]
    rows = {}
    for csv, store in zip(people, stores, strict=True):
        nearest = min(truths, key=lambda t: _mpjpe(read_joints_csv(csv)[1], read_joints_csv(t)[1]))
        rows[f"{store.name} ({nearest.name})"] = _score(store, nearest)
    return rows


def _noisy(paths: list[Path], noise_mm: float, work: Path, seed: int) -> list[Path]:
    """``paths`` (joints CSVs) with Gaussian noise of ``noise_mm`` per axis, written to ``work``."""
    if noise_mm <= 0:
        return paths
    rng = np.random.default_rng(seed)
    out = []
    for p in paths:
        frames, joints = read_joints_csv(p)
        out.append(work / f"noise{noise_mm:g}_{p.name}")
        write_joints_csv(out[-1], frames, joints + rng.normal(0.0, noise_mm / 1000.0, joints.shape))
    return out


def _second_alone(config: SynthConfig, dest: Path) -> None:
    """Render ``config`` (two people) with the second person as the only one: the same body, motion,
    path and appearance, the same room and cameras."""
    build = synth_pipeline.build_scene

    def second(*args, **kwargs):
        scene = build(*args, **kwargs)
        other = scene.others[0]
        return dataclasses.replace(scene, posed=other.posed, appearance=other.appearance, others=(), _cache={})

    synth_pipeline.build_scene = second
    try:
        write_synth_capture(config, dest)
    finally:
        synth_pipeline.build_scene = build


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/people_pvh"))
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--start", type=int, default=30)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--cams", type=int, default=2)
    ap.add_argument("--start-views", default="cam_01")
    ap.add_argument("--joints-noise-mm", type=float, default=0.0,
                    help="Gaussian noise (mm per axis) added to the people's joints that feed the exclusion")
    ap.add_argument("--people-all", action="store_true",
                    help="Score every person (infer --people-joints) instead of the subject with and without the other")
    ap.add_argument("--reuse", action="store_true", help="Read result stores already in WORK instead of inferring")
    args = ap.parse_args()
    caps = {}
    for people in (2, 1):
        caps[people] = args.work / f"p{people}"
        if not (caps[people] / "capture.toml").exists():
            write_synth_capture(SynthConfig(seed=args.seed, rig="ring8", size=(320, 180), start=args.start,
                                            max_frames=args.frames, people=people), caps[people])
    two = caps[2]
    if args.people_all and not (args.work / "p2alone" / "capture.toml").exists():
        _second_alone(SynthConfig(seed=args.seed, rig="ring8", size=(320, 180), start=args.start,
                                  max_frames=args.frames, people=2), args.work / "p2alone")
    rig = read_calibration(two / "calibration.toml")
    results = triangulate_people_files(rig, two / "ground_truth" / "keypoints", args.work / "tri" / "j.csv",
                                       people="all", overwrite=True)
    truth = read_joints_csv(two / "joints3d.csv")[1]
    paths = sorted((r.path for r in results), key=lambda p: _mpjpe(read_joints_csv(p)[1], truth))
    exclude = tuple(_noisy(paths, args.joints_noise_mm, args.work / "tri", args.seed))
    rows = {"subject_triangulated_mm": round(_mpjpe(read_joints_csv(exclude[0])[1], truth), 1)}
    masked = f"r2m{args.joints_noise_mm:g}" if args.joints_noise_mm > 0 else "r2m"
    for view in args.start_views.split(","):
        if args.people_all:
            rows[view] = {**_every_person(two, args.work / f"{masked.replace('r2m', 'r2all')}_{view}.zarr",
                                          args.cams, view, list(exclude), args.reuse),
                          "subject alone": _infer(caps[1], args.work / f"r1_{view}.zarr", args.cams, view, (),
                                                  args.reuse),
                          "second person alone": _infer(args.work / "p2alone", args.work / f"r2alone_{view}.zarr",
                                                        args.cams, view, (), args.reuse)}
            continue
        rows[view] = {
            "two_people": _infer(two, args.work / f"r2_{view}.zarr", args.cams, view, (), args.reuse),
            "two_people_masked": _infer(two, args.work / f"{masked}_{view}.zarr", args.cams, view, exclude, args.reuse),
            "alone": _infer(caps[1], args.work / f"r1_{view}.zarr", args.cams, view, (), args.reuse),
        }
    print(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
