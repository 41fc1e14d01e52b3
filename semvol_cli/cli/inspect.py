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
    import numpy as np
    from rich.console import Console
    from rich.table import Table

    from semvol_cli.errors import CalibrationError
    from semvol_cli.geometry.sanity import check_rig
    from semvol_cli.io.capture import load_capture

    with load_capture(capture, calibration=calibration, frames=slice(0, None), check_calibration=False) as cap:
        rig = cap.rig
        out = Console(width=max(console.width, 140))
        out.print(f"[bold]{cap.root}[/]  calibration: {cap.calibration}")
        meta = cap.capture_meta
        out.print(
            f"frames: {cap.frame_count}   fps: {cap.fps if cap.fps else 'unknown'}   "
            f"up axis: {meta.up_axis}   subject: {meta.subject or '-'}   sequence: {meta.sequence or '-'}"
        )
        t = Table(title=f"{len(rig)} cameras")
        for col in ("camera", "source", "size", "frames", "fps", "f (px)", "distortion", "centre (m)", "plate"):
            t.add_column(col)
        for cam in rig:
            src = cap.sources[cam.name]
            c = cam.center
            t.add_row(
                cam.name,
                src.path.name,
                f"{cam.width}x{cam.height}",
                str(src.frame_count),
                f"{src.fps:.2f}" if src.fps else "-",
                f"{cam.matrix[0, 0]:.0f}",
                "fisheye" if cam.fisheye else ("yes" if cam.has_distortion else "no"),
                f"({c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f})",
                cap.backgrounds[cam.name].name if cam.name in cap.backgrounds else "estimated",
            )
        out.print(t)
        b = rig.baselines()
        bt = Table(title="baselines between camera centres (m)")
        bt.add_column("")
        for n in rig.names:
            bt.add_column(n)
        for i, n in enumerate(rig.names):
            bt.add_row(n, *[f"{b[i, j]:.2f}" for j in range(len(rig))])
        out.print(bt)
        order = rig.ring_order()
        axes = [cam.optical_axis for cam in rig]
        angles = (
            [
                np.degrees(np.arccos(np.clip(axes[order[k]] @ axes[order[(k + 1) % len(order)]], -1, 1)))
                for k in range(len(order))
            ]
            if len(order) > 1
            else []
        )
        ring = " -> ".join(f"{rig.names[i]}" for i in order)
        out.print(f"ring order (neighbouring views for --cams): {ring}")
        if angles:
            out.print("angle between neighbouring optical axes (deg): " + ", ".join(f"{a:.0f}" for a in angles))
        check = check_rig(rig, up_axis=meta.up_axis)
        out.print(_check_text(check))
        if not check.ok:
            raise CalibrationError(check.message())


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
