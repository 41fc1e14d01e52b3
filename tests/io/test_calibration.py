"""Calibration formats: round trips, detection, lookup, name matching and bad input."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from semvol_cli.errors import CalibrationError, CaptureError
from semvol_cli.geometry.camera import Camera, rodrigues
from semvol_cli.geometry.rig import Rig
from semvol_cli.io.calibration import (
    CALIBRATION_FORMATS,
    camera_key,
    detect_format,
    find_calibration,
    match_camera_names,
    name_match_level,
    read_calibration,
    write_calibration,
)
from semvol_cli.io.calibration.qualisys import write_qca
from semvol_cli.io.calibration.toml_format import format_toml, parse_toml

CONTRACT_EXAMPLE = """\
[cam_01]
name = "cam_01"
size = [ 1920.0, 1080.0 ]
matrix = [ [ 1500.0, 0.0, 959.5 ], [ 0.0, 1502.0, 539.5 ], [ 0.0, 0.0, 1.0 ] ]
distortions = [ -0.05, 0.1, 0.001, -0.002 ]
rotation = [ 1.2, -1.2, 1.2 ]
translation = [ 0.1, 1.2, 4.0 ]
fisheye = false

[cam_02]
name = "cam_02"
size = [ 1920.0, 1080.0 ]
matrix = [ [ 1500.0, 0.0, 959.5 ], [ 0.0, 1500.0, 539.5 ], [ 0.0, 0.0, 1.0 ] ]
distortions = [ -0.05, 0.1, 0.001, -0.002, 0.01 ]
rotation = [ 1.5, 0.2, -0.3 ]
translation = [ -0.4, 1.0, 3.5 ]
fisheye = false

[metadata]
adjusted = false
error = 0.0
"""


def make_rig(count: int = 3, *, seed: int = 0, prefix: str = "cam_") -> Rig:
    rng = np.random.default_rng(seed)
    cams = []
    for i in range(count):
        a = 2 * np.pi * i / count
        centre = np.array([3 * np.cos(a), 3 * np.sin(a), 1.5])
        z = -centre / np.linalg.norm(centre)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        rot = np.stack([x, np.cross(z, x), z])
        cams.append(Camera(
            name=f"{prefix}{i + 1:02d}", size=(1088, 1920),
            matrix=[[rng.uniform(1500, 1700), 0, rng.uniform(520, 560)],
                    [0, rng.uniform(1500, 1700), rng.uniform(940, 980)], [0, 0, 1]],
            distortions=[rng.uniform(-0.1, 0), rng.uniform(0, 0.2), 1e-4, -3e-4, 0.0],
            rotation=rot, translation=-rot @ centre))
    return Rig(cameras=tuple(cams), source="<test>")


def assert_same_rig(a: Rig, b: Rig, *, atol: float = 1e-12) -> None:
    assert a.names == b.names
    for ca, cb in zip(a, b, strict=True):
        assert ca.size == cb.size and ca.fisheye == cb.fisheye
        np.testing.assert_allclose(cb.matrix, ca.matrix, rtol=1e-15, atol=0)
        np.testing.assert_allclose(cb.distortions, ca.distortions, rtol=1e-15, atol=0)
        np.testing.assert_allclose(cb.rotation, ca.rotation, atol=atol)
        np.testing.assert_allclose(cb.translation, ca.translation, atol=atol)


def one_line(exc: pytest.ExceptionInfo, *needles: str) -> None:
    msg = str(exc.value)
    assert "\n" not in msg, msg
    for needle in needles:
        assert needle in msg, msg


# ------------------------------------------------------------------------------ TOML
def test_contract_example_reads():
    rig = parse_toml(CONTRACT_EXAMPLE, source="x.toml")
    assert rig.names == ("cam_01", "cam_02")
    cam = rig["cam_01"]
    assert cam.size == (1920, 1080) and not cam.fisheye
    np.testing.assert_array_equal(cam.distortions, [-0.05, 0.1, 0.001, -0.002, 0.0])
    np.testing.assert_array_equal(rig["cam_02"].distortions[4], 0.01)
    np.testing.assert_allclose(cam.rotation, rodrigues([1.2, -1.2, 1.2]))
    np.testing.assert_array_equal(cam.translation, [0.1, 1.2, 4.0])


def test_toml_written_layout(tmp_path):
    path = tmp_path / "calibration.toml"
    write_calibration(parse_toml(CONTRACT_EXAMPLE), path)
    text = path.read_text()
    assert text.startswith('[cam_01]\nname = "cam_01"\nsize = [ 1920.0, 1080.0 ]\n')
    assert "distortions = [ -0.05, 0.1, 0.001, -0.002 ]" in text
    assert "distortions = [ -0.05, 0.1, 0.001, -0.002, 0.01 ]" in text
    assert text.endswith("[metadata]\nadjusted = false\nerror = 0.0\n")
    assert_same_rig(parse_toml(CONTRACT_EXAMPLE), read_calibration(path))


finite = st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def cameras(draw, index: int) -> Camera:
    fisheye = draw(st.booleans())
    fx = draw(st.floats(50, 5000))
    k = [[fx, draw(st.floats(-1, 1)), draw(st.floats(-100, 3000))],
         [0, draw(st.floats(50, 5000)), draw(st.floats(-100, 3000))], [0, 0, 1]]
    n = 4 if fisheye else draw(st.sampled_from([4, 5]))
    dist = draw(st.lists(st.floats(-1, 1), min_size=n, max_size=n))
    axis = draw(st.lists(st.floats(-1, 1), min_size=3, max_size=3))
    if np.linalg.norm(axis) < 1e-3:
        axis = [1.0, 0.0, 0.0]
    theta = draw(st.floats(0, math.pi))
    rvec = np.asarray(axis) / np.linalg.norm(axis) * theta
    name = draw(st.text(min_size=1, max_size=12)) + f"#{index}"
    return Camera(name=name, size=(draw(st.integers(1, 8000)), draw(st.integers(1, 8000))),
                  matrix=k, distortions=dist, rotation=rvec, fisheye=fisheye,
                  translation=draw(st.lists(st.floats(-50, 50), min_size=3, max_size=3)))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(1, 4).flatmap(lambda n: st.tuples(*[cameras(i) for i in range(n)])))
def test_toml_round_trip_property(cams):
    rig = Rig(cameras=cams)
    back = parse_toml(format_toml(rig))
    assert_same_rig(rig, back, atol=1e-9)


def test_camera_named_metadata_round_trips():
    rig = Rig(cameras=(make_rig(1)["cam_01"].renamed("metadata"),))
    assert parse_toml(format_toml(rig)).names == ("metadata",)


def test_fisheye_toml(tmp_path):
    five = CONTRACT_EXAMPLE.rsplit("fisheye = false", 1)
    with pytest.raises(CalibrationError) as info:  # a fisheye camera takes k1..k4 only
        parse_toml("fisheye = true".join(five), source="f.toml")
    one_line(info, "f.toml", "[cam_02]", "k1, k2, k3, k4")
    rig = parse_toml(CONTRACT_EXAMPLE.replace("fisheye = false", "fisheye = true", 1))
    assert rig["cam_01"].fisheye and not rig["cam_02"].fisheye
    path = tmp_path / "c.toml"
    write_calibration(rig, path)
    assert_same_rig(rig, read_calibration(path))


@pytest.mark.parametrize(
    ("edit", "needles"),
    [
        (lambda t: t.replace("[cam_02]", "[cam_02"), ("not valid TOML",)),
        (lambda t: t.replace("matrix = [ [ 1500.0, 0.0, 959.5 ], [ 0.0, 1502.0, 539.5 ], "
                             "[ 0.0, 0.0, 1.0 ] ]\n", ""), ("[cam_01]", "matrix")),
        (lambda t: t.replace("0.1, 1.2, 4.0", "nan, 1.2, 4.0"), ("[cam_01]", "NaN")),
        (lambda t: t.replace("[ 1500.0, 0.0, 959.5 ], [ 0.0, 1502.0", "[ 0.0, 0.0, 959.5 ], "
                             "[ 0.0, 1502.0"), ("[cam_01]", "singular")),
        (lambda t: t.replace("rotation = [ 1.2, -1.2, 1.2 ]", "rotation = [ 1.2, -1.2 ]"),
         ("[cam_01]", "rotation")),
        (lambda t: t.replace("rotation = [ 1.2, -1.2, 1.2 ]",
                             "rotation = [ [2.0, 0, 0], [0, 1, 0], [0, 0, 1] ]"),
         ("cam_01", "not a proper rotation")),
        (lambda t: t.replace("distortions = [ -0.05, 0.1, 0.001, -0.002 ]",
                             "distortions = [ -0.05, 0.1 ]"), ("[cam_01]", "distortions")),
        (lambda t: t.replace("size = [ 1920.0, 1080.0 ]", "size = [ 1920.5, 1080.0 ]", 1),
         ("[cam_01]", "size")),
        (lambda t: t.replace('"cam_02"', '"cam_01"'), ("repeat", "cam_01")),
        (lambda t: t.replace("translation = [ 0.1, 1.2, 4.0 ]", 'translation = "far"'),
         ("[cam_01]", "translation")),
    ],
)
def test_bad_toml(tmp_path, edit, needles):
    path = tmp_path / "calib.toml"
    path.write_text(edit(CONTRACT_EXAMPLE))
    with pytest.raises(CalibrationError) as info:
        read_calibration(path)
    one_line(info, *needles)


def test_millimetres_and_coincident_cameras(tmp_path):
    path = tmp_path / "mm.toml"
    path.write_text(CONTRACT_EXAMPLE.replace("[ 0.1, 1.2, 4.0 ]", "[ 100.0, 1200.0, 4000.0 ]"))
    with pytest.raises(CalibrationError) as info:
        read_calibration(path)
    one_line(info, "mm.toml", "cam_01", "millimetres")
    assert len(read_calibration(path, check=False)) == 2
    path.write_text(CONTRACT_EXAMPLE.replace("rotation = [ 1.5, 0.2, -0.3 ]\n"
                                             "translation = [ -0.4, 1.0, 3.5 ]",
                                             "rotation = [ 1.2, -1.2, 1.2 ]\n"
                                             "translation = [ 0.1, 1.2, 4.0 ]"))
    with pytest.raises(CalibrationError) as info:
        read_calibration(path)
    one_line(info, "mm.toml", "cam_01", "cam_02", "apart")


def test_empty_toml(tmp_path):
    path = tmp_path / "e.toml"
    path.write_text("[metadata]\nadjusted = false\n")
    with pytest.raises(CalibrationError) as info:
        read_calibration(path)
    one_line(info, "e.toml", "no camera")


# ------------------------------------------------------------------------------ Qualisys
def test_qualisys_round_trip(tmp_path):
    rig = make_rig(4, seed=1)
    path = tmp_path / "Calib.qca.txt"
    write_calibration(rig, path, format="qualisys")
    assert detect_format(path) == "qualisys"
    assert_same_rig(rig, read_calibration(path), atol=1e-12)
    divided = read_calibration(path, distortion="pose2sim")
    np.testing.assert_allclose(divided["cam_02"].distortions, rig["cam_02"].distortions / 64)


def test_qualisys_conversion_by_hand(tmp_path):
    # a camera at lab y = -2 m looking along lab +y, image x along lab +x, image up = lab +z
    rq = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # rows: camera x, y (up), z (back)
    attrs = " ".join(f'r{i + 1}{j + 1}="{rq[i, j]}"' for i in range(3) for j in range(3))
    path = tmp_path / "hand.qca.txt"
    path.write_text(
        "<?xml version='1.0' encoding='ASCII'?>\n<calibration><cameras>"
        '<camera active="1" serial="12345" viewrotation="0">'
        '<fov_video left="8" top="4" right="1031" bottom="771"/>'
        '<fov_video_max left="0" top="0" right="1279" bottom="1023"/>'
        f'<transform x="0" y="-2000" z="0" {attrs}/>'
        '<intrinsic focalLengthU="64000" focalLengthV="64064" centerPointU="40960" '
        'centerPointV="32768" sensorMaxU="81856" sensorMaxV="65472" skew="0" '
        'radialDistortion1="-0.1" radialDistortion2="0.05" radialDistortion3="0.01" '
        'tangentalDistortion1="0.001" tangentalDistortion2="-0.002"/>'
        "</camera></cameras></calibration>")
    cam = read_calibration(path, check=False)["12345"]
    assert cam.size == (1024, 768)
    np.testing.assert_allclose(cam.matrix, [[1000, 0, 640 - 8], [0, 1001, 512 - 4], [0, 0, 1]])
    np.testing.assert_allclose(cam.distortions, [-0.1, 0.05, 0.001, -0.002, 0.01])
    np.testing.assert_allclose(cam.center, [0, -2, 0], atol=1e-12)
    np.testing.assert_allclose(cam.optical_axis, [0, 1, 0], atol=1e-12)
    # a point 1 m in front, 0.1 m to the image right and 0.2 m up the lab z axis
    pix, depth = Camera(name="p", size=cam.size, matrix=cam.matrix, rotation=cam.rotation,
                        translation=cam.translation).project(np.array([0.1, -1.0, 0.2]))
    np.testing.assert_allclose(depth, 1.0)
    np.testing.assert_allclose(pix, [632 + 100, 508 - 200.2])


def qca_text() -> str:
    return (
        "<?xml version='1.0'?>\n<calibration><cameras>"
        '<camera active="1" serial="cam01" viewrotation="0">'
        '<fov_video left="0" top="0" right="1087" bottom="1919"/>'
        '<transform x="1000" y="-2000" z="1500" r11="1" r12="0" r13="0" r21="0" r22="0" '
        'r23="1" r31="0" r32="-1" r33="0"/>'
        '<intrinsic focalLengthU="107000" focalLengthV="107000" centerPointU="34000" '
        'centerPointV="61000" sensorMaxU="69568" sensorMaxV="122816" skew="0" '
        'radialDistortion1="-0.04" radialDistortion2="0.1" radialDistortion3="0" '
        'tangentalDistortion1="0" tangentalDistortion2="0"/>'
        "</camera></cameras></calibration>")


@pytest.mark.parametrize(
    ("old", "new", "needles"),
    [
        ("</calibration>", "", ("not valid Qualisys XML",)),
        ('focalLengthU="107000" ', "", ("'cam01'", "focalLengthU")),
        ('x="1000"', 'x="abc"', ("'cam01'", "not a number")),
        ('r11="1"', 'r11="2"', ("'cam01'", "rotation")),
        ('viewrotation="0"', 'viewrotation="90"', ("'cam01'", "viewrotation")),
        ('skew="0"', 'skew="3"', ("'cam01'", "skew")),
        ('sensorMaxV="122816"', 'sensorMaxV="99999"', ("'cam01'", "sub-pixel")),
        ('r11="1"', 'r11="NaN"', ("'cam01'", "not finite")),
        ("<calibration>", "<calib>", ("not valid Qualisys XML",)),
    ],
)
def test_bad_qualisys(tmp_path, old, new, needles):
    path = tmp_path / "bad.qca.txt"
    text = qca_text()
    assert old in text
    path.write_text(text.replace(old, new))
    with pytest.raises(CalibrationError) as info:
        read_calibration(path, check=False)
    one_line(info, "bad.qca.txt", *needles)


def test_qualisys_options(tmp_path):
    path = tmp_path / "a.qca.txt"
    path.write_text(qca_text())
    with pytest.raises(CalibrationError) as info:
        read_calibration(path, distortion="halved")
    one_line(info, "raw", "pose2sim")
    with pytest.raises(CalibrationError) as info:
        read_calibration(path, default_size=(10, 10))
    one_line(info, "no option default_size", "distortion")
    inactive = tmp_path / "b.qca.txt"
    inactive.write_text(qca_text().replace('active="1"', 'active="0"'))
    with pytest.raises(CalibrationError, match="inactive"):
        read_calibration(inactive)


# ------------------------------------------------------------------------------ OpenCV YAML
def test_opencv_round_trip(tmp_path):
    rig = make_rig(3, seed=2, prefix="")
    write_calibration(rig, tmp_path / "yml", format="opencv")
    assert sorted(p.name for p in (tmp_path / "yml").iterdir()) == ["extri.yml", "intri.yml"]
    for path in (tmp_path / "yml", tmp_path / "yml" / "intri.yml", tmp_path / "yml" / "extri.yml"):
        assert detect_format(path) == "opencv"
        assert_same_rig(rig, read_calibration(path), atol=0)


EASYMOCAP_INTRI = """%YAML:1.0
---
names:
  - "1"
  - "2"
K_1: !!opencv-matrix
  rows: 3
  cols: 3
  dt: d
  data: [1000.0, 0.0, 960.2, 0.0, 1000.0, 539.7, 0.0, 0.0, 1.0]
dist_1: !!opencv-matrix
  rows: 1
  cols: 5
  dt: d
  data: [-0.1, 0.02, 0.0, 0.0, 0.0]
K_2: !!opencv-matrix
  rows: 3
  cols: 3
  dt: d
  data: [1100.0, 0.0, 640.0, 0.0, 1100.0, 360.0, 0.0, 0.0, 1.0]
dist_2: !!opencv-matrix
  rows: 1
  cols: 5
  dt: d
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
"""

EASYMOCAP_EXTRI = """%YAML:1.0
---
names:
  - "1"
  - "2"
R_1: !!opencv-matrix
  rows: 3
  cols: 1
  dt: d
  data: [1.5, 0.0, 0.0]
T_1: !!opencv-matrix
  rows: 3
  cols: 1
  dt: d
  data: [0.0, 1.0, 3.0]
R_2: !!opencv-matrix
  rows: 3
  cols: 1
  dt: d
  data: [1.2, 1.2, -1.2]
Rot_2: !!opencv-matrix
  rows: 3
  cols: 3
  dt: d
  data: [1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0]
T_2: !!opencv-matrix
  rows: 3
  cols: 1
  dt: d
  data: [0.5, 1.0, 3.0]
"""


def test_easymocap_files(tmp_path, caplog):
    (tmp_path / "intri.yml").write_text(EASYMOCAP_INTRI)
    (tmp_path / "extri.yml").write_text(EASYMOCAP_EXTRI)
    with caplog.at_level(logging.WARNING):
        rig = read_calibration(tmp_path)
    assert rig.names == ("1", "2")
    assert rig["1"].size == (1920, 1079) and rig["2"].size == (1280, 720)
    assert "no W_/H_ image size" in caplog.text
    np.testing.assert_allclose(rig["1"].rotation, rodrigues([1.5, 0, 0]))
    np.testing.assert_allclose(rig["2"].rotation, rodrigues([np.pi / 2, 0, 0]), atol=1e-12)
    sized = read_calibration(tmp_path / "intri.yml", default_size=(1920, 1080))
    assert sized["1"].size == (1920, 1080)


@pytest.mark.parametrize(
    ("intri", "extri", "needles"),
    [
        (EASYMOCAP_INTRI.replace("K_2", "K_3"), EASYMOCAP_EXTRI, ("intri.yml", "'K_2'")),
        (EASYMOCAP_INTRI, EASYMOCAP_EXTRI.replace("T_1", "T_9"), ("extri.yml", "'T_1'")),
        (EASYMOCAP_INTRI, EASYMOCAP_EXTRI.replace('  - "2"\n', "", 1), ("extrinsics", "2")),
        (EASYMOCAP_INTRI.replace("  rows: 3\n  cols: 3\n  dt: d\n  data: [1000.0",
                                 "  rows: 3\n  cols: 3\n  dt: d\n  data: [1000.0\n"),
         EASYMOCAP_EXTRI, ("intri.yml", "not a readable OpenCV YAML")),
        (EASYMOCAP_INTRI.replace("[-0.1, 0.02, 0.0, 0.0, 0.0]", "[-0.1, 0.02, .nan, 0.0, 0.0]"),
         EASYMOCAP_EXTRI, ("'dist_1'", "NaN")),
        (EASYMOCAP_INTRI.replace("names:", "cameras:"), EASYMOCAP_EXTRI, ("'names'",)),
    ],
)
def test_bad_opencv(tmp_path, intri, extri, needles):
    (tmp_path / "intri.yml").write_text(intri)
    (tmp_path / "extri.yml").write_text(extri)
    with pytest.raises(CalibrationError) as info:
        read_calibration(tmp_path, check=False, default_size=(100, 100))
    one_line(info, *needles)


def test_opencv_missing_extri(tmp_path):
    (tmp_path / "intri.yml").write_text(EASYMOCAP_INTRI)
    with pytest.raises(CalibrationError) as info:
        read_calibration(tmp_path / "intri.yml")
    one_line(info, "extri.yml", "missing")


# ------------------------------------------------------------------------------ registry
def test_registry_and_detection(tmp_path):
    assert set(CALIBRATION_FORMATS) == {"toml", "qualisys", "opencv"}
    rig = make_rig(2)
    xml = tmp_path / "export.xml"
    write_qca(rig, xml)
    assert detect_format(xml) == "qualisys"
    plain = tmp_path / "calib.txt"
    plain.write_text(format_toml(rig))
    assert detect_format(plain) == "toml"
    assert_same_rig(rig, read_calibration(plain), atol=1e-12)
    junk = tmp_path / "junk.dat"
    junk.write_text("hello")
    with pytest.raises(CalibrationError) as info:
        read_calibration(junk)
    one_line(info, "junk.dat", "unknown calibration format", "toml", "qualisys", "opencv")
    with pytest.raises(CalibrationError) as info:
        read_calibration(plain, format="vicon")
    one_line(info, "'vicon'", "qualisys")
    with pytest.raises(CalibrationError, match="no such"):
        read_calibration(tmp_path / "missing.toml")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CalibrationError, match="folder without intri.yml"):
        read_calibration(tmp_path / "empty")
    with pytest.raises(CalibrationError, match="cannot write"):
        write_calibration(rig, tmp_path / "x", format="vicon")


# ------------------------------------------------------------------------------ names, lookup
@pytest.mark.parametrize(
    ("name", "key"),
    [("cam_01", "cam01"), ("Cam01", "cam01"), ("cam01.mp4", "cam01"), ("cam01_json", "cam01"),
     ("int_cam01_img", "cam01"), ("ext_cam01_img", "cam01"), ("12345", "12345"), ("json", "json")],
)
def test_camera_key(name, key):
    assert camera_key(name) == key


def test_match_camera_names():
    cal = ["cam_01", "cam_02", "cam_03"]
    assert match_camera_names(cal, ["cam02_json", "cam_01"]) == {"cam02_json": "cam_02",
                                                                 "cam_01": "cam_01"}
    with pytest.raises(CaptureError) as info:
        match_camera_names(cal, ["cam04"])
    one_line(info, "'cam04'", "no camera", "cam_01")
    with pytest.raises(CaptureError, match="several"):
        match_camera_names(["cam_01", "Cam01"], ["cam01.mp4"])
    with pytest.raises(CaptureError, match="both match"):
        match_camera_names(cal, ["cam01.mp4", "cam01_json"])


def test_find_calibration(tmp_path):
    rig = make_rig(2)
    (tmp_path / "calibration").mkdir()
    (tmp_path / "Config.toml").write_text('[project]\nname = "x"\n')
    with pytest.raises(CaptureError) as info:
        find_calibration(tmp_path)
    one_line(info, "no calibration found", "--calibration PATH")
    write_calibration(rig, tmp_path / "calibration" / "Calib_scene.toml")
    assert find_calibration(tmp_path) == tmp_path / "calibration" / "Calib_scene.toml"
    write_qca(Rig(cameras=tuple(c.renamed(c.name.replace("_", "")) for c in make_rig(3))),
              tmp_path / "Calib.qca.txt")
    with pytest.raises(CaptureError) as info:
        find_calibration(tmp_path)
    one_line(info, "several calibrations", "Calib.qca.txt", "Calib_scene.toml", "--calibration")
    assert find_calibration(tmp_path, ["cam03.mp4"]) == tmp_path / "Calib.qca.txt"
    with pytest.raises(CaptureError) as info:
        find_calibration(tmp_path, ["cam09"])
    one_line(info, "do not match", "cam09", "--calibration PATH")
    write_calibration(rig, tmp_path / "calibration.toml")
    assert find_calibration(tmp_path, ["cam09"]) == tmp_path / "calibration.toml"


def test_name_match_level_prefers_closer_names(tmp_path):
    assert name_match_level(["cam01", "cam02"], ["cam02"]) == 0
    assert name_match_level(["Cam_01", "cam_02"], ["cam01", "CAM02"]) == 1
    assert name_match_level(["int_cam01_img"], ["cam01"]) == 2
    assert name_match_level(["cam01"], ["cam03"]) is None
    assert name_match_level(["cam_01", "cam01"], ["CAM01"]) is None
    rig = make_rig(2, prefix="cam")
    write_qca(rig, tmp_path / "Calib.qca.txt")
    (tmp_path / "calibration").mkdir()
    write_calibration(Rig(cameras=tuple(c.renamed(f"int_{c.name}_img") for c in rig)),
                      tmp_path / "calibration" / "Calib_scene.toml")
    assert find_calibration(tmp_path, ["cam01", "cam02"]) == tmp_path / "Calib.qca.txt"
    with pytest.raises(CaptureError, match="several"):
        find_calibration(tmp_path, ["cam01_json", "cam02_json"])


def test_find_calibration_opencv(tmp_path):
    write_calibration(make_rig(2, prefix="c"), tmp_path / "calibration", format="opencv")
    assert find_calibration(tmp_path) == tmp_path / "calibration" / "intri.yml"
    assert read_calibration(find_calibration(tmp_path, ["c01", "c02"])).names == ("c01", "c02")


def test_write_rejects_what_a_format_cannot_hold(tmp_path):
    cam = make_rig(1)["cam_01"]
    fish = Camera(name="f", size=cam.size, matrix=cam.matrix, rotation=cam.rotation,
                  translation=cam.translation, fisheye=True)
    for fmt in ("qualisys", "opencv"):
        with pytest.raises(CalibrationError, match="fisheye"):
            write_calibration(Rig(cameras=(fish,)), tmp_path / f"x.{fmt}", format=fmt)
    with pytest.raises(CalibrationError, match="letters"):
        write_calibration(Rig(cameras=(cam.renamed("a b"),)), tmp_path / "o", format="opencv")


def test_paths_are_accepted_as_str(tmp_path):
    write_calibration(make_rig(2), str(tmp_path / "c.toml"))
    assert len(read_calibration(str(tmp_path / "c.toml"))) == 2
    assert isinstance(find_calibration(str(tmp_path)), Path)
