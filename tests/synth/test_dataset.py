"""The TotalCapture-like dataset builder: grouping, split, subjects, resuming."""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import ConfigError, MotionError, OutputExistsError
from semvol_cli.synth.config import DEFAULT_MOTION
from semvol_cli.testing import mocap_folder
from semvol_cli.training.synth_dataset import PRESETS, group_of, plan_dataset, write_dataset

SHARED_MOCAP = Path(__file__).resolve().parents[2].parent / "shared" / "mocap"


@pytest.fixture(scope="module")
def mocap(tmp_path_factory) -> Path:
    """The shared mocap folder (with its MANIFEST) when present, else copies of the bundled clip."""
    return mocap_folder(tmp_path_factory.mktemp("mocap"))


@pytest.fixture(scope="module")
def dataset(mocap, tmp_path_factory):
    plan = plan_dataset(tmp_path_factory.mktemp("ds") / "set", mocap, preset="tiny", seed=1)
    return plan, write_dataset(plan)


def test_actions_map_onto_the_totalcapture_groups():
    expected = {
        "walking": "Walking", "jumping (forward hops), turning": "Walking", "sports: basketball dribble": "Walking",
        "acting: punch/strike": "Acting", "acting/sport: swordplay": "Acting",
        "climbing, sitting, dangling legs, lowering to ground": "Acting", "climbing, jumping down": "Acting",
        "acting: bend over, scoop up, lift arm": "ROM", "gesturing: wash self": "ROM",
        "dancing (salsa, partner of 61_05)": "Freestyle", "dancing (Indian)": "Freestyle",
        "sports/martial arts (karate side kick)": "Freestyle", "": "Freestyle", "juggling": "Freestyle",
    }
    assert {a: group_of(a) for a in expected} == expected


@pytest.mark.skipif(not (SHARED_MOCAP / "MANIFEST.csv").is_file(), reason="shared/mocap is not present")
def test_plan_of_the_shared_mocap_follows_totalcapture(tmp_path):
    plan = plan_dataset(tmp_path / "ds", SHARED_MOCAP, preset="medium", seed=0)
    seqs = {s.name: s for s in plan.sequences}
    assert {s.group for s in plan.sequences} == {"ROM", "Walking", "Freestyle", "Acting"}
    assert sorted(n for n, s in seqs.items() if s.held_out) == ["Acting3", "Freestyle3", "Walking2"]
    assert len(plan.sequences) == 25 and seqs["Walking5"].clip == "cmu_mb/02_01.bvh"
    split = plan.split()
    assert {p.split("/")[0] for p in split["train"]} == {"S1", "S2", "S3"}
    assert {p.split("/")[0] for p in split["test_unseen"]} == {"S4", "S5"}
    assert {p.split("/")[1] for p in split["test_seen"]} == {"Acting3", "Freestyle3", "Walking2"}
    assert {p.split("/")[1] for p in split["test_unseen"]} == {"Acting3", "Freestyle3", "Walking2"}
    assert len(split["train"]) == 3 * 22 and len(split["test_seen"]) == 9 and len(split["test_unseen"]) == 6
    assert all(c.frames == min(150, plan.clip_frames[c.clip]) for c in plan.captures)
    assert all(0 <= c.start <= plan.clip_frames[c.clip] - c.frames for c in plan.captures)


def test_the_hd_preset_is_the_compact_plan_at_twice_the_image_size(tmp_path, mocap):
    compact = plan_dataset(tmp_path / "a", mocap, preset="compact", seed=0)
    hd = plan_dataset(tmp_path / "b", mocap, preset="compact-hd", seed=0)
    assert hd.preset.size == (640, 360) and compact.preset.size == (320, 180)
    assert hd.captures == compact.captures and hd.subjects == compact.subjects
    assert {k: v for k, v in vars(hd.preset).items() if k not in ("name", "size")} == {
        k: v for k, v in vars(compact.preset).items() if k not in ("name", "size")}


def test_a_plan_made_again_reads_an_unchanged_clip_once_and_a_changed_one_again(tmp_path, monkeypatch):
    import os

    import semvol_cli.training.synth_dataset as sd

    read, load = [], sd.load_motion
    monkeypatch.setattr(sd, "load_motion", lambda path, **kw: read.append(Path(path).name) or load(path, **kw))
    folder = tmp_path / "mocap"
    folder.mkdir()
    for name in ("a_walk.bvh", "b_walk.bvh"):
        shutil.copy(DEFAULT_MOTION, folder / name)
        st = (folder / name).stat()
        os.utime(folder / name, ns=(st.st_atime_ns, st.st_mtime_ns - 10**10))  # written 10 s ago
    first = plan_dataset(tmp_path / "a", folder, preset="small", seed=0)
    assert sorted(read) == ["a_walk.bvh", "b_walk.bvh"]
    again = plan_dataset(tmp_path / "b", folder, preset="small", seed=0)
    assert len(read) == 2 and again.clip_frames == first.clip_frames and again.captures == first.captures
    lines = DEFAULT_MOTION.read_text().splitlines()  # b: 100 frames fewer
    header = lines.index("MOTION")
    frames = int(lines[header + 1].split(":")[1])
    body = lines[:header + 1] + [f"Frames: {frames - 100}"] + lines[header + 2:len(lines) - 100]
    (folder / "b_walk.bvh").write_text("\n".join(body) + "\n")
    changed = plan_dataset(tmp_path / "c", folder, preset="small", seed=0)
    assert read[2:] == ["b_walk.bvh"]  # just written: read at every plan
    assert changed.clip_frames["b_walk.bvh"] < first.clip_frames["b_walk.bvh"] == changed.clip_frames["a_walk.bvh"]

def test_subjects_are_distinct(dataset):
    plan, _ = dataset
    heights = sorted(s["body_shape"]["height_m"] for s in plan.subjects)
    girths = sorted(s["body_shape"]["girth"] for s in plan.subjects)
    assert [s["name"] for s in plan.subjects] == ["S1", "S2", "S3", "S4", "S5"]
    assert (np.diff(heights) > 0.015).all()  # one in each fifth of 1.50-1.95 m
    assert (np.diff(girths) > 0.015).all()
    assert len({s["subject_seed"] for s in plan.subjects}) == 5


def test_tiny_dataset_writes_the_split_and_its_captures(dataset):
    plan, res = dataset
    meta = tomllib.loads((plan.out / "dataset.toml").read_text(encoding="utf-8"))
    assert meta["complete"] is True and meta["preset"] == "tiny" and meta["seed"] == 1
    split = meta["split"]
    assert len(split["train"]) == 3 and len(split["test_seen"]) == 3 and len(split["test_unseen"]) == 2
    assert sorted(res.written) == sorted(split["train"] + split["test_seen"] + split["test_unseen"])
    for path in res.written:
        cap = plan.out / path
        assert (cap / "calibration.toml").is_file() and (cap / "ground_truth" / "occupancy.zarr").is_dir()
        info = tomllib.loads((cap / "capture.toml").read_text(encoding="utf-8"))
        assert info["subject"] == path.split("/")[0]
        assert len(list((cap / "images").iterdir())) == 4  # tiny: 4 cameras
    # the same subject looks the same in every sequence; the studio is the same for all captures
    subject = [tomllib.loads((plan.out / p / "capture.toml").read_text(encoding="utf-8"))["synth"]
               for p in res.written if p.startswith("S1/")]
    assert len(subject) == 2 and subject[0]["appearance"] == subject[1]["appearance"]
    assert subject[0]["body"] == subject[1]["body"] and subject[0]["lighting"] != subject[1]["lighting"]
    calibs = {(plan.out / p / "calibration.toml").read_text() for p in res.written}
    assert len(calibs) == 1


def test_resuming_skips_complete_captures_and_remakes_deleted_ones(dataset, mocap):
    plan, _ = dataset
    again = plan_dataset(plan.out, mocap, preset="tiny", seed=1)
    res = write_dataset(again)
    assert res.written == () and len(res.skipped) == len(plan.captures)
    victim = plan.out / plan.captures[-1].path
    before = (victim / "joints3d.csv").read_bytes()
    shutil.rmtree(victim)
    (victim.parent / f".{victim.name}.partial").mkdir()  # an interrupted run's leftover is not complete
    frames = []
    res = write_dataset(again, advance=frames.append)
    assert res.written == (plan.captures[-1].path,)
    assert (victim / "joints3d.csv").read_bytes() == before  # the same capture again
    assert sum(frames) == plan.total_frames and not list(victim.parent.glob(".*partial"))


def test_a_folder_of_another_dataset_is_refused(dataset, mocap):
    plan, _ = dataset
    other = plan_dataset(plan.out, mocap, preset="tiny", seed=2)
    with pytest.raises(OutputExistsError, match="--overwrite"):
        write_dataset(other)


def test_bad_inputs(tmp_path, mocap):
    with pytest.raises(ConfigError, match="size preset"):
        plan_dataset(tmp_path / "x", mocap, preset="huge")
    with pytest.raises(ConfigError, match="no such mocap folder"):
        plan_dataset(tmp_path / "x", tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(MotionError, match="no .bvh files"):
        plan_dataset(tmp_path / "x", tmp_path / "empty")
    assert {"tiny", "small", "compact", "medium", "large"} <= set(PRESETS)  # scripts may register more


def test_without_a_manifest_every_clip_is_one_group(tmp_path):
    for name in ("x.bvh", "y.bvh", "z.bvh", "w.bvh"):
        shutil.copy(DEFAULT_MOTION, tmp_path / name)
    plan = plan_dataset(tmp_path / "ds", tmp_path, preset="small", seed=0)
    assert {s.group for s in plan.sequences} == {"Freestyle"}
    assert [s.name for s in plan.sequences if s.held_out] == ["Freestyle3"]
    assert not plan.manifest and plan.captures[0].frames == 60
