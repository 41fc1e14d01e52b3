"""The PVH's semantic channels made again from a labels store's keypoints (``labels_from_keypoints``):
the same labels as the store's own for keypoint detectors, and left/right keypoints swapped give the
left/right channels swapped; ``semvol infer --labels`` with a streamed model feeds the network from
those keypoints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from semvol_cli.detectors import Detection
from semvol_cli.imaging.mattes import MatteConfig
from semvol_cli.io.capture import load_capture
from semvol_cli.io.stores import open_store
from semvol_cli.models import ModelConfig
from semvol_cli.pipeline.label import write_label_store
from semvol_cli.pipeline.labellers import GroundTruthDetector
from semvol_cli.pipeline.mattes import write_mattes_store
from semvol_cli.pipeline.pvh import PVHStoreConfig, build_pvh_store
from semvol_cli.testing import run_cli
from semvol_cli.training.detector_noise import SWAP
from semvol_cli.volume.grid import GridConfig
from semvol_cli.volume.semantic import SemanticConfig

EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
MOTION = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "motion"
VIEWS = ["cam_01", "cam_02"]
FRAMES = range(0, 3)


class SwappedTruth(GroundTruthDetector):
    """The true joints with the performer's left and right exchanged."""

    def detect(self, frame, *, camera, index, matte=None) -> Detection:
        d = super().detect(frame, camera=camera, index=index, matte=matte)
        return Detection(keypoints=d.keypoints[SWAP], people=d.people, dropped=d.dropped)


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    root = tmp_path_factory.mktemp("pvh_keypoints")
    with load_capture(EXAMPLE, frames=lambda n: FRAMES) as cap:
        write_mattes_store(cap, root / "mattes.zarr", config=MatteConfig(), cameras=VIEWS)
        for name, backend in (("truth", GroundTruthDetector), ("swapped", SwappedTruth)):
            write_label_store(cap, root / "mattes.zarr", root / f"{name}.zarr", backend=backend(capture_root=EXAMPLE),
                              cameras=VIEWS)
        rig = cap.rig
    return root, rig


def _pvh(root: Path, rig, labels: str, from_keypoints: bool, name: str) -> np.ndarray:
    out = root / f"{name}.zarr"
    build_pvh_store(rig, root / "mattes.zarr", out, PVHStoreConfig(
        views=VIEWS, grid_config=GridConfig(size_m=2.2, resolution=24), labels_path=root / labels,
        semantic=SemanticConfig(form="parts"), labels_from_keypoints=from_keypoints))
    return np.asarray(open_store(out, stage="pvh")["pvh"][:])


def test_keypoint_labels_are_the_stores_own_labels_for_a_keypoint_detector(stores):
    root, rig = stores
    a = _pvh(root, rig, "truth.zarr", False, "images")
    b = _pvh(root, rig, "truth.zarr", True, "keypoints")
    assert a[:, 1:].sum() > 10
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_swapped_keypoints_swap_the_left_and_right_channels(stores):
    root, rig = stores
    truth = _pvh(root, rig, "truth.zarr", True, "t")
    swapped = _pvh(root, rig, "swapped.zarr", True, "s")
    names = SemanticConfig(form="parts").channel_names()
    left, right = names.index("part:left_upper_arm") + 1, names.index("part:right_upper_arm") + 1
    np.testing.assert_allclose(truth[:, 0], swapped[:, 0])  # the occupancy does not depend on the labels
    assert np.abs(truth[:, left] - truth[:, right]).sum() > 1.0
    assert np.abs(swapped[:, left] - truth[:, right]).sum() < 0.05 * np.abs(truth[:, right]).sum()


def test_infer_labels_feed_a_streamed_models_channels(stores, tmp_path):
    from semvol_cli.training.stream import StreamConfig
    from semvol_cli.training.stream_train import StreamTrainOptions, default_stream_model, train_streamed

    root, _ = stores
    tiny = ModelConfig(grid=16, enc_filters=(4, 4, 8, 8, 8), dec_filters=(8, 8, 8, 4, 4), latent=8, lstm_hidden=16,
                       disc_filters=(4, 8, 8))
    stream = StreamConfig(grid=16, window=3, cams=(2,))
    train_streamed(tmp_path / "run", config=default_stream_model(tiny, stream), stream=stream,
                   options=StreamTrainOptions(mocap=(MOTION,), windows=1, workers=0, max_steps=2, val_windows=1))
    joints = {}
    for run, name in (("a", "truth"), ("b", "truth"), ("c", "swapped")):
        out = tmp_path / f"{run}_result.zarr"
        r = run_cli("infer", EXAMPLE, "--views", ",".join(VIEWS), "--frames", "0:3", "--labels", root / f"{name}.zarr",
                    "--model", tmp_path / "run", "--no-fuse", "-o", out)
        assert r.exit_code == 0, r.output
        joints[run] = np.asarray(open_store(out, stage="result")["joints_raw"][:])
    assert np.isfinite(joints["a"]).all()
    # the same keypoints give the same joints; the swapped keypoints move them (a 2-step model barely
    # reads its input yet, so the move is small, but it is there)
    np.testing.assert_array_equal(joints["a"], joints["b"])
    assert np.abs(joints["a"] - joints["c"]).max() > 1e-6


def _enlarged_copy(src: Path, out: Path) -> None:
    """The mattes store ``src`` (held reduced) enlarged back to the frames' sizes, as ``infer --matte-side``
    stored it before it kept them reduced (bilinear, then quantised again)."""
    from semvol_cli.imaging.mattes import dequantize_matte, enlarge_matte, quantize_matte
    from semvol_cli.io.stores import create_store, open_typed

    group, meta = open_typed(src, "mattes")
    attrs = {k: v for k, v in meta.stage_attrs().items() if k != "stored_sizes"}
    (w, h), held = meta.image_sizes[0], meta.held_size(meta.cameras[0])
    small = np.asarray(group["matte"][:])[..., :held[1], :held[0]]
    with create_store(out, stage="mattes", overwrite=True, attrs=attrs) as g:
        g.create_array("matte", shape=(*small.shape[:2], h, w), chunks=(1, 1, h, w), dtype="uint8")[:] = np.stack(
            [[quantize_matte(enlarge_matte(dequantize_matte(m), (w, h))) for m in frame] for frame in small])
        g.create_array("frame_index", shape=(len(small),), chunks=(len(small),), dtype="int64")[:] = group[
            "frame_index"][:]


@pytest.fixture(scope="module")
def halved(stores):
    """The example's mattes computed and kept at half its size (160 x 90), and the same enlarged back."""
    root, rig = stores
    with load_capture(EXAMPLE, frames=lambda n: FRAMES) as cap:
        write_mattes_store(cap, root / "half.zarr", config=MatteConfig(), cameras=VIEWS, max_side=160)
    _enlarged_copy(root / "half.zarr", root / "half_enlarged.zarr")
    return root, rig


def _pvh_of(root: Path, rig, mattes: str, from_keypoints: bool, name: str) -> np.ndarray:
    out = root / f"{name}.zarr"
    build_pvh_store(rig, root / mattes, out, PVHStoreConfig(
        views=VIEWS, grid_config=GridConfig(size_m=2.2, resolution=24), labels_path=root / "truth.zarr",
        semantic=SemanticConfig(form="parts"), labels_from_keypoints=from_keypoints))
    return np.asarray(open_store(out, stage="pvh")["pvh"][:])


def test_mattes_kept_reduced_record_their_size_and_the_labeller_reads_them_at_the_frames(halved):
    from semvol_cli.pipeline.label import _Mattes

    root, _ = halved
    m = open_store(root / "half.zarr", stage="mattes")
    assert m["matte"].shape == (3, 2, 90, 160)
    assert m.attrs["semvol"]["stored_sizes"] == [[160, 90], [160, 90]]
    assert m.attrs["semvol"]["image_sizes"] == [[320, 180], [320, 180]]
    assert "stored_sizes" not in open_store(root / "mattes.zarr", stage="mattes").attrs["semvol"]
    reader = _Mattes(root / "half.zarr", VIEWS, {v: (320, 180) for v in VIEWS}, list(FRAMES), made_from=None)
    full = _Mattes(root / "half_enlarged.zarr", VIEWS, {v: (320, 180) for v in VIEWS}, list(FRAMES), made_from=None)
    a, b = reader.read_frame(1)["cam_01"], full.read_frame(1)["cam_01"]
    assert a.shape == (180, 320) and a.max() > 0.9
    assert np.abs(a - b).max() <= 1 / 255 + 1e-6  # the same enlargement, quantised once or twice
    np.testing.assert_array_equal(reader.read("cam_02", 2), reader.read_frame(2)["cam_02"])


#: the PVH of mattes kept at half the example's size against the same mattes enlarged back (the path before
#: they were kept reduced), 3 frames, 24³: the largest difference of a voxel's probability, and the mean
#: (measured 2026-12-24: 0.16 and 0.0003 from keypoints, 0.24 and 0.0004 from label images; docs/performance.md)
HELD_MAX, HELD_MEAN = 0.3, 0.002


@pytest.mark.parametrize("from_keypoints", [True, False])
def test_the_pvh_of_mattes_kept_reduced_is_that_of_the_mattes_enlarged(halved, from_keypoints):
    root, rig = halved
    kept = _pvh_of(root, rig, "half.zarr", from_keypoints, f"kept_{from_keypoints}")
    enlarged = _pvh_of(root, rig, "half_enlarged.zarr", from_keypoints, f"enlarged_{from_keypoints}")
    assert kept[:, 0].max() > 0.5 and kept[:, 1:].sum() > 10
    d = np.abs(kept - enlarged)
    print(f"keypoints={from_keypoints}: max {d.max():.4f} mean {d.mean():.5f} "
          f"occ mean {d[:, 0].mean():.5f} parts mean {d[:, 1:].mean():.5f}")
    assert d.max() < HELD_MAX and d.mean() < HELD_MEAN
    inside_a, inside_b = kept[:, 0] >= 0.5, enlarged[:, 0] >= 0.5
    assert (inside_a & inside_b).sum() / (inside_a | inside_b).sum() > 0.95
