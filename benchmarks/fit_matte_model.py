"""Measure mattes' errors against a body, in the terms of the streamed samples' matte-error model.

A matte is compared with capsules round the person's bones (:func:`semvol_cli.imaging.people_mask.
capsule_footprint`), projected into its view:

* **body lost**: the share of the body's core (capsules of :data:`CORE_M` round the bones: inside
  the limbs and the trunk of any adult) whose matte is below 0.5: holes, lost limbs, clothing that
  matches the plate;
* **false foreground**: pixels above 0.5 outside the body's hull (capsules of :data:`HULL_M`, wider
  than any body part plus the joints' error), in units of the body's area (capsules of
  :data:`BODY_M`): shadows, ghosts of an estimated plate, blobs; **near** counts those within
  :data:`NEAR_M` of the bones apart (ghosts and shadows stick to the body);
* **background level**: the median matte outside the hull.

For a real take, the person's joints are those of a triangulation of all cameras; for the model, the
matte-error model's mattes are taken from streamed samples (``training.stream.SampleMaker``) with
their true joints. Both print the 10th / 50th / 90th percentiles over view-frames and the share of
view-frames with more than a quarter of the body lost, so the model's parameters
(``training.matte_noise.MatteNoise``) can be set to cover what real footage does.

Run:
  python benchmarks/fit_matte_model.py --real CAPTURE:MATTES:JOINTS_CSV [...]   # e.g. the Pose2Sim take
  python benchmarks/fit_matte_model.py --model 40                               # 40 streamed windows
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from semvol_cli.geometry.camera import held_camera
from semvol_cli.imaging.people_mask import capsule_footprint
from semvol_cli.io.capture import load_capture
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.stores import open_typed
from semvol_cli.training.motion_library import MotionLibrary
from semvol_cli.training.stream import SampleMaker, StreamConfig

#: capsule radii, metres: inside every body part / about the body's area / beyond any part / near it
CORE_M, BODY_M, HULL_M, NEAR_M = 0.035, 0.12, 0.25, 0.6
MOTION = Path(__file__).resolve().parents[1] / "semvol_cli" / "data" / "motion"


def matte_stats(matte: np.ndarray, camera, joints: np.ndarray) -> dict[str, float] | None:
    """The statistics of one view-frame's matte (H, W) in [0, 1] against ``joints`` (26, 3) metres."""
    core = capsule_footprint(camera, joints, radius_m=CORE_M)
    if core.sum() < 20:
        return None
    body = capsule_footprint(camera, joints, radius_m=BODY_M)
    hull = capsule_footprint(camera, joints, radius_m=HULL_M)
    near = capsule_footprint(camera, joints, radius_m=NEAR_M) & ~hull
    fg = matte > 0.5
    outside = ~hull
    return {"body_lost": float((matte[core] < 0.5).mean()),
            "false_fg": float((fg & outside).sum() / body.sum()),
            "false_fg_near": float((fg & near).sum() / body.sum()),
            "background": float(np.median(matte[outside])) if outside.any() else float("nan")}


def real_stats(capture: Path, mattes: Path, joints_csv: Path) -> list[dict[str, float]]:
    """The statistics of every view-frame of a mattes store whose frame has all of ``joints_csv``'s joints."""
    with load_capture(capture) as cap:
        rig = cap.rig
    g, meta = open_typed(mattes, "mattes")
    frames, joints = read_joints_csv(joints_csv)
    by_frame = {int(f): j for f, j in zip(frames, joints, strict=True)}
    m = g["matte"]
    rows = []
    for t, f in enumerate(np.asarray(g["frame_index"][:])):
        if int(f) not in by_frame or not np.isfinite(by_frame[int(f)]).all():
            continue
        for c, name in enumerate(meta.cameras):
            w, h = meta.held_size(name)  # the store pads smaller images and may hold reduced mattes
            mat = np.asarray(m[t, c, :h, :w], dtype=np.float32) / 255.0
            s = matte_stats(mat, held_camera(rig[name], (w, h)), by_frame[int(f)])
            if s is not None:
                rows.append(s)
    return rows


def model_stats(windows: int, seed: int = 0, joint_noise_m: float = 0.0, matte: dict | None = None
                ) -> list[dict[str, float]]:
    """The matte-error model's mattes in ``windows`` streamed windows (the default stream's views),
    measured against their true joints moved by ``joint_noise_m`` (standard deviation per axis,
    metres: a real take's reference joints are a triangulation, not the truth)."""
    noise = np.random.default_rng(seed + 1)
    stream = StreamConfig.from_dict({"window": 1, "bystander": 0.0, "matte": matte or {}})
    maker = SampleMaker(stream, MotionLibrary([MOTION]), seed=seed)
    rows: list[dict[str, float]] = []
    inner = maker._view_inputs

    def spy(rng, work, proxy, other, joints, **kw):
        mattes, labels = inner(rng, work, proxy, other, joints, **kw)
        for cam, mat in zip(work, mattes, strict=True):
            s = matte_stats(mat, cam, joints + noise.normal(0.0, joint_noise_m, joints.shape))
            if s is not None:
                rows.append(s)
        return mattes, labels

    maker._view_inputs = spy
    for i in range(windows):
        maker.sample(i)
    return rows


def summary(rows: list[dict[str, float]]) -> str:
    out = [f"{len(rows)} view-frames"]
    for key in ("body_lost", "false_fg", "false_fg_near", "background"):
        v = np.array([r[key] for r in rows])
        p = np.nanpercentile(v, [10, 50, 90])
        out.append(f"{key} {p[0]:.3f} / {p[1]:.3f} / {p[2]:.3f}")
    lost = np.array([r["body_lost"] for r in rows])
    out.append(f"body lost > 25 %: {100 * np.mean(lost > 0.25):.0f} % of view-frames")
    return "; ".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--real", action="append", default=[], help="CAPTURE:MATTES:JOINTS_CSV")
    ap.add_argument("--model", type=int, default=0, help="streamed windows of the matte-error model")
    ap.add_argument("--joint-noise-m", type=float, default=0.0,
                    help="error of the model's reference joints, metres (as a real take's triangulation has)")
    ap.add_argument("--matte-json", default="{}", help="MatteNoise fields in place of the stream's, as JSON")
    args = ap.parse_args()
    print("percentiles 10 / 50 / 90 over view-frames")
    for spec in args.real:
        capture, mattes, joints = (Path(p) for p in spec.split(":"))
        print(f"real {mattes}: {summary(real_stats(capture, mattes, joints))}")
    if args.model:
        rows = model_stats(args.model, joint_noise_m=args.joint_noise_m, matte=json.loads(args.matte_json))
        print(f"matte-error model, {args.model} windows, reference joints +-{args.joint_noise_m} m: {summary(rows)}")


if __name__ == "__main__":
    main()
