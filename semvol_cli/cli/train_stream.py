"""``semvol train --stream``: the network trained on samples made on the fly (no dataset, no pairs)."""

from __future__ import annotations

from pathlib import Path

from semvol_cli.cli._common import console, progress_bar
from semvol_cli.errors import ConfigError
from semvol_cli.models import get_preset
from semvol_cli.training.stream import StreamConfig
from semvol_cli.training.stream_train import (
    CHECKPOINT,
    StreamTrainOptions,
    default_stream_model,
    train_streamed,
)
from semvol_cli.training.train import check_init_model, resolve_device
from semvol_cli.training.train_request import with_model_json

#: the packaged clip: what ``--stream`` trains on when no ``--mocap`` folder is given
PACKAGED_MOTION = Path(__file__).resolve().parents[1] / "data" / "motion"


def run_stream(*, output: Path, mocap: list[Path] | None, preset: str, model_json: Path | None, minutes: float,
               windows: int, workers: int, validate_every: int, seed: int, resume: bool, overwrite: bool,
               init_from: Path | None, device: str, adversarial: bool) -> None:
    """Parse the ``--stream`` options, run :func:`~semvol_cli.training.stream_train.train_streamed`, print."""
    if resume and overwrite:
        raise ConfigError("--resume continues the run in --output and --overwrite starts it again: give one")
    if not resume and (output / CHECKPOINT).exists() and not overwrite:
        raise ConfigError(f"{output} already holds a run: add --resume to continue it or --overwrite to start again")
    if init_from is not None and not resume:  # before the run folder, the motion library or any sample is made
        check_init_model(init_from)
    if not mocap:
        console.print(f"no --mocap folder: training on the packaged clip only ({PACKAGED_MOTION}); give the "
                      "CMU folders for a useful model", highlight=False)
    stream = StreamConfig()
    config = with_model_json(default_stream_model(get_preset(preset), stream), model_json)
    options = StreamTrainOptions(mocap=tuple(mocap or [PACKAGED_MOTION]), max_minutes=minutes, windows=windows,
                                 workers=workers, validate_every=validate_every, seed=seed, adversarial=adversarial,
                                 init_from=init_from)
    with progress_bar("train (frames)", None) as advance:
        res = train_streamed(output, config=config, stream=stream, options=options, resume=resume,
                             device=resolve_device(device), advance=advance)
    val = res.last_val_mpjpe_mm
    console.print(f"trained {res.steps} steps in this call ({res.frames_seen} frames seen in all); held-out "
                  f"2-camera MPJPE {'-' if val is None else f'{val:.1f} mm'}; model: {output / 'model.pt'}",
                  highlight=False)
