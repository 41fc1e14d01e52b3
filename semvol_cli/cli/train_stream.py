"""``semvol train --stream``: the network trained on samples made on the fly (no dataset, no pairs)."""

from __future__ import annotations

import json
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


def stream_config(run_dir: Path | None, stream_json: Path | None) -> StreamConfig:
    """The stream of a run: ``run_dir``'s recorded one (a resumed run) or the defaults, with the fields
    of ``stream_json`` (a JSON object of :class:`StreamConfig` fields) in their place."""
    base = StreamConfig()
    recorded = None if run_dir is None else run_dir / "config.json"
    if recorded is not None and recorded.is_file():
        try:
            base = StreamConfig.from_dict(json.loads(recorded.read_text())["stream"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ConfigError(f"{recorded}: unreadable stream record ({exc}); start the run again without "
                              "--resume") from None
    if stream_json is None:
        return base
    try:
        data = json.loads(stream_json.read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--stream-json {stream_json}: not a readable JSON file ({exc}); give a JSON object of "
                          "stream fields") from None
    stream = StreamConfig.from_dict(data, base=base)
    console.print(f"stream: {', '.join(f'{k}={v}' for k, v in data.items())} (from {stream_json})", highlight=False)
    return stream


def run_stream(*, output: Path, mocap: list[Path] | None, preset: str, model_json: Path | None, minutes: float,
               windows: int, workers: int, validate_every: int, seed: int, resume: bool, overwrite: bool,
               init_from: Path | None, device: str, adversarial: bool, stream_json: Path | None = None) -> None:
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
    stream = stream_config(output if resume else None, stream_json)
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
