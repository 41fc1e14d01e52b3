"""Shared fixtures of the stage tests: two tiny synthetic captures, their pair stores, a 16³ model.

The captures (4 cameras, 160x90, 6 frames) and pairs are built once per test session.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from semvol_cli.models import ModelConfig
from semvol_cli.pipeline.synth import write_synth_capture
from semvol_cli.synth.config import SynthConfig
from semvol_cli.training.pairs import PairsConfig, build_pairs

TINY = ModelConfig(grid=16, enc_filters=(4, 4, 8, 8, 8), dec_filters=(8, 8, 8, 4, 4), latent=8, lstm_hidden=16,
                   disc_filters=(4, 8, 8), window=3, learning_rate=3e-3, batch_size=4)
PAIRS = PairsConfig(cams=(2,), starts=2, resolution=16)


@pytest.fixture(scope="session")
def tiny_model_config() -> ModelConfig:
    """A 16³ model with 4-8 filters that trains in milliseconds per step."""
    return TINY


@pytest.fixture(scope="session")
def pairs_config() -> PairsConfig:
    """The pairs of :func:`pairs`: 2-camera inputs from 2 start views, 16³."""
    return PAIRS


@pytest.fixture(scope="session")
def captures(tmp_path_factory) -> list[Path]:
    """Two synthetic captures ``cap1``, ``cap2`` in one folder (seeds 1 and 2, ring of 4 cameras)."""
    pytest.importorskip("cv2")
    root = tmp_path_factory.mktemp("caps")
    return [write_synth_capture(SynthConfig(seed=s, rig="ring4", size=(160, 90), max_frames=6, grid_resolution=16,
                                            supersample=1, masks=False), root / f"cap{s}").path for s in (1, 2)]


@pytest.fixture(scope="session")
def pairs(captures, tmp_path_factory) -> list[Path]:
    """The pair stores of :func:`captures` with :data:`PAIRS`."""
    return list(build_pairs(captures, tmp_path_factory.mktemp("pairs"), config=PAIRS).stores)
