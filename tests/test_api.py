"""semvol_cli.api: docs/api.md's script runs as written, without Typer or Rich, and writes the joints
the CLI writes; the functions raise SemvolErrors."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from semvol_cli import api
from semvol_cli.errors import ConfigError, OutputExistsError, SemvolError, StoreNotFoundError
from semvol_cli.io.calibration import write_calibration
from semvol_cli.io.joints_csv import read_joints_csv, write_joints_csv
from semvol_cli.io.keypoints import write_openpose_json
from semvol_cli.joints import N_JOINTS
from semvol_cli.pipeline.infer import DEFAULT_MODEL
from semvol_cli.pipeline.infer_request import person_requests
from semvol_cli.synth.body import BodyModel
from semvol_cli.synth.rigs import ring_rig

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "semvol_cli" / "data" / "example_capture"

needs_model = pytest.mark.skipif(not DEFAULT_MODEL.is_file(), reason="no packaged volumetric model")

#: runs the script, then fails if it loaded the CLI's libraries
RUNNER = ("import runpy, sys; runpy.run_path('take.py', run_name='__main__'); "
          "loaded = [m for m in ('typer', 'rich', 'click') if m in sys.modules]; "
          "sys.exit(f'the script loaded {loaded}' if loaded else 0)")


def _env() -> dict[str, str]:
    """This checkout first on the path of a subprocess."""
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def doc_script() -> str:
    """The first ```python block of docs/api.md."""
    found = re.search(r"```python\n(.*?)```", (ROOT / "docs" / "api.md").read_text(), re.S)
    assert found, "docs/api.md has no ```python block"
    return found.group(1)


@pytest.fixture(scope="module")
def script_run(tmp_path_factory) -> Path:
    """The folder docs/api.md's script ran in."""
    here = tmp_path_factory.mktemp("script")
    (here / "take.py").write_text(doc_script())
    done = subprocess.run([sys.executable, "-c", RUNNER], cwd=here, env=_env(), capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "3 frames, 3 with a subject: result.zarr" in done.stdout
    return here


def test_doc_script_is_short():
    lines = [line for line in doc_script().splitlines() if line.strip()]
    assert len(lines) <= 12


@needs_model
def test_doc_script_writes_a_result_meshes_and_joints(script_run):
    assert (script_run / "result.zarr" / "zarr.json").is_file()
    meshes = sorted((script_run / "meshes").glob("frame_*.obj"))
    assert [m.name for m in meshes] == ["frame_000000.obj", "frame_000001.obj", "frame_000002.obj"]
    frames, joints = read_joints_csv(script_run / "joints.csv")
    assert frames.tolist() == [0, 1, 2] and joints.shape == (3, 26, 3)
    assert np.isfinite(joints[:, 0]).all()  # the hips of every frame
    read_frames, read = api.read_joints(script_run / "result.zarr")
    assert read_frames.tolist() == [0, 1, 2]
    np.testing.assert_allclose(read, joints, atol=1e-6)  # the CSV holds 6 decimals of a metre


@needs_model
def test_doc_script_joints_equal_the_clis(script_run, tmp_path):
    assert 'cams=2, frames="0:3"' in doc_script(), "docs/api.md's call changed: change the CLI call below too"
    for args in (("infer", EXAMPLE, "-o", tmp_path / "result.zarr", "--cams", "2", "--frames", "0:3"),
                 ("export-joints", tmp_path / "result.zarr", "-o", tmp_path / "joints.csv")):
        done = subprocess.run([sys.executable, "-m", "semvol_cli", *map(str, args)], env=_env(), capture_output=True,
                              text=True, timeout=300)  # a fresh process, as the script's
        assert done.returncode == 0, done.stderr[-3000:]
    cli_frames, cli_joints = read_joints_csv(tmp_path / "joints.csv")
    frames, joints = read_joints_csv(script_run / "joints.csv")
    assert frames.tolist() == cli_frames.tolist()
    assert np.isfinite(cli_joints).sum() == np.isfinite(joints).sum() > 0
    # the stores' joints to 1e-6 m ...
    _, stored = api.read_joints(script_run / "result.zarr")
    _, cli_stored = api.read_joints(tmp_path / "result.zarr")
    np.testing.assert_allclose(stored, cli_stored, atol=1e-6, rtol=0)
    # ... and the CSVs, rounded to 6 decimals: a value on a rounding edge may differ by one last digit
    np.testing.assert_allclose(joints, cli_joints, atol=1e-6 + 1e-9, rtol=0)


@needs_model
def test_errors_are_semvol_errors(script_run, tmp_path):
    with pytest.raises(OutputExistsError, match="joints.csv"):
        api.export_joints(script_run / "result.zarr", script_run / "joints.csv")
    with pytest.raises(ConfigError, match="--joints 'best'"):
        api.read_joints(script_run / "result.zarr", joints="best")
    with pytest.raises(StoreNotFoundError):
        api.export_mesh(tmp_path / "missing.zarr", tmp_path / "meshes")
    assert not (tmp_path / "meshes").exists()
    with pytest.raises(ConfigError, match="--tta"):
        api.infer(EXAMPLE, tmp_path / "result.zarr", tta=5)
    with pytest.raises(SemvolError):
        api.mattes(tmp_path / "no_capture", tmp_path / "mattes.zarr")


def test_triangulate_detection_files_with_a_cleanup_config(tmp_path):
    rig = ring_rig(3, radius=3.5, size=(640, 480))
    write_calibration(rig, tmp_path / "calibration.toml")
    truth = np.repeat(BodyModel.default().rest_joints26[None], 6, axis=0)
    for cam in rig:
        uv, _ = cam.project(truth.reshape(-1, 3))
        kp = np.concatenate([uv.reshape(6, N_JOINTS, 2), np.full((6, N_JOINTS, 1), 0.9)], -1)
        (tmp_path / "pose" / cam.name).mkdir(parents=True)
        for f in range(6):
            write_openpose_json(tmp_path / "pose" / cam.name / f"{f:04d}.json", kp[f][None],
                                keypoint_format="semvol26")
    def butterworth(fps):  # a calibration alone has no frame rate: None
        return api.CleanupConfig(filter="butterworth", cutoff_hz=4.0, fps=fps)

    with pytest.raises(ConfigError, match="frame rate"):
        api.triangulate(None, tmp_path / "b.csv", keypoints=tmp_path / "pose",
                        calibration=tmp_path / "calibration.toml", cleanup=butterworth)
    assert not (tmp_path / "b.csv").exists()
    (result,) = api.triangulate(None, tmp_path / "j.csv", keypoints=tmp_path / "pose",
                                calibration=tmp_path / "calibration.toml",
                                cleanup=api.CleanupConfig(fill_gaps=2), views="cam_01,cam_02")
    assert result.path == tmp_path / "j.csv" and result.views == ("cam_01", "cam_02")
    frames, joints = read_joints_csv(result.path)
    assert frames.tolist() == list(range(6))
    np.testing.assert_allclose(joints, truth, atol=1e-4)  # exact detections: the true joints


def test_infer_takes_the_other_peoples_joints_to_clear_from_the_mattes(tmp_path, monkeypatch):
    with pytest.raises(ConfigError, match="--subject-joints"):
        api.infer(EXAMPLE, tmp_path / "result.zarr", other_joints=[EXAMPLE / "joints3d.csv"])
    other = tmp_path / "other.csv"  # a second person 3 m away
    frames, joints = read_joints_csv(EXAMPLE / "joints3d.csv")
    write_joints_csv(other, frames, joints + np.array([3.0, 0.0, 0.0]))
    requests = []
    monkeypatch.setattr(api, "run_infer", lambda request, progress: requests.append(request))
    api.infer(EXAMPLE, tmp_path / "result.zarr", subject_joints=EXAMPLE / "joints3d.csv", other_joints=[str(other)])
    api.infer(EXAMPLE, tmp_path / "result.zarr")
    assert requests[0].exclude is not None and requests[1].exclude is None


def test_infer_people_makes_a_request_per_person(tmp_path, monkeypatch):
    frames, joints = read_joints_csv(EXAMPLE / "joints3d.csv")
    people = [tmp_path / "j_P1.csv", tmp_path / "j_P2.csv"]
    for k, path in enumerate(people):  # two people 3 m apart
        write_joints_csv(path, frames, joints + np.array([3.0 * k, 0.0, 0.0]))
    asked = []
    monkeypatch.setattr(api, "run_infer_people", lambda request, progress: asked.append(request))
    api.infer_people(EXAMPLE, tmp_path / "result.zarr", people, cams=3)
    (request,) = asked
    assert request.people == tuple(people) and request.cams == 3 and request.exclude is None
    first, second = person_requests(request)
    assert (first.output, second.output) == (tmp_path / "result_P1.zarr", tmp_path / "result_P2.zarr")
    assert first.exclude.sources["subject"] == str(people[0]) and second.exclude.sources["others"] == [str(people[0])]
    assert first.cams == second.cams == 3 and not first.people
    with pytest.raises(TypeError, match="unexpected keyword arguments \\['camz'\\]"):
        api.infer_people(EXAMPLE, tmp_path / "result.zarr", people, camz=3)
