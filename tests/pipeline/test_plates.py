"""Clean plates estimated with the performer left out (semvol_cli.pipeline.plates): on a take whose
performer stands still in most frames, the plain temporal median keeps the performer and the matte
loses it; guided by the performer's detections, the plate is the room and the matte the performer."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import StoreError
from semvol_cli.imaging.mattes import MatteConfig
from semvol_cli.io.capture import load_capture
from semvol_cli.io.joints2d_csv import read_joints2d_csv
from semvol_cli.io.stores import open_store, semvol_attrs
from semvol_cli.joints import MIRROR, N_JOINTS
from semvol_cli.pipeline.label import write_label_store
from semvol_cli.pipeline.labellers import GroundTruthDetector
from semvol_cli.pipeline.mattes import write_mattes_store
from semvol_cli.pipeline.plates import PlateGuide, guided_plate, read_plate_guide
from semvol_cli.testing import edited_store, run_cli

EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
CAMS = ("cam_01", "cam_02")
#: the take: the example's frame 0 eight times (the performer stands still), then four frames of the walk
SOURCE_FRAMES = (0, 0, 0, 0, 0, 0, 0, 0, 8, 14, 20, 26)


def _keypoints(camera: str) -> np.ndarray:
    """(len(SOURCE_FRAMES), 26, 3): the true 2D joints of the take's frames, confidence 1."""
    frames, uv, _ = read_joints2d_csv(EXAMPLE / "ground_truth" / "joints2d" / f"{camera}.csv")
    row = {int(f): i for i, f in enumerate(frames)}
    kp = np.ones((len(SOURCE_FRAMES), N_JOINTS, 3))
    kp[..., :2] = uv[[row[f] for f in SOURCE_FRAMES]]
    return kp


@pytest.fixture(scope="module")
def still_take(tmp_path_factory) -> Path:
    """A capture folder without clean plates whose performer stands still for 8 of its 12 frames."""
    root = tmp_path_factory.mktemp("still") / "take"
    root.mkdir()
    for name in ("calibration.toml", "capture.toml"):
        shutil.copy(EXAMPLE / name, root / name)
    for cam in sorted(c.name for c in (EXAMPLE / "images").iterdir()):  # every camera of the calibration
        (root / "images" / cam).mkdir(parents=True)
        for i, f in enumerate(SOURCE_FRAMES):
            shutil.copy(EXAMPLE / "images" / cam / f"{f:04d}.jpg", root / "images" / cam / f"{i:04d}.jpg")
    (root / "ground_truth" / "joints2d").mkdir(parents=True)  # the true 2D joints, for GroundTruthDetector
    for cam in CAMS:
        lines = (EXAMPLE / "ground_truth" / "joints2d" / f"{cam}.csv").read_text().splitlines()
        rows = {int(line.split(",", 1)[0]): line.split(",", 1)[1] for line in lines[1:]}
        text = "\n".join([lines[0], *(f"{i},{rows[f]}" for i, f in enumerate(SOURCE_FRAMES))]) + "\n"
        (root / "ground_truth" / "joints2d" / f"{cam}.csv").write_text(text)
    return root


def _guide() -> PlateGuide:
    return PlateGuide(path=Path("truth"), frames=np.arange(len(SOURCE_FRAMES)),
                      keypoints={c: _keypoints(c) for c in CAMS})


def test_the_guided_plate_is_the_room_where_the_plain_median_keeps_the_performer(still_take):
    import cv2

    with load_capture(still_take) as cap:
        for cam in CAMS:
            truth = cv2.imread(str(EXAMPLE / "background" / f"{cam}.png")).astype(int)
            plain = cap.clean_plate(cam).astype(int)
            guided = guided_plate(cap, cam, _guide())
            wrong = np.abs(plain - truth).max(axis=-1) > 40  # where the plain median holds the performer
            assert wrong.sum() > 300
            err_plain = np.abs(plain - truth)[wrong].mean()
            err_guided = np.abs(guided.plate.astype(int) - truth)[wrong].mean()
            assert err_guided < 0.1 * err_plain, (cam, err_plain, err_guided)
            assert guided.frames == len(SOURCE_FRAMES) and guided.masked_frames == len(SOURCE_FRAMES)
            assert guided.held_share == 0.0  # the walk leaves the stance: no pixel is covered in all 12 frames


def test_a_guide_drawing_the_same_masks_reuses_the_plate_and_other_detections_make_their_own(still_take):
    guide = _guide()
    swapped = PlateGuide(path=Path("swapped"), frames=guide.frames,  # the sides labelled the other way round
                         keypoints={c: kp[:, list(MIRROR)] for c, kp in guide.keypoints.items()})
    moved = PlateGuide(path=Path("moved"), frames=guide.frames,
                       keypoints={c: kp + [6.0, 0.0, 0.0] for c, kp in guide.keypoints.items()})
    with load_capture(still_take) as cap:
        first = guided_plate(cap, "cam_01", guide)
        assert guided_plate(cap, "cam_01", swapped).plate is first.plate  # the same masks: not estimated again
        other = guided_plate(cap, "cam_01", moved).plate
        assert guided_plate(cap, "cam_02", guide).plate is not first.plate
    with load_capture(still_take) as fresh:  # what each guide gives on its own
        np.testing.assert_array_equal(guided_plate(fresh, "cam_01", moved).plate, other)
        np.testing.assert_array_equal(guided_plate(fresh, "cam_01", swapped).plate, first.plate)
    assert not np.array_equal(other, first.plate)


def test_mattes_guided_by_the_detections_hold_the_still_performer(still_take, tmp_path):
    with load_capture(still_take) as cap:
        write_mattes_store(cap, tmp_path / "plain.zarr", config=MatteConfig(), cameras=list(CAMS))
        write_mattes_store(cap, tmp_path / "guided.zarr", config=MatteConfig(), cameras=list(CAMS),
                           plate_guide=_guide())
    with load_capture(EXAMPLE, frames=lambda n: range(1)) as cap:  # the true plates: the reference matte
        write_mattes_store(cap, tmp_path / "truth.zarr", config=MatteConfig(), cameras=list(CAMS))
    ref = np.asarray(open_store(tmp_path / "truth.zarr", stage="mattes")["matte"][0]) > 127
    plain_store = open_store(tmp_path / "plain.zarr", stage="mattes")
    guided_store = open_store(tmp_path / "guided.zarr", stage="mattes")
    plain, guided = (np.asarray(s["matte"][0]) > 127 for s in (plain_store, guided_store))

    def iou(a, b):
        return (a & b).sum() / max((a | b).sum(), 1)

    assert iou(plain, ref) < 0.2  # the still performer is in the plain plate: the matte loses it (0.0)
    assert iou(guided, ref) > 0.9  # 0.955
    block = semvol_attrs(guided_store)
    assert block["clean_plates"] == {c: "estimated, performer left out" for c in CAMS}
    assert set(block["plate_guide"]["held_share"]) == set(CAMS)
    assert "plate_guide" not in semvol_attrs(plain_store)


def test_a_labels_store_is_read_as_a_guide_and_checked_against_the_capture(still_take, tmp_path):
    with load_capture(still_take, frames=lambda n: range(3)) as cap:
        write_mattes_store(cap, tmp_path / "m.zarr", config=MatteConfig(), cameras=list(CAMS))
        write_label_store(cap, tmp_path / "m.zarr", tmp_path / "l.zarr", cameras=list(CAMS),
                          backend=GroundTruthDetector(capture_root=still_take))
        guide = read_plate_guide(tmp_path / "l.zarr", cap, ["cam_02", "cam_07"])  # cam_07 is not labelled: left out
        assert list(guide.keypoints) == ["cam_02"] and guide.keypoints["cam_02"].shape == (3, N_JOINTS, 3)
        np.testing.assert_array_equal(guide.frames, [0, 1, 2])
        assert guided_plate(cap, "cam_02", guide).masked_frames == 3
        with pytest.raises(StoreError, match=r"has no labels of camera\(s\) cam_05"):
            read_plate_guide(tmp_path / "l.zarr", cap, ["cam_05"])
        with edited_store(tmp_path / "l.zarr") as g:  # labelled on frames of another size
            g.attrs["semvol"] = {**dict(g.attrs["semvol"]), "image_sizes": [[320, 180], [640, 360]]}
        with pytest.raises(StoreError, match="cam_02.* are 640x360 px, not 320x180"):
            read_plate_guide(tmp_path / "l.zarr", cap, ["cam_02"])
    with load_capture(EXAMPLE, frames=lambda n: range(3)) as cap:  # its cameras have clean plates: not read
        assert read_plate_guide(tmp_path / "nothing.zarr", cap, list(CAMS)) is None


def test_semvol_mattes_plate_labels_guides_the_estimated_plates(still_take, tmp_path):
    with load_capture(still_take) as cap:
        write_mattes_store(cap, tmp_path / "m.zarr", config=MatteConfig(), cameras=list(CAMS))
        write_label_store(cap, tmp_path / "m.zarr", tmp_path / "l.zarr", cameras=list(CAMS),
                          backend=GroundTruthDetector(capture_root=still_take))
    r = run_cli("mattes", still_take, "--views", ",".join(CAMS), "--plate-labels", tmp_path / "l.zarr",
                "-o", tmp_path / "guided.zarr")
    assert r.exit_code == 0, r.output
    guided = open_store(tmp_path / "guided.zarr", stage="mattes")
    plain = open_store(tmp_path / "m.zarr", stage="mattes")
    assert semvol_attrs(guided)["clean_plates"]["cam_01"] == "estimated, performer left out"
    assert (np.asarray(guided["matte"][0]) > 127).sum() > 20 * max((np.asarray(plain["matte"][0]) > 127).sum(), 1)
    r = run_cli("mattes", still_take, "--plate-labels", tmp_path / "nothing.zarr", "-o", tmp_path / "x.zarr")
    assert r.exit_code == 1 and "nothing.zarr does not exist" in r.output
    assert not (tmp_path / "x.zarr").exists()


def test_infer_without_labels_estimates_the_plates_again_without_the_labellers_performer(still_take, tmp_path):
    """No clean plate and no --labels: the mattes are made again with plates guided by the labeller's
    own detections, so the still performer is in the PVH's mattes (the plain plate had lost it)."""
    from semvol_cli.pipeline.infer import build_capture_pvh, load_trained

    loaded = load_trained(None, device="cpu")
    with load_capture(still_take) as cap:
        pvh = build_capture_pvh(cap, list(CAMS), tmp_path, loaded=loaded, label_for_fusion=True)
    with load_capture(EXAMPLE, frames=lambda n: range(1)) as cap:
        write_mattes_store(cap, tmp_path / "truth.zarr", config=MatteConfig(), cameras=list(CAMS))
    ref = np.asarray(open_store(tmp_path / "truth.zarr", stage="mattes")["matte"][0]) > 127
    plain = np.asarray(open_store(tmp_path / "mattes.zarr", stage="mattes")["matte"][0]) > 127
    guided_store = open_store(tmp_path / "mattes_guided.zarr", stage="mattes")
    guided = np.asarray(guided_store["matte"][0]) > 127
    assert semvol_attrs(guided_store)["plate_guide"]["labels"].endswith("labels.zarr")

    def iou(a, b):
        return (a & b).sum() / max((a | b).sum(), 1)

    assert iou(plain, ref) < 0.2 and iou(guided, ref) > 0.8
    assert semvol_attrs(open_store(pvh, stage="pvh"))["mattes"].endswith("mattes_guided.zarr")
