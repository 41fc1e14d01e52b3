"""BVH export read back by bvhio (an independent reader): the same joint positions (semvol_cli.io.bvh_export)."""

import numpy as np

from semvol_cli.geometry.skeleton_fit import fit_skeleton
from semvol_cli.io.bvh import read_bvh
from semvol_cli.io.bvh_export import ZUP_TO_YUP, bvhio, write_skeleton_bvh
from semvol_cli.joints import JOINT_NAMES
from semvol_cli.synth.body import BodyModel
from semvol_cli.testing import articulated_joints as articulated


def reimport(path) -> tuple[list[str], np.ndarray]:
    """Joint names and (T, J, 3) world positions (Z up) of every joint and end site, by bvhio."""
    root = bvhio.readAsHierarchy(str(path))
    layout = [j for j, _, _ in root.layout()]
    frames = read_bvh(path).n_frames
    out = []
    for t in range(frames):
        root.loadPose(t)
        out.append([np.array(j.PositionWorld) for j in layout])
    return [j.Name for j in layout], np.array(out) @ ZUP_TO_YUP


def test_bvh_reimported_gives_the_joint_positions_within_5_mm(tmp_path):
    truth = articulated()
    motion = fit_skeleton(truth, BodyModel.default().rest_joints26)
    path = tmp_path / "take.bvh"
    write_skeleton_bvh(path, motion, fps=30.0)
    names, pos = reimport(path)
    assert len(names) == 25 and names[0] == "Hips"  # 21 joints and 4 roots; the 5 ...End joints are end sites
    keep = [i for i, n in enumerate(names) if n in JOINT_NAMES]
    got = pos[:, keep] - pos[:, :1] + truth[:, :1]  # bvhio's world of a joint is its head
    err = np.linalg.norm(got - truth[:, [JOINT_NAMES.index(names[i]) for i in keep]], axis=-1)
    assert err.max() < 0.005
    bvh = read_bvh(path)  # our reader takes it too
    assert bvh.n_frames == len(truth) and abs(bvh.header_fps - 30.0) < 1e-6
