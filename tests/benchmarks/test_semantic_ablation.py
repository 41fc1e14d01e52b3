"""benchmarks/semantic_ablation.py: the same pairs, with and without the semantic channels."""

from __future__ import annotations

import math

import pytest
import torch

from semvol_cli.pipeline.synth import write_synth_capture
from semvol_cli.synth.config import SynthConfig

from .conftest import import_script

pytest.importorskip("cv2")
TINY = {"grid": 16, "enc_filters": [4, 4, 8, 8, 8], "dec_filters": [8, 8, 8, 4, 4], "latent": 8, "lstm_hidden": 16,
        "disc_filters": [4, 8, 8], "window": 3, "batch_size": 4}


def test_both_encoders_train_on_the_same_stores_with_their_own_channels(tmp_path):
    script = import_script("semantic_ablation.py")
    data = tmp_path / "data"
    for i in (1, 2):
        write_synth_capture(SynthConfig(seed=i, rig="ring4", size=(160, 90), max_frames=6, grid_resolution=16,
                                        supersample=1, masks=False), data / f"cap{i}")
    curves = script.run(data, tmp_path / "out", pairs=None, semantic="parts", epochs=2, steps=2, cams=(2,),
                        starts=1, seed=0, detector="truth", model_json=TINY)
    assert set(curves) == {"all", "occupancy"}
    assert all(len(c) == 2 and all(math.isfinite(v) and v > 0 for v in c) for c in curves.values())
    reads = {}
    for name in curves:
        saved = torch.load(tmp_path / "out" / name / "model.pt", map_location="cpu", weights_only=True)
        reads[name] = saved["config"]["in_channels"]
    assert reads == {"all": 11, "occupancy": 1}  # occupancy + 10 part channels, and occupancy alone
    # one set of pair stores served both
    assert len(list((tmp_path / "out" / "pairs").glob("*.zarr"))) == 2
