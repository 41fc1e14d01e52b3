"""Which frames and views a command works on: ``--frames``, ``--cams``/``--start-view``, ``--views``.

Parsers of option text against a take or a rig; each error names its flag. Light imports only (the
command-line interface imports this module).
"""

from __future__ import annotations

from semvol_cli.errors import ConfigError

__all__ = ["choose_views", "parse_frames", "parse_names"]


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
