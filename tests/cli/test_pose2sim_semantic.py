"""Real data: the Pose2Sim demo's OpenPose detections (S00 BalancingTrial, BODY_25B) through
``label`` -> ``build-pvh --labels --semantic parts --cams 4`` -> ``export-mesh --channel``, the
part channels checked against Pose2Sim's own triangulated markers of the same take."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from semvol_cli.cli import app
from semvol_cli.io.stores import open_store
from semvol_cli.joints import JOINT_GROUPS
from tests.cli.conftest import DEMO_FRAMES

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "pose2sim-demo"
DEMO = SHARED / "Demo_SinglePerson"
TRIAL = SHARED / "S00_Demo_Session" / "S00_P00_SingleParticipant" / "S00_P00_T01_BalancingTrial"
POSE = TRIAL / "pose"
TRC = TRIAL / "pose-3d" / "S00_P00_T01_BalancingTrial_0-100.trc"
FRAMES = "0:100:33"

pytestmark = [pytest.mark.slow, pytest.mark.skipif(
    not (DEMO.is_dir() and POSE.is_dir() and TRC.is_file()), reason="shared Pose2Sim demo not available")]

runner = CliRunner()


def run(*args):
    r = runner.invoke(app, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    return r


def read_trc(path: Path) -> tuple[list[str], np.ndarray]:
    """Marker names and (frames, markers, 3) in the calibration's Z-up world (TRC is Y-up)."""
    lines = path.read_text().splitlines()
    names = [n for n in lines[3].split("\t")[2:] if n.strip()]
    rows = [ln.split("\t") for ln in lines[5:] if ln.strip()]
    data = np.array([[float(v) for v in r[2:2 + 3 * len(names)]] for r in rows])
    return names, data.reshape(len(rows), len(names), 3)[:, :, [2, 0, 1]]


def seg_dist(pts: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    s = np.clip(((pts - a) @ (b - a)) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(pts - (a + s[..., None] * (b - a)), axis=-1)


def around(grid, point: np.ndarray, r: int = 1) -> tuple[slice, slice, slice]:
    """The voxels within ``r`` of the one holding ``point``."""
    i, j, k = np.round((point - grid.origin) / grid.voxel_size).astype(int)
    return (slice(max(k - r, 0), k + r + 1), slice(max(j - r, 0), j + r + 1), slice(max(i - r, 0), i + r + 1))


def group_distance(names, m, group: str, pts: np.ndarray) -> np.ndarray:
    """Distance of each point to the bones a group's labels cover, from Pose2Sim's markers:
    the head from the (upper) neck to the head top and the nose; a shin and foot from the middle
    of the shin to the ankle, toes and heel."""
    mk = {n: m[i] for i, n in enumerate(names)}
    if group == "head":
        return np.minimum(seg_dist(pts, mk["Neck"], mk["Head"]), np.linalg.norm(pts - mk["Nose"], axis=-1))
    s = group[0].upper()
    ankle = mk[s + "Ankle"]
    d = seg_dist(pts, (mk[s + "Knee"] + ankle) / 2, ankle)
    for end in ("BigToe", "SmallToe", "Heel"):
        d = np.minimum(d, seg_dist(pts, ankle, mk[s + end]))
    return d


@pytest.fixture(scope="module")
def semantic_pvh(pose2sim_mattes, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("p2s_semantic")  # the mattes of FRAMES, shared with test_pose2sim_pvh.py
    assert FRAMES == DEMO_FRAMES
    run("label", DEMO, "--keypoints", POSE, "--frames", FRAMES, "-o", out / "labels.zarr")
    run("build-pvh", DEMO, "--mattes", pose2sim_mattes, "--labels", out / "labels.zarr", "--semantic", "parts",
        "--cams", "4", "-o", out / "pvh.zarr")
    return out


def test_four_view_semantic_pvh_puts_the_parts_on_pose2sims_markers(semantic_pvh):

    from semvol_cli.pipeline.pvh import read_grid

    g = open_store(semantic_pvh / "pvh.zarr", stage="pvh", arrays=("pvh",))
    block = g.attrs["semvol"]
    channels = block["channel_names"]
    assert channels == ["occupancy"] + [f"part:{n}" for n, _ in JOINT_GROUPS]
    assert block["semantic"]["form"] == "parts" and sorted(block["cameras"]) == ["cam01", "cam02", "cam03", "cam04"]
    assert g["pvh"].shape[:2] == (4, 11) and g["present"][:].all()
    names, markers = read_trc(TRC)
    held_ankles = 0
    for t, f in enumerate(g["frame_index"][:]):
        vol = g["pvh"][t]
        grid = read_grid(g, t)
        pts = grid.points()
        m = markers[f]

        head = channels.index("part:head")
        # near Pose2Sim's Head (head top) marker the head channel is high and the largest part
        near = vol[:, *around(grid, m[names.index("Head")])].reshape(len(channels), -1)
        best = np.argmax(near[head])
        assert near[head, best] >= 0.5 and near[head, best] == near[1:, best].max(), (f, near[:, best])
        for side, other in (("left", "right"), ("right", "left")):
            ankle = around(grid, m[names.index(f"{side[0].upper()}Ankle")])
            if vol[0][ankle].max() < 0.5:
                continue  # the estimated clean plate loses that foot in this frame
            held_ankles += 1
            ch = vol[channels.index(f"part:{side}_shin_foot")][ankle]
            # the foot's own channel, not the other foot's (measured: 0.91-1.00 against 0-0.25)
            assert ch.max() >= 0.5, (f, side, ch.max())
            assert ch.max() > vol[channels.index(f"part:{other}_shin_foot")][ankle].max(), (f, side)
        # what the head and feet channels hold (>= 0.5) lies on those body parts
        # (measured: 83-100 % within 12 cm of Pose2Sim's bones)
        for group in ("head", "left_shin_foot", "right_shin_foot"):
            high = vol[channels.index(f"part:{group}")] >= 0.5
            if high.any():
                near = group_distance(names, m, group, pts)[high] <= 0.12
                assert near.mean() >= 0.8, (f, group, near.mean())
    assert held_ankles >= 5  # measured: 6 of 8 (the left foot is lost in frames 33 and 66)


def test_mesh_of_the_head_channel(semantic_pvh):
    import trimesh

    run("export-mesh", semantic_pvh / "pvh.zarr", "--channel", "part:head", "-o", semantic_pvh / "head",
        "--format", "ply", "--frames", "0:1")
    names, markers = read_trc(TRC)
    mesh = trimesh.load(semantic_pvh / "head" / "frame_000000.ply", force="mesh")
    lo, hi = mesh.bounds
    assert (hi - lo).max() < 0.45  # a head, not a body
    top = markers[0, names.index("Head")]
    assert np.linalg.norm((lo + hi) / 2 - top) < 0.2  # measured: 15 cm (the top is 10 cm above the centre)
