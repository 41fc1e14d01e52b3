"""Shared pieces of the command-line interface: errors, logging, progress, option parsing.

Only light imports here (typer, rich): ``semvol --help`` must stay instant.
"""

from __future__ import annotations

import functools
import logging
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.logging import RichHandler
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from semvol_cli.errors import SemvolError, word_options

console = Console(stderr=True)
#: set to 1 to draw progress bars also when stderr is not a terminal (a log file, a pipe), as ``semvol --progress``
PROGRESS_ENV = "SEMVOL_PROGRESS"
#: ``semvol --progress`` was given
_FORCED: list[bool] = []


def force_progress(on: bool | None = True) -> None:
    """Draw progress bars even when stderr is not a terminal (``semvol --progress``); None: as
    :data:`PROGRESS_ENV` says."""
    _FORCED[:] = [] if on is None else [on]


def progress_forced() -> bool:
    """Whether ``--progress`` or ``SEMVOL_PROGRESS=1`` asks for progress bars off a terminal."""
    if _FORCED:
        return _FORCED[0]
    return os.environ.get(PROGRESS_ENV, "").strip().lower() in ("1", "true", "yes", "on")

#: options shared by several commands
CaptureArg = Annotated[Path, typer.Argument(help="Capture folder (CONTRACT §1).")]
CalibrationOpt = Annotated[
    Path | None, typer.Option("--calibration", help="Calibration file, if not CAPTURE/calibration.toml.")
]
OverwriteOpt = Annotated[bool, typer.Option("--overwrite", help="Replace the output if it exists.")]
CamsOpt = Annotated[int | None, typer.Option("--cams", help="Use N neighbouring views around the ring.")]
StartViewOpt = Annotated[
    str | None, typer.Option("--start-view", help="First view for --cams (default: the calibration's first camera).")
]
ViewsOpt = Annotated[str | None, typer.Option("--views", help="Use these views, by name: a,b,c.")]


class Markers(StrEnum):
    """Marker names of a TRC or C3D export (semvol_cli.markers.MARKER_SETS)."""

    semvol26 = "semvol26"
    body25b = "body25b"
    halpe26 = "halpe26"
    coco17 = "coco17"


MarkersOpt = Annotated[Markers, typer.Option("--markers", help="TRC/C3D marker names: the 26 joints', or those of "
                                             "Pose2Sim's OpenSim setups (docs/export.md).")]


MaxMemoryOpt = Annotated[
    float | None,
    typer.Option("--max-memory", help="GiB of memory the stage may take; a run estimated to need more is refused "
                 "before any work (default: 60 % of the memory available)."),
]
log = logging.getLogger("semvol")

F = TypeVar("F", bound=Callable[..., Any])


def setup_logging(verbose: bool = False) -> None:
    """Route semvol's log records to stderr through Rich (once)."""
    root = logging.getLogger("semvol_cli")
    for name in ("semvol_cli", "semvol"):
        lg = logging.getLogger(name)
        lg.setLevel(logging.DEBUG if verbose else logging.INFO)
        if not any(isinstance(h, RichHandler) for h in lg.handlers):
            lg.addHandler(
                RichHandler(console=console, show_path=False, show_time=False, markup=False, rich_tracebacks=False)
            )
        lg.propagate = False
    del root


def handle_errors(func: F) -> F:
    """Turn a :class:`SemvolError`, or an ``OSError`` of the file system, into one line on stderr and exit
    code 1."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        setup_logging()
        try:
            return func(*args, **kwargs)
        except SemvolError as exc:
            msg = word_options(str(exc).splitlines()[0]) if str(exc) else type(exc).__name__
        except OSError as exc:  # the file system refused: a missing or read-only folder, a full disk
            where = f"{exc.filename}: " if exc.filename else ""
            msg = (f"{where}{exc.strerror or exc} ({type(exc).__name__}); check the path, its permissions and the "
                   "free disk space")
        console.print(f"[bold red]error:[/] {escape(msg)}", highlight=False, soft_wrap=True)
        raise typer.Exit(1) from None

    return wrapper  # type: ignore[return-value]


@contextmanager
def progress_bar(description: str, total: int) -> Iterator[Callable[[int], None]]:
    """A Rich progress bar on stderr when stderr is a terminal, or when asked for (``semvol --progress``,
    ``SEMVOL_PROGRESS=1``: then drawn as on a terminal, into the log or pipe); never otherwise, where it would sit
    beside the one error line of a failing run. Yields ``advance(n)``."""
    forced = progress_forced() and not console.is_terminal
    if not (console.is_terminal or forced):
        yield lambda n=1: None
        return
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True, force_terminal=True) if forced else console,
        transient=False,
    ) as progress:
        task = progress.add_task(description, total=total)
        yield lambda n=1: progress.advance(task, n)


