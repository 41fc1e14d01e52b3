"""``semvol build-pvh --labels --semantic``: the analytic example capture with exact part labels
(every pixel labelled by the capsule it sees), the store's channels, and each bad input."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.io.stores import open_store
from semvol_cli.joints import JOINT_GROUPS, JOINT_NAMES, N_JOINTS
from semvol_cli.testing import one_line_error
from semvol_cli.testing import run_cli as run

FRAMES, SIZE = 3, (192, 108)

#: the example body's parts and the joint whose label each one carries
PART_JOINT = {
    "upper_leg_l": "LeftUpLeg", "lower_leg_l": "LeftFoot", "foot_l": "LeftToeBase",
    "upper_leg_r": "RightUpLeg", "lower_leg_r": "RightFoot", "foot_r": "RightToeBase",
    "upper_arm_l": "LeftArm", "lower_arm_l": "LeftHand", "upper_arm_r": "RightArm",
    "lower_arm_r": "RightHand", "torso_l": "Spine1", "torso_r": "Spine1", "neck": "Neck",
    "head": "HeadEnd",
}
GROUP_OF = {j: name for name, joints in JOINT_GROUPS for j in joints}
PART_NAMES = [f"part:{n}" for n, _ in JOINT_GROUPS]






def exact_labels(cam, body) -> np.ndarray:
    """(H, W) uint8: the label of the part each pixel centre's ray meets first."""
    from semvol_cli.synth.analytic import intersect_rays

    yy, xx = np.mgrid[0:cam.height, 0:cam.width]
    rays = cam.pixel_rays(np.stack([xx, yy], -1).reshape(-1, 2).astype(float))
    _, part, _ = intersect_rays(body, cam.center, rays)
    codes = np.array([JOINT_NAMES.index(PART_JOINT[n]) + 1 for n in body.part_names] + [0], np.uint8)
    return codes[part].reshape(cam.height, cam.width)


def part_masks(body, group: str, pts: np.ndarray, margin: float):
    """The voxels inside the body's parts of a group, and those within ``margin`` of them."""
    if group == "head":
        h = body.head
        return (np.linalg.norm((pts - h.centre) / h.radii, axis=-1) <= 1.0,
                np.linalg.norm((pts - h.centre) / (h.radii + margin), axis=-1) <= 1.0)
    dist = np.full(pts.shape[:-1], np.inf)
    for cap in body.capsules:
        if GROUP_OF[PART_JOINT[cap.name]] == group:
            seg = cap.p1 - cap.p0
            s = np.clip(((pts - cap.p0) @ seg) / (seg @ seg), 0, 1)
            dist = np.minimum(dist, np.linalg.norm(pts - (cap.p0 + s[..., None] * seg), axis=-1) - cap.radius)
    return dist <= 0, dist <= margin


def write_labels(path, rig, bodies, *, cameras=None, frames=None, size=SIZE):
    from semvol_cli.io.stores import create_store

    cams = [rig[n] for n in (cameras or rig.names)]
    frames = list(range(len(bodies))) if frames is None else frames
    lab = np.zeros((len(frames), len(cams), size[1], size[0]), np.uint8)
    for t, f in enumerate(frames):
        for c, cam in enumerate(cams):
            lab[t, c, :cam.height, :cam.width] = exact_labels(cam, bodies[f])
    attrs = {"cameras": [c.name for c in cams], "image_sizes": [list(size)] * len(cams),
             "joint_names": list(JOINT_NAMES), "label_encoding": "uint8: 0 background, j + 1 = joint j"}
    with create_store(path, stage="labels", overwrite=False, attrs=attrs) as g:
        g.create_array("labels", data=lab, chunks=(1, 1, size[1], size[0]),
                       dimension_names=("t", "camera", "y", "x"))
        g.create_array("keypoints", data=np.full((len(frames), len(cams), N_JOINTS, 3), np.nan, np.float32))
        g.create_array("frame_index", data=np.asarray(frames, np.int64), dimension_names=("t",))
    return path


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    from semvol_cli.io.calibration import read_calibration
    from semvol_cli.synth.example import read_occupancy_params, write_example_capture

    root = tmp_path_factory.mktemp("sem")
    capture = write_example_capture(root / "capture", n_cameras=4, n_frames=FRAMES, size=SIZE, seed=1)
    rig = read_calibration(capture / "calibration.toml")
    bodies = read_occupancy_params(capture / "ground_truth" / "occupancy_params.json")
    r = run("mattes", capture, "-o", root / "mattes.zarr")
    assert r.exit_code == 0, r.output
    write_labels(root / "labels.zarr", rig, bodies)
    r = run("build-pvh", capture, "--mattes", root / "mattes.zarr", "--labels", root / "labels.zarr",
            "--semantic", "parts", "-o", root / "parts.zarr")
    assert r.exit_code == 0, r.output
    return {"root": root, "capture": capture, "rig": rig, "bodies": bodies}


def test_parts_store(setup):

    from semvol_cli.pipeline.pvh import read_grid

    g = open_store(setup["root"] / "parts.zarr", stage="pvh", arrays=("pvh",))
    block = g.attrs["semvol"]
    assert block["channel_names"] == ["occupancy"] + PART_NAMES
    sem = block["semantic"]
    assert sem["form"] == "parts" and sem["combine"] == "mean" and sem["sampling"] == "bilinear"
    assert sem["groups"]["head"] == ["Head", "HeadEnd"]
    assert sem["labels"] == str(setup["root"] / "labels.zarr")
    pv = g["pvh"]
    assert pv.shape == (FRAMES, 1 + len(JOINT_GROUPS), 64, 64, 64) and pv.chunks == (1, *pv.shape[1:])  # a frame each
    assert g["present"][:].all()
    for t in range(FRAMES):
        vol = pv[t]
        assert (vol[1:] <= vol[0] + 1e-6).all()
        # the parts share the occupancy, up to the store's rounding of each plane to 1/255 (half a level each)
        assert (vol[1:].sum(axis=0) <= vol[0] + (len(JOINT_GROUPS) + 1) * 0.5 / 255 + 1e-6).all()
        body = setup["bodies"][t]
        grid = read_grid(g, t)
        pts = grid.points()
        # the hull of this capture loses the lower legs (dressed like the floor) and the thin
        # forearms; where it holds a part (and no other: the capsules overlap at the joints),
        # that part's channel is the largest (measured: 96-100 %), and what a channel holds
        # (>= 0.5) lies within two voxels of its group's true parts (4 views leave phantoms)
        hull = vol[0] >= 0.5
        best = np.argmax(vol[1:], axis=0)
        masks = [part_masks(body, name, pts, 2 * grid.voxel_size) for name, _ in JOINT_GROUPS]
        shared = np.sum([truth for truth, _ in masks], axis=0) > 1
        checked = []
        for c, ((name, _), (truth, near)) in enumerate(zip(JOINT_GROUPS, masks, strict=True)):
            held = hull & truth & ~shared
            if held.sum() >= 20:
                assert (best[held] == c).mean() >= 0.9, (t, name, (best[held] == c).mean())
                checked.append(name)
            high = vol[1 + c] >= 0.5
            assert (high & near).sum() >= 0.9 * high.sum(), (t, name, (high & near).sum(), high.sum())
        assert {"head", "torso", "left_thigh", "right_thigh", "left_upper_arm"} <= set(checked)
    # the exported mesh of one part
    r = run("export-mesh", setup["root"] / "parts.zarr", "--channel", "part:head", "-o",
            setup["root"] / "head_meshes", "--format", "ply")
    assert r.exit_code == 0, r.output
    import trimesh

    mesh = trimesh.load(setup["root"] / "head_meshes" / "frame_000000.ply", force="mesh")
    np.testing.assert_allclose(mesh.bounds.mean(axis=0), setup["bodies"][0].head.centre, atol=0.06)


@pytest.mark.parametrize("combine", ["product", "mean"])
def test_dual_store(setup, tmp_path, combine):

    root = setup["root"]
    r = run("build-pvh", setup["capture"], "--mattes", root / "mattes.zarr", "--labels", root / "labels.zarr",
            "--semantic", "dual", "--semantic-combine", combine, "--cams", "3", "--frames", "0:1",
            "-o", tmp_path / "dual.zarr")
    assert r.exit_code == 0, r.output
    g = open_store(tmp_path / "dual.zarr", stage="pvh", arrays=("pvh",))
    block = g.attrs["semvol"]
    assert block["channel_names"] == ["occupancy", "label"]
    assert block["semantic"]["combine"] == combine and block["semantic"]["sampling"] == "nearest"
    assert g["pvh"].shape == (1, 2, 64, 64, 64)
    codes = np.round(g["pvh"][0, 1] * N_JOINTS)
    used = {JOINT_NAMES.index(j) + 1 for j in PART_JOINT.values()}
    assert set(np.unique(codes)) - {0} <= used
    assert len(set(np.unique(codes)) - {0}) >= 5


def test_no_semantic_store_records_it(setup, tmp_path):
    import zarr

    root = setup["root"]
    r = run("build-pvh", setup["capture"], "--mattes", root / "mattes.zarr", "--cams", "2", "--frames", "0:1",
            "-o", tmp_path / "pvh.zarr")
    assert r.exit_code == 0, r.output
    block = zarr.open_group(str(tmp_path / "pvh.zarr"), mode="r").attrs["semvol"]
    assert block["channel_names"] == ["occupancy"]
    assert block["semantic"] == {"form": "none", "combine": "mean", "labels": None}


def test_bad_semantic_inputs(setup, tmp_path):
    root, capture, rig, bodies = setup["root"], setup["capture"], setup["rig"], setup["bodies"]
    base = ["build-pvh", capture, "--mattes", root / "mattes.zarr", "-o", tmp_path / "p.zarr"]
    labels = root / "labels.zarr"
    assert "needs --labels" in one_line_error(run(*base, "--semantic", "parts"))
    assert "--semantic parts or --semantic dual" in one_line_error(run(*base, "--labels", labels))
    assert "none|dual|parts" in one_line_error(run(*base, "--labels", labels, "--semantic", "all"))
    assert "product|mean" in one_line_error(
        run(*base, "--labels", labels, "--semantic", "parts", "--semantic-combine", "max"))
    assert "applies to the semantic channels" in one_line_error(run(*base, "--semantic-combine", "product"))
    assert "does not exist" in one_line_error(
        run(*base, "--labels", tmp_path / "none.zarr", "--semantic", "parts"))
    # a labels store of other cameras, other frames, other sizes
    few = write_labels(tmp_path / "few.zarr", rig, bodies, cameras=["cam_01", "cam_02"])
    text = one_line_error(run(*base, "--labels", few, "--semantic", "parts"))
    assert "no labels of camera(s) cam_03, cam_04" in text and "semvol label" in text
    r = run(*base[:-2], "-o", tmp_path / "ok.zarr", "--labels", few, "--semantic", "parts",
            "--views", "cam_01,cam_02", "--frames", "0:1")
    assert r.exit_code == 0, r.output
    short = write_labels(tmp_path / "short.zarr", rig, bodies, frames=[0, 2])
    text = one_line_error(run(*base, "--labels", short, "--semantic", "dual"))
    assert "no labels for frame(s) 1 of the mattes" in text and "--frames" in text
    wide = tmp_path / "wide.zarr"
    write_labels(wide, rig, bodies, frames=[0], size=(200, 108))
    text = one_line_error(run(*base, "--labels", wide, "--semantic", "parts", "--frames", "0:1"))
    assert "are 200x108 px, not 192x108 as in the calibration" in text
    mattes = one_line_error(run(*base, "--labels", root / "mattes.zarr", "--semantic", "parts"))
    assert "mattes.zarr" in mattes
    assert not (tmp_path / "p.zarr").exists()
