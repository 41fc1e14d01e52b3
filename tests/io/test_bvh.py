"""BVH parsing and name-map files: every shared mocap file against its MANIFEST row, the
syntax variants real exporters write, and malformed files -> MotionError naming file and line."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import MotionError, SemvolError
from semvol_cli.io.bvh import builtin_name_maps, read_bvh, read_name_map

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
MOCAP = SHARED / "mocap"
needs_mocap = pytest.mark.skipif(not (MOCAP / "MANIFEST.csv").is_file(),
                                 reason="shared mocap data not available")

SMALL = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
1 2 3 0 0 0 10 20 30
4 5 6 0 0 0 40 50 60
"""


def _write(tmp_path: Path, text: str, name: str = "clip.bvh", newline: str = "\n") -> Path:
    path = tmp_path / name
    path.write_bytes(text.replace("\n", newline).encode())
    return path


@pytest.fixture(scope="module")
def manifest() -> dict[str, dict[str, str]]:
    with open(MOCAP / "MANIFEST.csv", newline="") as f:
        return {row["file"]: row for row in csv.DictReader(f)}


@pytest.fixture(scope="module")
def parsed(manifest):
    return {name: read_bvh(MOCAP / name) for name in manifest}


@needs_mocap
def test_every_shared_file_matches_its_manifest_row(manifest, parsed):
    assert len(parsed) == 25
    for name, row in manifest.items():
        bvh = parsed[name]
        assert bvh.n_frames == int(row["frames"]), name
        assert bvh.n_channels == int(row["channels"]), name
        assert bvh.motion.shape == (int(row["frames"]), int(row["channels"]))
        assert bvh.motion.dtype == np.float64
        assert len(bvh.joints) == int(row["joints"]), name
        assert bvh.n_end_sites == int(row["end_sites"]), name
        assert bvh.frame_time == pytest.approx(float(row["header_frame_time"]), rel=1e-9)
        root = bvh.joints[0]
        assert root.name == row["root"] and root.parent == -1
        assert " ".join(root.channels) == row["root_channels"]
        assert all(0 <= j.parent < i for i, j in enumerate(bvh.joints) if i)
        assert np.isfinite(bvh.motion).all()


@needs_mocap
def test_channel_orders_of_the_schemes(parsed):
    daz = parsed["cmu_daz/60_05.bvh"]
    assert daz.joints[daz.index("abdomen")].channels == ("Zrotation", "Xrotation", "Yrotation")
    mb = parsed["cmu_mb/01_01.bvh"]
    assert {j.channels for j in mb.joints[1:]} == {("Zrotation", "Yrotation", "Xrotation")}
    starts = [j.channel_start for j in mb.joints]
    assert starts == sorted(starts) and starts[1] == 6


def test_small_file_fields(tmp_path):
    bvh = read_bvh(_write(tmp_path, SMALL))
    assert bvh.names == ("Hips", "Chest")
    assert bvh.joints[1].parent == 0 and bvh.joints[1].channel_start == 6
    np.testing.assert_array_equal(bvh.joints[1].offset, [0, 10, 0])
    np.testing.assert_array_equal(bvh.joints[1].end_sites[0], [0, 5, 0])
    assert bvh.joints[0].end_sites == ()
    np.testing.assert_array_equal(bvh.motion[1], [4, 5, 6, 0, 0, 0, 40, 50, 60])
    assert bvh.header_fps == pytest.approx(30.0, rel=1e-5)


def test_syntax_variants_parse_the_same(tmp_path):
    reference = read_bvh(_write(tmp_path, SMALL))
    variant = (SMALL.replace("  ", "\t").replace("Frames: 2", "Frames:\t2")
               .replace("0.0333333", ".0333333").replace("End Site", "End site")
               .replace("CHANNELS 3 Zrotation", "channels 3 zROTATION"))
    variant = variant.replace("4 5 6 0 0 0 40 50 60\n", "4 5 6 0 0 0 40 50 60\n\n\n")
    bvh = read_bvh(_write(tmp_path, variant, "crlf.bvh", newline="\r\n"))
    assert bvh.names == reference.names
    np.testing.assert_array_equal(bvh.motion, reference.motion)
    assert bvh.joints[1].channels == ("Zrotation", "Xrotation", "Yrotation")
    assert bvh.frame_time == pytest.approx(reference.frame_time)


def test_zero_frames_is_valid(tmp_path):
    text = SMALL.split("Frames:")[0] + "Frames: 0\nFrame Time: 0.01\n"
    assert read_bvh(_write(tmp_path, text)).motion.shape == (0, 9)


BROKEN = {
    "truncated numbers": (SMALL[: SMALL.rindex("50")], "20"),
    "a missing frame": (SMALL.replace("4 5 6 0 0 0 40 50 60\n", ""), "only 1 of 2"),
    "an extra frame": (SMALL + "1 1 1 1 1 1 1 1 1\n", "more frame lines"),
    "a non-number": (SMALL.replace("40 50", "40 abc"), "'abc'"),
    "a NaN": (SMALL.replace("40 50", "40 nan"), "not a finite"),
    "an unclosed joint": (SMALL.replace("    }\n  }\n}", "    }\n}"), "left open"),
    "an extra brace": (SMALL.replace("MOTION", "}\nMOTION"), "unbalanced"),
    "JOINT without a brace": (SMALL.replace("JOINT Chest\n  {", "JOINT Chest"), "expected '{'"),
    "a bad channel": (SMALL.replace("Xrotation Yrotation\n  JOINT", "Xrotation Wrotation\n  JOINT"),
                      "unknown channel"),
    "a channel count mismatch": (SMALL.replace("CHANNELS 3 Z", "CHANNELS 4 Z"), "lists 3"),
    "a short OFFSET": (SMALL.replace("OFFSET 0 10 0", "OFFSET 0 10"), "OFFSET needs 3"),
    "no HIERARCHY": (SMALL.replace("HIERARCHY", "HIERARCH"), "HIERARCHY"),
    "no MOTION": (SMALL.split("MOTION")[0], "no MOTION"),
    "no Frame Time": (SMALL.replace("Frame Time: 0.0333333", "Frametime 0.03"), "Frame Time"),
    "a bad frame count": (SMALL.replace("Frames: 2", "Frames: two"), "Frames"),
    "a joint without OFFSET": (SMALL.replace("    OFFSET 0 10 0\n", ""), "lacks OFFSET"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_broken_files_raise_motion_error_naming_file_and_line(tmp_path, case):
    text, fragment = BROKEN[case]
    path = _write(tmp_path, text, "broken_clip.bvh")
    with pytest.raises(MotionError) as info:
        read_bvh(path)
    message = str(info.value)
    assert str(path) in message and fragment in message
    assert message.split(str(path))[1][0] == ":"  # "<path>:<line>: ..."
    int(message.split(str(path))[1][1:].split(":")[0])
    assert isinstance(info.value, SemvolError) and isinstance(info.value, ValueError)


def test_truncated_numbers_error_names_the_last_line(tmp_path):
    path = _write(tmp_path, SMALL[: SMALL.rindex("50")])
    with pytest.raises(MotionError, match=r":20: frame 1 has 7 values"):
        read_bvh(path)


def test_missing_file_is_a_motion_error(tmp_path):
    with pytest.raises(MotionError, match="cannot read"):
        read_bvh(tmp_path / "absent.bvh")


@needs_mocap
def test_truncated_real_file(tmp_path):
    raw = (MOCAP / "cmu_mb/02_01.bvh").read_bytes()
    path = tmp_path / "02_01.bvh"
    path.write_bytes(raw[: len(raw) - 500])
    with pytest.raises(MotionError, match=r"02_01\.bvh:\d+: frame 342 has"):
        read_bvh(path)


# --- name maps ----------------------------------------------------------------------------


def test_builtin_name_maps():
    maps = builtin_name_maps()
    assert set(maps) == {"cmu_mb", "cmu_daz", "iclone_cc"}
    rig = {"Hips", "LHipJoint", "LeftHandFinger1", "RThumb"}
    for m in maps.values():
        assert m.detect and m.metres_per_unit > 0 and m.path is not None
        assert all(isinstance(b, tuple) for b in m.bones.values())
    assert maps["cmu_mb"].bones["LFingers"] == maps["cmu_mb"].bones["LeftHandIndex1"]
    assert maps["iclone_cc"].bones["CC_Base_Pelvis"] == ("LHipJoint", "RHipJoint")
    assert rig <= {b for bs in maps["cmu_mb"].bones.values() for b in bs}
    # the cgspeed trial table: 326 CMU trials at 60 fps, none for iClone
    assert len(maps["cmu_mb"].trial_fps) == 326 and maps["cmu_daz"].trial_fps["60_05"] == 60.0
    assert maps["iclone_cc"].trial_fps == {} and maps["iclone_cc"].rest == "upright"
    assert maps["cmu_daz"].fractions["LeftToeBase"] == (1.0, 1.4)
    assert maps["iclone_cc"].tails["CC_Base_L_ToeBase"] == "CC_Base_L_MidToe1"


def test_user_name_map_with_inline_trial_table(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text("""
[scheme]
name = "mine"
metres_per_unit = 0.001
detect = ["pelvis"]
cmu_trial_fps = true
[bones]
pelvis = "Hips"
spine = ["LowerBack"]
[tails]
head = [0, 1, 2]
[fractions]
Spine = 0.25
[trial_fps]
7 = { fps = 30, trials = "1-2,9" }
""")
    m = read_name_map(path)
    assert m.name == "mine" and m.bones == {"pelvis": ("Hips",), "spine": ("LowerBack",)}
    assert m.tails == {"head": (0.0, 1.0, 2.0)} and m.fractions == {"Spine": (0.25, None)}
    assert m.trial_fps == {"07_01": 30.0, "07_02": 30.0, "07_09": 30.0}
    assert m.matches(["pelvis", "x"]) and not m.matches(["hip"])


@pytest.mark.parametrize("text, fragment", [
    ("[scheme\nname=1", "not valid TOML"),
    ("[scheme]\nname = 'x'\n[bones]\na = 'Hips'\n", "metres_per_unit"),
    ("[scheme]\nname = 'x'\nmetres_per_unit = -1\n[bones]\na = 'Hips'\n", "> 0"),
    ("[scheme]\nname = 'x'\nmetres_per_unit = 1\n", "[bones]"),
    ("[scheme]\nname = 'x'\nmetres_per_unit = 1\n[bones]\na = 3\n", "[bones]"),
    ("[scheme]\nname = 'x'\nmetres_per_unit = 1\n[bones]\na = 'Hips'\n[tails]\na = [1, 2]\n",
     "3 numbers"),
    ("[scheme]\nname = 'x'\nmetres_per_unit = 1\ntrial_fps_table = 'nope.toml'\n[bones]\n"
     "a = 'Hips'\n", "not found"),
])
def test_bad_name_maps(tmp_path, text, fragment):
    path = tmp_path / "bad_map.toml"
    path.write_text(text)
    with pytest.raises(MotionError) as info:
        read_name_map(path)
    assert str(path) in str(info.value) and fragment in str(info.value)
