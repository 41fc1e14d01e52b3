"""Shared fixtures of the synthetic-capture tests."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.geometry.camera import Camera
from semvol_cli.synth.rigs import look_at_rotation


@pytest.fixture
def look_camera():
    """A factory of pinhole cameras at ``center`` looking at ``target`` (world metres)."""

    def make(center=(3.0, -2.0, 1.6), target=(0.0, 0.0, 0.5), size=(240, 180), f=200.0,
             distortion=(-0.1, 0.02, 0.0, 0.0, 0.0)):
        c = np.asarray(center, dtype=float)
        r = look_at_rotation(c, np.asarray(target, dtype=float))
        w, h = size
        k = np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
        return Camera(name="c", size=size, matrix=k, rotation=r, translation=-r @ c,
                      distortions=np.asarray(distortion))

    return make
