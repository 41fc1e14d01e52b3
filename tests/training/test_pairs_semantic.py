"""Semantic PVH channels in the training pairs and in inference (training/pairs.py, pipeline/infer.py).

One tiny synthetic capture (4 cameras, 160x90, 6 frames): parts pairs labelled from its 2D
ground truth on a 32³ grid (where the part channels can be checked against the true joints),
dual pairs labelled by the packaged cpm on a 16³ grid (a tiny model trained on them, then
``semvol infer`` on the capture).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from semvol_cli.errors import CaptureError, ConfigError, StoreError
from semvol_cli.joints import JOINT_GROUPS, JOINT_NAMES
from semvol_cli.models import ModelConfig
from semvol_cli.pipeline.labellers import GroundTruthDetector
from semvol_cli.pipeline.synth import write_synth_capture
from semvol_cli.synth.config import SynthConfig
from semvol_cli.testing import one_line_error, run_cli
from semvol_cli.training.pair_dataset import PairDataset, SequenceDataset, load_pairs
from semvol_cli.training.pairs import PairsConfig, _stored_options, build_pairs
from semvol_cli.training.train import TrainOptions, train

pytest.importorskip("cv2")
TINY = ModelConfig(grid=16, enc_filters=(4, 4, 8, 8, 8), dec_filters=(8, 8, 8, 4, 4), latent=8, lstm_hidden=16,
                   disc_filters=(4, 8, 8), window=3, learning_rate=3e-3, batch_size=4)
PARTS = PairsConfig(cams=(2,), starts=1, resolution=32, semantic="parts", detector="truth")
DUAL = PairsConfig(cams=(2,), starts=2, resolution=16, semantic="dual")  # detector: cpm (the default)
#: group index of each of the 26 joints
GROUP_OF = np.array([next(g for g, (_, js) in enumerate(JOINT_GROUPS) if name in js) for name in JOINT_NAMES])


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    return write_synth_capture(SynthConfig(seed=1, rig="ring4", size=(160, 90), max_frames=6, grid_resolution=16,
                                           supersample=1, masks=False), tmp_path_factory.mktemp("cap") / "cap1").path


@pytest.fixture(scope="module")
def parts(capture, tmp_path_factory) -> Path:
    return build_pairs([capture], tmp_path_factory.mktemp("parts"), config=PARTS).stores[0]


@pytest.fixture(scope="module")
def dual(capture, tmp_path_factory) -> Path:
    return build_pairs([capture], tmp_path_factory.mktemp("dual"), config=DUAL).stores[0]


@pytest.fixture(scope="module")
def run_dir(dual, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "run"
    train([dual], out, config=TINY, options=TrainOptions(epochs=(1, 1, 1), cams=(2,), seed=0))
    return out


def _at_joints(volumes: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Trilinear samples ``(F, C, 26)`` of uint8 volumes ``(F, C, g, g, g)`` at normalised joints."""
    v = torch.from_numpy(volumes.astype(np.float32) / 255)
    grid = torch.from_numpy(joints.astype(np.float32))[:, :, None, None, :]
    return torch.nn.functional.grid_sample(v, grid, align_corners=False).reshape(len(v), v.shape[1], -1).numpy()


def test_parts_pairs_have_a_channel_per_group_highest_at_its_joints(parts):
    s = load_pairs([parts])[0]
    assert s.channel_names == ("occupancy", *(f"part:{name}" for name, _ in JOINT_GROUPS))
    assert s.target.shape[1] == 11 and s.inputs.shape[2] == 11 == 1 + len(JOINT_GROUPS)
    ok = s.present
    for vols, least in ((s.target[ok], 0.9), (s.inputs[0][ok], 0.85)):  # 4 views, then 2 views' labels only
        samples = _at_joints(vols, s.joints[ok])
        inside = samples[:, 0] > 0.3  # joints inside the hull (many limbs are thin at 160x90)
        best = samples[:, 1:].argmax(axis=1)
        assert inside.sum() >= 15
        assert (best == GROUP_OF[None])[inside].mean() >= least
        # no part exceeds the occupancy (docs/pvh.md)
        assert (vols[:, 1:].astype(int) <= vols[:, :1].astype(int) + 1).all()
    block = _attrs(parts)
    assert block["pvh"]["semantic"]["form"] == "parts" and block["pvh"]["labels"]["detector"] == "truth"
    assert block["pairs"] == PARTS.to_dict()


def test_dual_pairs_from_cpm_labels_have_two_channels_and_record_the_labeller(dual):
    s = load_pairs([dual])[0]
    assert s.channel_names == ("occupancy", "label") and s.target.shape[1] == 2 and s.inputs.shape[:3] == (2, 6, 2)
    # the label channel is a code (j + 1) / 26 and lives on the hull only
    codes = np.rint(np.arange(27) * 255 / 26).astype(np.uint8)
    for vols in (s.target, s.inputs[0], s.inputs[1]):
        assert np.isin(vols[:, 1], codes).all()
        assert not ((vols[:, 1] > 0) & (vols[:, 0] == 0)).any()
    pvh = _attrs(dual)["pvh"]
    assert pvh["semantic"]["form"] == "dual" and pvh["semantic"]["combine"] == "mean"
    assert pvh["labels"]["detector"] == "cpm" and len(pvh["labels"]["sha256"]) == 64
    assert pvh["combine"] == "product" and pvh["outside"] == "empty"


def _attrs(path: Path) -> dict:
    from semvol_cli.io.stores import open_store, semvol_attrs

    return semvol_attrs(open_store(path, stage="pairs"))


def test_a_cached_store_of_other_semantic_options_is_refused(dual, capture):
    again = build_pairs([capture], dual.parent, config=DUAL)
    assert (again.built, again.reused) == (0, 1)
    for other, said in ((PairsConfig(cams=(2,), starts=2, resolution=16, semantic="parts"), "semantic dual"),
                        (PairsConfig(cams=(2,), starts=2, resolution=16, semantic="dual", semantic_combine="product"),
                         "semantic_combine mean"),
                        (PairsConfig(cams=(2,), starts=2, resolution=16, semantic="dual", detector="truth"),
                         "detector cpm"),
                        (PairsConfig(cams=(2,), starts=2, resolution=16), "semantic dual (asked: none)")):
        with pytest.raises(StoreError, match="other options") as err:
            build_pairs([capture], dual.parent, config=other)
        assert said in str(err.value)
    # stores made before the semantic options count as semantic none; without semantic channels
    # the combine and labeller do not matter
    old = {k: v for k, v in PairsConfig().to_dict().items() if k != "semantic"}
    assert _stored_options(old) == PairsConfig(detector="truth", semantic_combine="product").to_dict()
    assert _stored_options(old) != PairsConfig(semantic="dual").to_dict()


def test_lazy_reading_of_semantic_pairs_gives_the_same_batches(parts):
    eager, lazy = load_pairs([parts], lazy=False), load_pairs([parts], lazy=True)
    a, b = PairDataset(eager), PairDataset(lazy)
    for x, y in zip(a.batch(range(len(a))), b.batch(range(len(b))), strict=True):
        assert torch.equal(x, y)
    a, b = SequenceDataset(eager, window=2), SequenceDataset(lazy, window=2)
    assert len(a) > 0
    for x, y in zip(a.batch(range(len(a))), b.batch(range(len(b))), strict=True):
        assert torch.equal(x, y)


def test_bad_pairs_options_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="--semantic 'both'"):
        PairsConfig(semantic="both")
    with pytest.raises(ConfigError, match="--semantic-combine"):
        PairsConfig(semantic="dual", semantic_combine="max")
    with pytest.raises(ConfigError, match="truth"):
        PairsConfig(semantic="dual", detector="openpose")
    det = GroundTruthDetector(capture_root=tmp_path)
    with pytest.raises(CaptureError, match="ground_truth/joints2d"):
        det.prepare(cameras=["cam_01"], sizes={"cam_01": (160, 90)}, frames=[0])
    msg = one_line_error(run_cli("train", tmp_path, "-o", tmp_path / "run", "--semantic", "none",
                                 "--semantic-combine", "product"))
    assert "--semantic parts" in msg
    msg = one_line_error(run_cli("train", tmp_path, "-o", tmp_path / "run", "--semantic", "all"))
    assert "none|dual|parts" in msg


def test_infer_labels_the_views_for_a_semantic_model_and_refuses_an_occupancy_pvh(run_dir, capture, tmp_path):
    config = json.loads((run_dir / "config.json").read_text())
    assert config["pvh"]["semantic"]["form"] == "dual" and config["model"]["in_channels"] == 2
    res = run_cli("infer", capture, "-o", tmp_path / "result.zarr", "--model", run_dir, "--cams", "2")
    assert res.exit_code == 0, res.output
    import zarr

    g = zarr.open_group(str(tmp_path / "result.zarr"), mode="r")
    assert g["volume"].shape == (6, 2, 16, 16, 16) and g.attrs["semvol"]["semantic"]["form"] == "dual"
    present = np.asarray(g["present"][:])
    assert present.sum() >= 4 and np.isfinite(np.asarray(g["joints"][:])[present]).all()
    # a PVH store of the occupancy alone: refused, naming the options that make the right one
    from semvol_cli.imaging.mattes import MatteConfig
    from semvol_cli.io.capture import load_capture
    from semvol_cli.pipeline.mattes import write_mattes_store
    from semvol_cli.pipeline.pvh import PVHStoreConfig, build_pvh_store
    from semvol_cli.volume.grid import GridConfig

    with load_capture(capture) as cap:
        write_mattes_store(cap, tmp_path / "mattes.zarr", config=MatteConfig(), cameras=["cam_01", "cam_02"])
        rig = cap.rig
    build_pvh_store(rig, tmp_path / "mattes.zarr", tmp_path / "pvh.zarr",
                    PVHStoreConfig(views=["cam_01", "cam_02"], grid_config=GridConfig(size_m=2.2, resolution=16)))
    msg = one_line_error(run_cli("infer", tmp_path / "pvh.zarr", "-o", tmp_path / "r.zarr", "--model", run_dir))
    assert "channels occupancy" in msg and "--semantic dual --semantic-combine mean --labels" in msg
    assert "--detector cpm" in msg and "--resolution 16" in msg
    assert not (tmp_path / "r.zarr").exists()


def test_a_pvh_store_of_other_semantic_or_hull_options_is_refused(run_dir, tmp_path):
    from semvol_cli.errors import StoreError
    from semvol_cli.io.schema import PVHMeta
    from semvol_cli.pipeline.infer import _check_pvh_store, load_trained

    def typed(block):
        return PVHMeta.from_attrs({"voxel_size_m": 2.2 / 16} | block, path=tmp_path / "p.zarr")

    loaded = load_trained(run_dir, device="cpu")
    good = {"grid_shape": [16] * 3, "grid_size_m": 2.2, "channel_names": ["occupancy", "label"],
            "semantic": {"form": "dual", "combine": "mean"}, "pvh": {"combine": "product", "outside": "empty"}}
    _check_pvh_store(typed(good), tmp_path / "p.zarr", loaded)
    for change, said in (({"semantic": {"form": "dual", "combine": "product"}}, "semantic dual/product"),
                         ({"pvh": {"combine": "paper", "outside": "empty"}}, "--combine paper"),
                         ({"channel_names": ["occupancy", "part:head"]}, "channels occupancy, part:head"),
                         ({"grid_shape": [32] * 3}, "not the model's")):
        with pytest.raises(StoreError, match="--semantic-combine mean") as err:
            _check_pvh_store(typed(good | change), tmp_path / "p.zarr", loaded)
        assert said in str(err.value)


def test_a_cached_store_labelled_by_other_cpm_weights_is_refused(dual, capture, tmp_path, monkeypatch):
    import semvol_cli.detectors.cpm as cpm

    other = tmp_path / "other_cpm.pt"
    other.write_bytes(cpm.DEFAULT_WEIGHTS.read_bytes() + b"\0")  # any other bytes: another sha256
    monkeypatch.setattr(cpm, "DEFAULT_WEIGHTS", other)
    with pytest.raises(StoreError, match="other cpm weights"):
        build_pairs([capture], dual.parent, config=DUAL)
    monkeypatch.undo()
    assert build_pairs([capture], dual.parent, config=DUAL).reused == 1


def test_a_cached_store_labelled_with_other_cpm_test_time_options_is_refused(dual, capture, monkeypatch):
    """Pairs labelled before the cpm's flip test (or with another decoder) are not reused under it."""
    import semvol_cli.detectors.cpm as cpm

    monkeypatch.setattr(cpm, "DEFAULT_FLIP_TEST", not cpm.DEFAULT_FLIP_TEST)
    with pytest.raises(StoreError, match=f"flip_test={not cpm.DEFAULT_FLIP_TEST}, decoder"):
        build_pairs([capture], dual.parent, config=DUAL)
    monkeypatch.undo()
    monkeypatch.setattr(cpm, "DEFAULT_DECODER", "softargmax")
    with pytest.raises(StoreError, match="decoder=softargmax"):
        build_pairs([capture], dual.parent, config=DUAL)
    monkeypatch.undo()
    assert build_pairs([capture], dual.parent, config=DUAL).reused == 1
