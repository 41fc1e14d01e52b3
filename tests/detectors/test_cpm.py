"""The built-in ``cpm`` detector: model shapes, peak decoding and crops against analytic truth, a
tiny CPM that learns on a tiny synthetic capture, the backend, the CLIs and missing weights."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from semvol_cli.cli import app
from semvol_cli.detectors import create_detector
from semvol_cli.detectors.cpm import (
    DEFAULT_WEIGHTS,
    PACKAGED_NAME,
    CPMDetector,
    CPMPredictor,
    WeightsError,
    crop_transform,
    load_cpm,
    save_cpm,
)
from semvol_cli.detectors.cpm_model import CPM, FLIP_PERMUTATION, CPMConfig, cpm_loss, decode_peaks
from semvol_cli.errors import ConfigError, ShapeError
from semvol_cli.evaluation.evaluate_labeller import evaluate_labeller, pck
from semvol_cli.joints import JOINT_NAMES, N_JOINTS
from semvol_cli.pipeline.jobs import single_thread
from semvol_cli.training.train_labeller import TrainLabellerConfig, make_example, train_labeller

runner = CliRunner()
EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
TINY = CPMConfig(input_size=32, backbone=(8, 16, 16), stage_channels=16, stages=2, sigma_px=1.5)


def test_model_shapes_and_config_round_trip():
    cfg = CPMConfig(input_size=32, backbone=(4, 8, 8), stage_channels=8, stages=3)
    out = CPM(cfg)(torch.zeros(2, 3, 32, 32))
    assert len(out) == 3
    assert all(o.shape == (2, N_JOINTS + 1, 8, 8) for o in out)
    assert CPMConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ShapeError):
        CPM(cfg)(torch.zeros(1, 3, 16, 16))
    with pytest.raises(ConfigError):
        CPMConfig(input_size=30)
    with pytest.raises(ConfigError):
        CPMConfig.from_dict({"input_size": 32, "colour": 1})
    loss = cpm_loss(out, torch.zeros_like(out[0]))
    assert loss.ndim == 0 and float(loss.detach()) >= 0


def test_flip_permutation_swaps_left_and_right():
    perm = FLIP_PERMUTATION
    assert all(perm[perm[j]] == j for j in range(N_JOINTS))
    li, ri = JOINT_NAMES.index("LeftHand"), JOINT_NAMES.index("RightHand")
    assert perm[li] == ri and perm[JOINT_NAMES.index("Neck")] == JOINT_NAMES.index("Neck")


def test_decode_peaks_finds_sub_cell_gaussian_centres():
    rng = np.random.default_rng(1)
    true = rng.uniform(4, 27, size=(N_JOINTS, 2))  # crop pixels of a 32-px crop (8x8 maps)
    cells = (np.arange(8) + 0.5) * 4 - 0.5
    gy, gx = np.meshgrid(cells, cells, indexing="ij")
    maps = np.exp(-((gx[None] - true[:, 0, None, None]) ** 2 + (gy[None] - true[:, 1, None, None]) ** 2)
                  / (2 * 5.0**2))
    kp = decode_peaks(0.9 * maps)
    assert np.abs(kp[:, :2] - true).max() < 1.0
    assert np.allclose(kp[:, 2], 0.9, atol=0.15)
    empty = decode_peaks(np.zeros((N_JOINTS, 8, 8)))
    assert np.isnan(empty[:, :2]).all() and (empty[:, 2] == 0).all()


def test_crop_transform_maps_the_box_centre_to_the_crop_centre_and_flips():
    a = crop_transform(100.0, 50.0, 40.0, 32)
    assert np.allclose(a @ [100, 50, 1], [15.5, 15.5])
    assert np.allclose(a @ [120, 50, 1] - a @ [100, 50, 1], [16, 0])
    f = crop_transform(100.0, 50.0, 40.0, 32, flip=True)
    assert np.allclose(f @ [120, 50, 1] - f @ [100, 50, 1], [-16, 0])


def test_pck_counts_visible_joints_within_a_tenth_of_the_diagonal():
    uv = np.zeros((N_JOINTS, 2))
    uv[:, 0] = np.linspace(0, 30, N_JOINTS)
    uv[:, 1] = np.linspace(0, 40, N_JOINTS)  # diagonal 50 px -> 5 px
    vis = np.ones(N_JOINTS, bool)
    vis[3] = False
    pred = np.column_stack([uv + [4.9, 0], np.ones(N_JOINTS)])
    pred[0, 0] += 0.2
    pred[1, :2] = np.nan
    ok, counted, thr = pck(pred, uv, vis)
    assert thr == pytest.approx(5.0)
    assert counted.sum() == N_JOINTS - 1
    assert not ok[0] and not ok[1] and not ok[3] and ok[2] and ok[4:].all()


@pytest.fixture(scope="module")
def tiny_capture(tmp_path_factory) -> Path:
    from semvol_cli.pipeline.synth import write_synth_capture
    from semvol_cli.synth.config import SynthConfig

    dest = tmp_path_factory.mktemp("cpm") / "tiny"
    cfg = SynthConfig(rig="ring4", size=(160, 90), max_frames=4, seed=5, grid_resolution=8, supersample=1)
    write_synth_capture(cfg, dest)
    return dest


@pytest.fixture(scope="module")
def tiny_models(tiny_capture, tmp_path_factory) -> tuple[Path, Path, list[dict]]:
    folder = tmp_path_factory.mktemp("models")
    torch.manual_seed(0)
    untrained = folder / "untrained.pt"
    save_cpm(untrained, CPM(TINY).eval())
    trained = folder / "trained.pt"
    # one torch thread: this network is too small to gain from two, and on a busy 2-core machine two
    # made its 20 epochs 8 times slower (37 s of CPU against 4.5 s)
    with single_thread():
        res = train_labeller([tiny_capture], trained, model_config=TINY,
                             config=TrainLabellerConfig(epochs=20, batch=8, lr=5e-3, val_fraction=0.0, seed=0))
    return untrained, trained, res.history


def _loss(path: Path, capture: Path) -> float:
    from semvol_cli.io.capture import load_capture
    from semvol_cli.io.joints2d_csv import read_joints2d_csv

    model, _ = load_cpm(path)
    total = []
    with load_capture(capture) as cap, torch.inference_mode(), single_thread():
        for name in cap.names:
            fr, uv, _ = read_joints2d_csv(capture / "ground_truth" / "joints2d" / f"{name}.csv")
            ex = [make_example(cap.read(name, int(f)), u, model.config) for f, u in zip(fr, uv, strict=True)]
            x = torch.from_numpy(np.stack([e[0] for e in ex])).permute(0, 3, 1, 2).float() / 255 - 0.5
            y = torch.from_numpy(np.stack([e[1] for e in ex]))
            total.append(float(cpm_loss(model(x)[-1:], y)))
    return float(np.mean(total))


def test_a_tiny_cpm_learns_on_a_tiny_synthetic_capture(tiny_capture, tiny_models):
    untrained, trained, history = tiny_models
    assert len(history) == 20 and history[-1]["train_loss"] < 0.5 * history[0]["train_loss"]
    before, after = _loss(untrained, tiny_capture), _loss(trained, tiny_capture)
    assert after < 0.7 * before, (before, after)
    for side in (".json", ".csv"):
        assert trained.with_suffix(side).is_file()


def test_resized_keeps_the_weights_and_scales_the_target_sigma():
    torch.manual_seed(3)
    model = CPM(TINY).eval()
    big = model.resized(48)
    assert big is not model and model.config.input_size == 32 and big.config.input_size == 48
    assert big.config.sigma_px == pytest.approx(TINY.sigma_px * 1.5)
    assert big.config.backbone == TINY.backbone and not big.training
    for k, v in model.state_dict().items():
        assert torch.equal(v, big.state_dict()[k]), k
    assert big(torch.zeros(1, 3, 48, 48))[-1].shape == (1, N_JOINTS + 1, 12, 12)
    assert model.resized(32) is model


def test_train_labeller_fine_tunes_weights_at_another_input_size(tiny_capture, tiny_models, tmp_path):
    _, trained, _ = tiny_models
    out = tmp_path / "big.pt"
    with single_thread():
        res = train_labeller([tiny_capture], out, init=trained, input_size=48,
                             config=TrainLabellerConfig(epochs=1, batch=8, lr=1e-3, val_fraction=0.0, seed=0))
    model, meta = load_cpm(out)
    assert model.config.input_size == 48 and res.steps > 0
    assert model.config.sigma_px == pytest.approx(TINY.sigma_px * 1.5)
    assert model(torch.zeros(1, 3, 48, 48))[-1].shape[-1] == 12


class _Oracle:
    """A backend that returns the ground-truth joints of the capture (confidence 1)."""

    name, needs_frames = "oracle", True

    def __init__(self, root: Path) -> None:
        from semvol_cli.io.joints2d_csv import read_joints2d_csv

        self.uv = {}
        for f in sorted((root / "ground_truth" / "joints2d").glob("*.csv")):
            fr, uv, _ = read_joints2d_csv(f)
            self.uv[f.stem] = dict(zip(fr.tolist(), uv, strict=True))

    def prepare(self, **_):
        pass

    def detect(self, frame, *, camera, index, matte=None):
        from semvol_cli.detectors import Detection

        uv = self.uv[camera][index]
        return Detection(keypoints=np.column_stack([uv, np.isfinite(uv).all(axis=1)]))

    def describe(self):
        return {"name": self.name}


def test_evaluation_of_a_perfect_detector_is_perfect(tiny_capture):
    ev = evaluate_labeller([tiny_capture], _Oracle(tiny_capture), use_matte=True)
    assert ev.images == 16 and ev.joints > 100
    assert ev.pck == 1.0 and ev.label_accuracy == pytest.approx(1.0, abs=1e-3) and ev.label_pixels > 1000
    assert ev.error_px_median == pytest.approx(0.0, abs=1e-3) and ev.error_px_p90 == pytest.approx(0.0, abs=1e-3)


class _SwappingOracle(_Oracle):
    """The ground truth with the legs swapped in every other camera, reporting image-ordered sides."""

    sides = "image"

    def detect(self, frame, *, camera, index, matte=None):
        from semvol_cli.pipeline.label import swap_permutation

        det = super().detect(frame, camera=camera, index=index, matte=matte)
        if int(camera[-1]) % 2:
            det.keypoints[:] = det.keypoints[swap_permutation(np.array([True, False]))]
        return det


def test_evaluation_resolves_the_sides_of_an_image_sided_detector(tiny_capture):
    resolved = evaluate_labeller([tiny_capture], _SwappingOracle(tiny_capture), use_matte=True)
    kept = evaluate_labeller([tiny_capture], _SwappingOracle(tiny_capture), use_matte=True, sides="keep")
    assert resolved.sides_resolved and not kept.sides_resolved
    assert resolved.pck == 1.0 and resolved.label_accuracy == pytest.approx(1.0, abs=1e-3)
    # kept: the swapped legs miss where the two legs are apart, but every joint is at one of the sides
    assert kept.pck < 0.97 and kept.pck_any_side == 1.0 and kept.label_accuracy < 0.99
    assert resolved.error_px_median == pytest.approx(0.0, abs=1e-3)
    assert kept.error_px_p90 > 1.0 and kept.error_px_median_per_joint["LeftFoot"] > 1.0  # the swapped legs
    with pytest.raises(ConfigError):
        evaluate_labeller([tiny_capture], _Oracle(tiny_capture), sides="maybe")


def test_backend_returns_keypoints_and_beliefs_inside_the_image(tiny_capture, tiny_models):
    from semvol_cli.io.capture import load_capture

    det = create_detector("cpm", model=tiny_models[1])
    assert det.needs_frames
    with load_capture(tiny_capture) as cap:
        image = cap.read(cap.names[0], 0)
    h, w = image.shape[:2]
    for matte in (None, np.ones((h, w), np.float32)):
        d = det.detect(image, camera="cam_01", index=0, matte=matte)
        kp = d.keypoints
        assert kp.shape == (N_JOINTS, 3)
        ok = np.isfinite(kp[:, :2]).all(axis=1)
        assert ok.any()
        assert (kp[ok, 0] >= -0.5).all() and (kp[ok, 0] <= w - 0.5).all()
        assert (kp[ok, 1] >= -0.5).all() and (kp[ok, 1] <= h - 0.5).all()
        assert ((kp[:, 2] >= 0) & (kp[:, 2] <= 1)).all()
        assert d.beliefs.shape[0] == N_JOINTS and d.beliefs.min() >= 0 and d.beliefs.max() <= 1
    assert det.describe()["name"] == "cpm"


def test_predictor_keypoints_follow_the_map_peaks_back_to_the_frame():
    """A crop's map peak maps back through the inverse crop transform (analytic check)."""
    pred = CPMPredictor(CPM(TINY))
    image = np.zeros((90, 160, 3), np.uint8)
    res = pred.predict_box(image, (60.0, 20.0, 90.0, 70.0))
    a = np.vstack([res.transform, [0, 0, 1]])
    fin = np.isfinite(res.keypoints[:, :2]).all(axis=1)
    crop_xy = (a @ np.column_stack([res.keypoints[fin, :2], np.ones(fin.sum())]).T).T[:, :2]
    assert np.allclose(crop_xy, decode_peaks(res.maps, decoder=pred.decoder)[fin, :2], atol=1e-6)


def test_network_passes_run_on_their_own_thread_count_and_leave_torchs_alone(tmp_path):
    """Inference runs on INFERENCE_THREADS torch threads (None: torch's), restoring the caller's count."""
    from semvol_cli.detectors.cpm import INFERENCE_THREADS

    torch.manual_seed(0)
    model = CPM(TINY).eval()
    seen: list[int] = []
    forward = model.forward

    def counting(x):
        seen.append(torch.get_num_threads())
        return forward(x)

    model.forward = counting
    image = np.random.default_rng(0).integers(0, 255, (90, 160, 3), dtype=np.uint8)
    before = torch.get_num_threads()
    torch.set_num_threads(3)
    try:
        own = CPMPredictor(model).predict_box(image, (60.0, 20.0, 90.0, 70.0))
        assert seen == [INFERENCE_THREADS] == [1] and torch.get_num_threads() == 3
        torchs = CPMPredictor(model, threads=None).predict_box(image, (60.0, 20.0, 90.0, 70.0))
        assert seen[-1] == 3
        np.testing.assert_allclose(own.maps, torchs.maps, atol=1e-6)
        np.testing.assert_allclose(own.keypoints, torchs.keypoints, atol=1e-4)
        path = tmp_path / "tiny.pt"
        save_cpm(path, CPM(TINY).eval())
        det = CPMDetector(model=path, threads=2)
        det.detect(image, camera="c", index=0, matte=None)
        assert det.predictor.threads == 2 and torch.get_num_threads() == 3
    finally:
        torch.set_num_threads(before)


def test_missing_weights_say_how_to_train(tmp_path, monkeypatch):
    with pytest.raises(WeightsError, match="train-labeller"):
        CPMDetector(model=tmp_path / "none.pt").prepare(cameras=["a"], sizes={"a": (8, 8)}, frames=[0])
    monkeypatch.setattr("semvol_cli.detectors.cpm.DEFAULT_WEIGHTS", tmp_path / "cpm_default.pt")
    with pytest.raises(WeightsError, match="packaged cpm weights not found.*train-labeller"):
        load_cpm(None)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a model")
    with pytest.raises(WeightsError, match="is not a cpm weights file.*unreadable.*train-labeller"):
        load_cpm(bad)
    r = runner.invoke(app, ["label", str(EXAMPLE), "-o", str(tmp_path / "l.zarr"), "--detector", "cpm",
                            "--model", str(tmp_path / "none.pt"), "--frames", "0:1"])
    assert r.exit_code == 1 and "train-labeller" in " ".join(r.output.split())


def test_train_labeller_cli_writes_weights_config_and_curves(tiny_capture, tmp_path):
    out = tmp_path / "m.pt"
    args = ["train-labeller", str(tiny_capture), "-o", str(out), "--epochs", "1", "--batch", "16",
            "--input-size", "32", "--stages", "2", "--val-fraction", "0.3"]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    assert out.is_file() and out.with_suffix(".json").is_file()
    rows = out.with_suffix(".csv").read_text().splitlines()
    assert rows[0].startswith("epoch,") and len(rows) == 2
    model, meta = load_cpm(out)
    assert model.config.input_size == 32 and "val_pck" in meta
    r = runner.invoke(app, args)
    assert r.exit_code == 1 and "--overwrite" in r.output
    r = runner.invoke(app, ["train-labeller", str(tmp_path / "nothing"), "-o", str(tmp_path / "x.pt")])
    assert r.exit_code == 1 and "no such folder" in r.output


@pytest.mark.skipif(not DEFAULT_WEIGHTS.is_file(), reason="packaged cpm weights not built")
def test_label_cli_with_the_packaged_cpm_writes_a_labels_store(tmp_path):
    import zarr

    out = tmp_path / "labels.zarr"
    r = runner.invoke(app, ["label", str(EXAMPLE), "-o", str(out), "--detector", "cpm", "--frames", "0:2",
                            "--views", "cam_01,cam_02", "--beliefs"])
    assert r.exit_code == 0, r.output
    g = zarr.open_group(str(out), mode="r")
    kp = g["keypoints"][:]
    assert kp.shape == (2, 2, N_JOINTS, 3)
    assert g["labels"].shape == (2, 2, 180, 320) and g["labels"][:].max() > 0
    assert g.attrs["semvol"]["detector"]["name"] == "cpm"
    # the packaged weights are recorded by a name that holds on any machine, a given file by its path
    assert g.attrs["semvol"]["detector"]["model"] == PACKAGED_NAME
    assert DEFAULT_WEIGHTS.stat().st_size < 3_000_000


def test_weights_are_recorded_by_their_path_unless_they_are_the_packaged_ones(tmp_path):
    import shutil

    assert load_cpm()[1]["recorded"] == PACKAGED_NAME
    assert load_cpm(DEFAULT_WEIGHTS.parent / ".." / "models" / DEFAULT_WEIGHTS.name)[1]["recorded"] == PACKAGED_NAME
    copy = tmp_path / "copy.pt"
    shutil.copy(DEFAULT_WEIGHTS, copy)
    model, meta = load_cpm(copy)
    assert meta["recorded"] == str(copy) == meta["path"]
    assert meta["sha256"] == load_cpm()[1]["sha256"]


def test_matte_box_keeps_the_subject_and_its_cut_off_parts_and_leaves_stray_regions_out():
    from semvol_cli.detectors.cpm import MATTE_BOX_GROWTH, matte_box

    m = np.zeros((180, 320), np.float32)
    assert matte_box(m) is None
    m[60:100, 140:170] = 0.9  # the upper body, 30 x 40 px
    assert matte_box(m) == (140.0, 60.0, 169.0, 99.0)
    m[100:140, 150:160] = 0.8  # the legs, cut off at the waist: a tenth of the body's area or more
    m[155:160, 152:157] = 0.8  # a foot the matte cut off, 15 px below the legs
    m[5, 310] = 1.0  # a stray pixel
    m[87:92, 314:320] = 0.7  # a lit object at the frame's edge (used to stretch the box to x = 319)
    m[20:30, 40:50] = 0.3  # soft background below the threshold
    assert matte_box(m) == (140.0, 60.0, 169.0, 159.0)
    # the reach: a part within it joins, and what joins brings more in reach (a chain)
    m[70:75, 80:85] = 0.8
    assert matte_box(m)[0] == 140.0  # 56 px to the left: beyond 1.5 x the 30-px width
    m[70:75, 100:105] = 0.8  # 36 px: within reach, and it brings the part at 80 in reach
    assert MATTE_BOX_GROWTH == 1.5 and matte_box(m) == (80.0, 60.0, 169.0, 159.0)
    assert matte_box(m, grow=0.25) == (140.0, 60.0, 169.0, 159.0)
    with pytest.raises(ShapeError):
        matte_box(np.zeros((2, 3, 4)))


def test_train_labeller_refuses_nonsense_options_in_one_line_naming_them(tmp_path):
    from semvol_cli.testing import one_line_error

    for args, message in ((("--seed", "-1"), "--seed -1"), (("--max-minutes", "0"), "--max-minutes 0"),
                          (("--max-minutes", "nan"), "--max-minutes nan"), (("--threads", "-1"), "--threads -1"),
                          (("--threads", "0"), "--threads 0"), (("--input-size", "0"), "--input-size 0"),
                          (("--input-size", "100000"), "--input-size 100000"), (("--lr", "1e30"), "--lr 1e+30"),
                          (("--sigma", "1e9"), "--sigma 1000000000.0"), (("--stages", "0"), "--stages 0"),
                          (("--epochs", "0"), "--epochs 0: give 1 or more")):
        out = one_line_error(runner.invoke(app, ["train-labeller", str(tmp_path), "-o", str(tmp_path / "m.pt"),
                                                 *args]))
        assert message in out, out
        assert "--batch" not in out
    assert not (tmp_path / "m.pt").exists()


def test_train_labeller_stops_on_a_diverged_loss_and_names_its_inputs(tiny_capture, tmp_path, monkeypatch):
    import semvol_cli.detectors.cpm_model as cpm_model
    import semvol_cli.training.train_labeller as loop
    from semvol_cli.testing import one_line_error

    base = ["train-labeller", str(tiny_capture), "--epochs", "1", "--batch", "16", "--input-size", "32",
            "--stages", "1"]
    out = one_line_error(runner.invoke(app, [*base[:2], str(tiny_capture), *base[2:], "-o", str(tmp_path / "a.pt")]))
    assert "given twice" in out
    real = cpm_model.cpm_loss
    monkeypatch.setattr(loop, "cpm_loss", lambda pred, target: real(pred, target) * float("nan"))
    out = one_line_error(runner.invoke(app, [*base, "-o", str(tmp_path / "b.pt")]))
    assert "training diverged in epoch 1" in out and "lower --lr" in out
    assert not (tmp_path / "b.pt").exists()
    monkeypatch.undo()
    first = tmp_path / "c.pt"
    assert runner.invoke(app, [*base, "-o", str(first)]).exit_code == 0
    out = one_line_error(runner.invoke(app, [*base[:-2], "--stages", "2", "--init", str(first),
                                             "-o", str(tmp_path / "d.pt")]))
    assert "--stages 2" in out and "1 stages" in out
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"junk")
    out = one_line_error(runner.invoke(app, [*base[:-2], "--init", str(junk), "-o", str(tmp_path / "e.pt")]))
    assert "--init" in out and "--model" not in out


def test_train_labeller_refuses_an_unfinished_dataset(tmp_path):
    from semvol_cli.testing import one_line_error

    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "dataset.toml").write_text('complete = false\n[split]\ntrain = ["S1/x"]\n')
    out = one_line_error(runner.invoke(app, ["train-labeller", str(ds), "-o", str(tmp_path / "m.pt")]))
    assert "incomplete" in out and "semvol synth dataset" in out


def test_train_labeller_checks_the_files_it_writes_beside_the_weights(tmp_path):
    from semvol_cli.testing import one_line_error

    (tmp_path / "w.csv").write_text("mine")
    out = one_line_error(runner.invoke(app, ["train-labeller", str(tmp_path), "-o", str(tmp_path / "w.pt")]))
    assert "w.csv exists" in out and (tmp_path / "w.csv").read_text() == "mine"
    (tmp_path / "x.json").mkdir()
    out = one_line_error(runner.invoke(app, ["train-labeller", str(tmp_path), "-o", str(tmp_path / "x.pt"),
                                             "--overwrite"]))
    assert "x.json is a folder" in out


def test_a_frames_views_in_one_network_pass_give_the_keypoints_of_one_view_at_a_time():
    """detect_many batches the crops (one pass with mattes; the first and second passes without): the
    packaged cpm on the bundled example gives the keypoints and maps of detect, within float noise."""
    from semvol_cli.io.capture import load_capture

    det = CPMDetector(beliefs=True)
    with load_capture(EXAMPLE) as cap:
        names = list(cap.names[:3])
        images = [cap.read(n, 4) for n in names]
    h, w = images[0].shape[:2]
    matte = np.zeros((h, w), np.float32)
    matte[h // 5:h - 5, w // 3:2 * w // 3] = 1.0
    mattes = [matte, None, None]
    one = [det.detect(im, camera=n, index=4, matte=m) for n, im, m in zip(names, images, mattes, strict=True)]
    calls: list[int] = []
    forward = det.predictor.model.forward

    def counting(x):
        calls.append(x.shape[0])
        return forward(x)

    det.predictor.model.forward = counting
    many = det.detect_many(images, cameras=names, index=4, mattes=mattes)
    second = sum(CPMPredictor._keypoint_box(det.predictor.predict_box(im, None)) is not None for im in images[1:])
    per_view = 2 if det.flip_test else 1  # a crop and its mirror image
    # the first passes together, then the second ones
    assert calls[:2] == [3 * per_view, second * per_view] and second >= 1
    # measured: with the matte (one pass) 2e-5 px and 1e-6 in the maps; without, the first pass's
    # keypoints move the second pass's crop a little: 1e-3 px, 1e-4 in the maps
    for a, b, tol in zip(one, many, (1e-4, 5e-3, 5e-3), strict=True):
        assert a.people == b.people and np.array_equal(np.isnan(a.keypoints), np.isnan(b.keypoints))
        np.testing.assert_allclose(b.keypoints, a.keypoints, atol=tol)
        np.testing.assert_allclose(b.beliefs, a.beliefs, atol=tol / 10 if tol < 1e-3 else 5e-4)
    assert det.detect_many([], cameras=[], index=4, mattes=[]) == []
