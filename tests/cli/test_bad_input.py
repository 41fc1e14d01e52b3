"""Damaged and degenerate inputs a user may hand the CLI: one line naming the file and the fix,
exit 1, nothing written (found by a hostile-input review of 2026-12-22)."""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
import zarr

from semvol_cli.io.capture import load_capture
from semvol_cli.io.stores import record_manifest
from semvol_cli.pipeline.infer import DEFAULT_MODEL
from semvol_cli.pipeline.label import write_label_store
from semvol_cli.pipeline.labellers import make_labeller
from semvol_cli.testing import edited_store, one_line_error
from semvol_cli.testing import run_cli as run

EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"


@pytest.fixture(scope="module")
def stores(tmp_path_factory) -> dict[str, Path]:
    """A PVH store on the packaged model's grid, its result, and a truth labels store (4 frames)."""
    from semvol_cli.pipeline.infer import build_capture_pvh, load_trained

    if not DEFAULT_MODEL.is_file():
        pytest.skip("no packaged default model")
    root = tmp_path_factory.mktemp("bad_input")
    with load_capture(EXAMPLE, frames=slice(0, 4)) as cap:
        pvh = build_capture_pvh(cap, ["cam_01", "cam_02"], root, loaded=load_trained(None))
        write_label_store(cap, None, root / "truth.zarr", backend=make_labeller("truth", capture_root=EXAMPLE),
                          cameras=["cam_01", "cam_02"])
    r = run("infer", pvh, "-o", root / "result.zarr")
    assert r.exit_code == 0, r.output
    return {"pvh": pvh, "result": root / "result.zarr", "labels": root / "truth.zarr"}


def _copy(src: Path, dst: Path) -> zarr.Group:
    shutil.copytree(src, dst)
    return zarr.open_group(str(dst), mode="r+")


def _chunk_files(array_folder: Path) -> list[Path]:
    """The chunk files of an array, whatever its chunk key layout (``c/0/0`` folders or ``c.0.0`` files)."""
    return sorted(f for f in array_folder.rglob("*") if f.is_file() and f.name != "zarr.json")


def test_non_finite_pvh_values_or_origins_are_refused(stores, tmp_path):
    # a float32 PVH store as an older semvol wrote it (a quantised store cannot hold NaN)
    vol = np.asarray(zarr.open_group(str(stores["pvh"]), mode="r")["pvh"][:], dtype=np.float32) / 255
    vol[1] = np.nan
    shutil.copytree(stores["pvh"], tmp_path / "nan.zarr")
    with edited_store(tmp_path / "nan.zarr") as g:
        del g["pvh"]
        g.create_array("pvh", data=vol, chunks=(1, 1, *vol.shape[2:]), dimension_names=("t", "c", "z", "y", "x"))
    msg = one_line_error(run("infer", tmp_path / "nan.zarr", "-o", tmp_path / "r.zarr"))
    assert "nan.zarr: frame 1 has values that are not finite" in msg and "semvol build-pvh" in msg
    assert not (tmp_path / "r.zarr").exists()
    g = _copy(stores["pvh"], tmp_path / "orig.zarr")
    origin = g["origin"][:]
    origin[2] = np.nan
    g["origin"][:] = origin
    record_manifest(tmp_path / "orig.zarr")
    msg = one_line_error(run("infer", tmp_path / "orig.zarr", "-o", tmp_path / "r.zarr"))
    assert "the grid origin of frame 2 is not finite" in msg and not (tmp_path / "r.zarr").exists()
    msg = one_line_error(run("export-mesh", tmp_path / "orig.zarr", "-o", tmp_path / "meshes"))
    assert "frame 2 has a grid origin that is not finite" in msg and not (tmp_path / "meshes").exists()


def test_a_result_store_missing_an_array_or_its_chunks(stores, tmp_path):
    shutil.rmtree(_copy(stores["result"], tmp_path / "r.zarr").store.root / "joints")
    msg = one_line_error(run("export-joints", tmp_path / "r.zarr", "-o", tmp_path / "j.csv"))
    assert "damaged 'result' store: it has no joints array" in msg and "semvol infer" in msg
    # a lost chunk file (a partial copy) is counted against the store's manifest, not read as fill values
    _copy(stores["result"], tmp_path / "c.zarr")
    (lost,) = _chunk_files(tmp_path / "c.zarr" / "joints")
    lost.unlink()
    msg = one_line_error(run("export-joints", tmp_path / "c.zarr", "-o", tmp_path / "c.csv"))
    assert "c.zarr is incomplete: 1 chunk file(s) of array 'joints' are missing" in msg
    assert "rerun `semvol infer`" in msg
    assert not (tmp_path / "c.csv").exists()


def test_labels_without_any_detection_are_refused_by_triangulate(stores, tmp_path):
    g = _copy(stores["labels"], tmp_path / "none.zarr")
    g["keypoints"][:] = np.nan
    record_manifest(tmp_path / "none.zarr")
    msg = one_line_error(run("triangulate", EXAMPLE, "--labels", tmp_path / "none.zarr", "-o", tmp_path / "t.csv"))
    assert "none.zarr: no joint has detections" in msg and "nothing to triangulate" in msg
    assert not (tmp_path / "t.csv").exists()


def test_outputs_inside_a_file_and_a_file_where_a_folder_goes(stores, tmp_path):
    (tmp_path / "afile").write_text("x")
    for args in (("export-joints", stores["result"]), ("export-mesh", stores["result"]),
                 ("infer", stores["pvh"]), ("mattes", EXAMPLE, "--frames", "0:2")):
        msg = one_line_error(run(*args, "-o", tmp_path / "afile" / "out"))
        assert "afile is a file, not a folder" in msg, args
    msg = one_line_error(run("export-mesh", stores["result"], "-o", tmp_path / "afile", "--overwrite"))
    assert "is a file and this command writes a folder there" in msg
    assert (tmp_path / "afile").read_text() == "x" and not list(tmp_path.glob(".afile*"))


def test_option_and_path_mistakes(stores, tmp_path, caplog):
    msg = one_line_error(run("infer", EXAMPLE, "--views", "cam_01,cam_01", "-o", tmp_path / "r.zarr"))
    assert "--views 'cam_01,cam_01' names cam_01 more than once" in msg
    msg = one_line_error(run("mattes", stores["pvh"], "-o", tmp_path / "m.zarr"))
    assert "is a zarr store, not a capture folder" in msg
    msg = one_line_error(run("export-joints", stores["result"], "-o", tmp_path / "j.trc", "-f", "trc", "--fps", "0"))
    assert "--fps 0: give the take's frame rate" in msg
    # a capture without a calibration: the error alone (capture.toml is not probed as a calibration)
    cap = tmp_path / "nocal"
    shutil.copytree(EXAMPLE, cap, ignore=shutil.ignore_patterns("calibration.toml", "ground_truth"))
    with caplog.at_level(logging.WARNING):
        msg = one_line_error(run("inspect", cap))
    assert "no calibration found" in msg and not [r for r in caplog.records if "capture.toml" in r.getMessage()]


def _damage_a_chunk(store: Path, array: str, dest: Path) -> Path:
    import os

    shutil.copytree(store, dest)
    chunks = sorted(p for p in (dest / array).rglob("*") if p.is_file() and p.name != "zarr.json")
    os.truncate(chunks[len(chunks) // 2], 7)  # a truncated copy or a full disk
    return dest


def test_a_damaged_chunk_is_named_with_its_store_and_array_and_the_stage_that_remakes_it(stores, tmp_path):
    cases = (("result", "joints", ("export-joints", "{s}", "-o", tmp_path / "j.csv"), "semvol infer"),
             ("pvh", "pvh", ("infer", "{s}", "-o", tmp_path / "r.zarr"), "semvol build-pvh"),
             ("labels", "keypoints", ("triangulate", EXAMPLE, "-l", "{s}", "-o", tmp_path / "t.csv"),
              "semvol label"))
    for key, array, args, remake in cases:
        bad = _damage_a_chunk(stores[key], array, tmp_path / f"bad_{key}.zarr")
        line = [str(a).replace("{s}", str(bad)) for a in args]
        out = one_line_error(run(*line))  # its size is not the manifest's: refused on opening, no chunk read
        assert f"{bad} is damaged: chunk " in out and f"of array '{array}' is of 7 bytes where" in out, out
        assert f"rerun the stage that made it (`{remake}`)" in out, out
        record_manifest(bad)  # damaged before its manifest was recorded: the codec's failure is named instead
        r = run(*line)
        out = one_line_error(r)
        assert f"its '{array}' array is damaged" in out and str(bad) in out and remake in out, out
        assert "Task was destroyed" not in r.output and "Event loop is closed" not in r.output
    assert not (tmp_path / "j.csv").exists() and not (tmp_path / "r.zarr").exists()


def test_exported_joints_go_into_a_new_folder_and_an_unwritable_one_is_one_line(stores, tmp_path):
    r = run("export-joints", stores["result"], "-o", tmp_path / "new" / "deeper" / "j.csv")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "new" / "deeper" / "j.csv").is_file()
    assert not list((tmp_path / "new" / "deeper").glob(".*partial"))
    if not Path("/proc/self").is_dir():
        pytest.skip("needs Linux /proc, where no folder can be made even by root")
    out = one_line_error(run("export-joints", stores["result"], "-o", "/proc/semvol-nope/j.trc"))
    assert "/proc/semvol-nope" in out and "check the path" in out


def test_export_mesh_refuses_levels_outside_a_probability_and_keeps_a_good_folder(stores, tmp_path):
    good = tmp_path / "meshes"
    r = run("export-mesh", stores["result"], "-o", good)
    assert r.exit_code == 0, r.output
    before = sorted(p.name for p in good.iterdir())
    assert any(n.endswith(".obj") for n in before)
    for level in ("0", "1", "-1", "2", "nan"):
        out = one_line_error(run("export-mesh", stores["result"], "-o", good, "--overwrite", "--level", level))
        assert "--level" in out and "(0, 1)" in out
    for smooth in ("-3", "100000"):
        out = one_line_error(run("export-mesh", stores["result"], "-o", good, "--overwrite", "--smooth", smooth))
        assert f"--smooth {smooth}" in out
    assert sorted(p.name for p in good.iterdir()) == before


def test_a_store_with_nothing_at_the_level_writes_no_empty_folder(stores, tmp_path):
    empty = tmp_path / "empty.zarr"
    shutil.copytree(stores["result"], empty)
    with edited_store(empty) as g:
        g["volume"][:] = 0
    out = one_line_error(run("export-mesh", empty, "-o", tmp_path / "m", "--shape", "volume"))
    assert "no mesh written" in out and not (tmp_path / "m").exists()


def test_triangulate_names_bad_confidence_and_threshold_options(stores, tmp_path):
    for option, value in (("--min-conf", "nan"), ("--min-conf", "2"), ("--threshold-px", "0"),
                          ("--threshold-px", "-5")):
        out = one_line_error(run("triangulate", EXAMPLE, "-l", stores["labels"], "-o", tmp_path / "t.csv",
                                 option, value))
        assert f"{option} {float(value)}" in out and "labels" not in out.split("error:")[1][:20]
    assert not (tmp_path / "t.csv").exists()


def test_overwrite_replaces_only_what_the_command_writes(stores, tmp_path):
    capture = tmp_path / "capture"
    shutil.copytree(EXAMPLE, capture)
    project = tmp_path / "project"
    project.mkdir()
    shutil.copytree(stores["result"], project / "result.zarr")
    pvh = tmp_path / "pvh.zarr"
    shutil.copytree(stores["pvh"], pvh)
    before = {p: sorted(q.name for q in p.iterdir()) for p in (capture, project, pvh)}
    calib = (capture / "calibration.toml").read_text()
    cases = (("export-mesh", stores["result"], "-o", capture), ("export-mesh", project / "result.zarr", "-o", project),
             ("export-mesh", pvh, "-o", pvh), ("infer", pvh, "-o", pvh),
             ("evaluate", project / "result.zarr", "-o", project, "--no-plots"),
             ("evaluate-2d", project / "result.zarr", "-o", project / "result.zarr", "--labels", stores["labels"]),
             ("export-joints", stores["result"], "-o", capture / "calibration.toml"),
             ("triangulate", EXAMPLE, "-l", stores["labels"], "-o", capture / "calibration.toml"),
             ("example-capture", project))
    for args in cases:
        out = one_line_error(run(*args, "--overwrite"))
        assert "semvol will not replace it" in out or "holds the input" in out, (args, out)
    assert {p: sorted(q.name for q in p.iterdir()) for p in before} == before
    assert (capture / "calibration.toml").read_text() == calib
    # an output of the command's own kind is still replaced
    r = run("export-joints", stores["result"], "-o", tmp_path / "j.csv")
    assert r.exit_code == 0 and run("export-joints", stores["result"], "-o", tmp_path / "j.csv",
                                    "--overwrite").exit_code == 0
    assert run("export-mesh", stores["result"], "-o", tmp_path / "m").exit_code == 0
    r = run("export-mesh", stores["result"], "-o", tmp_path / "m", "--overwrite")
    assert r.exit_code == 0, r.output


def test_infer_options_out_of_range_are_one_line_with_exit_1(stores, tmp_path):
    for args, message in ((("--device", "foo"), "--device 'foo'"), (("--smooth-s", "1e9"), "--smooth-s 1000000000.0"),
                          (("--fuse-agree", "-1"), "--fuse-agree -1.0"), (("--gap-fill-s", "nan"), "--gap-fill-s nan"),
                          (("--lone-ray-m", "inf"), "--lone-ray-m inf")):
        out = one_line_error(run("infer", stores["pvh"], "-o", tmp_path / "r.zarr", *args))
        assert message in out, out
    assert not (tmp_path / "r.zarr").exists()


def test_a_model_with_non_finite_weights_is_refused(stores, tmp_path):
    import torch

    data = torch.load(DEFAULT_MODEL, map_location="cpu", weights_only=True)
    name = next(k for k, v in data["model"].items() if v.is_floating_point() and v.numel() > 1)
    data["model"][name] = data["model"][name].clone().fill_(float("nan"))
    torch.save(data, tmp_path / "diverged.pt")
    out = one_line_error(run("infer", stores["pvh"], "-o", tmp_path / "r.zarr", "--model", tmp_path / "diverged.pt"))
    assert "not finite" in out and "diverged" in out and not (tmp_path / "r.zarr").exists()
    del data["model"][name]
    torch.save(data, tmp_path / "cut.pt")
    out = one_line_error(run("infer", stores["pvh"], "-o", tmp_path / "r.zarr", "--model", tmp_path / "cut.pt"))
    assert "do not fit its own config" in out


def test_labels_of_other_frames_than_the_take_are_refused_by_infer(stores, tmp_path):
    with load_capture(EXAMPLE) as cap:
        write_label_store(cap, None, tmp_path / "later.zarr", backend=make_labeller("truth", capture_root=EXAMPLE),
                          cameras=["cam_01", "cam_02"], frames=range(10, 13))
    out = one_line_error(run("infer", stores["pvh"], "-o", tmp_path / "r.zarr", "--labels", tmp_path / "later.zarr"))
    assert "none in common" in out and "10, 11, 12" in out and "0, 1, 2, 3" in out
    assert not (tmp_path / "r.zarr").exists()


def test_an_input_inside_the_output_folder_is_never_replaced(stores, tmp_path):
    folder = tmp_path / "mm"
    assert run("export-mesh", stores["result"], "-o", folder, "--frames", "0:2").exit_code == 0
    shutil.copytree(stores["result"], folder / "r.zarr")
    out = one_line_error(run("export-mesh", folder / "r.zarr", "-o", folder, "--overwrite"))
    assert "holds the input" in out and (folder / "r.zarr" / "zarr.json").is_file()


@pytest.mark.skipif(not hasattr(__import__("signal"), "SIGTERM") or shutil.which("semvol") is None,
                    reason="needs POSIX signals and the semvol console script")
def test_sigterm_cleans_up_like_ctrl_c(tmp_path):
    import signal
    import subprocess
    import time

    out = tmp_path / "run" / "r.zarr"
    out.parent.mkdir()
    proc = subprocess.Popen(["semvol", "infer", str(EXAMPLE), "-o", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not list(out.parent.glob(".semvol-infer-*")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    if proc.poll() is not None:
        pytest.skip("infer finished before it could be interrupted")
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=120)
    assert proc.returncode != 0
    assert not list(out.parent.iterdir()), sorted(p.name for p in out.parent.iterdir())


def test_export_joints_takes_the_format_from_the_suffix_and_refuses_a_contradiction(stores, tmp_path):
    assert run("export-joints", stores["result"], "-o", tmp_path / "j.trc").exit_code == 0
    assert (tmp_path / "j.trc").read_text().startswith("PathFileType")
    for name, fmt in (("a.trc", "csv"), ("b.csv", "trc")):
        out = one_line_error(run("export-joints", stores["result"], "-o", tmp_path / name, "-f", fmt))
        assert f"--format {fmt}" in out and not (tmp_path / name).exists()


def test_a_file_output_without_a_known_suffix_is_replaced_but_never_an_input_kind(stores, tmp_path):
    for _ in range(2):
        r = run("export-joints", stores["result"], "-o", tmp_path / "joints", "-f", "csv", "--overwrite")
        assert r.exit_code == 0, r.output
    (tmp_path / "notes.txt").write_text("a Qualisys calibration, perhaps")
    out = one_line_error(run("export-joints", stores["result"], "-o", tmp_path / "notes.txt", "-f", "csv",
                             "--overwrite"))
    assert "may be a capture's" in out and (tmp_path / "notes.txt").read_text().startswith("a Qualisys")


def test_start_view_without_cams_is_refused_where_it_would_be_ignored(stores, tmp_path):
    out = one_line_error(run("triangulate", EXAMPLE, "-l", stores["labels"], "-o", tmp_path / "t.csv",
                             "--start-view", "cam_02"))
    assert "--start-view cam_02 applies with --cams" in out
    out = one_line_error(run("triangulate", EXAMPLE, "-l", stores["labels"], "-o", tmp_path / "t.csv",
                             "--start-view", "cam_02", "--views", "cam_01,cam_02"))
    assert "--start-view" in out
