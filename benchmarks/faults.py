"""Fault suite of issue 20: broken captures, damaged stores, concurrent and killed runs, unbounded options.

Every case runs the CLI (a fresh ``python -m semvol_cli`` process; ``--in-process`` uses
``semvol_cli.testing.run_cli``) on a small synthetic capture (3 cameras, 3 frames, 128x72) and checks
what the user sees and keeps: exit code 1, one ``error:`` line and nothing else on stderr, no traceback, no
finished-looking output, and every input unchanged (sha256 of its files before and after). The one case
that is not refused (non-finite joints) must exit 0 with one warning and an output without ``inf``.
Then writers killed at random points (kill -9) must never leave a store that opens as complete
unless it is whole, and the next run must take over their lock and finish.

Prints a table (case, exit, one line, no traceback, inputs intact, pass) and the pass rate.

Run: ``python benchmarks/faults.py [--kills 20] [--in-process] [--keep DIR]``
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
    next(f for f in sorted((store / "matte" / "c").rglob("*")) if f.is_file()).unlink()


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
        Case(name="non-finite joints (warned, empty)", args=("export-joints", str(fx.result), "-o",
                                                             str(out / "j.csv"), "--overwrite"),
             inputs=(fx.result,), output=out / "j.csv", exit_code=0, check=_one_warning, check_output=_no_inf),
    ]
    if Path("/dev/full").exists():
        found.insert(-1, Case(name="--overwrite onto /dev/full", args=("mattes", str(cap), "-o", "/dev/full",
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
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
