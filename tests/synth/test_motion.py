"""Motion on the rig's bones: FK against analytic truth, quaternions and resampling, name
mapping, and the shared CMU clips (schemes, frame rates, T-pose frames, units, heights)."""

from __future__ import annotations

import csv
import json
import logging
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import MotionError, ParameterError
from semvol_cli.io.bvh import builtin_name_maps, read_bvh, read_name_map
from semvol_cli.synth.kinematics import (
    forward_kinematics,
    local_transforms,
    matrix_from_quat,
    quat_from_matrix,
    quat_slerp,
    resample_local,
    resample_times,
    tpose_frame0,
    true_fps,
)
from semvol_cli.synth.motion import (
    BONE_NAMES,
    BVH_TO_WORLD,
    RIG_BONES,
    detect_scheme,
    load_motion,
    motion_from_bvh,
    standing_height,
)

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
MOCAP = SHARED / "mocap"
needs_mocap = pytest.mark.skipif(not (MOCAP / "MANIFEST.csv").is_file(),
                                 reason="shared mocap data not available")
FOLDER_SCHEME = {"cmu_mb": "cmu_mb", "cmu_daz": "cmu_daz", "cmu_iclone_cc": "iclone_cc"}


def _rot(axis: str, degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    return {"X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def _chain_bvh(order: str, frames: list[list[float]], *, child_channels: str = "",
               frame_time: str = "0.0083333") -> str:
    """Root (6 ch) -> A (3 rotations in ``order``) -> B, offsets (0,0,0), (0,10,0), (0,5,0)."""
    rot = " ".join(f"{a}rotation" for a in order)
    b_channels = child_channels or "Zrotation Xrotation Yrotation"
    count = len(b_channels.split())
    rows = "\n".join(" ".join(str(v) for v in row) for row in frames)
    return f"""HIERARCHY
ROOT Root
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT A
  {{
    OFFSET 0 10 0
    CHANNELS 3 {rot}
    JOINT B
    {{
      OFFSET 0 5 0
      CHANNELS {count} {b_channels}
      End Site
      {{
        OFFSET 0 2 0
      }}
    }}
  }}
}}
MOTION
Frames: {len(frames)}
Frame Time: {frame_time}
{rows}
"""


SYNTH_MAP = """
[scheme]
name = "synthetic"
metres_per_unit = 0.1
detect = ["Root", "A", "B"]
[bones]
Root = "Hips"
A = "LeftUpLeg"
B = "LeftLeg"
"""


@pytest.fixture(scope="module")
def manifest() -> dict[str, dict[str, str]]:
    with open(MOCAP / "MANIFEST.csv", newline="") as f:
        return {row["file"]: row for row in csv.DictReader(f)}


@pytest.fixture(scope="module")
def parsed(manifest):
    return {name: read_bvh(MOCAP / name) for name in manifest}


@pytest.fixture(scope="module")
def clips(parsed):
    maps = builtin_name_maps()
    return {name: motion_from_bvh(b, detect_scheme(b.names, maps)) for name, b in parsed.items()}


# --- rotations, FK --------------------------------------------------------------------------


def test_quaternion_round_trip_and_slerp():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    m = matrix_from_quat(q)
    np.testing.assert_allclose(m @ np.swapaxes(m, 1, 2), np.broadcast_to(np.eye(3), m.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=1e-12)
    back = quat_from_matrix(m)
    np.testing.assert_allclose(np.abs(np.sum(back * q, axis=1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(matrix_from_quat(back), m, atol=1e-12)
    # half turns (w = 0) are the hard case of matrix -> quaternion
    for axis in "XYZ":
        np.testing.assert_allclose(matrix_from_quat(quat_from_matrix(_rot(axis, 180.0))),
                                   _rot(axis, 180.0), atol=1e-12)
    # slerp about a fixed axis is linear in the angle, and takes the short way round
    q0, q1 = quat_from_matrix(_rot("Z", 10.0)), quat_from_matrix(_rot("Z", 50.0))
    np.testing.assert_allclose(matrix_from_quat(quat_slerp(q0, q1, 0.25)), _rot("Z", 20.0),
                               atol=1e-12)
    np.testing.assert_allclose(matrix_from_quat(quat_slerp(q0, -q1, 0.5)), _rot("Z", 30.0),
                               atol=1e-12)
    np.testing.assert_allclose(quat_slerp(q0, q0, 0.3), q0, atol=1e-12)


@pytest.mark.parametrize("order", ["ZXY", "ZYX", "XYZ", "YXZ"])
def test_rotation_only_bvh_moves_the_child_analytically(tmp_path, order):
    angles = [30.0, -50.0, 70.0]
    path = tmp_path / "chain.bvh"
    path.write_text(_chain_bvh(order, [[0] * 6 + [0, 0, 0] + [0, 0, 0],
                                       [0] * 6 + angles + [0, 0, 0]]))
    bvh = read_bvh(path)
    g, p = forward_kinematics([j.parent for j in bvh.joints], *local_transforms(bvh))
    expected = _rot(order[0], angles[0]) @ _rot(order[1], angles[1]) @ _rot(order[2], angles[2])
    np.testing.assert_allclose(g[1, 1], expected, atol=1e-12)
    np.testing.assert_allclose(p[0], [[0, 0, 0], [0, 10, 0], [0, 15, 0]], atol=1e-12)
    np.testing.assert_allclose(p[1, 2], [0, 10, 0] + expected @ [0, 5, 0], atol=1e-12)
    # through the rig mapping: metres, Z up, rotation of LeftUpLeg, LeftLeg tail = End Site
    mapping = tmp_path / "synthetic.toml"
    mapping.write_text(SYNTH_MAP)
    clip = load_motion(path, name_map=mapping)
    up, leg = clip.bone_index("LeftUpLeg"), clip.bone_index("LeftLeg")
    c = BVH_TO_WORLD
    np.testing.assert_allclose(clip.rotations[1, up], c @ expected @ c.T, atol=1e-12)
    np.testing.assert_allclose(clip.tails[1, up], 0.1 * c @ (p[1, 2]), atol=1e-12)
    # LeftFoot/LeftToeBase are missing: they split B -> End Site by the rig's bone lengths
    end = 0.1 * c @ (p[1, 2] + expected @ [0, 2, 0])
    f = 0.4076 / (0.4076 + 0.1389 + 0.0183)
    np.testing.assert_allclose(clip.tails[1, leg], (1 - f) * clip.heads[1, leg] + f * end,
                               atol=1e-12)
    np.testing.assert_allclose(clip.tails[1, clip.bone_index("LeftToeBase")], end, atol=1e-12)
    np.testing.assert_allclose(clip.rest_tails[clip.bone_index("LeftToeBase")], [0, 0, 1.7],
                               atol=1e-12)
    assert clip.source.scheme == "synthetic" and "LHipJoint" in clip.source.derived_bones


def test_root_and_child_position_channels(tmp_path):
    # root: translation, then ZYX rotation; child B with its own position channels
    frames = [[1, 2, 3, 90, 0, 0, 0, 0, 0, 0.5, 0.25, 0, 0, 0, 0]]
    path = tmp_path / "pos.bvh"
    path.write_text(_chain_bvh("ZXY", frames, child_channels=(
        "Xposition Yposition Zposition Zrotation Xrotation Yrotation")))
    bvh = read_bvh(path)
    parents = [j.parent for j in bvh.joints]
    g, p = forward_kinematics(parents, *local_transforms(bvh))
    rz = _rot("Z", 90.0)
    np.testing.assert_allclose(p[0, 0], [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(p[0, 1], [1, 2, 3] + rz @ [0, 10, 0], atol=1e-12)
    np.testing.assert_allclose(p[0, 2], p[0, 1] + rz @ [0.5, 5.25, 0], atol=1e-12)  # added
    _, p_rep = forward_kinematics(parents, *local_transforms(bvh, replace_offset=True))
    np.testing.assert_allclose(p_rep[0, 2], p[0, 1] + rz @ [0.5, 0.25, 0], atol=1e-12)
    np.testing.assert_allclose(p_rep[0, 0], [1, 2, 3], atol=1e-12)


@needs_mocap
def test_fk_at_rest_is_the_cumulative_offsets(parsed):
    for name, bvh in parsed.items():
        g, p = forward_kinematics([j.parent for j in bvh.joints],
                                  *local_transforms(bvh, np.zeros((1, bvh.n_channels))))
        expected = np.zeros((len(bvh.joints), 3))
        for i, joint in enumerate(bvh.joints):
            expected[i] = joint.offset + (expected[joint.parent] if joint.parent >= 0 else 0.0)
        np.testing.assert_allclose(p[0], expected, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(g[0], np.broadcast_to(np.eye(3), g[0].shape), atol=0)


@needs_mocap
def test_rest_height_units_and_scale_match_the_manifest(manifest, parsed):
    maps = builtin_name_maps()
    for name, row in manifest.items():
        bvh = parsed[name]
        _, p = forward_kinematics([j.parent for j in bvh.joints],
                                  *local_transforms(bvh, np.zeros((1, bvh.n_channels))))
        ends = [p[0, i] + e for i, j in enumerate(bvh.joints) for e in j.end_sites]
        y = np.concatenate([p[0, :, 1], np.array(ends)[:, 1]])
        units = float(row["rest_height_units"])
        assert y.max() - y.min() == pytest.approx(units, abs=2e-3), name
        scale = maps[FOLDER_SCHEME[name.split("/")[0]]].metres_per_unit
        assert scale * units == pytest.approx(float(row["rest_height_m"]), abs=1e-3), name


# --- frame rates, T-pose frames, resampling ---------------------------------------------------


@needs_mocap
def test_detection_true_fps_and_tpose_frames(manifest, parsed, clips):
    for name, row in manifest.items():
        bvh, clip = parsed[name], clips[name]
        assert clip.source.scheme == FOLDER_SCHEME[name.split("/")[0]], name
        fps, reason = true_fps(bvh, builtin_name_maps()[clip.source.scheme])
        assert fps == pytest.approx(float(row["true_fps"]), rel=1e-4), name
        assert clip.fps == fps and (reason == "CMU trial table") == (name[8:10] in ("60", "61"))
        assert tpose_frame0(bvh) == (row["frame0_is_tpose"] == "True"), name
        assert clip.source.dropped_tpose_frame == tpose_frame0(bvh)
        assert clip.n_frames == int(row["frames"]) - clip.source.dropped_tpose_frame
        # MANIFEST duration = frames / true fps (rounded to 10 ms)
        assert clip.n_frames / clip.fps == pytest.approx(float(row["duration_s"]),
                                                         abs=1.0 / clip.fps + 0.005), name


@needs_mocap
def test_tpose_frame_kept_on_request_and_usable_as_rest(parsed):
    bvh = parsed["cmu_mb/01_01.bvh"]
    m = builtin_name_maps()["cmu_mb"]
    kept = motion_from_bvh(bvh, m, drop_tpose_frame=False, rest=0)
    assert kept.n_frames == bvh.n_frames and kept.source.rest == "file frame 0"
    np.testing.assert_allclose(kept.rotations[0], np.broadcast_to(np.eye(3), (31, 3, 3)),
                               atol=1e-12)
    np.testing.assert_allclose(kept.heads[0], kept.rest_heads, atol=1e-12)
    # the synthetic T-pose has vertical legs, unlike the OFFSET skeleton's inverted V
    i = kept.bone_index
    for rest in (kept.rest_heads, motion_from_bvh(bvh, m).rest_heads):
        spread = rest[i("LeftFoot"), 0] - rest[i("LeftUpLeg"), 0]
        assert (spread < 0.05) == (rest is kept.rest_heads)


def test_resample_times():
    t, index, frac = resample_times(9, 120.0, 30.0)
    np.testing.assert_array_equal(index, [0, 4, 8]) and np.testing.assert_array_equal(frac, 0)
    t, index, frac = resample_times(10, 120.0, 30.0)  # 9/120 s: the last sample at 8/120 s
    assert t[-1] == pytest.approx(8 / 120) and len(t) == 3
    t, index, frac = resample_times(3, 30.0, 120.0)
    np.testing.assert_array_equal(index, [0, 0, 0, 0, 1, 1, 1, 1, 2])
    np.testing.assert_allclose(frac, [0, .25, .5, .75, 0, .25, .5, .75, 0])
    with pytest.raises(ParameterError):
        resample_times(3, 0.0, 30.0)


def test_resample_local_is_slerp_and_lerp():
    angles = np.array([0.0, 40.0, 80.0])
    rot = np.stack([_rot("X", a) for a in angles])[:, None]
    trans = np.array([[[0.0, 0, 0]], [[1.0, 0, 0]], [[3.0, 0, 0]]])
    r, t = resample_local(rot, trans, 10.0, 40.0)
    assert r.shape == (9, 1, 3, 3)
    for k in range(9):
        np.testing.assert_allclose(r[k, 0], _rot("X", 10.0 * k), atol=1e-12)
    np.testing.assert_allclose(t[:, 0, 0], [0, .25, .5, .75, 1, 1.5, 2, 2.5, 3], atol=1e-12)


@needs_mocap
def test_resampling_120_to_30_keeps_duration_and_hits_original_frames(parsed):
    bvh = parsed["cmu_mb/02_01.bvh"]  # 343 frames at 120 fps
    m = builtin_name_maps()["cmu_mb"]
    full = motion_from_bvh(bvh, m)
    low = motion_from_bvh(bvh, m, fps=30.0)
    assert low.fps == 30.0 and low.n_frames == (bvh.n_frames - 1) // 4 + 1
    assert full.duration - 1 / 30 < low.duration <= full.duration
    np.testing.assert_array_equal(low.heads, full.heads[::4])
    np.testing.assert_array_equal(low.rotations, full.rotations[::4])
    np.testing.assert_array_equal(low.rest_heads, full.rest_heads)
    # upsampling: in-between frames lie between their neighbours, bone lengths are kept
    high = motion_from_bvh(bvh, m, fps=240.0)
    np.testing.assert_array_equal(high.heads[::2], full.heads)
    length = np.linalg.norm(high.tails - high.heads, axis=-1)
    np.testing.assert_allclose(length, np.broadcast_to(length[0], length.shape), atol=1e-9)
    mid = high.heads[1::2]
    assert np.abs(mid - 0.5 * (full.heads[:-1] + full.heads[1:])).max() < 2e-3


# --- the rig mapping on real clips ------------------------------------------------------------


def test_rig_table_matches_the_shared_rig():
    rig_file = SHARED / "body" / "rig.cmu_mb.json"
    if not rig_file.is_file():
        pytest.skip("shared body rig not available")
    rig = json.loads(rig_file.read_text())
    assert set(rig) == set(BONE_NAMES) and len(BONE_NAMES) == 31

    def key(spec):
        return spec.get("cube_name") or tuple(spec["vertex_indices"])

    for bone, parent, nxt, length in RIG_BONES:
        assert rig[bone]["parent"] == parent
        following = [c for c, s in rig.items() if s["parent"] == bone
                     and key(s["head"]) == key(rig[bone]["tail"])]
        assert following == ([nxt] if nxt else [])
        ends = [rig[bone][e]["default_position"] for e in ("head", "tail")]
        assert np.linalg.norm(np.subtract(*ends)) == pytest.approx(length, abs=1e-4)
        assert not parent or BONE_NAMES.index(parent) < BONE_NAMES.index(bone)


@needs_mocap
def test_clip_shapes_rotations_and_rigid_tails(clips, caplog):
    for name, clip in clips.items():
        t = clip.n_frames
        assert clip.bone_names == BONE_NAMES
        assert clip.heads.shape == clip.tails.shape == (t, 31, 3)
        assert clip.rotations.shape == (t, 31, 3, 3)
        assert clip.rest_heads.shape == clip.rest_tails.shape == (31, 3)
        r = clip.rotations
        np.testing.assert_allclose(r @ np.swapaxes(r, -1, -2),
                                   np.broadcast_to(np.eye(3), r.shape), atol=1e-9)
        assert np.all(np.linalg.det(r) > 0)
        moved = np.einsum("tbij,bj->tbi", r, clip.rest_tails - clip.rest_heads)
        np.testing.assert_allclose(moved, clip.tails - clip.heads, atol=1e-9, err_msg=name)
    with caplog.at_level(logging.WARNING):
        motion_from_bvh(read_bvh(MOCAP / "cmu_iclone_cc/06_02.bvh"),
                        builtin_name_maps()["iclone_cc"])
    assert not caplog.records  # no non-rigid tails, no zero-length leaves


@needs_mocap
def test_standing_heights_are_plausible(clips):
    for name, clip in clips.items():
        assert 1.4 <= standing_height(clip) <= 2.0, name
        length = np.linalg.norm(clip.tails[:, clip.bone_index("Head")]
                                - clip.heads[:, clip.bone_index("Head")], axis=-1)
        assert np.all(length > 0.05), name  # the head has a top in every scheme


@needs_mocap
def test_rest_pose_facing_and_shape(clips):
    for name in ("cmu_mb/01_01.bvh", "cmu_mb/02_01.bvh", "cmu_daz/60_05.bvh",
                 "cmu_iclone_cc/02_05.bvh"):
        clip = clips[name]
        h, t, i = clip.rest_heads, clip.rest_tails, clip.bone_index
        assert h[i("LeftUpLeg"), 0] > 0 > h[i("RightUpLeg"), 0], name  # left is +X
        assert h[i("Head"), 2] > h[i("Hips"), 2] > h[i("LeftFoot"), 2], name  # Z up
        if name.startswith("cmu_iclone_cc"):
            assert clip.source.rest.startswith("upright")
            continue
        assert clip.source.rest == "offsets"
        assert t[i("LeftToeBase"), 1] < h[i("LeftFoot"), 1] - 0.05, name  # toes point -Y
        # arms straight out sideways: a T
        arm = t[i("LeftForeArm")] - h[i("LeftArm")]
        assert arm[0] > 0.4 and abs(arm[2]) < 0.05, name


@needs_mocap
def test_iclone_offset_skeleton_on_request(parsed):
    bvh = parsed["cmu_iclone_cc/02_05.bvh"]
    m = builtin_name_maps()["iclone_cc"]
    clip = motion_from_bvh(bvh, m, rest="offsets")
    i = clip.bone_index
    assert clip.rest_heads[i("LeftFoot"), 2] > clip.rest_heads[i("LeftUpLeg"), 2] + 0.9  # legs up
    upright = motion_from_bvh(bvh, m)
    k = int(upright.source.rest.split()[-1])
    np.testing.assert_allclose(upright.rotations[k], np.broadcast_to(np.eye(3), (31, 3, 3)),
                               atol=1e-12)
    np.testing.assert_allclose(upright.rest_tails, upright.tails[k], atol=1e-12)
    np.testing.assert_allclose(upright.heads, clip.heads, atol=1e-12)
    with pytest.raises(ParameterError, match="rest"):
        motion_from_bvh(bvh, m, rest="sideways")


@needs_mocap
def test_derived_bones_fill_their_gaps(clips):
    daz = clips["cmu_daz/60_05.bvh"]
    i = daz.bone_index
    assert set(daz.source.derived_bones) == {"LHipJoint", "RHipJoint", "Spine", "Neck1",
                                             "LeftFingerBase", "RightFingerBase",
                                             "LeftToeBase", "RightToeBase"}
    # Spine lies on the abdomen->chest segment at the rig's proportion (0.497)
    f = 0.1424 / (0.1424 + 0.1443)
    np.testing.assert_allclose(daz.heads[:, i("Spine")], (1 - f) * daz.heads[:, i("LowerBack")]
                               + f * daz.heads[:, i("Spine1")], atol=1e-12)
    np.testing.assert_allclose(daz.rotations[:, i("Spine")], daz.rotations[:, i("LowerBack")])
    # LHipJoint: from the hip to the thigh, rotating with the hip
    np.testing.assert_allclose(daz.heads[:, i("LHipJoint")], daz.heads[:, i("Hips")])
    np.testing.assert_allclose(daz.tails[:, i("LHipJoint")], daz.heads[:, i("LeftUpLeg")])
    # toes: from the foot's End Site (ball of the foot) 40 % of the foot length further
    foot = daz.tails[:, i("LeftFoot")] - daz.heads[:, i("LeftFoot")]
    np.testing.assert_allclose(daz.tails[:, i("LeftToeBase")] - daz.heads[:, i("LeftToeBase")],
                               0.4 * foot, atol=1e-12)
    mb = clips["cmu_mb/01_01.bvh"]
    assert mb.source.derived_bones == ()


@needs_mocap
def test_joint_positions26(clips):
    clip = clips["cmu_mb/02_01.bvh"]
    j = clip.joint_positions26()
    assert j.shape == (clip.n_frames, 26, 3)
    i = clip.bone_index
    np.testing.assert_array_equal(j[:, 0], clip.heads[:, i("Hips")])
    np.testing.assert_array_equal(j[:, 5], clip.tails[:, i("Head")])
    np.testing.assert_array_equal(j[:, 10], clip.tails[:, i("LeftToeBase")])
    np.testing.assert_array_equal(j[:, 20], clip.tails[:, i("LeftFingerBase")])
    np.testing.assert_array_equal(j[:, 25], clip.tails[:, i("RightFingerBase")])
    # the cgspeed MB skeleton: LowerBack on Hips, Neck on Spine1 (documented coincidences)
    np.testing.assert_allclose(j[:, 1], j[:, 0]) and np.testing.assert_allclose(j[:, 3], j[:, 2])
    # 02_01 has zero End Sites: the map's [tails] give the head a top 10 cm up
    assert np.linalg.norm(j[0, 5] - j[0, 4]) == pytest.approx(0.1, abs=0.005)


# --- name maps on files ----------------------------------------------------------------------


@needs_mocap
def test_custom_name_map_loads_a_renamed_copy(tmp_path, parsed):
    text = (MOCAP / "cmu_mb/02_01.bvh").read_text()
    names = [j.name for j in parsed["cmu_mb/02_01.bvh"].joints]
    for name in sorted(names, key=len, reverse=True):
        text = text.replace(f"ROOT {name}\n", f"ROOT mx:{name}\n")
        text = text.replace(f"JOINT {name}\n", f"JOINT mx:{name}\n")
    renamed = tmp_path / "walk.bvh"
    renamed.write_text(text)
    with pytest.raises(MotionError, match="bvh_map="):
        load_motion(renamed)
    builtin = builtin_name_maps()["cmu_mb"]
    lines = ["[scheme]", 'name = "mixamo_like"', f"metres_per_unit = {builtin.metres_per_unit!r}",
             'detect = ["mx:Hips"]', "[bones]"]
    lines += [f'"mx:{k}" = {list(v)!r}'.replace("'", '"') for k, v in builtin.bones.items()]
    lines += ["[tails]"] + [f'"mx:{k}" = {list(v)!r}' for k, v in builtin.tails.items()]
    mapping = tmp_path / "mixamo_like.toml"
    mapping.write_text("\n".join(lines) + "\n")
    assert read_name_map(mapping).name == "mixamo_like"
    mine = load_motion(renamed, name_map=mapping)
    original = load_motion(MOCAP / "cmu_mb/02_01.bvh")
    assert mine.source.scheme == "mixamo_like"
    np.testing.assert_array_equal(mine.heads, original.heads)
    np.testing.assert_array_equal(mine.tails, original.tails)
    np.testing.assert_array_equal(mine.rotations, original.rotations)
    # detection also finds the user's map when it is passed with scheme=
    assert load_motion(renamed, name_map=mapping, scheme="mixamo_like").n_frames == mine.n_frames


def test_scheme_selection_errors(tmp_path):
    path = tmp_path / "chain.bvh"
    path.write_text(_chain_bvh("ZXY", [[0] * 12]))
    with pytest.raises(MotionError, match=r"chain\.bvh.*match no known"):
        load_motion(path)
    with pytest.raises(MotionError, match="unknown BVH scheme"):
        load_motion(path, scheme="nope")
    with pytest.raises(MotionError, match="'Hips'"):
        load_motion(path, scheme="cmu_mb")  # nothing maps to Hips
    bad = tmp_path / "bad.toml"
    bad.write_text(SYNTH_MAP.replace('B = "LeftLeg"', 'B = "Knee"'))
    with pytest.raises(MotionError, match="not a rig bone"):
        load_motion(path, name_map=bad)
    twice = tmp_path / "twice.toml"
    twice.write_text(SYNTH_MAP.replace('B = "LeftLeg"', 'B = "LeftUpLeg"'))
    with pytest.raises(MotionError, match="both 'A' and 'B'"):
        load_motion(path, name_map=twice)
    upside = tmp_path / "upside.toml"
    upside.write_text(SYNTH_MAP.replace('A = "LeftUpLeg"', 'A = "LeftLeg"')
                      .replace('B = "LeftLeg"', 'B = "LeftUpLeg"'))
    with pytest.raises(MotionError, match="not below"):
        load_motion(path, name_map=upside)
    mapping = tmp_path / "synthetic.toml"
    mapping.write_text(SYNTH_MAP)
    with pytest.raises(ParameterError, match="rest"):
        load_motion(path, name_map=mapping, rest=5)
    with pytest.raises(ParameterError, match="fps"):
        load_motion(path, name_map=mapping, fps=-1.0)
    clip = load_motion(path, name_map=mapping, source_fps=50.0)
    assert clip.fps == 50.0 and clip.source.fps_reason == "override"
