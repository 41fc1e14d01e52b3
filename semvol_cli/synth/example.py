"""The bundled example capture: the analytic capsule scene written as a capture folder.

The folder follows CONTRACT §1::

    DEST/
      calibration.toml              the ring rig (CONTRACT §2)
      images/<cam>/<frame>.jpg      frames 0000.jpg, 0001.jpg, ... (JPEG quality 92)
      background/<cam>.png          clean plates (no subject, no shadow, no sensor noise)
      capture.toml                  fps, up_axis, subject, sequence, notes
      ground_truth/occupancy_params.json
                                    the capsule body of every frame, so that exact occupancy can be
                                    recomputed (:func:`read_occupancy_params`)

There is no ``joints3d.csv``: the 26 contract joints are defined on the CC0 body rig, which this
analytic body does not have.
"""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import numpy as np

from semvol_cli.errors import CaptureError, OutputExistsError, ParameterError
from semvol_cli.io.calibration import write_calibration
from semvol_cli.synth.analytic import CapsuleBody, render, textured_background
from semvol_cli.synth.rigs import ring_rig

__all__ = ["EXAMPLE_FPS", "read_occupancy_params", "write_example_capture"]

log = logging.getLogger(__name__)

EXAMPLE_FPS = 30
#: mild barrel distortion of every example camera (OpenCV k1, k2, p1, p2, k3)
EXAMPLE_DISTORTION = (-0.05, 0.01, 0.0, 0.0, 0.0)
JPEG_QUALITY = 92
OCCUPANCY_FORMAT = "semvol-capsule-body"
_WRITTEN = ("calibration.toml", "capture.toml", "images", "background", "ground_truth")


def _toml_string(s: str) -> str:
    # JSON string escapes are a subset of TOML basic-string escapes
    return json.dumps(s, ensure_ascii=True).replace("\x7f", "\\u007f")


def _prepare(dest: Path, overwrite: bool) -> None:
    if dest.exists() and not dest.is_dir():
        raise OutputExistsError(f"{dest}: exists and is not a folder; choose another destination")
    if dest.is_dir() and any(dest.iterdir()):
        if not overwrite:
            raise OutputExistsError(
                f"{dest}: folder is not empty; choose an empty destination or pass overwrite=True"
            )
        # remove only what a previous run wrote
        for name in _WRITTEN:
            p = dest / name
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()
    dest.mkdir(parents=True, exist_ok=True)


def _imwrite(path: Path, image: np.ndarray, params: list[int]) -> None:
    import cv2

    ok, buf = cv2.imencode(path.suffix, image, params)
    if not ok:
        raise CaptureError(f"{path}: OpenCV could not encode the image")
    path.write_bytes(buf.tobytes())


def write_example_capture(
    dest: Path,
    *,
    n_cameras: int = 8,
    n_frames: int = 12,
    size: tuple[int, int] = (320, 180),
    seed: int = 0,
    overwrite: bool = False,
) -> Path:
    """Render the analytic capsule scene and write it as a capture folder (CONTRACT §1).

    Parameters
    ----------
    dest : Path
        Capture folder to create; it must be empty or absent unless ``overwrite``.
    n_cameras : int
        Cameras on a 4 m ring (:func:`~semvol_cli.synth.rigs.ring_rig`, heights 1.5 to 2.5 m,
        mild lens distortion :data:`EXAMPLE_DISTORTION`).
    n_frames : int
        Frames at :data:`EXAMPLE_FPS` frames per second (frame i is time i / 30 s).
    size : (int, int)
        Image width and height in pixels.
    seed : int
        Seeds the room texture and the sensor noise; the output is a function of the arguments.
    overwrite : bool
        Replace the files of an earlier run in ``dest`` (other files are left alone).

    Returns
    -------
    Path
        ``dest``.

    Raises
    ------
    OutputExistsError
        If ``dest`` is not empty and ``overwrite`` is false.
    ParameterError
        If ``n_cameras`` or ``n_frames`` is below 1.
    """
    import cv2


    if n_cameras < 1 or n_frames < 1:
        raise ParameterError(f"n_cameras and n_frames must be at least 1, got {n_cameras}, {n_frames}")
    dest = Path(dest)
    _prepare(dest, overwrite)
    rig = ring_rig(n_cameras, size=size, distortion=EXAMPLE_DISTORTION)
    write_calibration(rig, dest / "calibration.toml")
    body0 = CapsuleBody.walking(0.0)
    bodies = [body0.posed(i / EXAMPLE_FPS) for i in range(n_frames)]
    jpeg = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
    png = [cv2.IMWRITE_PNG_COMPRESSION, 9]
    (dest / "background").mkdir()
    for ci, cam in enumerate(rig):
        plate = textured_background(cam, seed)
        _imwrite(dest / "background" / f"{cam.name}.png", plate, png)
        folder = dest / "images" / cam.name
        folder.mkdir(parents=True)
        for fi, body in enumerate(bodies):
            image, _ = render(cam, body, plate, seed=[seed, ci, fi])
            _imwrite(folder / f"{fi:04d}.jpg", image, jpeg)
    (dest / "ground_truth").mkdir()
    params = {
        "format": OCCUPANCY_FORMAT,
        "version": 1,
        "fps": EXAMPLE_FPS,
        "units": "metres, world frame of calibration.toml, Z up; colours BGR",
        "frames": [{"frame": i, **b.to_dict()} for i, b in enumerate(bodies)],
    }
    (dest / "ground_truth" / "occupancy_params.json").write_text(
        json.dumps(params, indent=1) + "\n", encoding="utf-8"
    )
    notes = (
        "Analytic capsule scene rendered by semvol_cli.synth: a capsule person walking in place "
        "and drifting across a tiled room, exact ray casting, Lambert shading, soft floor shadow, "
        f"sensor noise, seed {seed}. The lower legs are dressed close to the floor colour on "
        "purpose. Exact occupancy: ground_truth/occupancy_params.json."
    )
    (dest / "capture.toml").write_text(
        "\n".join([
            f"fps = {EXAMPLE_FPS}",
            'up_axis = "z"',
            f"subject = {_toml_string('analytic capsule body, 1.75 m')}",
            f"sequence = {_toml_string('walking in place')}",
            f"notes = {_toml_string(notes)}",
        ]) + "\n",
        encoding="utf-8",
    )
    log.info("wrote example capture %s (%d cameras, %d frames)", dest, n_cameras, n_frames)
    return dest


def read_occupancy_params(path: Path) -> list[CapsuleBody]:
    """The bodies of ``ground_truth/occupancy_params.json``, one per frame, in frame order.

    Parameters
    ----------
    path : Path
        The JSON file, or the capture folder holding ``ground_truth/occupancy_params.json``.

    Raises
    ------
    CaptureError
        If the file is missing or is not a capsule-body file.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "ground_truth" / "occupancy_params.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise CaptureError(
            f"{path}: no such file; this capture has no analytic ground truth"
        ) from exc
    except json.JSONDecodeError as exc:
        raise CaptureError(f"{path}: not valid JSON ({exc}); regenerate the capture") from exc
    if not isinstance(data, dict) or data.get("format") != OCCUPANCY_FORMAT:
        raise CaptureError(f"{path}: not a {OCCUPANCY_FORMAT} file; regenerate the capture")
    frames = sorted(data["frames"], key=lambda f: int(f["frame"]))
    return [CapsuleBody.from_dict(f) for f in frames]
