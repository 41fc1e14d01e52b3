"""Evaluation metrics (pure numpy, no I/O): 3D pose errors and volume agreement.

* :mod:`semvol_cli.metrics.pose` — MPJPE, Procrustes-aligned MPJPE (PA-MPJPE), PCK, aggregation
  per frame, per joint and over a sequence.
* :mod:`semvol_cli.metrics.volume` — volume MSE against a reference volume, IoU against a true
  occupancy, and resampling of a voxel grid onto another.
* :mod:`semvol_cli.metrics.reprojection` — without 3D truth: reprojection error against 2D
  detections, agreement with a reference in millimetres.

``semvol evaluate`` (:mod:`semvol_cli.evaluation.evaluate`) and ``semvol evaluate-2d``
(:mod:`semvol_cli.evaluation.evaluate_2d`) read the stores and call these;
docs/evaluation.md defines every metric.
"""

from semvol_cli.metrics import pose, reprojection, volume
from semvol_cli.metrics.pose import *  # noqa: F403 (the names in pose.__all__)
from semvol_cli.metrics.reprojection import *  # noqa: F403 (the names in reprojection.__all__)
from semvol_cli.metrics.volume import *  # noqa: F403 (the names in volume.__all__)

__all__ = sorted([*pose.__all__, *reprojection.__all__, *volume.__all__])
