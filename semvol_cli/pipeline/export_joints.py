"""The ``export-joints`` stage: a ``result`` store -> joints CSV (CONTRACT §3) or OpenSim TRC."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from semvol_cli.errors import ConfigError

__all__ = ["JOINT_FORMATS", "JOINT_KINDS", "export_joints"]

log = logging.getLogger(__name__)

JOINT_FORMATS = ("csv", "trc")
#: ``--joints`` choices and the result store's array of each
JOINT_KINDS = {"final": "joints", "lstm": "joints_lstm", "raw": "joints_raw"}


def export_joints(store: Path, out: Path, *, which: str = "final", format: str | None = None,
                  fps: float | None = None, overwrite: bool = False) -> Path:
    """Write the joints of a result store.

    Parameters
    ----------
    store : Path
        A ``result`` store (`semvol infer`).
    out : Path
        The file to write.
    which : {"final", "lstm", "raw"}
        ``joints`` (fused with the 2D detections where `semvol infer` did), ``joints_lstm`` (the
        network's after the LSTM; ``joints`` of a store from before the fusion) or ``joints_raw``
        (per frame, from the bottleneck).
    format : str, optional
        ``csv`` (CONTRACT §3) or ``trc`` (OpenSim/Pose2Sim, Y up); by default the file's suffix
        (``.trc``: trc, else csv). A format that contradicts a ``.csv``/``.trc`` suffix is refused.
    fps : float, optional
        Frame rate for TRC (the store's, else 30).
    """
    from semvol_cli.io.joints_csv import write_joints_csv
    from semvol_cli.io.stores import check_output_path, open_store, semvol_attrs
    from semvol_cli.io.trc import write_trc
    from semvol_cli.joints import JOINT_NAMES
    from semvol_cli.pipeline.infer import lstm_joints_name

    out = Path(out)
    suffix = out.suffix.lower().lstrip(".")
    fmt = (format or ("trc" if suffix == "trc" else "csv")).lower()
    if fmt not in JOINT_FORMATS:
        raise ConfigError(f"--format {format!r}: choose {' or '.join(JOINT_FORMATS)}")
    if suffix in JOINT_FORMATS and suffix != fmt:
        raise ConfigError(f"--format {fmt} but {out} is named .{suffix}; name the file .{fmt} or leave --format out")
    if fps is not None and fmt == "csv":
        log.warning("--fps applies to TRC only; the CSV is per frame (CONTRACT §3)")
    if which not in JOINT_KINDS:
        raise ConfigError(f"--joints {which!r}: choose {', '.join(JOINT_KINDS)}")
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise ConfigError(f"--fps {fps:g}: give the take's frame rate, a number > 0")
    check_output_path(out, overwrite=overwrite, folder=False, replaces=(".csv", ".trc"))
    g = open_store(store, stage="result")
    check_output_path(out, overwrite=overwrite, folder=False, replaces=(".csv", ".trc"),
                      within=[semvol_attrs(g).get("capture")])
    name = lstm_joints_name(g) if which == "lstm" else JOINT_KINDS[which]
    joints = np.asarray(g[name][:])
    frames = np.asarray(g["frame_index"][:])
    if frames.size and not np.isfinite(joints).any():
        log.warning("%s has no %s joints in any of its %d frames (no subject found, or a damaged store): the "
                    "file's fields are empty", store, which, len(frames))
    if fmt == "csv":
        write_joints_csv(out, frames, joints)
    else:
        rate = fps or semvol_attrs(g).get("fps")
        if not rate:
            rate = 30.0
            log.warning("%s records no frame rate: the TRC says 30 fps; pass --fps for the take's", store)
        write_trc(out, frames, joints, JOINT_NAMES, fps=float(rate))
    log.info("read %s (%d frames); wrote its %s (%s joints) to %s", store, len(frames), name, which, out)
    return out
