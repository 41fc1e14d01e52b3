"""``semvol_cli.errors``: the hierarchy's builtin mixins and the message helpers."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import (
    CaptureError,
    ConfigError,
    SemvolError,
    ShapeError,
    StoreNotFoundError,
    check_distinct,
    check_shape,
    frame_list,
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
