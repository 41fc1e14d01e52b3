"""``pipeline.labellers.label_detector``: the back end ``semvol label --detector`` makes."""

from __future__ import annotations

import pytest

from semvol_cli.errors import ConfigError
from semvol_cli.pipeline.labellers import label_detector


def test_auto_imports_the_detections_beside_the_capture(tmp_path):
    (tmp_path / "pose").mkdir()
    found = label_detector("auto", capture=tmp_path, keypoint_format="coco17")
    assert found.name == "keypoints" and found.keypoints_dir == tmp_path / "pose" and found.requested == "coco17"
    given = tmp_path / "elsewhere"
    assert label_detector("auto", capture=tmp_path / "bare", keypoints=given).keypoints_dir == given


def test_auto_runs_the_built_in_cpm_without_detections(tmp_path):
    backend = label_detector("auto", capture=tmp_path, model=tmp_path / "w.pt")
    assert backend.name == "cpm" and backend.model_path == tmp_path / "w.pt"
    assert label_detector("keypoints", capture=tmp_path).keypoints_dir == tmp_path / "keypoints"


def test_an_unknown_detector_lists_the_known(tmp_path):
    with pytest.raises(ConfigError, match="unknown detector; choose one of .*cpm"):
        label_detector("nope", capture=tmp_path)
