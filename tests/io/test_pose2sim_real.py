"""The Qualisys reader on the real Pose2Sim demo capture (docs/calibration.md has the figures).

Checks, on ``/work/shared/pose2sim-demo`` (skipped where it is absent):

* the conversion reproduces Pose2Sim's own ``Calib_qualisys.toml`` exactly (with Pose2Sim's /64
  distortion) and agrees with the independent image-based ``Calib_scene.toml``;
* OpenPose keypoints of the S00 balancing trial triangulate consistently: median reprojection
  error under Pose2Sim's 15 px threshold (about 5 px on the views RANSAC keeps), while a wrong
  principal-point convention is clearly worse.  Keypoints lie near the image centres, so they
  cannot tell the two distortion scalings apart;
* checkerboard corners of the intrinsics images: a planar board maps to the undistorted image by
  a homography, and the raw qca distortion coefficients make it fit better than the /64 ones.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import CaptureError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.rig import Rig
from semvol_cli.geometry.triangulation import (
    reprojection_errors,
    triangulate_dlt,
    triangulate_ransac,
)
from semvol_cli.io.calibration import find_calibration, match_camera_names, read_calibration
from semvol_cli.io.keypoints import list_openpose_frames, read_openpose_json

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
DEMO = SHARED / "pose2sim-demo"
S00 = DEMO / "S00_Demo_Session"
SINGLE = DEMO / "Demo_SinglePerson"
S00_QCA = S00 / "S00_Calibration" / "Calib.qca.txt"
POSE = S00 / "S00_P00_SingleParticipant" / "S00_P00_T01_BalancingTrial" / "pose"
CONF_MIN = 0.3  # Pose2Sim's likelihood_threshold_triangulation for this demo

pytestmark = pytest.mark.skipif(not (S00.is_dir() and SINGLE.is_dir()),
                                reason="shared Pose2Sim demo data not available")


def rotation_deg(a: Camera, b: Camera) -> float:
    d = a.rotation @ b.rotation.T
    return float(np.degrees(np.arccos(np.clip((np.trace(d) - 1) / 2, -1, 1))))


# ------------------------------------------------------------------------------ calibration files
def test_qca_reproduces_pose2sim_conversion():
    ours = read_calibration(S00_QCA, distortion="pose2sim")
    theirs = read_calibration(S00 / "S00_Calibration" / "Calib_qualisys.toml")
    assert ours.names == theirs.names == ("cam_01", "cam_02", "cam_03", "cam_04")
    for a, b in zip(ours, theirs, strict=True):
        assert a.size == b.size == (1088, 1920)
        np.testing.assert_allclose(a.matrix, b.matrix, rtol=1e-12)
        np.testing.assert_allclose(a.distortions, b.distortions, rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(a.center, b.center, atol=1e-6)
        assert rotation_deg(a, b) < 1e-4
    raw = read_calibration(S00_QCA)
    np.testing.assert_allclose(raw["cam_01"].distortions, [-0.046183, 0.139983, 0.000608,
                                                           0.00069, 0.0])
    np.testing.assert_array_equal(raw["cam_01"].matrix, ours["cam_01"].matrix)


def test_qca_agrees_with_image_based_solve():
    qca = read_calibration(SINGLE / "calibration" / "Calib.qca.txt")
    scene = read_calibration(SINGLE / "calibration" / "Calib_scene.toml")
    pairs = match_camera_names(scene.names, qca.names)
    assert pairs == {f"cam0{i}": f"int_cam0{i}_img" for i in range(1, 5)}
    grid = np.stack(np.meshgrid(np.linspace(-1.5, -0.5, 5), np.linspace(-0.5, 0.5, 5),
                                np.linspace(0.0, 1.8, 7)), -1).reshape(-1, 3)
    for name, other in pairs.items():
        a, b = qca[name], scene[other]
        assert np.linalg.norm(a.center - b.center) < 0.2  # measured 5-14 cm
        assert rotation_deg(a, b) < 3.0  # measured 0.9-2.7 degrees
        assert abs(a.matrix[0, 0] / b.matrix[0, 0] - 1) < 0.015  # measured < 1 %
        # the two disagree by 10-29 px (median) on the capture volume around the performer
        gap = np.linalg.norm(a.project(grid)[0] - b.project(grid)[0], axis=1)
        assert np.median(gap) < 35.0


def test_names_across_the_demo_folders():
    qca = read_calibration(SINGLE / "calibration" / "Calib.qca.txt")
    videos = sorted(p.name for p in (SINGLE / "videos").glob("*.mp4"))
    assert match_camera_names(qca.names, videos) == {v: v[:5] for v in videos}
    folders = sorted(p.name for p in POSE.glob("cam*_json"))
    assert match_camera_names(read_calibration(S00_QCA).names, folders) == {
        f"cam0{i}_json": f"cam_0{i}" for i in range(1, 5)}
    # the qca names are the video stems; the scene TOML's int_camNN_img match only loosely
    stems = [v[:5] for v in videos]
    assert find_calibration(SINGLE, stems) == SINGLE / "calibration" / "Calib.qca.txt"
    # cam_NN of both S00 files match camNN_json equally loosely: the user must choose
    with pytest.raises(CaptureError, match="several calibrations.*--calibration"):
        find_calibration(S00 / "S00_Calibration", folders)


# ------------------------------------------------------------------------------ keypoints
@pytest.fixture(scope="module")
def balancing() -> dict[str, list[np.ndarray]]:
    """``{json folder name: [(people, 25, 3) per frame]}`` of the S00 balancing trial."""
    out = {}
    for folder in sorted(POSE.glob("cam*_json")):
        out[folder.name] = [read_openpose_json(p, keypoints=25)
                            for p in list_openpose_frames(folder)]
    return out


def pick_people(cams: list[Camera], frames: list[list[np.ndarray]]):
    """Per frame, the one person per camera whose keypoints agree best across the views.

    Returns the ``(C, M, 2)`` pixels and ``(C, M)`` weights of the chosen people (``M`` =
    frames x 25), confidences at or below ``CONF_MIN`` set to weight 0.
    """
    pixels, weights = [], []
    for t in range(len(frames[0])):
        people = [frames[c][t] for c in range(len(cams))]
        best = None
        for combo in itertools.product(*[range(len(p)) for p in people]):
            kp = np.stack([people[c][i] for c, i in enumerate(combo)])
            w = np.where(kp[..., 2] > CONF_MIN, kp[..., 2], 0.0)
            err = reprojection_errors(cams, triangulate_dlt(cams, kp[..., :2], w), kp[..., :2])
            err = err[(w > 0) & np.isfinite(err)]
            if err.size >= 20 and (best is None or np.median(err) < best[0]):
                best = (float(np.median(err)), kp[..., :2], w)
        assert best is not None, f"frame {t}: no consistent person"
        pixels.append(best[1])
        weights.append(best[2])
    return np.concatenate(pixels, axis=1), np.concatenate(weights, axis=1)


def keypoint_errors(rig: Rig, balancing) -> np.ndarray:
    """Reprojection errors (px) of every confident keypoint view, after DLT."""
    pairs = match_camera_names(rig.names, list(balancing))
    cams = [rig[pairs[name]] for name in balancing]
    px, w = pick_people(cams, list(balancing.values()))
    err = reprojection_errors(cams, triangulate_dlt(cams, px, w), px)
    return err[(w > 0) & np.isfinite(err)]


def with_principal_point(rig: Rig, mirror: bool) -> Rig:
    cams = []
    for c in rig:
        k = c.matrix.copy()
        if mirror:
            k[0, 2] = c.width - 1 - k[0, 2]
        cams.append(Camera(name=c.name, size=c.size, matrix=k, distortions=c.distortions,
                           rotation=c.rotation, translation=c.translation))
    return Rig(cameras=tuple(cams))


@pytest.mark.slow
def test_keypoints_triangulate_consistently(balancing):
    raw = keypoint_errors(read_calibration(S00_QCA), balancing)
    divided = keypoint_errors(read_calibration(S00_QCA, distortion="pose2sim"), balancing)
    assert raw.size > 8000
    # measured: median 12.3 px, 90th percentile 24.8 px, for both scalings
    assert np.median(raw) < 15.0 and np.percentile(raw, 90) < 30.0
    assert abs(np.median(raw) - np.median(divided)) < 0.5
    # a wrong principal-point convention (x mirrored) is much worse: 20.1 px
    mirrored = keypoint_errors(with_principal_point(read_calibration(S00_QCA), True), balancing)
    assert np.median(mirrored) > 1.4 * np.median(raw)


@pytest.mark.slow
def test_ransac_keeps_most_views(balancing):
    rig = read_calibration(S00_QCA)
    pairs = match_camera_names(rig.names, list(balancing))
    cams = [rig[pairs[name]] for name in balancing]
    px, w = pick_people(cams, list(balancing.values()))
    pts, inliers = triangulate_ransac(cams, px, w, threshold_px=15.0)
    err = reprojection_errors(cams, pts, px)[inliers]
    # measured: 75 % of the confident views kept, median 5.1 px (90th percentile 11.0) on them
    assert inliers.sum() > 0.65 * (w > 0).sum()
    assert np.median(err) < 8.0


# ------------------------------------------------------------------------------ checkerboards
def board_residual(cam: Camera, corners: np.ndarray, board: np.ndarray) -> float:
    """RMS px of the best homography from the board plane to the undistorted corners."""
    import cv2

    xy = cam.undistort_pixels(corners)
    h, _ = cv2.findHomography(board, xy, 0)
    fit = np.c_[board, np.ones(len(board))] @ h.T
    return float(np.sqrt(np.mean(np.sum((fit[:, :2] / fit[:, 2:] - xy) ** 2, axis=1)))
                 * cam.matrix[0, 0])


@pytest.mark.slow
def test_checkerboards_prefer_raw_distortion():
    import cv2

    board = np.array([[i, j] for j in range(7) for i in range(4)], dtype=np.float64) * 0.06
    raw = read_calibration(S00_QCA)
    divided = read_calibration(S00_QCA, distortion="pose2sim")
    totals = {"raw": [], "pose2sim": []}
    for name in raw.names:
        folder = S00 / "S00_Calibration" / "intrinsics" / f"int_{name.replace('_', '')}_img"
        res = {"raw": [], "pose2sim": []}
        for image in sorted(folder.glob("*.jpg")):
            gray = cv2.imread(str(image), cv2.IMREAD_GRAYSCALE)
            found, corners = cv2.findChessboardCorners(gray, (4, 7))
            if not found:
                continue
            criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
            corners = cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), criteria).reshape(-1, 2)
            res["raw"].append(board_residual(raw[name], corners, board))
            res["pose2sim"].append(board_residual(divided[name], corners, board))
        assert len(res["raw"]) >= 5
        assert np.median(res["raw"]) < np.median(res["pose2sim"]), name
        for key, values in res.items():
            totals[key] += values
    # measured (24 boards): mean RMS 0.274 px raw, 0.329 px with /64, 0.331 px without distortion
    assert np.mean(totals["raw"]) < 0.9 * np.mean(totals["pose2sim"])
