"""The semvol error hierarchy.

Every error that a user can cause by their input derives from :class:`SemvolError` and from the
builtin exception that fits it, so that callers may catch either.  The CLI turns a
``SemvolError`` into one line on stderr and exit code 1; its message must name the file at fault
and say how to fix it.  Pure computation writes a parameter as ``name=value``; :func:`word_options`
words it as the CLI option that sets it, for the CLI's line and for a batch summary.
"""

from __future__ import annotations

import re


class SemvolError(Exception):
    """Base of every error semvol raises on bad input."""


class CalibrationError(SemvolError, ValueError):
    """A calibration file is unreadable, inconsistent or physically implausible."""


class CaptureError(SemvolError, ValueError):
    """A capture folder is incomplete or inconsistent (cameras, frames, clean plates)."""


class FrameReadError(SemvolError, OSError):
    """A video or image could not be decoded, or ended early."""


class KeypointError(SemvolError, ValueError):
    """A 2D keypoint file (OpenPose JSON, ...) is unreadable or malformed."""


class MotionError(SemvolError, ValueError):
    """A motion file (BVH) or a joint name map is unreadable, malformed or of an unknown scheme."""


class StoreError(SemvolError, ValueError):
    """A zarr store is of the wrong stage, of a newer version, or damaged."""


class StoreNotFoundError(SemvolError, FileNotFoundError):
    """A zarr store that a stage needs does not exist."""


class OutputExistsError(SemvolError, FileExistsError):
    """An output path exists and ``--overwrite`` was not given."""


class OutputLockedError(SemvolError, BlockingIOError):
    """An output is being written by another running semvol (its lock file names the process)."""


class OutputPathError(SemvolError, OSError):
    """An output cannot be written where it was asked for (its folder is a file, or a file is where
    a folder goes, or the reverse)."""


class ShapeError(SemvolError, ValueError):
    """An array passed to a public function has the wrong shape."""


class NoSubjectError(SemvolError, ValueError):
    """A stage found no subject in any frame: its output would be empty (a wrong calibration, empty
    mattes, a search box beside the subject)."""


class ModelFileError(SemvolError, ValueError):
    """A model file (a trained network, a labeller's weights) is missing, unreadable, damaged or of
    another kind (``detectors.cpm.WeightsError`` is this class)."""


class UsageError(SemvolError, ValueError):
    """The caller's request is wrong: an option, a parameter or a configuration value out of its valid range,
    or options that do not go together."""


class ConfigError(UsageError):
    """An option or a configuration value is out of its valid range (the usage error most code raises)."""


class ParameterError(ConfigError):
    """A parameter of pure computation (a function's or a config's) is out of its range.

    Pure modules name no CLI flag: their messages write a parameter as a Python keyword, ``name=value``
    (``"level=1.5: the iso-level of a probability; ..."``), which the CLI words as its option
    (:func:`word_options`: ``"--level 1.5: ..."``). ``parameter`` holds the name.
    """

    def __init__(self, message: str, parameter: str = "") -> None:
        super().__init__(message, parameter)
        self.parameter = parameter

    def __str__(self) -> str:
        return str(self.args[0])


#: the library's parameters, as pure modules' messages write them (``name=value``), and the options that set them
OPTIONS = {
    "prior_weight": "--fuse-weight", "agree_m": "--fuse-agree", "smooth_s": "--smooth-s", "gap_fill_s": "--gap-fill-s",
    "lone_ray_m": "--lone-ray-m", "sides": "--fuse-sides", "level": "--level", "smooth_iterations": "--smooth",
    "decimate": "--decimate", "upsample": "--upsample", "search_box": "--search-box", "marker_set": "--markers",
    "volume": "--volume", "max_px": "--max-error-px", "factor": "--bone-factor", "subject": "--subject",
    "people": "--people", "count": "--cams", "keypoint_format": "--keypoint-format", "rig": "--rig", "size": "--size",
    "bvh_map": "--bvh-map", "scheme": "--bvh-scheme", "min_conf": "--min-conf", "threshold_px": "--threshold-px",
}
_PARAMETER = re.compile(r"(?<![\w.])(" + "|".join(OPTIONS) + r")=")


def word_options(message: str) -> str:
    """``message`` with each parameter the library names (``level=0.5``, :data:`OPTIONS`) written as the
    option that sets it (``--level 0.5``): how the CLI's one error line and a batch summary word a message
    of pure computation, which names no flag."""
    return _PARAMETER.sub(lambda m: OPTIONS[m.group(1)] + " ", message)


def check_shape(name: str, array, expected: tuple[int | None, ...]) -> None:
    """Raise :class:`ShapeError` unless ``array.shape`` matches ``expected``.

    ``None`` in ``expected`` matches any length along that axis.
    """
    shape = tuple(getattr(array, "shape", ()))
    ok = len(shape) == len(expected) and all(
        e is None or e == s for e, s in zip(expected, shape, strict=True)
    )
    if not ok:
        want = "(" + ", ".join("*" if e is None else str(e) for e in expected) + ")"
        raise ShapeError(f"{name}: expected shape {want}, got {shape}")


def frame_list(frames) -> str:
    """Frame numbers for a message: the first five of ``frames`` (an iterable of ints) and how many more."""
    f = [int(x) for x in frames]
    return ", ".join(map(str, f[:5])) + (f" and {len(f) - 5} more" if len(f) > 5 else "")


def check_distinct(paths, *, what: str, error: type[SemvolError] = ConfigError) -> None:
    """Raise ``error`` naming the first of ``paths`` given twice (compared resolved), e.g. the same store listed
    twice on a command line; ``what`` says what each should be ("result store")."""
    from pathlib import Path

    seen: set = set()
    for path in paths:
        key = Path(path).resolve()
        if key in seen:
            raise error(f"{path} is given twice; give each {what} once")
        seen.add(key)
