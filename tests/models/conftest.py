"""Shared fixtures of the model tests."""

from __future__ import annotations

import pytest

from semvol_cli.models import ModelConfig


def _tiny(**kw) -> ModelConfig:
    base = dict(grid=16, enc_filters=(4, 4, 8, 8, 8), dec_filters=(8, 8, 8, 4, 4), latent=8,
                lstm_hidden=16, disc_filters=(4, 8, 8), learning_rate=3e-3, batch_size=4)
    base.update(kw)
    return ModelConfig(**base)


@pytest.fixture
def tiny_config():
    """Factory of a tiny configuration (16³ grid, 4-8 filters) that runs in milliseconds."""
    return _tiny
