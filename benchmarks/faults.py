"""Fault suite of issue 20: broken captures, damaged stores, concurrent and killed runs, unbounded options.

Every case runs the CLI (a fresh ``python -m semvol_cli`` process; ``--in-process`` uses
``semvol_cli.testing.run_cli``) on a small synthetic capture (3 cameras, 3 frames, 128x72) and checks
what the user sees and keeps: exit code 1, one ``error:`` line and nothing else on stderr, no traceback, no
finished-looking output, and every input unchanged (sha256 of its files before and after). The one case
that is not refused (non-finite joints) must exit 0 with one warning and an output without ``inf``.
The accepted cases (exit 0) are checked by their own test: non-finite joints (one warning, no ``inf`` in
the output) and a work folder a killed run left beside the output (removed by the next run, with one
warning). Then writers killed at random points (kill -9) must never leave a store that opens as complete
unless it is whole, and the next run must take over their lock and finish; ``build-pvh`` stopped by
SIGTERM or SIGINT at random points must end within a second with one error line and no store that opens;
and 2, then 4, ``build-pvh`` processes started at once on one output: one writes it, the others fail in
under a second after they try its lock (a probe records that moment).

Prints a table (case, exit, one line, no traceback, inputs intact, pass) and the pass rate, then the
kill, stop and race figures.

Run: ``python benchmarks/faults.py [--kills 20] [--stops 6] [--races] [--in-process] [--keep DIR]``
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from semvol_cli.io.manifest import chunk_files

EXAMPLE = Path(__file__).resolve().parents[1] / "semvol_cli" / "data" / "example_capture"

#: a process that holds the lock of a store output until its ``ready`` file is removed
_HOLDER = """
import sys, time
from pathlib import Path
from semvol_cli.io.stores import create_store
out, ready = Path(sys.argv[1]), Path(sys.argv[2])
with create_store(out, stage="pvh", overwrite=False, attrs={}):
    ready.write_text("writing")
    while ready.exists():
        time.sleep(0.02)
"""


@dataclass(frozen=True, kw_only=True)
class Case:
    """One fault: the command line, what it must leave alone, and what must not appear."""

    name: str
    args: tuple[str, ...]
    inputs: tuple[Path, ...]
    output: Path | None = None  # must not exist afterwards (nor be changed if it existed: list it in inputs)
    exit_code: int = 1
    locked: bool = False  # another writer holds the output while the command runs
    check: Callable[[str], bool] | None = None  # on stderr (an accepted case: its one warning)
    check_output: Callable[[Path], bool] | None = None  # on the output an accepted case writes


@dataclass(frozen=True, kw_only=True)
class Outcome:
    name: str
    exit_code: int
    one_line: bool
    no_traceback: bool
    no_output: bool
    inputs_intact: bool
    line: str
    passed: bool


@dataclass(kw_only=True)
class Fixtures:
    """The captures and stores the cases damage copies of (built once)."""

    root: Path
    capture: Path
    mattes: Path
    pvh: Path
    result: Path
    made: dict[str, Path] = field(default_factory=dict)


# ----------------------------------------------------------------------------- checksums
def checksum(paths: Sequence[Path]) -> dict[str, str]:
    """sha256 of every regular file under ``paths`` (a device or FIFO: its kind), by path."""
    out: dict[str, str] = {}
    for top in paths:
        top = Path(top)
        files = sorted(p for p in top.rglob("*")) if top.is_dir() else [top]
        for p in files:
            if p.is_symlink() or not p.exists():
                out[str(p)] = "link" if p.is_symlink() else "missing"
            elif p.is_file():
                out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
            elif not p.is_dir():
                out[str(p)] = f"special {os.stat(p).st_mode:o}"
    return out


# ----------------------------------------------------------------------------- running
def run_semvol(args: Sequence[str], *, in_process: bool = False) -> tuple[int, str, str]:
    """``(exit code, stdout, stderr)`` of ``semvol ARGS``."""
    if in_process:
        from semvol_cli.testing import run_cli

        r = run_cli(*args)
        return r.exit_code, r.stdout, r.stderr
    env = {**os.environ, "COLUMNS": "200"}
    p = subprocess.run([sys.executable, "-m", "semvol_cli", *map(str, args)], capture_output=True, text=True,
                       timeout=300, env=env)
    return p.returncode, p.stdout, p.stderr


@contextmanager
def holding(out: Path) -> Iterator[None]:
    """Another process writing ``out`` (holding its lock) while the block runs."""
    ready = out.with_name(f"{out.name}.ready")
    proc = subprocess.Popen([sys.executable, "-c", _HOLDER, str(out), str(ready)])
    try:
        deadline = time.monotonic() + 60
        while not ready.exists():
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("the holding writer did not start")
            time.sleep(0.02)
        yield
    finally:
        ready.unlink(missing_ok=True)
        proc.wait(timeout=60)
        shutil.rmtree(out, ignore_errors=True)


def run_case(case: Case, *, in_process: bool = False) -> Outcome:
    """Run one case and check what it printed, wrote and left."""
    before = checksum(case.inputs)
    existed = case.output is not None and (case.output.exists() or case.output.is_symlink())
    if case.locked:
        with holding(case.output):
            code, out, err = run_semvol(case.args, in_process=in_process)
    else:
        code, out, err = run_semvol(case.args, in_process=in_process)
    errors = [ln for ln in err.splitlines() if ln.strip().startswith("error:")]
    text = out + err
    intact = checksum(case.inputs) == before
    if case.exit_code == 0:  # accepted: its warning and its output are checked instead
        one = case.check(err) if case.check else True
        no_output = case.check_output(case.output) if case.check_output else True
        line = " ".join(err.split())  # its warning (folded: a terminal may wrap it)
    else:  # the error line alone: no warning, progress bar or log line beside it
        one = len(errors) == 1 and len([ln for ln in err.splitlines() if ln.strip()]) == 1
        no_output = case.output is None or existed or not case.output.exists()
        line = errors[0].strip() if errors else (err.strip().splitlines() or [""])[-1]
    no_tb = "Traceback" not in text
    passed = code == case.exit_code and one and no_tb and no_output and intact
    return Outcome(name=case.name, exit_code=code, one_line=one, no_traceback=no_tb, no_output=no_output,
                   inputs_intact=intact, line=line, passed=passed)


# ----------------------------------------------------------------------------- fixtures
def build_fixtures(root: Path, *, in_process: bool = False) -> Fixtures:
    """A synthetic capture (3 cameras, 3 frames, 128x72, with a ``joints3d.csv``), its mattes and 16³ PVH store,
    and a result store whose joints hold inf."""
    from semvol_cli.io.joints_csv import write_joints_csv
    from semvol_cli.synth.example import write_example_capture
    from semvol_cli.testing import write_volume_store

    root.mkdir(parents=True, exist_ok=True)
    capture = write_example_capture(root / "capture", n_cameras=3, n_frames=3, size=(128, 72), seed=3)
    mattes, pvh = root / "mattes.zarr", root / "pvh.zarr"
    for args in (("mattes", capture, "-o", mattes),
                 ("build-pvh", capture, "--mattes", mattes, "--resolution", "16", "-o", pvh)):
        code, _, err = run_semvol([str(a) for a in args], in_process=in_process)
        if code != 0:
            raise RuntimeError(f"fixture {args[0]} failed: {err}")
    write_joints_csv(capture / "joints3d.csv", range(3), np.ones((3, 26, 3)))  # its ground truth (CONTRACT §1)
    joints = np.zeros((3, 26, 3))
    joints[0, 4] = np.inf
    joints[2, 9, 0] = -np.inf
    result = write_volume_store(root / "result.zarr", "result", np.zeros((3, 1, 4, 4, 4)), np.zeros((3, 3)),
                                range(3), joints=(joints, joints), capture=capture)
    return Fixtures(root=root, capture=capture, mattes=mattes, pvh=pvh, result=result)


def _with_camera(fx: Fixtures, name: str, change: Callable) -> Path:
    """A copy of the capture whose camera 2 is ``change(camera)``."""
    from semvol_cli.geometry.rig import Rig
    from semvol_cli.io.calibration import read_calibration, write_calibration

    dest = fx.root / name
    if dest.exists():
        return dest
    shutil.copytree(fx.capture, dest)
    rig = read_calibration(dest / "calibration.toml")
    cams = list(rig.cameras)
    cams[1] = change(cams[1])
    write_calibration(Rig(cameras=tuple(cams)), dest / "calibration.toml")
    return dest


def _camera(c, rotation, translation):
    from semvol_cli.geometry.camera import Camera

    return Camera(name=c.name, size=c.size, matrix=c.matrix, distortions=c.distortions, rotation=rotation,
                  translation=translation)


def _copy_store(src: Path, dest: Path, damage: Callable[[Path], None]) -> Path:
    if not dest.exists():
        shutil.copytree(src, dest)
        damage(dest)
    return dest


def _drop_chunk(store: Path) -> None:
    chunk_files(store / "matte")[0].unlink()


def _truncate_meta(store: Path) -> None:
    meta = store / "pvh" / "zarr.json"
    meta.write_bytes(meta.read_bytes()[:-30])


def _huge_frame(capture: Path) -> None:
    import zlib

    ihdr = (30000).to_bytes(4, "big") * 2 + bytes([8, 2, 0, 0, 0])
    crc = zlib.crc32(b"IHDR" + ihdr).to_bytes(4, "big")
    head = b"\x89PNG\r\n\x1a\n" + (13).to_bytes(4, "big") + b"IHDR" + ihdr + crc
    frame = sorted((capture / "images" / "cam_02").iterdir())[0]
    frame.write_bytes(head + b"\0" * 64)


def _flip_byte(store: Path) -> None:
    """One byte of a chunk file flipped, its size unchanged (bit rot, a bad copy): only ``semvol check`` sees it."""
    chunk = chunk_files(store / "pvh")[0]
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0x40
    chunk.write_bytes(bytes(data))


class _RunsCode:
    """A pickled object whose loading would run code: it writes the file it is given."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return (Path.write_text, (Path(self.path), "code ran"))


def _pickle_model(path: Path, payload: Path) -> Path:
    import torch

    if not path.exists():
        torch.save({"kind": "semvol-volumetric-model", "model": _RunsCode(payload)}, path)
    return path


def _stale_work(out: Path) -> Path:
    """A work folder beside ``out`` as a killed ``infer`` leaves it (its pid no longer runs)."""
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    left = out.with_name(f".{out.name}.work-{gone.pid}-k9")
    (left / "mattes.zarr").mkdir(parents=True, exist_ok=True)
    return left


def _stale_removed(out: Path) -> bool:
    return (out / "zarr.json").is_file() and not list(out.parent.glob(f".{out.name}.*"))


def _one_stale_warning(err: str) -> bool:
    return " ".join(err.split()).count("which no longer runs (an interrupted run)") == 1 and "error:" not in err


def _one_warning(err: str) -> bool:
    return " ".join(err.split()).count("are not finite") == 1 and "error:" not in err


def _no_inf(path: Path) -> bool:
    return path.is_file() and "inf" not in path.read_text().lower()


def cases(fx: Fixtures) -> list[Case]:
    """The fault cases of issue 20 over ``fx`` (copies are damaged, never the fixtures themselves)."""
    cap, out = fx.capture, fx.root / "out"
    out.mkdir(exist_ok=True)
    c2w = _with_camera(fx, "c2w", lambda c: _camera(c, c.rotation.T, -c.rotation.T @ c.translation))
    turned = _with_camera(fx, "turned", lambda c: _camera(c, np.diag([-1.0, 1.0, -1.0]) @ c.rotation,
                                                          np.diag([-1.0, 1.0, -1.0]) @ c.translation))
    other = _with_camera(fx, "other", lambda c: _camera(c, c.rotation, c.translation - c.rotation @ [0.02, 0, 0]))
    part = _copy_store(fx.mattes, fx.root / "part.zarr", _drop_chunk)
    trunc = _copy_store(fx.pvh, fx.root / "trunc.zarr", _truncate_meta)
    fifo = fx.root / "fifo"
    if not fifo.exists():
        shutil.copytree(cap, fifo)
        frame = sorted((fifo / "images" / "cam_02").iterdir())[1]
        frame.unlink()
        os.mkfifo(frame)  # reading it would block
    huge = fx.root / "huge"
    if not huge.exists():
        shutil.copytree(cap, huge)
        _huge_frame(huge)
    flipped = _copy_store(fx.pvh, fx.root / "flipped.zarr", _flip_byte)
    evil = _pickle_model(fx.root / "evil.pt", out / "code-ran.txt")
    shutil.rmtree(out / "m6.zarr", ignore_errors=True)
    _stale_work(out / "m6.zarr")
    res16 = ("--resolution", "16")
    found = [
        Case(name="extrinsics camera->world", args=("mattes", str(c2w), "-o", str(out / "m1.zarr")),
             inputs=(c2w,), output=out / "m1.zarr"),
        Case(name="camera turned 180 deg", args=("mattes", str(turned), "-o", str(out / "m2.zarr")),
             inputs=(turned,), output=out / "m2.zarr"),
        Case(name="missing chunk file", args=("build-pvh", str(cap), "--mattes", str(part), *res16, "-o",
                                              str(out / "p1.zarr")), inputs=(cap, part), output=out / "p1.zarr"),
        Case(name="truncated zarr.json", args=("export-mesh", str(trunc), "-o", str(out / "meshes")),
             inputs=(trunc,), output=out / "meshes"),
        Case(name="mattes of another capture", args=("build-pvh", str(other), "--mattes", str(fx.mattes), *res16,
                                                     "-o", str(out / "p2.zarr")),
             inputs=(other, fx.mattes), output=out / "p2.zarr"),
        Case(name="two writers of one output", args=("build-pvh", str(cap), "--mattes", str(fx.mattes), *res16,
                                                     "-o", str(out / "p3.zarr")),
             inputs=(cap, fx.mattes), output=out / "p3.zarr", locked=True),
        Case(name="--resolution 400", args=("build-pvh", str(cap), "--mattes", str(fx.mattes), "--resolution",
                                            "400", "-o", str(out / "p4.zarr")),
             inputs=(cap, fx.mattes), output=out / "p4.zarr"),
        Case(name="--clean-radius 100000", args=("mattes", str(cap), "--clean-radius", "100000", "-o",
                                                 str(out / "m3.zarr")), inputs=(cap,), output=out / "m3.zarr"),
        Case(name="--belief-scale 1000", args=("label", str(cap), "--beliefs", "--belief-scale", "1000", "-o",
                                               str(out / "l1.zarr")), inputs=(cap,), output=out / "l1.zarr"),
        Case(name="a frame that is a FIFO", args=("mattes", str(fifo), "-o", str(out / "m5.zarr")),
             inputs=(fifo,), output=out / "m5.zarr"),
        Case(name="frame declaring 30000x30000 px", args=("mattes", str(huge), "-o", str(out / "m4.zarr")),
             inputs=(huge,), output=out / "m4.zarr"),
        Case(name="--overwrite onto the capture's truth", args=("export-joints", str(fx.result), "-o",
                                                               str(cap / "joints3d.csv"), "--overwrite"),
             inputs=(cap, fx.result)),
        Case(name="--overwrite onto the input store", args=("build-pvh", str(cap), "--mattes", str(fx.mattes),
                                                            *res16, "-o", str(fx.mattes), "--overwrite"),
             inputs=(cap, fx.mattes)),
        Case(name="a flipped byte in a chunk (check)", args=("check", str(fx.pvh), str(flipped)),
             inputs=(fx.pvh, flipped)),
        Case(name="--max-memory below the estimate", args=("build-pvh", str(cap), "--mattes", str(fx.mattes),
                                                           "--resolution", "64", "--max-memory", "0.001", "-o",
                                                           str(out / "p5.zarr")),
             inputs=(cap, fx.mattes), output=out / "p5.zarr"),
        Case(name="--max-memory 0", args=("mattes", str(cap), "--max-memory", "0", "-o", str(out / "m7.zarr")),
             inputs=(cap,), output=out / "m7.zarr"),
        Case(name="--init-from a missing model", args=("train", str(cap), "--init-from", str(fx.root / "none.pt"),
                                                       "-o", str(out / "run1")),
             inputs=(cap,), output=out / "run1"),
        Case(name="--init-from a pickle that runs code", args=("train", str(cap), "--init-from", str(evil), "-o",
                                                               str(out / "run2")),
             inputs=(cap, evil), output=out / "code-ran.txt"),
        Case(name="non-finite joints (warned, empty)", args=("export-joints", str(fx.result), "-o",
                                                             str(out / "j.csv"), "--overwrite"),
             inputs=(fx.result,), output=out / "j.csv", exit_code=0, check=_one_warning, check_output=_no_inf),
        Case(name="work folder of a killed run (removed)", args=("mattes", str(cap), "-o", str(out / "m6.zarr")),
             inputs=(cap,), output=out / "m6.zarr", exit_code=0, check=_one_stale_warning,
             check_output=_stale_removed),
    ]
    if Path("/dev/full").exists():
        found.insert(-2, Case(name="--overwrite onto /dev/full", args=("mattes", str(cap), "-o", "/dev/full",
                                                                       "--overwrite"),
                              inputs=(cap, Path("/dev/full"))))
    return found


# ----------------------------------------------------------------------------- killed runs
def kill_trials(fx: Fixtures, trials: int, *, seed: int = 0) -> dict[str, int]:
    """Run ``build-pvh`` and kill it (SIGKILL) at random points of its run, ``trials`` times; after each,
    the output must not exist, or be refused by ``open_store``, or be whole (equal to a finished run's).
    Each run takes over the lock and partial store the killed one before it left; a last, unkilled run must
    finish and leave nothing hidden beside its output."""
    from semvol_cli.errors import StoreError, StoreNotFoundError
    from semvol_cli.io.stores import open_store

    out = fx.root / "killed" / "pvh.zarr"
    out.parent.mkdir(exist_ok=True)
    args = [sys.executable, "-m", "semvol_cli", "build-pvh", str(fx.capture), "--mattes", str(fx.mattes),
            "--resolution", "16", "-o", str(out), "--overwrite"]
    t0 = time.monotonic()
    subprocess.run(args, capture_output=True, check=True, timeout=300)
    span = time.monotonic() - t0
    want = np.asarray(open_store(out, stage="pvh")["pvh"][:])
    rng = np.random.default_rng(seed)
    tally = {"trials": trials, "absent or refused": 0, "whole": 0, "complete but damaged": 0}
    for _ in range(trials):
        shutil.rmtree(out, ignore_errors=True)
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(float(rng.uniform(0.3, 1.0)) * span)
        proc.kill()
        proc.wait()
        try:
            g = open_store(out, stage="pvh", arrays=("pvh",))
        except (StoreError, StoreNotFoundError):
            tally["absent or refused"] += 1
            continue
        whole = np.array_equal(np.asarray(g["pvh"][:]), want)
        tally["whole" if whole else "complete but damaged"] += 1
    last = subprocess.run(args, capture_output=True, timeout=300)
    tally["next run finished"] = int(last.returncode == 0 and np.array_equal(
        np.asarray(open_store(out, stage="pvh")["pvh"][:]), want))
    tally["left beside the output"] = len(list(out.parent.glob(f".{out.name}.*")))
    return tally


# ----------------------------------------------------------------------------- stopped and racing runs
#: ``semvol`` with a probe that records (CLOCK_MONOTONIC, the same in every process) when it tries the lock
_PROBED = """
import sys, time
from semvol_cli.io import atomic
take, probe = atomic._take, sys.argv[1]
def probed(lock):
    with open(probe, "w") as fh:
        fh.write(repr(time.monotonic()))
    return take(lock)
atomic._take = probed
sys.argv = ["semvol", *sys.argv[2:]]
from semvol_cli.cli import main
main()
"""


def example_mattes(root: Path, frames: int = 12) -> Path:
    """A mattes store of the bundled example's first ``frames`` frames (what the stopped and racing runs read)."""
    out = root / "example_mattes.zarr"
    if not out.exists():
        code, _, err = run_semvol(["mattes", str(EXAMPLE), "--frames", f"0:{frames}", "-o", str(out)])
        if code != 0:
            raise RuntimeError(f"example mattes failed: {err}")
    return out


def _pvh_args(mattes: Path, out: Path) -> list[str]:
    return ["build-pvh", str(EXAMPLE), "--mattes", str(mattes), "--resolution", "128", "-o", str(out)]


def stop_trials(root: Path, trials: int, *, seed: int = 1) -> dict[str, object]:
    """Stop ``build-pvh`` (12 frames at 128³ of the example) by SIGTERM or SIGINT (alternately) at random points
    after it began its store; each must end within a second with code 128 + N, one ``error:`` line, no store
    that opens and no lock left."""
    import signal

    from semvol_cli.errors import StoreError, StoreNotFoundError
    from semvol_cli.io.stores import open_store

    mattes = example_mattes(root)
    out = root / "stopped" / "pvh.zarr"
    out.parent.mkdir(exist_ok=True)
    rng = np.random.default_rng(seed)
    took, good = [], 0
    for k in range(trials):
        signum = (signal.SIGTERM, signal.SIGINT)[k % 2]
        proc = subprocess.Popen([sys.executable, "-m", "semvol_cli", *_pvh_args(mattes, out)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        partial = out.with_name(f".{out.name}.partial")
        while not partial.exists() and proc.poll() is None:
            time.sleep(0.005)
        time.sleep(float(rng.uniform(0.0, 2.0)))
        sent = time.monotonic()
        proc.send_signal(signum)
        err = proc.communicate(timeout=120)[1]
        took.append(time.monotonic() - sent)
        lines = [ln for ln in err.splitlines() if ln.strip().startswith("error:")]
        try:
            open_store(out, stage="pvh")
            opens = True
        except (StoreError, StoreNotFoundError):
            opens = False
        good += int(proc.returncode == 128 + signum and len(lines) == 1 and "interrupted by" in lines[0]
                    and "Traceback" not in err and not opens and not out.with_name(f".{out.name}.lock").exists())
    return {"trials": trials, "clean stops": good, "max s": round(max(took), 2), "median s":
            round(float(np.median(took)), 2)}


def race_trials(root: Path, n: int) -> dict[str, object]:
    """``n`` ``build-pvh`` processes started at once on one output: how many wrote it, how many failed with
    "is being written by", and the losers' seconds from trying the lock to their exit."""
    mattes = example_mattes(root)
    out = root / f"race{n}" / "pvh.zarr"
    shutil.rmtree(out.parent, ignore_errors=True)
    out.parent.mkdir()
    probes = [out.parent / f"tried-{i}" for i in range(n)]
    procs = [subprocess.Popen([sys.executable, "-c", _PROBED, str(p), *_pvh_args(mattes, out)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) for p in probes]
    ended: dict[int, float] = {}
    while len(ended) < n:
        for i, p in enumerate(procs):
            if i not in ended and p.poll() is not None:
                ended[i] = time.monotonic()
        time.sleep(0.005)
    errs = [p.communicate()[1] for p in procs]
    lost = [i for i, p in enumerate(procs) if p.returncode != 0]
    locked = [i for i in lost if "is being written by" in errs[i] and probes[i].is_file()]
    waits = [ended[i] - float(probes[i].read_text()) for i in locked]
    return {"runs": n, "wrote it": sum(p.returncode == 0 for p in procs), "refused as being written": len(locked),
            "slowest refusal s": round(max(waits), 3) if waits else None}


# ----------------------------------------------------------------------------- report
def table(outcomes: Sequence[Outcome]) -> str:
    """The outcomes as a text table, with the pass rate."""
    def yes(v: bool) -> str:
        return "yes" if v else "NO"

    rows = [("case", "exit", "one line", "no traceback", "no output", "inputs intact", "pass")]
    rows += [(o.name, str(o.exit_code), yes(o.one_line), yes(o.no_traceback), yes(o.no_output),
              yes(o.inputs_intact), yes(o.passed)) for o in outcomes]
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    passed = sum(o.passed for o in outcomes)
    lines.append(f"pass rate: {passed}/{len(outcomes)} ({100 * passed / max(1, len(outcomes)):.0f} %)")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=20, help="kill -9 trials (0: none)")
    ap.add_argument("--in-process", action="store_true", help="run the CLI in this process (faster, less real)")
    ap.add_argument("--keep", type=Path, help="build the fixtures here and keep them")
    ap.add_argument("--lines", action="store_true", help="print each case's error line")
    ap.add_argument("--stops", type=int, default=6, help="SIGTERM/SIGINT trials (0: none)")
    ap.add_argument("--races", action="store_true", help="2, then 4, build-pvh processes at once on one output")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="semvol-faults-") as tmp:
        fx = build_fixtures(a.keep or Path(tmp), in_process=a.in_process)
        outcomes = [run_case(c, in_process=a.in_process) for c in cases(fx)]
        print(table(outcomes))
        if a.lines:
            for o in outcomes:
                print(f"{o.name}: {o.line}")
        if a.kills:
            tally = kill_trials(fx, a.kills)
            print("kill -9 at random points of build-pvh: " + ", ".join(f"{k} {v}" for k, v in tally.items()))
        ok = all(o.passed for o in outcomes) and (not a.kills or (tally["complete but damaged"] == 0
                                                                 and tally["next run finished"] == 1
                                                                 and tally["left beside the output"] == 0))
        if a.stops:
            stops = stop_trials(fx.root, a.stops)
            print("SIGTERM/SIGINT at random points of build-pvh: " + ", ".join(f"{k} {v}" for k, v in stops.items()))
            ok = ok and stops["clean stops"] == a.stops and stops["max s"] < 1.0
        for n in (2, 4) if a.races else ():
            race = race_trials(fx.root, n)
            print(f"{n} build-pvh at once on one output: " + ", ".join(f"{k} {v}" for k, v in race.items()))
            ok = ok and race["wrote it"] == 1 and race["refused as being written"] == n - 1 and (
                race["slowest refusal s"] or 0) < 1.0
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
