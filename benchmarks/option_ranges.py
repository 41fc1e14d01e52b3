"""Every numeric option of mattes, label, build-pvh and infer at the two ends of its documented range (issue 20).

Target: no value inside an option's range crashes or runs past 2x the time of the default. Each stage runs
in this process (``semvol_cli.testing.run_cli``: the imports are paid once, so the time is the stage's own)
on the bundled example capture (8 cameras, 320x180) for a few frames (``--frames``; mattes, the fastest,
all 30), with one option at its minimum or maximum; the default's time is the median of runs with every
option at its default, one before each option's pair. Time is this process's CPU time (all its threads:
``time.process_time``), which a machine busy with other work changes far less than the wall time (also
printed). A run
passes when it exits 0 or refuses the value in one ``error:`` line (exit 1, no traceback), and takes at most
2x the default's time times the cost the option is documented to have (``--resolution R``: (R/64)³ voxels;
``--tta N``: N network passes; 1 for every other option). A slower run is timed once more (the faster counts).

Prints a table (stage, option, value, CPU seconds, wall seconds, x default, allowed x, exit, pass) and the
pass count.

Run: ``nice python benchmarks/option_ranges.py [--frames 4] [--only mattes,label]``
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

EXAMPLE = Path(__file__).resolve().parents[1] / "semvol_cli" / "data" / "example_capture"
#: frames of the example (the mattes runs read them all)
ALL_FRAMES = 30


@dataclass(frozen=True, kw_only=True)
class Option:
    """One option's range: where it is checked (``where``) and the cost it is documented to scale by."""

    stage: str
    flag: str
    default: float
    low: float
    high: float
    where: str
    cost: Callable[[float], float] = lambda value: 1.0
    extra: tuple[str, ...] = ()  # flags it needs (``--beliefs`` for ``--belief-scale``)


#: the ranges as the code checks them (min, max); an option without an upper bound is swept at a large value
OPTIONS: tuple[Option, ...] = (
    Option(stage="mattes", flag="--threshold", default=0.15, low=0.001, high=1000.0, where="MatteConfig: > 0"),
    Option(stage="mattes", flag="--softness", default=0.03, low=0.001, high=1000.0, where="MatteConfig: > 0"),
    Option(stage="mattes", flag="--value-weight", default=1.0, low=0.0, high=1000.0, where="MatteConfig: >= 0"),
    Option(stage="mattes", flag="--shadow-weight", default=0.7, low=0.0, high=1.0, where="MatteConfig: [0, 1]"),
    Option(stage="mattes", flag="--clean-radius", default=2, low=0, high=10,
           where="pipeline.mattes: <= 10 px (was a quarter of the short side: 45 px here, 5.7x) and that quarter"),
    Option(stage="mattes", flag="--min-area", default=0, low=0, high=10_000_000, where="MatteConfig: >= 0"),
    Option(stage="label", flag="--belief-scale", default=0.8, low=0.01, high=1.0, extra=("--beliefs",),
           where="pipeline.label.check_belief_scale: (0, 1]"),
    Option(stage="label", flag="--sigma", default=0.03, low=0.001, high=0.2, where="LabelConfig: (0, 0.2]"),
    Option(stage="label", flag="--min-belief", default=0.05, low=0.0, high=1.0, where="LabelConfig: [0, 1]"),
    Option(stage="build-pvh", flag="--size", default=2.2, low=0.05, high=50.0, where="GridConfig: 0.05-50 m"),
    Option(stage="build-pvh", flag="--resolution", default=64, low=2, high=322, cost=lambda r: max(1.0, (r / 64) ** 3),
           where="pipeline.pvh.check_pvh_size: 2 to 322 (one cv2.remap) and --max-memory"),
    Option(stage="infer", flag="--fuse-weight", default=float("nan"), low=1e-6, high=1e6,
           where="FusionConfig: > 0 or auto (the default)"),
    Option(stage="infer", flag="--fuse-agree", default=0.1, low=0.0, high=10.0, where="FusionConfig: 0-10 m"),
    Option(stage="infer", flag="--smooth-s", default=0.067, low=0.0, high=10.0, where="FusionConfig: 0-10 s"),
    Option(stage="infer", flag="--gap-fill-s", default=1.0, low=0.0, high=60.0, where="FusionConfig: 0-60 s"),
    Option(stage="infer", flag="--lone-ray-m", default=0.3, low=0.0, high=10.0, where="FusionConfig: 0-10 m"),
    Option(stage="infer", flag="--tta", default=1, low=1, high=4, cost=lambda n: n,
           where="models.augment.check_quarter_turns: 1-4"),
)


@dataclass(frozen=True, kw_only=True)
class Run:
    stage: str
    flag: str
    value: str
    seconds: float  # CPU
    wall: float
    ratio: float
    allowed: float
    exit_code: int
    clean: bool  # exit 0, or one error line without a traceback

    @property
    def passed(self) -> bool:
        return self.clean and self.ratio <= self.allowed


def _text(value: float) -> str:
    return str(int(value)) if float(value).is_integer() and abs(value) < 1e12 else f"{value:g}"


def stage_args(stage: str, out: Path, mattes: Path, frames: int) -> list[str]:
    """The command line of ``stage`` on the example's first ``frames`` frames, writing ``out``."""
    sel = ("--frames", f"0:{frames}")
    return {"mattes": ["mattes", str(EXAMPLE), *sel],
            "label": ["label", str(EXAMPLE), "--mattes", str(mattes), *sel],
            "build-pvh": ["build-pvh", str(EXAMPLE), "--mattes", str(mattes)],
            "infer": ["infer", str(EXAMPLE), *sel, "--device", "cpu"]}[stage] + ["-o", str(out), "--overwrite"]


def timed(args: Sequence[str]) -> tuple[float, float, int, bool]:
    """``(CPU seconds, wall seconds, exit code, clean)`` of ``semvol ARGS`` in this process."""
    from semvol_cli.testing import run_cli

    c0, t0 = time.process_time(), time.perf_counter()
    r = run_cli(*args)
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    errors = [ln for ln in r.output.splitlines() if ln.strip().startswith("error:")]
    clean = r.exit_code == 0 or (r.exit_code == 1 and len(errors) == 1 and "Traceback" not in r.output)
    return cpu, wall, r.exit_code, clean


def sweep(options: Sequence[Option], root: Path, frames: int, echo: Callable[[str], None] = print) -> list[Run]:
    """Time the default of each stage, then each option at its ends (module notes)."""
    mattes = root / "mattes.zarr"
    code = timed(stage_args("mattes", mattes, mattes, frames))[2]
    if code != 0:
        raise RuntimeError("the example's mattes could not be made")
    runs: list[Run] = []
    defaults: dict[tuple[str, ...], list[float]] = {}
    for opt in options:
        n = ALL_FRAMES if opt.stage == "mattes" else frames
        args = [*stage_args(opt.stage, root / f"out-{opt.stage}.zarr", mattes, n), *opt.extra]
        key = (opt.stage, *opt.extra)  # the default with the flags the option needs (label --beliefs)
        defaults.setdefault(key, []).append(timed(args)[0])
        base = float(np.median(defaults[key]))
        echo(f"{' '.join(key)}: default {defaults[key][-1]:.2f} s CPU (median {base:.2f} s)")
        for value in (opt.low, opt.high):
            line = [*args, opt.flag, _text(value)]
            took, wall, code, clean = timed(line)
            allowed = 2.0 * opt.cost(value)
            if took / base > allowed:  # once more: a busy machine
                again = timed(line)
                took, wall = min(took, again[0]), min(wall, again[1])
            run = Run(stage=opt.stage, flag=opt.flag, value=_text(value), seconds=took, wall=wall, ratio=took / base,
                      allowed=allowed, exit_code=code, clean=clean)
            echo(f"  {opt.flag} {run.value}: {took:.2f} s CPU ({wall:.2f} s wall), x{run.ratio:.2f} (allowed "
                 f"x{allowed:g}), exit {code}")
            runs.append(run)
    return runs


def table(runs: Sequence[Run]) -> str:
    """The runs as a text table, with the pass count."""
    rows = [("stage", "option", "value", "CPU s", "wall s", "x default", "allowed", "exit", "pass")]
    rows += [(r.stage, r.flag, r.value, f"{r.seconds:.2f}", f"{r.wall:.2f}", f"{r.ratio:.2f}", f"{r.allowed:.3g}",
              str(r.exit_code), "yes" if r.passed else "NO") for r in runs]
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
    lines.append(f"pass: {sum(r.passed for r in runs)}/{len(runs)}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=4, help="frames of the example each run reads")
    ap.add_argument("--only", help="stages to sweep: mattes,label,build-pvh,infer (default: all)")
    a = ap.parse_args()
    chosen = [o for o in OPTIONS if a.only is None or o.stage in a.only.split(",")]
    with tempfile.TemporaryDirectory(prefix="semvol-ranges-") as tmp:
        runs = sweep(chosen, Path(tmp), a.frames, echo=lambda s: print(s, file=sys.stderr, flush=True))
    print(table(runs))
    sys.exit(0 if all(r.passed for r in runs) else 1)


if __name__ == "__main__":
    main()
