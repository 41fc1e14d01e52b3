"""The evaluate stage on hand-built result stores with known answers (the bundled synthetic example).

The result stores hold the true joints plus a known offset and, as the refined volume, the true
occupancy resampled onto the result grids: MPJPE must equal the offset, PA-MPJPE 0, IoU 1.
"""

from __future__ import annotations

import functools
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import CaptureError, ConfigError, StoreError
from semvol_cli.evaluation.evaluate import EvaluateOptions, EvaluationInput, evaluate, pair_inputs
from semvol_cli.io.stores import open_store
from semvol_cli.testing import truth_joints, truth_volumes, write_volume_store

cv2 = pytest.importorskip("cv2")
EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
FRAMES = (0, 1, 2, 3)
OFFSET = np.array([0.006, 0.0, 0.008])  # 10 mm
RAW_OFFSET = np.array([0.0, 0.036, 0.048])  # 60 mm
#: a result (or pvh) store of the given arrays that records the example as its capture
write_store = functools.partial(write_volume_store, capture=EXAMPLE)


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    # result grids shifted off the truth's lattice, the truth resampled onto them
    vol, origin = truth_volumes(EXAMPLE, FRAMES, resolution=24, shift=0.05)
    gt = truth_joints(EXAMPLE, FRAMES)
    store = write_store(root / "res.zarr", "result", vol, origin, FRAMES, joints=(gt + OFFSET, gt + RAW_OFFSET))
    return root, store, vol, origin, gt


@pytest.fixture(scope="module")
def report(made):
    root, store, *_ = made
    return evaluate(pair_inputs([store]), root / "out", options=EvaluateOptions(keep_reference=True))


def test_known_answers(report, made):
    m = report.metrics
    s = m["stores"][0]
    assert s["capture"] == str(EXAMPLE) and s["truth"] == "recorded"
    assert s["frames"] == {"total": 4, "present": 4, "scored": 4, "absent": [], "scored_frame_index": [0, 1, 2, 3]}
    assert s["joints"]["mpjpe_mm"] == pytest.approx(10.0)
    assert s["joints"]["pa_mpjpe_mm"] == pytest.approx(0.0, abs=1e-6)
    assert s["joints"]["pck"] == {"50": 1.0, "100": 1.0, "150": 1.0}
    assert s["joints_raw"]["mpjpe_mm"] == pytest.approx(60.0)
    assert s["joints_raw"]["pck"] == {"50": 0.0, "100": 1.0, "150": 1.0}
    assert s["joints"]["per_joint"]["LeftHand"]["mpjpe_mm"] == pytest.approx(10.0)
    assert s["joints"]["per_frame"]["mpjpe_mm"] == pytest.approx([10.0] * 4)
    v = s["volume"]
    assert v["iou"] == pytest.approx(1.0) and v["per_frame"]["iou"] == pytest.approx([1.0] * 4)
    # the 8-camera PVH is a fair but imperfect hull of the body; the 2-camera one much worse
    assert 0.6 < v["reference_pvh_iou"] < 0.95
    assert v["input_pvh_iou"] < v["reference_pvh_iou"]
    assert 0 < v["mse"] < v["input_pvh_mse"] < 0.1 and v["mse_x1e3"] == pytest.approx(1e3 * v["mse"])
    assert s["reference_pvh"]["source"] == "built" and len(s["reference_pvh"]["cameras"]) == 8
    assert s["input_pvh"] == {"source": "rebuilt", "cameras": ["cam_01", "cam_02"]}
    assert m["overall"]["joints"]["mpjpe_mm"] == pytest.approx(10.0)
    assert m["overall"]["frames_scored"] == 4


def test_files_written(report, made):
    root = made[0]
    out = root / "out"
    assert report.path == out and not (root / ".out.partial").exists()
    assert json.loads((out / "metrics.json").read_text())["stores"][0]["name"] == "res"
    md = (out / "summary.md").read_text()
    assert "| res | walking (CMU 02_01, first second) | 4 | 10.0 | 0.0 | 100.0 | 100.0 | 100.0 |" in md
    assert "| 1.000 |" in md and "## Raw joints" in md and "| 60.0 | 0.0 | 0.0 | 100.0 |" in md
    names = {p.name for p in (out / "res").iterdir()}
    assert {"per_frame_error.png", "per_joint_error.png", "volumes_f0000.png", "volumes_f0003.png",
            "joints_f0000_cam_01.png", "reference_pvh.zarr"} <= names
    assert not (out / ".work").exists()
    for p in report.written[2:]:
        img = cv2.imread(str(p))
        assert img is not None and img.ndim == 3 and min(img.shape[:2]) > 100, p
    # the kept reference is a pvh store on the result's grids, usable as --reference-pvh
    kept = out / "res" / "reference_pvh.zarr"
    np.testing.assert_allclose(open_store(kept, stage="pvh")["origin"][:], made[3])
    again = evaluate(pair_inputs([made[1]], references=[str(kept)]), root / "again",
                     options=EvaluateOptions(plots=False))
    v0, v1 = report.metrics["stores"][0]["volume"], again.metrics["stores"][0]["volume"]
    assert v1["mse"] == pytest.approx(v0["mse"]) and v1["reference_pvh_iou"] == pytest.approx(v0["reference_pvh_iou"])


def test_given_reference_and_source_pvh(made, tmp_path):
    root, store, vol, origin, gt = made
    # reference: a constant 0.5 volume, so the MSE is the mean of (v - 0.5)^2
    half = write_store(tmp_path / "half.zarr", "pvh", np.full_like(vol, 0.5), origin, FRAMES)
    # a result that records no capture, only its source PVH (equal to the refined volume), which records it
    src = write_store(tmp_path / "src.zarr", "pvh", vol, origin, FRAMES)
    res = write_store(tmp_path / "r2.zarr", "result", vol, origin, FRAMES, joints=(gt, gt),
                      attrs={"capture": None, "source_pvh": str(src)})
    r = evaluate([EvaluationInput(result=res, reference_pvh=half)], tmp_path / "o",
                 options=EvaluateOptions(plots=False))
    v = r.metrics["stores"][0]["volume"]
    assert v["mse"] == pytest.approx(float(np.mean((vol.astype(np.float64) - 0.5) ** 2)), rel=1e-6)
    assert v["input_pvh_mse"] == pytest.approx(v["mse"]) and v["input_pvh_iou"] == pytest.approx(1.0)
    s = r.metrics["stores"][0]
    assert s["capture"] == str(EXAMPLE) and s["input_pvh"]["source"] == "source_pvh"
    assert s["reference_pvh"]["source"] == "given" and s["joints"]["mpjpe_mm"] == pytest.approx(0.0)
    assert s["plots"] == [] and sorted(p.name for p in (tmp_path / "o").iterdir()) == ["metrics.json", "summary.md"]
    # a reference on other grids is refused
    moved = write_store(tmp_path / "moved.zarr", "pvh", vol, origin + 0.1, FRAMES)
    with pytest.raises(StoreError, match="another grid"):
        evaluate([EvaluationInput(result=res, reference_pvh=moved)], tmp_path / "o2")
    assert not (tmp_path / "o2").exists() and not (tmp_path / ".o2.partial").exists()


def test_absent_frames_are_counted_not_scored(made, tmp_path):
    _, _, vol, origin, gt = made
    est = gt + OFFSET
    est[2] = np.nan
    o = origin.copy()
    o[2] = np.nan
    v = vol.copy()
    v[2] = 0
    res = write_store(tmp_path / "gap.zarr", "result", v, o, FRAMES, joints=(est, est),
                      present=[True, True, False, True])
    r = evaluate(pair_inputs([res]), tmp_path / "o", options=EvaluateOptions(reference=False, frames=(1, 2)))
    s = r.metrics["stores"][0]
    assert s["frames"]["scored"] == 3 and s["frames"]["absent"] == [2]
    assert s["joints"]["mpjpe_mm"] == pytest.approx(10.0) and s["joints"]["pck"]["50"] == 1.0
    assert s["volume"]["mse"] is None and s["volume"]["iou"] == pytest.approx(1.0)
    assert s["reference_pvh"]["source"] is None and s["input_pvh"]["source"] is None
    assert (tmp_path / "o" / "gap" / "volumes_f0002.png").is_file()
    assert "| – |" in (tmp_path / "o" / "summary.md").read_text()
    # with the reference: built on the present frames only, its MSE per frame NaN at the gap
    r = evaluate(pair_inputs([res]), tmp_path / "o", options=EvaluateOptions(plots=False), overwrite=True)
    v = r.metrics["stores"][0]["volume"]
    assert v["mse"] > 0 and len(v["per_frame"]["mse"]) == 3 and None not in v["per_frame"]["mse"]


def test_frame_range_renders_the_frames_inside(made, tmp_path):
    _, store, *_ = made
    r = evaluate(pair_inputs([store]), tmp_path / "o", options=EvaluateOptions(reference=False, frames=range(1, 9, 2)))
    assert r.metrics["options"]["frames"] == "1:9:2"
    assert sorted(p.name for p in (tmp_path / "o" / "res").glob("volumes_*.png")) == ["volumes_f0001.png",
                                                                                   "volumes_f0003.png"]


def test_explicit_truth_without_occupancy(made, tmp_path):
    _, _, vol, origin, gt = made
    cap = tmp_path / "cap"
    shutil.copytree(EXAMPLE, cap, ignore=shutil.ignore_patterns("occupancy.zarr", "images"))
    res = write_store(tmp_path / "away.zarr", "result", vol, origin, FRAMES, joints=(gt + OFFSET, gt),
                      attrs={"capture": str(tmp_path / "gone")})
    with pytest.raises(CaptureError, match="does not exist here; pass --truth"):
        evaluate(pair_inputs([res]), tmp_path / "o")
    # a capture without frames: no reference can be built (skipped by default, refused when asked for)
    with pytest.raises(CaptureError, match="no frames found"):
        evaluate(pair_inputs([res], truths=[str(cap)]), tmp_path / "o", options=EvaluateOptions(reference=True))
    r = evaluate(pair_inputs([res], truths=[str(cap)]), tmp_path / "o")
    s = r.metrics["stores"][0]
    assert s["truth"] == "given" and s["occupancy"] is None and s["volume"]["iou"] is None
    assert s["joints"]["mpjpe_mm"] == pytest.approx(10.0)
    assert {p.name for p in (tmp_path / "o" / "away").iterdir()} == {"per_frame_error.png", "per_joint_error.png",
                                                                     "volumes_f0000.png", "volumes_f0002.png",
                                                                     "volumes_f0003.png"}


def test_bad_inputs(made, tmp_path):
    root, store, vol, origin, gt = made
    later = write_store(tmp_path / "later.zarr", "result", vol, origin, (40, 41, 42, 43), joints=(gt, gt))
    with pytest.raises(CaptureError, match=r"joints3d.csv has no row for frame\(s\) 40, 41, 42, 43"):
        evaluate(pair_inputs([later]), tmp_path / "o")
    pvh = write_store(tmp_path / "p.zarr", "pvh", vol, origin, FRAMES)
    with pytest.raises(StoreError, match="is a 'pvh' store; this command needs a 'result' store"):
        evaluate(pair_inputs([pvh]), tmp_path / "o")
    with pytest.raises(ConfigError, match="has no such frame"):
        evaluate(pair_inputs([store]), tmp_path / "o", options=EvaluateOptions(reference=False, frames=(7,)))
    with pytest.raises(ConfigError, match=r"--frames 10:20:1: .*holds none of these frames \(it holds 0, 1, 2, 3\)"):
        evaluate(pair_inputs([store]), tmp_path / "o", options=EvaluateOptions(reference=False, frames=range(10, 20)))
    assert not (tmp_path / "o").exists()


def test_pair_inputs(tmp_path):
    a, b = tmp_path / "a.zarr", tmp_path / "b.zarr"
    assert [i.truth for i in pair_inputs([a, b])] == [None, None]
    assert [i.truth for i in pair_inputs([a, b], truths=["c1"])] == [Path("c1")] * 2
    assert [i.truth for i in pair_inputs([a, b], truths=["c1", "c2"])] == [Path("c1"), Path("c2")]
    pairs = pair_inputs([a, b], truths=[f"{b}=cb"], references=[f"{a}=ra"])
    assert [(i.truth, i.reference_pvh) for i in pairs] == [(None, Path("ra")), (Path("cb"), None)]
    with pytest.raises(ConfigError, match="given 3 times for 2 stores"):
        pair_inputs([a, b], truths=["x", "y", "z"])
    with pytest.raises(ConfigError, match="STORE=PATH or none"):
        pair_inputs([a, b], truths=[f"{a}=x", "y"])
    with pytest.raises(ConfigError, match="at least one"):
        pair_inputs([])
    with pytest.raises(ConfigError, match="given twice"):
        pair_inputs([a, a])
    with pytest.raises(ConfigError, match="is not one of the stores given"):
        pair_inputs([a, b], truths=[f"{tmp_path / 'other.zarr'}=cap"])
    with pytest.raises(ConfigError, match="is not one of the stores given"):
        pair_inputs([a, b], truths=["=cap"])


def test_two_stores_pool(made, tmp_path):
    _, store, vol, origin, gt = made
    other = write_store(tmp_path / "res.zarr", "result", vol[:2], origin[:2], FRAMES[:2],
                        joints=(gt[:2] + 3 * OFFSET, gt[:2]))
    r = evaluate(pair_inputs([store, other]), tmp_path / "o", options=EvaluateOptions(reference=False, plots=False))
    s1, s2 = r.metrics["stores"]
    assert (s1["name"], s2["name"]) == ("res", "res-2")
    assert s2["joints"]["mpjpe_mm"] == pytest.approx(30.0)
    # pooled over the 6 frames: (4 x 10 + 2 x 30) / 6
    assert r.metrics["overall"]["joints"]["mpjpe_mm"] == pytest.approx(100 / 6)
    assert r.metrics["overall"]["mean_of_stores"]["mpjpe_mm"] == pytest.approx(20.0)
    assert math.isclose(r.metrics["overall"]["volume"]["iou"], 1.0)
    md = (tmp_path / "o" / "summary.md").read_text()
    assert "| res-2 |" in md and "| **all (pooled frames)** |  | 6 | 16.7 |" in md
