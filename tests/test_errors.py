"""``semvol_cli.errors``: the hierarchy's builtin mixins and the message helpers."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from semvol_cli.detectors.cpm import WeightsError
from semvol_cli.errors import (
    OPTIONS,
    CaptureError,
    ConfigError,
    ModelFileError,
    ParameterError,
    SemvolError,
    ShapeError,
    StoreNotFoundError,
    UsageError,
    check_distinct,
    check_shape,
    frame_list,
    word_options,
)


def test_errors_are_semvol_errors_and_their_builtin():
    assert issubclass(CaptureError, SemvolError) and issubclass(CaptureError, ValueError)
    assert issubclass(StoreNotFoundError, FileNotFoundError)


def test_frame_list_names_five_and_counts_the_rest():
    assert frame_list(np.array([3, 1, 4])) == "3, 1, 4"
    assert frame_list(range(10, 17)) == "10, 11, 12, 13, 14 and 2 more"
    assert frame_list([]) == ""


def test_check_shape_and_check_distinct(tmp_path):
    check_shape("joints", np.zeros((2, 26, 3)), (None, 26, 3))
    with pytest.raises(ShapeError, match=r"joints: expected shape \(\*, 26, 3\), got \(2, 25, 3\)"):
        check_shape("joints", np.zeros((2, 25, 3)), (None, 26, 3))
    check_distinct([tmp_path / "a", tmp_path / "b"], what="result store")
    with pytest.raises(ConfigError, match="is given twice; give each result store once"):
        check_distinct([tmp_path / "a", tmp_path / "x" / ".." / "a"], what="result store")


def test_kinds_of_error():
    err = ParameterError("level=1.5: give a number in (0, 1)", "level")
    assert isinstance(err, ConfigError) and isinstance(err, UsageError) and isinstance(err, ValueError)
    assert str(err) == "level=1.5: give a number in (0, 1)" and err.parameter == "level"
    back = pickle.loads(pickle.dumps(err))  # crosses process boundaries (workers) intact
    assert type(back) is ParameterError and str(back) == str(err) and back.parameter == "level"
    assert WeightsError is ModelFileError and issubclass(ModelFileError, SemvolError)
    assert issubclass(ConfigError, UsageError) and not issubclass(ModelFileError, UsageError)


def test_the_cli_words_parameters_as_its_options():
    assert word_options("level=1.5: give a number in (0, 1)") == "--level 1.5: give a number in (0, 1)"
    assert word_options("prior_weight='x': give a number > 0 or auto") == "--fuse-weight 'x': give a number > 0 or auto"
    assert word_options("subject=largest: people 2 and 1 tie; pick one by ID (subject=2 or 1; people=all writes "
                        "each)") == ("--subject largest: people 2 and 1 tie; pick one by ID (--subject 2 or 1; "
                                     "--people all writes each)")
    # not a parameter: inside a longer name, after a dot, or a name the CLI has no option for
    assert word_options("grid_size=2 cfg.level=3 colour=red") == "grid_size=2 cfg.level=3 colour=red"
    assert all(option.startswith("--") for option in OPTIONS.values())
