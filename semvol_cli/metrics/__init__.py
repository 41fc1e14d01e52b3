"""Evaluation metrics (pure numpy, no I/O): 3D pose errors and volume agreement.

* :mod:`semvol_cli.metrics.pose` — MPJPE, Procrustes-aligned MPJPE (PA-MPJPE), PCK, aggregation
  per frame, per joint and over a sequence.
* :mod:`semvol_cli.metrics.volume` — volume MSE against a reference volume, IoU against a true
  occupancy, and resampling of a voxel grid onto another.

``semvol evaluate`` (:mod:`semvol_cli.stages.evaluate`) reads the stores and calls these;
docs/evaluation.md defines every metric.
"""

from semvol_cli.metrics.pose import (
    DEFAULT_PCK_MM,
    PoseSummary,
    joint_errors_mm,
    mpjpe,
    pa_joint_errors_mm,
    pa_mpjpe,
    pck,
    procrustes_align,
    summarize_pose,
)
from semvol_cli.metrics.volume import (
    ResampleMethod,
    iou,
    resample_volume,
    to_probability,
    volume_mse,
)

__all__ = [
    "DEFAULT_PCK_MM",
    "PoseSummary",
    "ResampleMethod",
    "iou",
    "joint_errors_mm",
    "mpjpe",
    "pa_joint_errors_mm",
    "pa_mpjpe",
    "pck",
    "procrustes_align",
    "resample_volume",
    "summarize_pose",
    "to_probability",
    "volume_mse",
]
