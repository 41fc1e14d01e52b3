"""``pipeline.pvh.PVHStoreConfig``: the options of ``build_pvh_store``, checked when made (the stores it
builds are tested in ``tests/cli/test_cli.py``, ``tests/pipeline/test_pvh_people.py`` and
``tests/pipeline/test_pvh_keypoints.py``)."""

from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import ConfigError, ParameterError
from semvol_cli.pipeline.pvh import PVHStoreConfig
from semvol_cli.volume.grid import GridConfig
from semvol_cli.volume.pvh import PVHConfig
from semvol_cli.volume.semantic import SemanticConfig, SemanticForm


def test_defaults_are_the_commands_defaults_and_sequences_become_tuples():
    cfg = PVHStoreConfig(views=["cam_01", "cam_02"], frames=np.arange(3))
    assert cfg.views == ("cam_01", "cam_02") and cfg.frames == (0, 1, 2)
    assert all(type(f) is int for f in cfg.frames)
    assert cfg.grid_config == GridConfig() and cfg.pvh_config == PVHConfig()
    assert cfg.semantic.form is SemanticForm.NONE and cfg.labels_path is None and not cfg.labels_from_keypoints
    assert PVHStoreConfig(views=("a",), frames=range(2, 4)).frames == (2, 3)
    assert PVHStoreConfig(views=("a",)).frames is None  # all frames
    with pytest.raises(AttributeError):
        cfg.views = ("x",)  # frozen
    with pytest.raises(TypeError):
        PVHStoreConfig(["cam_01"])  # keyword-only


@pytest.mark.parametrize(("kwargs", "message", "parameter"), [
    ({"views": []}, r"views=\[\]: give the names", "views"),
    ({"views": ["cam_01", 2]}, "give the names of the cameras", "views"),
    ({"views": ["cam_01", "cam_01"]}, "give each camera once", "views"),
    ({"views": ["a"], "frames": [0, 1.5]}, "whole numbers", "frames"),
    ({"views": ["a"], "frames": [True]}, "whole numbers", "frames"),
    ({"views": ["a"], "semantic": SemanticConfig(form="parts")}, "'parts' needs labels_path=", "labels_path"),
    ({"views": ["a"], "labels_path": Path("l.zarr")}, r"labels_path=l.zarr is read by a semantic form only",
     "labels_path"),
    ({"views": ["a"], "labels_from_keypoints": True, "semantic": SemanticConfig(form="dual")}, "needs labels_path",
     "labels_path"),
])
def test_bad_options_are_refused_naming_the_parameter(kwargs, message, parameter):
    with pytest.raises(ParameterError, match=message) as info:
        PVHStoreConfig(**kwargs)
    assert info.value.parameter == parameter and isinstance(info.value, ConfigError)
    assert "--" not in str(info.value)  # the library names no flag


def test_labels_from_keypoints_needs_a_labels_store():
    with pytest.raises(ParameterError, match="labels_from_keypoints=True needs labels_path"):
        PVHStoreConfig(views=["a"], labels_from_keypoints=True)
    ok = PVHStoreConfig(views=["a"], labels_path=Path("l.zarr"), semantic=SemanticConfig(form="dual"),
                        labels_from_keypoints=True)
    assert ok.labels_from_keypoints
