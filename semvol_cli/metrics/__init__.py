"""Evaluation metrics (pure numpy, no I/O): 3D pose errors and volume agreement.

* :mod:`semvol_cli.metrics.pose` — MPJPE, Procrustes-aligned MPJPE (PA-MPJPE), PCK, aggregation
  per frame, per joint and over a sequence.
* :mod:`semvol_cli.metrics.volume` — volume MSE against a reference volume, IoU against a true
  occupancy, and resampling of a voxel grid onto another.

``semvol evaluate`` (:mod:`semvol_cli.stages.evaluate`) reads the stores and calls these;
docs/evaluation.md defines every metric.
"""

from semvol_cli.metrics import pose, volume
from semvol_cli.metrics.pose import *  # noqa: F403 (the names in pose.__all__)
from semvol_cli.metrics.volume import *  # noqa: F403 (the names in volume.__all__)

__all__ = sorted([*pose.__all__, *volume.__all__])
