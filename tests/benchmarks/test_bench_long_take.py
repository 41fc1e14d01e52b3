"""``benchmarks/bench_long_take.py``: its ping-pong clip, its log reading and its report, on known answers."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.io.bvh import read_bvh
from semvol_cli.synth.config import DEFAULT_MOTION
from semvol_cli.synth.kinematics import true_fps
from semvol_cli.synth.motion import load_motion
from tests.benchmarks.conftest import import_script


@pytest.fixture(scope="module")
def bench():
    return import_script("bench_long_take.py")


def test_the_ping_pong_clip_plays_forward_then_backward_without_a_doubled_turn(bench, tmp_path):
    src = read_bvh(DEFAULT_MOTION)
    n = src.n_frames
    dest = tmp_path / "walk-pingpong.bvh"
    assert bench.ping_pong_bvh(DEFAULT_MOTION, dest, frames=2 * n + 10, fps=120.0) == 2 * n + 10
    out = read_bvh(dest)
    body = src.motion[1:]  # frame 0 left out (drop_first)
    m = len(body)
    assert out.n_frames == 2 * n + 10
    np.testing.assert_allclose(out.motion[:m], body)  # forward
    np.testing.assert_allclose(out.motion[m:2 * m - 1], body[::-1][1:])  # backward, the last frame once
    np.testing.assert_allclose(out.motion[2 * m - 1:], body[1:out.n_frames - 2 * m + 2])  # forward again
    assert true_fps(out) == (120.0, "header")
    assert out.joints[0].name == src.joints[0].name and len(out.joints) == len(src.joints)


def test_the_ping_pong_clip_loads_as_a_motion_of_its_length(bench, tmp_path):
    dest = tmp_path / "walk-pingpong.bvh"
    bench.ping_pong_bvh(DEFAULT_MOTION, dest, frames=900, fps=120.0)
    clip = load_motion(dest, fps=30.0)
    assert clip.n_frames == 225  # 900 frames of 1/120 s resampled to 30 fps: frames 0, 4, ... 896
    assert clip.source.fps_reason == "header" and not clip.source.dropped_tpose_frame
    assert np.isfinite(clip.heads).all()


def test_the_stages_are_read_off_the_log_lines(bench):
    assert bench.stage_ended("INFO     wrote mattes store /tmp/x/mattes.zarr") == "mattes"
    assert bench.stage_ended("INFO     wrote labels store /tmp/x/labels.zarr") == "label"
    assert bench.stage_ended("INFO     wrote pvh store /tmp/x/pvh.zarr") == "build-pvh"
    assert bench.stage_ended("INFO     joints refined from the rays of /tmp/x (cam_01)") == "network+lstm+refine"
    assert bench.stage_ended("INFO     wrote result store /tmp/r.zarr") == "fusion+write"
    assert bench.stage_ended("INFO     read 900 frames x 2 cameras from T; wrote mattes M") is None
    assert bench.stage_ended("         /tmp/wrote result store") is None  # a continued line


def test_the_report_gives_each_peaks_growth_per_1000_frames(bench):
    def run(frames, peak, label):
        stages = dict.fromkeys(bench.STAGES, 300.0) | {"label": label, "network+lstm+refine": peak}
        return bench.InferRun(frames=frames, wall_s=frames / 10, peak_mb=peak, stage_peak_mb=stages,
                              stage_wall_s=dict.fromkeys(bench.STAGES, 1.0))

    assert bench.growth_per_1000([300, 900], [1000.0, 1003.0]) == pytest.approx(5.0)
    text = bench.report([run(300, 1000.0, 350.0), run(900, 1006.0, 362.0), run(1800, 1015.0, 380.0)])
    lines = text.splitlines()
    assert lines[2] == "| 300 | 30.0 | 10.00 | 1000 | 300 | 350 | 300 | 1000 | 300 |"
    assert "peak RSS growth: 10.0 MB per 1000 frames" in lines[-1]
    assert "1033 MB at 3600 frames" in lines[-1]  # 1000 + 10 x 3.3
    assert "label 20.0" in lines[-1] and "mattes 0.0" in lines[-1]
