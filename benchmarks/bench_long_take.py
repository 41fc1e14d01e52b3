"""Benchmark of ``semvol infer`` on a long take: wall time, frames/s and peak memory against the frame count.

Issue 22's target: the peak resident memory of ``semvol infer TAKE --cams 2`` on a 3600-frame take
(two minutes at 30 fps) is at most 2 GB.  No mocap clip of ``../shared/mocap`` lasts two minutes
(the longest, CMU 60_12 salsa, 28 s: 845 frames at 30 fps) and ``semvol synth capture`` renders at
most a clip's frames, so the take is made from a *ping-pong* clip: 60_12 forward, backward, forward
... (its T-pose frame 0 left out), written as one BVH file of 60 fps frames, so that the performer
moves on without a jump at the joins.  It is rendered by ``semvol synth capture`` with the
Human3.6M-like rig (4 cameras; ``infer --cams 2`` reads two of them) at 320 x 180, the size of the
bundled example, without true silhouettes and with a 16³ true occupancy (neither is read by infer):
the target is about how memory grows with the frame count, not the image size.

Then, for each ``--frames`` count N, ``semvol infer TAKE --cams 2 --frames 0:N -o OUT`` runs in a
fresh process under ``/usr/bin/time -v``.  As each stage's log line says it is done (mattes, label,
build-pvh, network + LSTM + refiner, fusion + the result's write: :data:`STAGE_ENDS`), the
process's peak resident memory so far (``VmHWM``) is read and reset (``/proc/PID/clear_refs``), so
that each stage has its own peak; the run's peak is the largest of them (the reset also resets the
figure ``/usr/bin/time`` reports, which then covers the last stages only).  A stage's peak is at least
the resident memory it starts from: the fusion's includes what the network left allocated.  The
table gives frames, wall s, frames/s, the peak RSS and each stage's (MB, 10^6 bytes), then each
peak's growth per 1000 frames (least squares over the runs) and the 3600-frame peak a straight line
extrapolates to.

Run: ``python benchmarks/bench_long_take.py [--take /work/longtake/take3600] [--frames 300,900,3600]
[--workers 2]`` (making the 3600-frame take once: about 10 min on 2 busy cores, 0.16 s a frame; later
runs reuse it).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MOCAP = ROOT / ".." / "shared" / "mocap"
#: The longest clip of the shared mocap (28.2 s; the cgspeed header says 120 fps, the CMU index 60).
CLIP = MOCAP / "cmu_daz" / "60_12.bvh"
CLIP_FPS = 60.0


def ping_pong_bvh(src: Path, dest: Path, *, frames: int, fps: float = CLIP_FPS, drop_first: bool = True) -> int:
    """Write ``src`` played forward, backward, forward ... to ``dest`` until it has ``frames`` frames.

    Parameters
    ----------
    src : Path
        A BVH file.
    dest : Path
        The BVH file to write (its name must not look like a CMU trial, ``NN_NN.bvh``, so that its
        ``Frame Time`` of ``1 / fps`` is read as written).
    frames : int
        Frames of ``dest`` (at ``fps``).
    fps : float
        The frame rate ``src`` really plays at (60 for the cgspeed salsa files, whose headers say 120).
    drop_first : bool
        Leave out the file's frame 0 (the synthetic T-pose of the cgspeed files).

    Returns
    -------
    int
        The frames written.
    """
    lines = src.read_text().splitlines()
    at = next(i for i, line in enumerate(lines) if line.strip().upper() == "MOTION")
    body = [line for line in lines[at + 3:] if line.strip()]
    if drop_first:
        body = body[1:]
    out: list[str] = []
    forward = True
    while len(out) < frames:
        run = body if forward else body[::-1]
        out.extend(run[1:] if out else run)   # the turning frame once
        forward = not forward
    out = out[:frames]
    head = lines[:at + 1] + [f"Frames: {len(out)}", f"Frame Time: {1.0 / fps:.8f}"]
    dest.write_text("\n".join(head + out) + "\n")
    return len(out)


def _semvol(*args: str) -> list[str]:
    return [sys.executable, "-m", "semvol_cli", *args]


def make_take(take: Path, *, frames: int, workers: int, size: str = "320x180") -> float:
    """Render the ``frames``-frame take at ``take`` (kept when it is there); the seconds it took."""
    if (take / "calibration.toml").exists():
        return 0.0
    take.parent.mkdir(parents=True, exist_ok=True)
    bvh = take.parent / f"{CLIP.stem}-pingpong.bvh"
    need = int(frames * CLIP_FPS / 30.0) + 2
    ping_pong_bvh(CLIP, bvh, frames=need)
    t0 = time.perf_counter()
    subprocess.run(_semvol("synth", "capture", str(bvh), "-o", str(take), "--rig", "h36m4", "--size", size,
                           "--frames", str(frames), "--no-masks", "--resolution", "16", "--workers", str(workers)),
                   check=True)
    return time.perf_counter() - t0


#: The log lines (their start, after the level) that end each stage of ``semvol infer`` from a capture,
#: in order; the last stage ends with the process.
STAGE_ENDS = (("mattes", "wrote mattes store"), ("label", "wrote labels store"), ("build-pvh", "wrote pvh store"),
              ("network+lstm+refine", "joints refined from"), ("fusion+write", "wrote result store"))
STAGES = (*(name for name, _ in STAGE_ENDS), "close")


def stage_ended(line: str) -> str | None:
    """The stage of :data:`STAGE_ENDS` that a log line of ``semvol infer`` ends (None: no stage)."""
    text = line.split("INFO", 1)[1].strip() if "INFO" in line else ""
    return next((name for name, start in STAGE_ENDS if text.startswith(start)), None)


def _child(pid: int, wait_s: float = 30.0) -> int | None:
    """The first child process of ``pid`` (the program ``/usr/bin/time`` runs), None if none came."""
    path = Path(f"/proc/{pid}/task/{pid}/children")
    t_end = time.monotonic() + wait_s
    while time.monotonic() < t_end:
        try:
            kids = path.read_text().split()
        except OSError:
            return None
        if kids:
            return int(kids[0])
        time.sleep(0.01)
    return None


def _take_hwm(pid: int | None) -> float:
    """The peak RSS (MB) of ``pid`` since the last reset, then reset it to the current RSS (``clear_refs`` 5)."""
    if pid is None:
        return float("nan")
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        Path(f"/proc/{pid}/clear_refs").write_text("5")
    except OSError:
        return float("nan")
    return int(re.search(r"VmHWM:\s+(\d+) kB", status)[1]) * 1024 / 1e6


@dataclass(frozen=True, kw_only=True)
class InferRun:
    """One ``semvol infer`` run: wall s, peak RSS (MB, 10^6 bytes) and per stage of :data:`STAGES` its peak
    RSS (MB: the process's high-water mark ``VmHWM``, reset as each stage ends) and wall s (from the log)."""

    frames: int
    wall_s: float
    peak_mb: float
    stage_peak_mb: dict[str, float]
    stage_wall_s: dict[str, float]


def run_infer(take: Path, frames: int, out_dir: Path, *, extra: tuple[str, ...] = ()) -> InferRun:
    """``semvol infer TAKE --cams 2 --frames 0:N -o OUT`` in a fresh process under ``/usr/bin/time -v``."""
    out = out_dir / f"result_{frames}.zarr"
    cmd = ["/usr/bin/time", "-v", *_semvol("infer", str(take), "--cams", "2", "--frames", f"0:{frames}",
                                             "-o", str(out), "--overwrite", *extra)]
    env = {**os.environ, "COLUMNS": "200"}  # one log record a line
    t0 = time.perf_counter()
    peaks, walls, log = {}, {}, []
    with subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env) as proc:
        pid, last = _child(proc.pid), t0
        for line in proc.stderr:
            log.append(line)
            name = stage_ended(line)
            if name is not None and name not in peaks:
                peaks[name], now = _take_hwm(pid), time.perf_counter()
                walls[name], last = now - last, now
        proc.wait()
    wall = time.perf_counter() - t0
    text = "".join(log)
    if proc.returncode != 0:
        raise RuntimeError(f"infer of {frames} frames failed:\n{text[-3000:]}")
    # resetting the high-water mark resets the one wait4 reports too: /usr/bin/time's figure is the last
    # stages' peak, and the take's is the largest of the stages'
    peak = max([int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", text)[1]) * 1024 / 1e6,
                *(v for v in peaks.values() if v == v)])
    walls["close"] = wall - (last - t0)
    peaks["close"] = float("nan")  # the process is gone: its share is within the overall peak
    return InferRun(frames=frames, wall_s=wall, peak_mb=peak, stage_peak_mb=peaks, stage_wall_s=walls)


def growth_per_1000(frames: list[int], values: list[float]) -> float:
    """The least-squares slope of ``values`` against ``frames``, per 1000 frames."""
    return round(float(np.polyfit(np.asarray(frames, float), np.asarray(values, float), 1)[0] * 1000), 3) + 0.0


def report(runs: list[InferRun]) -> str:
    """The table of the runs, the growth of each peak per 1000 frames and the 3600-frame extrapolation."""
    head = f"| frames | wall s | frames/s | peak RSS MB | {' | '.join(s for s in STAGES[:-1])} |"
    lines = [head, "|" + "---|" * (4 + len(STAGES) - 1)]
    for r in runs:
        cells = " | ".join(f"{r.stage_peak_mb.get(s, float('nan')):.0f}" for s in STAGES[:-1])
        lines.append(f"| {r.frames} | {r.wall_s:.1f} | {r.frames / r.wall_s:.2f} | {r.peak_mb:.0f} | {cells} |")
    if len(runs) > 1:
        n = [r.frames for r in runs]
        slope = growth_per_1000(n, [r.peak_mb for r in runs])
        at = float(np.polyval(np.polyfit(n, [r.peak_mb for r in runs], 1), 3600))
        per = ", ".join(f"{s} {growth_per_1000(n, [r.stage_peak_mb[s] for r in runs]):.1f}" for s in STAGES[:-1])
        lines.append(f"peak RSS growth: {slope:.1f} MB per 1000 frames (a line through the runs: {at:.0f} MB at "
                     f"3600 frames); per stage, MB per 1000 frames: {per}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--take", type=Path, default=Path("/work/longtake/take3600"), help="the long take (made if absent)")
    ap.add_argument("--take-frames", type=int, default=3600, help="frames of the take to make")
    ap.add_argument("--frames", default="300,900,3600", help="frame counts to infer, comma separated")
    ap.add_argument("--workers", type=int, default=2, help="processes rendering the take")
    ap.add_argument("--make-only", action="store_true", help="make the take and stop")
    args = ap.parse_args()
    os.environ.setdefault("PYTHONPATH", str(ROOT))
    secs = make_take(args.take, frames=args.take_frames, workers=args.workers)
    if secs:
        print(f"made {args.take}: {args.take_frames} frames in {secs:.0f} s ({secs / args.take_frames:.2f} s/frame)")
    if args.make_only:
        return
    counts = [int(c) for c in args.frames.split(",")]
    runs = []
    with tempfile.TemporaryDirectory(dir=args.take.parent) as tmp:
        for n in counts:
            runs.append(run_infer(args.take, n, Path(tmp)))
            r = runs[-1]
            walls = ", ".join(f"{s} {r.stage_wall_s.get(s, float('nan')):.0f}" for s in STAGES)
            print(f"{n} frames: {r.wall_s:.1f} s, peak RSS {r.peak_mb:.0f} MB; stage wall s: {walls}", flush=True)
    print(report(runs))


if __name__ == "__main__":
    main()
