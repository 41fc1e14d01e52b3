"""The ``semvol`` command line: one Typer app, one module per subcommand.

Only Typer and Rich are imported here; each command imports what it needs when it runs, so that
``semvol --help`` is instant.
"""

from __future__ import annotations

from typing import Annotated

import typer

from semvol_cli import __version__
from semvol_cli.cli import (
    batch,
    build_pvh,
    check,
    demo,
    evaluate,
    evaluate_2d,
    export_joints,
    export_mesh,
    infer,
    inspect,
    label,
    mattes,
    synth,
    train,
    train_labeller,
    train_refiner,
    triangulate,
)
from semvol_cli.cli._common import force_progress

app = typer.Typer(
    name="semvol",
    help="3D skeletal pose and volumetric body shape from as few as two calibrated cameras.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"semvol {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
    progress: Annotated[
        bool, typer.Option("--progress", help="Draw progress bars also when stderr is not a terminal (a log, a pipe); "
                           "or set SEMVOL_PROGRESS=1.")
    ] = False,
) -> None:
    """semvol: capture folder -> mattes -> probabilistic visual hull -> meshes and joints."""
    force_progress(True if progress else None)  # each command line anew (tests run several in one process)


for module in (inspect, mattes, build_pvh, export_mesh, demo, label, triangulate, synth, train_labeller, train,
               train_refiner, infer, export_joints, evaluate, evaluate_2d, batch, check):
    module.register(app)


#: OpenCV's and FFmpeg's own console messages, set before cv2 is imported (a user's environment wins):
#: on a damaged video they print decoder lines ("[mjpeg @ 0x...] overread 8") before semvol's one-line
#: error that names the file and the fix
QUIET_OPENCV = {"OPENCV_LOG_LEVEL": "ERROR", "OPENCV_FFMPEG_LOGLEVEL": "-8"}


#: the first stop signal this process received (SIGINT or SIGTERM), for its one error line
_STOPPED: list[int] = []


def _stop(signum: int, frame: object) -> None:
    """SIGINT (Ctrl-C) and SIGTERM (``kill``, ``timeout``, a batch scheduler) stop the stage at the next Python
    line, between frames: the stages' clean-up runs (partial stores and work folders are removed, the output's
    lock is released) before the process ends with one error line (:func:`run_command_line`)."""
    if not _STOPPED:
        _STOPPED.append(signum)
    raise KeyboardInterrupt(f"signal {signum}")


def _stopped_line(signum: int) -> str:
    import signal

    name = signal.Signals(signum).name
    return (f"interrupted by {name}: the stage stopped and left no finished-looking output (what it had written "
            "under a temporary name is removed, now or by the next run on that output); run it again")


def _stop_after_finish(signum: int, frame: object) -> None:
    """A stop signal after the command has returned (while the interpreter exits): its output is complete, so
    nothing is left to clean up; say so in one line and end at once with ``128 + signum``."""
    import os
    import signal
    import sys

    name = signal.Signals(signum).name
    sys.stderr.write(f"error: interrupted by {name} after the command finished: its output is complete\n")
    sys.stderr.flush()
    os._exit(128 + signum)


def main() -> None:
    """Console-script entry point."""
    import os
    import signal
    import sys

    for key, value in QUIET_OPENCV.items():
        os.environ.setdefault(key, value)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _stop)
    code = run_command_line(sys.argv[1:])
    if not _STOPPED:  # the command is done: a signal from now on interrupts only the interpreter's exit
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, _stop_after_finish)
    if _STOPPED or code == 1:  # stopped or refused: end now, not after the I/O threads' and libraries' exit
        sys.stdout.flush()      # handlers (seconds on a busy machine); the stage has closed what it wrote
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


def run_command_line(argv: list[str]) -> int:
    """Run ``semvol ARGV`` and return its exit code, with a usage error (an unknown option, a value of the
    wrong type, a missing argument) as one ``error:`` line and code 1, like every other bad input."""
    from rich.markup import escape
    from typer.main import get_command

    from semvol_cli.cli._common import console

    try:
        code = get_command(app).main(args=argv, prog_name="semvol", standalone_mode=False)
    except Exception as exc:  # the CLI library's own exceptions, told apart by their interface
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and ctx is not None:
            print(ctx.get_help())
            return 0
        if getattr(exc, "exit_code", None) == 2 and hasattr(exc, "format_message"):
            where = ctx.command_path if ctx is not None else "semvol"
            msg = " ".join(exc.format_message().split())
            console.print(f"[bold red]error:[/] {escape(msg)} (see `{where} --help`)", highlight=False,
                          soft_wrap=True)
            return 1
        if type(exc).__name__ == "Abort":  # Ctrl-C or SIGTERM, after the stages' clean-up
            code = 130
        else:
            raise
    except KeyboardInterrupt:  # one that arrived outside the command (while its options were read)
        code = 130
    if _STOPPED or code == 130:
        signum = _STOPPED[0] if _STOPPED else 2
        console.print(f"[bold red]error:[/] {escape(_stopped_line(signum))}", highlight=False, soft_wrap=True)
        return 128 + signum
    return code if isinstance(code, int) else 0
