"""``semvol evaluate`` through the CLI: a run on a hand-built result store and the one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.stores import create_store, open_store, semvol_attrs
from semvol_cli.metrics import resample_volume
from semvol_cli.testing import one_line_error, run_cli
from semvol_cli.volume.grid import GridConfig, VoxelGrid

pytest.importorskip("cv2")
EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
FRAMES = [0, 1, 2]


def _store(path: Path, stage: str, *, offset=(0.0, 0.0, 0.02), res: int = 16) -> Path:
    """A store on the truth: joints = truth + offset (20 mm), volume = true occupancy resampled."""
    occ = open_store(EXAMPLE / "ground_truth" / "occupancy.zarr", stage="occupancy")
    b = semvol_attrs(occ)
    cfg = GridConfig(size_m=2.2, resolution=res)
    vols, origins = [], []
    for f in FRAMES:
        src = VoxelGrid(origin=occ["origin"][f], voxel_size=b["voxel_size_m"], shape=tuple(b["grid_shape"]))
        g = cfg.grid_at(src.centre)
        origins.append(g.origin)
        vols.append(resample_volume(occ["occupancy"][f], src, g))
    gt = read_joints_csv(EXAMPLE / "joints3d.csv")[1][FRAMES] + np.asarray(offset)
    arrays = {"origin": np.stack(origins), "present": np.ones(len(FRAMES), bool),
              "frame_index": np.array(FRAMES, np.int64)}
    if stage == "result":
        arrays |= {"joints": gt, "joints_raw": gt}
    attrs = {"channel_names": ["occupancy"], "voxel_size_m": cfg.voxel_size, "grid_size_m": 2.2,
             "grid_shape": [res] * 3, "cameras": ["cam_03", "cam_04"], "capture": str(EXAMPLE)}
    with create_store(path, stage=stage, overwrite=True, attrs=attrs) as g:
        vol = np.stack(vols)[:, None]
        g.create_array("volume" if stage == "result" else "pvh", shape=vol.shape, chunks=(1, 1, res, res, res),
                       dtype="float32")[:] = vol
        for k, v in arrays.items():
            g.create_array(k, shape=v.shape, chunks=v.shape, dtype=v.dtype)[:] = v
    return path


@pytest.fixture(scope="module")
def result(tmp_path_factory) -> Path:
    return _store(tmp_path_factory.mktemp("cli") / "take.zarr", "result")


def test_evaluate_writes_the_report(result, tmp_path):
    out = tmp_path / "eval"
    r = run_cli("evaluate", result, "-o", out, "--no-reference", "--frames", "1", "--pck", "10,25", "--camera",
                "cam_05", "--resample", "nearest")
    assert r.exit_code == 0, r.output
    text = " ".join(r.output.split())
    assert "MPJPE 20.0 mm" in text and "IoU 1.000" in text
    md = (out / "summary.md").read_text()
    assert "PCK@10 (%) | PCK@25 (%)" in md and "| 20.0 | 0.0 | 0.0 | 100.0 | – | 1.000 |" in md
    m = json.loads((out / "metrics.json").read_text())
    assert m["options"]["resample"] == "nearest" and m["options"]["thresholds_mm"] == [10.0, 25.0]
    assert m["stores"][0]["result"] == str(result)
    assert sorted(p.name for p in (out / "take").iterdir()) == ["joints_f0001_cam_05.png", "per_frame_error.png",
                                                               "per_joint_error.png", "volumes_f0001.png"]
    # an existing output is kept unless --overwrite
    assert "--overwrite" in one_line_error(run_cli("evaluate", result, "-o", out, "--no-plots"))
    assert run_cli("evaluate", result, "-o", out, "--no-plots", "--no-reference", "--overwrite").exit_code == 0
    assert not (out / "take").exists()


def test_evaluate_one_line_errors(result, tmp_path):
    out = tmp_path / "o"
    pvh = _store(tmp_path / "p.zarr", "pvh")
    msg = one_line_error(run_cli("evaluate", pvh, "-o", out))
    assert "p.zarr is a 'pvh' store; this command needs a 'result' store (made by `semvol infer`)" in msg
    msg = one_line_error(run_cli("evaluate", tmp_path / "none.zarr", "-o", out))
    assert "none.zarr does not exist" in msg
    msg = one_line_error(run_cli("evaluate", result, "-o", out, "--truth", tmp_path))
    assert "has no joints3d.csv" in msg and "semvol synth capture" in msg
    msg = one_line_error(run_cli("evaluate", result, "-o", out, "--truth", "a", "--truth", "b"))
    assert "given 2 times for 1 stores" in msg
    msg = one_line_error(run_cli("evaluate", result, "-o", out, "--frames", "9", "--no-reference"))
    assert "--frames 9" in msg and "has no such frame" in msg
    msg = one_line_error(run_cli("evaluate", result, "-o", out, "--pck", "5,x"))
    assert "--pck" in msg
    msg = one_line_error(run_cli("evaluate", result, "-o", out, "--camera", "cam_99", "--no-reference"))
    assert "cam_99" in msg and "cam_01" in msg
    msg = one_line_error(run_cli("evaluate", result, "-o", out, "--reference-pvh", result))
    assert "is a 'result' store; this command needs a 'pvh' store" in msg
    assert not out.exists()


def test_help_lists_evaluate():
    r = run_cli("--help")
    assert r.exit_code == 0 and "evaluate" in r.output
