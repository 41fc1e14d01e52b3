"""semvol's TOML writer (tomli-w underneath): what it records reads back with tomllib."""

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.io.toml_writer import dumps


def test_round_trip_of_what_semvol_records():
    data = {"fps": np.float32(30.0), "frames": np.int64(12), "ok": np.bool_(True), "name": 'a "quoted"\tname',
            "path": Path("x/y"), "size": (640, 360), "matrix": np.eye(2), "skip": None, "inf": math.inf,
            "synth": {"seed": 3, "none": None, "lights": [{"kind": "key", "power": 1.5}, {"kind": "fill"}]}}
    back = tomllib.loads(dumps(data))
    assert back["fps"] == 30.0 and back["frames"] == 12 and back["ok"] is True and back["name"] == data["name"]
    assert back["path"] == "x/y" and back["size"] == [640, 360] and back["matrix"] == [[1.0, 0.0], [0.0, 1.0]]
    assert "skip" not in back and "none" not in back["synth"] and back["inf"] == math.inf
    assert back["synth"]["lights"] == [{"kind": "key", "power": 1.5}, {"kind": "fill"}]
    assert math.isnan(tomllib.loads(dumps({"x": float("nan")}))["x"])


def test_unknown_types_are_refused():
    with pytest.raises(TypeError):
        dumps({"x": object()})
