"""Helpers for semvol's own tests and for users testing code built on semvol (as ``zarr.testing``).

Nothing here is imported by the tool itself.
"""

from __future__ import annotations

import numpy as np

from semvol_cli.geometry.camera import Camera

__all__ = ["camera_ring", "one_line_error", "run_cli"]


def run_cli(*args: object):
    """Invoke the ``semvol`` CLI in-process (``typer.testing.CliRunner``); arguments are str()-ed."""
    from typer.testing import CliRunner

    from semvol_cli.cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


def one_line_error(result) -> str:
    """Assert that a CLI result is a domain error (exit 1, one ``error:`` line, no traceback).

    Returns the whole output with white space folded, for ``in`` checks of the message.
    """
    assert result.exit_code == 1, (result.exit_code, result.output)
    lines = [ln for ln in result.output.splitlines() if ln.strip().startswith("error:")]
    assert len(lines) == 1, result.output
    assert "Traceback" not in result.output
    return " ".join(result.output.split())


def camera_ring(n: int, size: tuple[int, int] = (320, 240), radius: float = 4.0,
                distortion=(-0.15, 0.05, 0.001, -0.001, 0.0)) -> list[Camera]:
    """``n`` cameras ``cam_01``... on a ring of ``radius`` m at 1.6 m height, looking at (0, 0, 1).

    Focal length 260 px, principal point at the image centre, the given OpenCV distortion.
    """
    cams = []
    w, h = size
    for k in range(n):
        a = 2 * np.pi * k / n
        eye = np.array([radius * np.cos(a), radius * np.sin(a), 1.6])
        f = np.array([0.0, 0.0, 1.0]) - eye
        f /= np.linalg.norm(f)
        r = np.cross(f, [0.0, 0.0, 1.0])
        r /= np.linalg.norm(r)
        rot = np.stack([r, np.cross(f, r), f])
        k_mat = np.array([[260.0, 0, w / 2 - 0.5], [0, 260.0, h / 2 - 0.5], [0, 0, 1]])
        cams.append(Camera(name=f"cam_{k + 1:02d}", size=size, matrix=k_mat,
                           distortions=np.array(distortion), rotation=rot, translation=-rot @ eye))
    return cams
