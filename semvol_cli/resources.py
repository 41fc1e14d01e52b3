"""How much memory a stage may take: the machine's available memory and the ``--max-memory`` budget.

The stages that allocate in proportion to their options (``build-pvh --resolution`` x cameras x
channels, ``label --belief-scale``, ``mattes --clean-radius`` and the frame size, ``infer``'s model
and grid) estimate their peak memory before any work and refuse a run beyond the budget in one
line that gives the estimate and the option to change (:meth:`MemoryBudget.refuse`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from semvol_cli.errors import ConfigError

__all__ = ["DEFAULT_MEMORY_FRACTION", "GIB", "MemoryBudget", "available_memory_bytes"]

#: the share of the available memory a stage may take without ``--max-memory``
DEFAULT_MEMORY_FRACTION = 0.6
GIB = float(1 << 30)


def available_memory_bytes() -> int | None:
    """Memory available to a new allocation (``MemAvailable`` of /proc/meminfo), None where unknown."""
    try:
        for line in Path("/proc/meminfo").read_text(encoding="ascii").splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


@dataclass(frozen=True, kw_only=True)
class MemoryBudget:
    """The most bytes a stage may allocate, and where that figure comes from (for messages).

    Parameters
    ----------
    limit : int or None
        Bytes; None where the machine's memory is unknown and no ``--max-memory`` was given (no check).
    source : str
        ``"--max-memory 2"`` or ``"60 % of the 7.3 GiB available"``.
    """

    limit: int | None
    source: str

    @classmethod
    def from_option(cls, max_memory_gib: float | None = None, *, available: int | None = None) -> MemoryBudget:
        """``--max-memory`` in GiB, or by default :data:`DEFAULT_MEMORY_FRACTION` of ``available`` (default: the
        machine's, :func:`available_memory_bytes`).

        Raises
        ------
        ConfigError
            A ``--max-memory`` that is not a finite number > 0.
        """
        if max_memory_gib is not None:
            if not (math.isfinite(max_memory_gib) and max_memory_gib > 0):
                raise ConfigError(f"--max-memory {max_memory_gib:g}: give the memory a stage may take, in GiB (> 0)")
            return cls(limit=int(max_memory_gib * GIB), source=f"--max-memory {max_memory_gib:g}")
        available = available_memory_bytes() if available is None else available
        if available is None:
            return cls(limit=None, source="the machine's memory is unknown")
        return cls(limit=int(DEFAULT_MEMORY_FRACTION * available),
                   source=f"{100 * DEFAULT_MEMORY_FRACTION:.0f} % of the {available / GIB:.1f} GiB available; "
                          "--max-memory GIB sets it")

    def fits(self, need: int | float) -> bool:
        """Whether ``need`` bytes fit (always, where the limit is unknown)."""
        return self.limit is None or need <= self.limit

    def largest(self, need: Callable[[int], int | float], lo: int, hi: int) -> int | None:
        """The largest integer option value in ``[lo, hi]`` whose ``need(value)`` bytes fit (``need`` grows with the
        value), None when not even ``lo`` fits."""
        if not self.fits(need(lo)):
            return None
        while lo < hi:
            mid = (lo + hi + 1) // 2
            lo, hi = (mid, hi) if self.fits(need(mid)) else (lo, mid - 1)
        return lo

    def refuse(self, need: int | float, *, what: str, change: str) -> None:
        """Raise unless ``need`` bytes fit.

        Parameters
        ----------
        need : int or float
            The stage's estimated peak, bytes.
        what : str
            What needs it, beginning with the option (``"--resolution 400: a frame of 1 channel(s)"``).
        change : str
            The option value that fits (``"choose --resolution 180 or less"``).

        Raises
        ------
        ConfigError
            ``"WHAT needs about X GiB, more than the Y GiB this run may take (SOURCE); CHANGE or raise --max-memory"``.
        """
        if self.fits(need):
            return
        raise ConfigError(f"{what} needs about {need / GIB:.2f} GiB, more than the {self.limit / GIB:.2f} GiB this "
                          f"run may take ({self.source}); {change} or raise --max-memory")
