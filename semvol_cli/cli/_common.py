"""Shared pieces of the command-line interface: errors, logging, progress, option parsing.

Only light imports here (typer, rich): ``semvol --help`` must stay instant.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.logging import RichHandler
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from semvol_cli.errors import ConfigError, SemvolError

console = Console(stderr=True)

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
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        except OSError as exc:  # the file system refused: a missing or read-only folder, a full disk
            where = f"{exc.filename}: " if exc.filename else ""
            msg = (f"{where}{exc.strerror or exc} ({type(exc).__name__}); check the path, its permissions and the "
                   "free disk space")
        console.print(f"[bold red]error:[/] {escape(msg)}", highlight=False, soft_wrap=True)
        raise typer.Exit(1) from None

    return wrapper  # type: ignore[return-value]


@contextmanager
def progress_bar(description: str, total: int) -> Iterator[Callable[[int], None]]:
    """A Rich progress bar on stderr; yields ``advance(n)``."""
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    ) as progress:
        task = progress.add_task(description, total=total)
        yield lambda n=1: progress.advance(task, n)


def parse_frames(text: str | None, count: int) -> range:
    """Parse ``--frames``: ``START:STOP[:STEP]`` (stop exclusive, either end may be empty), or
    a single index, against a take of ``count`` frames."""
    if text is None or text.strip() in ("", "all", ":"):
        return range(count)
    parts = text.split(":")
    try:
        if len(parts) == 1:
            i = int(parts[0])
            vals = [i, i + 1, 1]
        elif len(parts) in (2, 3):
            vals = [int(p) if p.strip() else None for p in parts] + [None] * (3 - len(parts))
        else:
            raise ValueError
    except ValueError:
        raise ConfigError(f"--frames {text!r}: use START:STOP or START:STOP:STEP (e.g. 0:100)") from None
    start = 0 if vals[0] is None else vals[0]
    stop = count if vals[1] is None else vals[1]
    step = 1 if vals[2] is None else vals[2]
    if step <= 0 or start < 0 or stop > count or start >= stop:
        raise ConfigError(f"--frames {text!r} does not fit a take of {count} frames (0:{count})")
    return range(start, stop, step)


def choose_views(rig, cams: int | None, start_view: str | None, views: str | None,
                 *, default: int | None = None) -> list[str] | None:
    """The views picked by ``--cams N [--start-view NAME]`` or ``--views a,b``.

    Without either: ``default`` neighbouring views, or None (all) when ``default`` is None.
    Unknown names and out-of-range counts raise :class:`ConfigError`.
    """
    if views is not None and cams is not None:
        raise ConfigError("give --cams N or --views a,b, not both")
    if start_view is not None and (views is not None or (cams is None and default is None)):
        raise ConfigError(f"--start-view {start_view} applies with --cams N (the first of N neighbouring views)")
    if views is not None:
        names = parse_names(views)
        rig.subset(names)  # raises for unknown names
        return names
    n = cams if cams is not None else default
    if n is None:
        return None
    return list(rig.neighbours(n, start_view).names)


def parse_names(text: str | None) -> list[str] | None:
    """Parse a comma-separated list of names."""
    if text is None:
        return None
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise ConfigError("--views needs at least one camera name")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ConfigError(f"--views {text!r} names {', '.join(repeated)} more than once; give each camera once")
    return names
