"""The PVH of the subject alone (semvol_cli.pipeline.pvh_people, imaging.people_mask): on a rendered
take of two people passing each other, the other person's capsules cleared from the mattes empty
its voxels and keep the subject's; painted over by the clean plate in the frames the labeller sees
(``OthersBlanked``), the fused joints of ``infer`` follow the subject instead of the other person."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from semvol_cli import api
from semvol_cli.detectors import Detection
from semvol_cli.detectors.cpm import DEFAULT_WEIGHTS as CPM_WEIGHTS
from semvol_cli.errors import CaptureError, ConfigError
from semvol_cli.imaging.mattes import MatteConfig
from semvol_cli.imaging.people_mask import capsule_footprint, others_footprint
from semvol_cli.io.capture import load_capture
from semvol_cli.io.joints2d_csv import read_joints2d_csv
from semvol_cli.io.joints_csv import read_joints_csv, write_joints_csv
from semvol_cli.io.stores import open_store, semvol_attrs
from semvol_cli.joints import JOINT_GROUPS, JOINT_NAMES
from semvol_cli.pipeline.fuse import fuse_with_labels
from semvol_cli.pipeline.infer import DEFAULT_MODEL, build_capture_pvh, infer_store, load_trained
from semvol_cli.pipeline.label import write_label_store
from semvol_cli.pipeline.labellers import make_labeller
from semvol_cli.pipeline.mattes import write_mattes_store
from semvol_cli.pipeline.pvh import PVHStoreConfig, build_pvh_store
from semvol_cli.pipeline.pvh_people import (
    OthersBlanked,
    PeopleExclusion,
    blank_others,
    every_person,
    people_outputs,
    person_labels,
)
from semvol_cli.pipeline.synth import write_synth_capture
from semvol_cli.synth.body import BodyModel
from semvol_cli.synth.config import SynthConfig
from semvol_cli.synth.rigs import ring_rig
from semvol_cli.testing import one_line_error, run_cli
from semvol_cli.volume.grid import GridConfig

pytest.importorskip("cv2")

HIPS = JOINT_NAMES.index("Hips")


def test_capsules_cover_the_bones_at_their_width():
    cam = ring_rig(4, radius=4.0, size=(320, 240)).cameras[0]
    rest = BodyModel.default().rest_joints26
    rest = rest - [rest[0, 0], rest[0, 1], 0.0]
    fp = capsule_footprint(cam, rest, radius_m=0.1)
    uv, depth = cam.project(rest)
    x, y = np.rint(uv).astype(int).T
    assert fp[y, x].all()  # every joint
    f = np.mean(np.diag(cam.matrix)[:2])
    row = fp[y[HIPS]]  # across the hips: about the hip bones' span plus two radii
    assert row.sum() > 2 * 0.1 * f / depth[HIPS]
    assert fp.mean() < 0.2
    assert not others_footprint(cam, None, [rest]).any()  # the subject unknown: nothing is cleared
    assert not others_footprint(cam, rest, [rest]).any()  # where the subject may be, nothing is cleared


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    root = tmp_path_factory.mktemp("pvh_people")
    cap = write_synth_capture(SynthConfig(seed=5, rig="ring4", size=(160, 90), start=40, max_frames=6, people=2,
                                          grid_resolution=16), root / "cap").path
    with load_capture(cap) as c:
        write_mattes_store(c, root / "mattes.zarr", config=MatteConfig())
        rig = c.rig
    return root, cap, rig


def _pvh(root: Path, rig, name: str, exclude=None):
    out = root / f"{name}.zarr"
    build_pvh_store(rig, root / "mattes.zarr", out, PVHStoreConfig(
        views=rig.names, grid_config=GridConfig(size_m=2.2, resolution=24), frames=[2, 3], exclude=exclude))
    return open_store(out, stage="pvh")


def _at(g, t: int, point: np.ndarray) -> float:
    voxel = semvol_attrs(g)["voxel_size_m"]
    i, j, k = np.rint((point - g["origin"][t]) / voxel).astype(int)
    return float(g["pvh"][t, 0, k, j, i]) if all(0 <= v < 24 for v in (i, j, k)) else float("nan")


def test_the_other_person_is_carved_out_and_the_subject_kept(take):
    root, cap, rig = take
    subject = read_joints_csv(cap / "joints3d.csv")[1]
    other = read_joints_csv(cap / "joints3d_P2.csv")[1]
    both = _pvh(root, rig, "both")
    alone = _pvh(root, rig, "alone", PeopleExclusion.from_files(cap / "joints3d.csv", [cap / "joints3d_P2.csv"]))
    assert semvol_attrs(alone)["people_mask"]["others"] == [str(cap / "joints3d_P2.csv")]
    for t, f in enumerate((2, 3)):
        spine = np.nanmean(other[f, :5], axis=0)  # the other person's trunk
        assert _at(both, t, spine) > 0.5 and _at(alone, t, spine) < 0.1
        kept = [_at(alone, t, subject[f, j]) for j in range(5)]  # the subject's trunk, as without the mask
        assert max(kept) > 0.9 and np.allclose(kept, [_at(both, t, subject[f, j]) for j in range(5)], atol=0.05)
    assert float(np.asarray(alone["pvh"][:, 0]).sum()) < 0.8 * float(np.asarray(both["pvh"][:, 0]).sum())


def test_an_exclusion_needs_other_people(take):
    _, cap, _ = take
    with pytest.raises(ConfigError, match="--other-joints"):
        PeopleExclusion.from_files(cap / "joints3d.csv", [])
    with pytest.raises(ConfigError, match="subject's own file"):
        PeopleExclusion.from_files(cap / "joints3d.csv", [cap / "joints3d.csv"])


def test_build_pvh_options(take, tmp_path):
    root, cap, _ = take
    r = run_cli("build-pvh", cap, "-m", root / "mattes.zarr", "-o", tmp_path / "p.zarr", "--resolution", "16",
                "--frames", "2:4", "--subject-joints", cap / "joints3d.csv", "--other-joints", cap / "joints3d_P2.csv")
    assert r.exit_code == 0, r.output
    assert semvol_attrs(open_store(tmp_path / "p.zarr", stage="pvh"))["people_mask"]["subject"] == str(
        cap / "joints3d.csv")
    r = run_cli("build-pvh", cap, "-m", root / "mattes.zarr", "-o", tmp_path / "q.zarr",
                "--other-joints", cap / "joints3d_P2.csv")
    assert "--subject-joints FILE" in one_line_error(r) and not (tmp_path / "q.zarr").exists()
    short = _people_csvs(cap, tmp_path, drop=3)  # P2's rows of frames 3-5 left out
    r = run_cli("build-pvh", cap, "-m", root / "mattes.zarr", "-o", tmp_path / "q.zarr", "--resolution", "16",
                "--frames", "2:4", "--subject-joints", short[0], "--other-joints", short[1])
    assert "j_P2.csv: no rows for frames 3 of" in one_line_error(r) and not (tmp_path / "q.zarr").exists()


def test_mattes_of_the_subject_alone(take, tmp_path):
    root, cap, rig = take
    exclude = PeopleExclusion.from_options(cap / "joints3d.csv", [cap / "joints3d_P2.csv"])
    with load_capture(cap, frames=lambda n: range(2, 4)) as c:
        write_mattes_store(c, tmp_path / "m.zarr", config=MatteConfig(), exclude=exclude)
    g = open_store(tmp_path / "m.zarr", stage="mattes")
    both = open_store(root / "mattes.zarr", stage="mattes")["matte"][2:4]
    alone = np.asarray(g["matte"][:])
    subject = read_joints_csv(cap / "joints3d.csv")[1]
    other = read_joints_csv(cap / "joints3d_P2.csv")[1]
    for t, f in enumerate((2, 3)):
        for v, cam in enumerate(rig):
            clear = others_footprint(cam, subject[f], [other[f]], radius_m=exclude.radius_m)
            assert not alone[t, v][clear].any()
            np.testing.assert_array_equal(alone[t, v][~clear], both[t, v][~clear])
    assert semvol_attrs(g)["people_mask"]["radius_m"] == exclude.radius_m
    assert PeopleExclusion.from_options(None, []) is None
    r = run_cli("infer", cap, "-o", tmp_path / "r.zarr", "--other-joints", cap / "joints3d_P2.csv")
    assert "--subject-joints FILE" in one_line_error(r)


class _Seen:
    """A labeller that records the frames it is given."""

    name, needs_frames, sides = "seen", True, "body"

    def __init__(self) -> None:
        self.frames: list[np.ndarray] = []

    def prepare(self, **_) -> None:
        pass

    def detect(self, frame, *, camera, index, matte=None) -> Detection:
        self.frames.append(frame)
        return Detection(keypoints=np.full((26, 3), np.nan))

    def describe(self) -> dict:
        return {"name": self.name}


def test_the_labeller_sees_the_clean_plate_where_the_others_are(take):
    _, cap, rig = take
    exclude = PeopleExclusion.from_files(cap / "joints3d.csv", [cap / "joints3d_P2.csv"])
    with load_capture(cap, frames=lambda n: range(2, 3)) as c:
        seen = _Seen()
        blanked = OthersBlanked(seen, exclude=exclude, rig=c.rig, plate=c.clean_plate)
        for cam in rig:
            (_, image), = c.iter_frames(cam.name, c.frames)
            blanked.detect(image, camera=cam.name, index=2)
            clear = exclude.footprint(2, cam)
            assert clear.any() and clear.mean() < 0.5
            np.testing.assert_array_equal(seen.frames[-1][clear], c.clean_plate(cam.name)[clear])
            np.testing.assert_array_equal(seen.frames[-1][~clear], image[~clear])
            assert exclude.blank(99, cam, image, c.clean_plate(cam.name)) is image  # no joints at frame 99
    assert blanked.describe()["others_blanked"]["others"] == [str(cap / "joints3d_P2.csv")]
    assert blanked.needs_frames and blanked.sides == "body" and blanked.detect(None, camera="cam_01", index=2)


@pytest.fixture(scope="module")
def passing(tmp_path_factory):
    """4 cameras at 320 x 180, 6 frames where the two people pass each other (the hips 0.7-0.8 m apart)."""
    if not DEFAULT_MODEL.is_file():
        pytest.skip("no packaged default model")
    root = tmp_path_factory.mktemp("infer_people")
    cap = write_synth_capture(SynthConfig(seed=5, rig="ring4", size=(320, 180), start=40, max_frames=6, people=2,
                                          grid_resolution=16), root / "cap").path
    return root, cap


@pytest.mark.slow
def test_infer_fuses_the_subjects_detections_not_the_other_persons(passing):
    root, cap = passing
    views = ["cam_01", "cam_02"]
    exclude = PeopleExclusion.from_files(cap / "joints3d.csv", [cap / "joints3d_P2.csv"])
    loaded = load_trained(None, device="cpu")
    truth = read_joints_csv(cap / "joints3d.csv")[1]

    def mpjpe(joints: np.ndarray) -> float:
        return float(np.nanmean(np.linalg.norm(joints - truth, axis=-1)))

    with load_capture(cap) as c:
        pvh = build_capture_pvh(c, views, root, loaded=loaded, label_for_fusion=True, exclude=exclude)
        infer_store(pvh, root / "result.zarr", loaded=loaded, rig=c.rig, labels=root / "labels.zarr")
        # the cpm on the same cleared mattes but the frames as they are: the other person's limbs in its crops
        write_label_store(c, root / "mattes.zarr", root / "unblanked.zarr", cameras=views,
                          backend=make_labeller("cpm", capture_root=c.root))
        rig = c.rig
    result = open_store(root / "result.zarr", stage="result")
    unblanked = fuse_with_labels(np.asarray(result["joints_lstm"][:]), np.asarray(result["frame_index"][:]),
                                 labels=root / "unblanked.zarr", rig=rig, views=views).joints
    # measured 2026-12-24: 64 mm, and 256 mm with the unblanked frames (the network's own: 94 mm)
    assert mpjpe(np.asarray(result["joints"][:])) < 0.09
    assert mpjpe(unblanked) > 0.18
    assert semvol_attrs(open_store(root / "labels.zarr", stage="labels"))["detector"].get("others_blanked")


def _people_csvs(cap: Path, into: Path, *, drop: int = 0, extra: bool = False) -> list[Path]:
    """The take's two people as ``j_P1.csv`` (the subject) and ``j_P2.csv``, the last ``drop`` rows of
    P2 left out, or a row beyond the take's frames added (``extra``)."""
    out = []
    for name, truth in (("j_P1.csv", "joints3d.csv"), ("j_P2.csv", "joints3d_P2.csv")):
        frames, joints = read_joints_csv(cap / truth)
        if name == "j_P2.csv":
            frames, joints = frames[:len(frames) - drop], joints[:len(joints) - drop]
            if extra:
                frames, joints = np.append(frames, frames[-1] + 10), np.concatenate([joints, joints[-1:]])
        write_joints_csv(into / name, frames, joints)
        out.append(into / name)
    return out


def test_every_person_is_the_subject_once(take, tmp_path):
    _, cap, rig = take
    paths = _people_csvs(cap, tmp_path)
    assert person_labels(paths) == ["P1", "P2"]
    assert person_labels([Path("anna.csv"), Path("ben.csv")]) == ["anna", "ben"]
    assert people_outputs(tmp_path / "result.zarr", paths) == [tmp_path / "result_P1.zarr", tmp_path / "result_P2.zarr"]
    first, second = every_person(paths)
    cam = rig.cameras[0]
    truth = [read_joints_csv(p)[1][2] for p in paths]
    (u1, v1), (u2, v2) = (np.rint(cam.project(t[HIPS:HIPS + 1])[0][0]).astype(int) for t in truth)
    # frame 2: the first person's exclusion clears the second one's hips and keeps its own, and the other way round
    assert first.footprint(2, cam)[v2, u2] and not first.footprint(2, cam)[v1, u1]
    assert second.footprint(2, cam)[v1, u1] and not second.footprint(2, cam)[v2, u2]
    assert first.sources["others"] == [str(paths[1])] and second.sources["subject"] == str(paths[1])
    with pytest.raises(ConfigError, match="two or more"):
        every_person(paths[:1])
    with pytest.raises(ConfigError, match="named 'j_P1'"):
        every_person([paths[0], tmp_path / "x" / "j_P1.csv"])


def test_a_persons_csv_of_another_take_is_refused(take, tmp_path):
    _, cap, _ = take
    short = _people_csvs(cap, tmp_path, drop=2)
    with pytest.raises(CaptureError, match=r"j_P2.csv: no rows for frames 4, 5 of .*triangulate --people all"):
        PeopleExclusion.from_files(short[0], short[1:]).check_frames(range(6), take=cap, frame_count=6)
    PeopleExclusion.from_files(short[0], short[1:]).check_frames(range(4), take=cap, frame_count=6)  # frames 0-3
    (tmp_path / "b").mkdir()
    beyond = _people_csvs(cap, tmp_path / "b", extra=True)
    with pytest.raises(CaptureError, match=r"j_P2.csv: frames 15 are beyond the 6 frames of .*another take"):
        PeopleExclusion.from_files(beyond[0], beyond[1:]).check_frames(range(6), take=cap, frame_count=6)


def test_infer_people_joints_refusals(take, tmp_path):
    _, cap, _ = take
    paths = _people_csvs(cap, tmp_path, drop=2)
    r = run_cli("infer", cap, "-o", tmp_path / "r.zarr", "--people-joints", paths[0])
    assert "give every person's joints CSV" in one_line_error(r)
    r = run_cli("infer", cap, "-o", tmp_path / "r.zarr", "--people-joints", paths[0], "--people-joints", paths[1],
                "--subject-joints", paths[0], "--other-joints", paths[1])
    assert "not both" in one_line_error(r)
    (tmp_path / "r_P2.zarr").mkdir()
    r = run_cli("infer", cap, "-o", tmp_path / "r.zarr", "--people-joints", paths[0], "--people-joints", paths[1])
    assert "r_P2.zarr" in one_line_error(r)  # every person's store is checked before any work
    if DEFAULT_MODEL.is_file():
        r = run_cli("infer", cap, "-o", tmp_path / "s.zarr", "--people-joints", paths[0], "--people-joints", paths[1])
        assert "j_P2.csv: no rows for frames 4, 5" in one_line_error(r)
        assert not list(tmp_path.glob("s_*.zarr"))
    with pytest.raises(TypeError, match="subject_joints"):
        api.infer_people(cap, tmp_path / "t.zarr", paths, subject_joints=paths[0])


def test_label_paints_the_others_over_for_a_detector_of_the_frames(take):
    _, cap, rig = take
    exclude = PeopleExclusion.from_files(cap / "joints3d.csv", [cap / "joints3d_P2.csv"])
    with load_capture(cap, frames=lambda n: range(2, 3)) as c:
        seen = _Matte()
        blanked = blank_others(seen, exclude, c)
        cam = rig.cameras[1]
        matte = np.ones((cam.height, cam.width), np.float32)
        blanked.detect(None, camera=cam.name, index=2, matte=matte)
        clear = exclude.footprint(2, cam)
        assert clear.any() and not seen.mattes[-1][clear].any() and seen.mattes[-1][~clear].all() and matte.all()
        assert blank_others(seen, None, c) is seen
        with pytest.raises(ConfigError, match="'keypoints' detector does not look at the frames.*--subject"):
            blank_others(_Files(), exclude, c)


class _Matte(_Seen):
    """A labeller that records the mattes it is given."""

    def __init__(self) -> None:
        super().__init__()
        self.mattes: list[np.ndarray] = []

    def detect(self, frame, *, camera, index, matte=None) -> Detection:
        self.mattes.append(matte)
        return super().detect(frame, camera=camera, index=index, matte=matte)


class _Files(_Seen):
    """Imported keypoints: a labeller that does not look at the pixels."""

    name, needs_frames = "keypoints", False


def _nearer_the_other(cap: Path, labels: Path, views: list[str], frames: slice = slice(None)) -> tuple[int, int]:
    """(detected joints, those nearer the other person's true 2D joints than the subject's) of a labels store
    of the take's ``frames``."""
    kp = np.asarray(open_store(labels, stage="labels")["keypoints"][:])
    seen = near = 0
    for c, cam in enumerate(views):
        subject = read_joints2d_csv(cap / "ground_truth" / "joints2d" / f"{cam}.csv")[1][frames]
        other = read_joints2d_csv(cap / "ground_truth" / "joints2d_P2" / f"{cam}.csv")[1][frames]
        ok = kp[:, c, :, 2] > 0
        uv = kp[:, c, :, :2]
        seen += int(ok.sum())
        near += int((ok & (np.linalg.norm(uv - other, axis=-1) < np.linalg.norm(uv - subject, axis=-1))).sum())
    return seen, near


@pytest.mark.slow
def test_label_with_the_cpm_sees_the_subject_alone(passing, tmp_path):
    _, cap = passing
    r = run_cli("label", cap, "-o", tmp_path / "l.zarr", "--detector", "cpm", "--views", "cam_01,cam_02",
                "--subject-joints", cap / "joints3d.csv", "--other-joints", cap / "joints3d_P2.csv")
    assert r.exit_code == 0, r.output
    seen, near = _nearer_the_other(cap, tmp_path / "l.zarr", ["cam_01", "cam_02"])
    # measured 2026-12-24: 28 of 312 joints nearer the other person, 124 of 312 with the frames as they are
    assert seen > 250 and near < 0.15 * seen
    detector = semvol_attrs(open_store(tmp_path / "l.zarr", stage="labels"))["detector"]
    assert detector["others_blanked"]["others"] == [str(cap / "joints3d_P2.csv")]


@pytest.mark.slow
def test_infer_every_person_of_the_take(passing, tmp_path):
    _, cap = passing
    paths = _people_csvs(cap, tmp_path)
    r = run_cli("infer", cap, "-o", tmp_path / "res.zarr", "--views", "cam_01,cam_02",
                "--people-joints", paths[0], "--people-joints", paths[1])
    assert r.exit_code == 0, r.output
    assert f"{tmp_path / 'res_P2.zarr'}: {paths[1]}'s joints" in " ".join(r.output.split())
    truths = [read_joints_csv(cap / t)[1] for t in ("joints3d.csv", "joints3d_P2.csv")]
    for person, (own, other) in enumerate((truths, truths[::-1]), start=1):
        out = tmp_path / f"P{person}.csv"
        assert run_cli("export-joints", tmp_path / f"res_P{person}.zarr", "-o", out).exit_code == 0
        joints = read_joints_csv(out)[1]
        # measured 2026-12-24: P1 63 mm and P2 88 mm of their own joints, 730 mm of the other's
        assert np.nanmean(np.linalg.norm(joints - own, axis=-1)) < 0.13
        assert np.nanmean(np.linalg.norm(joints - other, axis=-1)) > 0.5
        mask = semvol_attrs(open_store(tmp_path / f"res_P{person}.zarr", stage="result"))["people_mask"]
        assert mask["subject"] == str(paths[person - 1]) and mask["others"] == [str(paths[2 - person])]
    assert not (tmp_path / "res.zarr").exists()  # only the people's stores


def _at_all(g, t: int, point: np.ndarray) -> np.ndarray:
    """(channels,) the PVH's channels at the voxel of ``point`` in its position ``t``; NaN outside the grid."""
    voxel = semvol_attrs(g)["voxel_size_m"]
    n = g["pvh"].shape[-1]
    i, j, k = np.rint((point - g["origin"][t]) / voxel).astype(int)
    inside = all(0 <= v < n for v in (i, j, k))
    return np.asarray(g["pvh"][t, :, k, j, i]) if inside else np.full(g["pvh"].shape[1], np.nan)


@pytest.mark.slow
@pytest.mark.skipif(not CPM_WEIGHTS.is_file(), reason="no packaged cpm weights")
def test_label_with_the_others_blanked_then_build_pvh_of_the_subject(take, tmp_path):
    """The chain ``label --subject-joints --other-joints`` -> ``build-pvh --labels``: the labels are the
    subject's (the other person painted over), and the semantic PVH holds the subject, not the other one."""
    root, cap, _ = take
    people = ["--subject-joints", cap / "joints3d.csv", "--other-joints", cap / "joints3d_P2.csv"]
    labels, pvh = tmp_path / "labels.zarr", tmp_path / "pvh.zarr"
    r = run_cli("label", cap, "-o", labels, "--detector", "cpm", "-m", root / "mattes.zarr", "--frames", "2:4",
                *people)
    assert r.exit_code == 0, r.output
    views = semvol_attrs(open_store(labels, stage="labels"))["cameras"]
    seen, near = _nearer_the_other(cap, labels, views, frames=slice(2, 4))
    # measured 2026-12-24: 18 of 208 joint detections nearer the other person (67 of 208 unpainted)
    assert seen > 150 and near < 0.15 * seen
    r = run_cli("build-pvh", cap, "-m", root / "mattes.zarr", "--labels", labels, "--semantic", "parts", "-o", pvh,
                "--resolution", "24", "--frames", "2:4", *people)
    assert r.exit_code == 0, r.output
    g = open_store(pvh, stage="pvh")
    meta = semvol_attrs(g)
    assert meta["semantic"]["labels"] == str(labels)
    assert meta["people_mask"]["others"] == [str(cap / "joints3d_P2.csv")]
    subject = read_joints_csv(cap / "joints3d.csv")[1]
    other = read_joints_csv(cap / "joints3d_P2.csv")[1]
    groups = meta["channel_names"]
    right = counted = 0
    for t, f in enumerate(np.asarray(g["frame_index"][:])):
        at_other = np.stack([_at_all(g, t, other[f, j]) for j in range(26)])
        assert np.nanmax(at_other) < 0.1  # no channel holds the other person anywhere
        at_subject = np.stack([_at_all(g, t, subject[f, j]) for j in range(26)])
        assert np.nanmax(at_subject[:5, 0]) > 0.9  # the subject's trunk
        for j, name in enumerate(JOINT_NAMES):
            if at_subject[j, 0] >= 0.25:  # in the hull: its strongest part is its joint's group
                counted += 1
                right += groups[1 + int(np.argmax(at_subject[j, 1:]))] == f"part:{_group_of(name)}"
    # measured 2026-12-24: 13 of 17 joints in the hull in their group's part (11 of 17 with unpainted labels)
    assert counted >= 12 and right >= 0.6 * counted


def _group_of(joint: str) -> str:
    return next(name for name, joints in JOINT_GROUPS if joint in joints)
