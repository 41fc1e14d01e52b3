"""``semvol inspect``: what a capture folder holds (cameras, sizes, frames, fps, baselines)."""

from __future__ import annotations

import typer

from semvol_cli.cli._common import CalibrationOpt, CaptureArg, console, handle_errors


def register(app: typer.Typer) -> None:
    app.command("inspect")(inspect)


@handle_errors
def inspect(
    capture: CaptureArg,
    calibration: CalibrationOpt = None,
) -> None:
    """Print cameras, resolution, frames, fps, the baselines between cameras and the calibration check."""
    from rich.console import Console

    from semvol_cli.errors import CalibrationError
    from semvol_cli.io.capture_summary import summarize_capture

    summary = summarize_capture(capture, calibration=calibration)
    out = Console(width=max(console.width, 140))
    out.print(f"[bold]{summary.root}[/]  calibration: {summary.calibration}")
    out.print(
        f"frames: {summary.frame_count}   fps: {summary.fps if summary.fps else 'unknown'}   "
        f"up axis: {summary.up_axis}   subject: {summary.subject or '-'}   sequence: {summary.sequence or '-'}"
    )
    out.print(_camera_table(summary))
    out.print(_baseline_table(summary))
    out.print(f"ring order (neighbouring views for --cams): {' -> '.join(summary.ring)}")
    if summary.angles_deg:
        out.print("angle between neighbouring optical axes (deg): " + ", ".join(f"{a:.0f}" for a in summary.angles_deg))
    out.print(_check_text(summary.check))
    if not summary.check.ok:
        raise CalibrationError(summary.check.message())


def _camera_table(summary):
    """The cameras of a :class:`~semvol_cli.io.capture_summary.CaptureSummary` as a table."""
    from rich.table import Table

    t = Table(title=f"{len(summary.cameras)} cameras")
    for col in ("camera", "source", "size", "frames", "fps", "f (px)", "distortion", "centre (m)", "plate"):
        t.add_column(col)
    for cam in summary.cameras:
        c = cam.centre
        t.add_row(cam.name, cam.source, f"{cam.size[0]}x{cam.size[1]}", str(cam.frames),
                  f"{cam.fps:.2f}" if cam.fps else "-", f"{cam.focal_px:.0f}", cam.distortion,
                  f"({c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f})", cam.plate)
    return t


def _baseline_table(summary):
    """The distances between the camera centres as a table."""
    from rich.table import Table

    b = summary.baselines
    bt = Table(title="baselines between camera centres (m)")
    bt.add_column("")
    for n in summary.names:
        bt.add_column(n)
    for i, n in enumerate(summary.names):
        bt.add_row(n, *[f"{b[i, j]:.2f}" for j in range(len(summary.names))])
    return bt


def _check_text(check) -> str:
    """The calibration check (:func:`semvol_cli.geometry.sanity.check_rig`) in a few lines."""
    if check.target is None:
        return "calibration check: one camera, nothing to compare it with"
    t = check.target
    lines = [f"calibration check: the cameras look together at ({t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f}) m"]
    for c in check.cameras:
        seen = f"at pixel ({c.pixel[0]:.0f}, {c.pixel[1]:.0f}), {c.depth:.2f} m ahead" if c.depth > 0 else \
            f"{-c.depth:.2f} m behind it"
        lines.append(f"  {c.name}: {'ok' if c.ok else 'FAILS'}, {seen}" + (f"; {c.problem}" if c.problem else ""))
    if check.layout:
        lines.append(f"  {check.layout}")
    lines.append("calibration check: " + ("passed" if check.ok else "FAILED"))
    return "\n".join(lines)
