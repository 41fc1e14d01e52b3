"""``semvol batch``: the infer pipeline over every take of a session, one Dask task per take.

Pure orchestration: the takes come from :func:`~semvol_cli.io.session.discover_takes`, each is run
by :func:`run_take` (what ``semvol label --keypoints`` and ``semvol infer --cams N --labels`` do for
it, on one thread) on a Dask ``distributed`` cluster, and the outcome of every take goes into a
summary table. The output folder mirrors the session::

    OUT/
      <take>/result.zarr     the take's result store (``semvol infer``)
      <take>/labels.zarr     its imported 2D detections, where it has a ``pose/`` folder
      <take>/take.json       what was run (options, frames, seconds): the take is finished
      summary.csv, summary.md

A take is finished when its ``take.json`` says so for the same options and its result store opens
(complete, every chunk file there: :func:`~semvol_cli.io.stores.open_store`); a second batch
skips it, and starts no cluster when nothing is left. A failed take does not stop the others:
its error (one line) is in the summary, and the next batch runs it again. A worker that dies
(killed, out of memory) costs its task, which the scheduler runs again on another worker; the
stores are written atomically, so the rerun starts clean.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import dask
from distributed import Client, LocalCluster, as_completed

from semvol_cli import __version__
from semvol_cli.errors import ConfigError, SemvolError, word_options
from semvol_cli.geometry.fusion import FusionConfig
from semvol_cli.io.atomic import write_text
from semvol_cli.io.capture import load_capture
from semvol_cli.io.session import Take, discover_takes
from semvol_cli.io.stores import open_store
from semvol_cli.pipeline.infer_request import InferRequest, run_infer
from semvol_cli.pipeline.jobs import single_thread
from semvol_cli.pipeline.label import write_label_store
from semvol_cli.pipeline.labellers import make_labeller
from semvol_cli.pipeline.mattes import AUTO_SIDE, parse_matte_side
from semvol_cli.pipeline.selection import parse_frames
from semvol_cli.progress import no_progress

__all__ = ["BatchConfig", "BatchSummary", "DONE", "CACHED", "FAILED", "NOT_RUN", "TakeResult", "batch_client",
           "finished_take", "run_batch", "run_take", "summary_csv", "summary_markdown"]

log = logging.getLogger(__name__)

#: a take's status in the summary: run now, finished by an earlier batch, failed, not runnable
DONE, CACHED, FAILED, NOT_RUN = "done", "cached", "failed", "not run"
#: Dask settings of the local cluster's workers: glibc's own threshold for giving freed memory back
#: (distributed sets 64 kB, which made the stages' numpy and OpenCV work 2-5 times slower in CPU time,
#: as each frame's arrays are mapped and zeroed again; docs/batch.md)
WORKER_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": 128 * 1024 * 1024}
#: the file that marks a finished take
RECORD = "take.json"
RESULT = "result.zarr"
LABELS = "labels.zarr"


@dataclass(frozen=True, kw_only=True)
class BatchConfig:
    """What every take is run with (``semvol infer``'s options of the same names).

    Parameters
    ----------
    cams : int
        Neighbouring views from the first camera.
    model : Path, optional
        A ``semvol train`` run folder or model file (default: the packaged model).
    device : str
    frames : str, optional
        ``START:STOP[:STEP]`` of every take (default: all).
    keypoints : bool
        Import a take's own 2D detections (``pose/`` or ``keypoints/``) and fuse with them (and,
        for a model whose channels are made from keypoints, make them from these).
    calibration : Path, optional
        One calibration file for every take (default: the take's own, else the session's).
    fuse : bool
        Fuse the network's joints with the 2D detections (``--fuse``).
    matte_side : int or "auto"
        Compute the mattes with the long side of the images reduced to this many pixels (0: full
        resolution; "auto": from each take's calibration; ``semvol infer --matte-side``).
    """

    cams: int = 2
    model: Path | None = None
    device: str = "cpu"
    frames: str | None = None
    keypoints: bool = True
    calibration: Path | None = None
    fuse: bool = True
    matte_side: int | str = AUTO_SIDE

    def __post_init__(self) -> None:
        object.__setattr__(self, "matte_side", parse_matte_side(self.matte_side))
        if self.cams < 2:
            raise ConfigError(f"--cams {self.cams}: the network needs 2 or more views")

    def to_dict(self) -> dict[str, Any]:
        return {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(self).items()}


@dataclass(frozen=True, kw_only=True)
class TakeResult:
    """The outcome of one take (a row of the summary)."""

    take: str
    status: str
    frames: int = 0
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    error: str = ""
    output: str = ""

    @property
    def frames_per_s(self) -> float | None:
        return self.frames / self.seconds if self.frames and self.seconds > 0 else None


@dataclass(frozen=True, kw_only=True)
class BatchSummary:
    """Every take's :class:`TakeResult` in session order, the batch's wall time and the summary files."""

    results: tuple[TakeResult, ...]
    wall_s: float
    csv: Path
    markdown: Path
    counts: dict[str, int] = field(default_factory=dict)


def _one_line(exc: BaseException) -> str:
    """A take's error for the summary: a SemvolError's first line, its parameters worded as the CLI's options
    (``level=1.5`` -> ``--level 1.5``, as ``semvol`` prints it), else the exception's type and first line."""
    text = str(exc).strip().splitlines()
    msg = text[0] if text else ""
    return word_options(msg) if isinstance(exc, SemvolError) else f"{type(exc).__name__}: {msg}".rstrip(": ")


def finished_take(take: Take, out: Path, config: BatchConfig) -> TakeResult | None:
    """The take's :data:`CACHED` result when an earlier batch finished it with ``config`` (module notes), else None."""
    folder = Path(out) / take.name
    try:
        record = json.loads((folder / RECORD).read_text(encoding="utf-8"))
        if record.get("status") != DONE or record.get("config") != config.to_dict():
            return None
        open_store(folder / RESULT, stage="result")
        if record.get("labels"):
            open_store(folder / LABELS, stage="labels")
    except (OSError, ValueError, SemvolError):
        return None
    return TakeResult(take=take.name, status=CACHED, frames=int(record["frames"]), seconds=float(record["seconds"]),
                      cpu_seconds=float(record.get("cpu_seconds", 0.0)), output=str(folder / RESULT))


def _import_labels(take: Take, out: Path, config: BatchConfig, calibration: Path | None) -> Path:
    """``semvol label TAKE --keypoints TAKE/pose -o OUT/labels.zarr`` for the frames of ``config``."""
    sel = None if config.frames is None else (lambda n: parse_frames(config.frames, n))
    with load_capture(take.path, calibration=calibration, frames=sel) as cap:
        write_label_store(cap, None, out, backend=make_labeller("keypoints", capture_root=take.path), overwrite=True)
    return out


def run_take(take: Take, out: Path, config: BatchConfig) -> TakeResult:
    """Run one take into ``out / take.name`` (module notes) on one torch and OpenCV thread.

    Never raises for a failure of the take itself: it is the :data:`FAILED` result, its error in one line.
    """
    folder = Path(out) / take.name
    start, cpu = time.perf_counter(), time.process_time()
    if take.problem:
        return TakeResult(take=take.name, status=NOT_RUN, error=take.problem)
    try:
        with single_thread():
            folder.mkdir(parents=True, exist_ok=True)
            (folder / RECORD).unlink(missing_ok=True)
            calibration = config.calibration or take.calibration
            labels = None
            if config.keypoints and take.keypoints is not None:
                labels = _import_labels(take, folder / LABELS, config, calibration)
            request = InferRequest(input=take.path, output=folder / RESULT, model=config.model, device=config.device,
                                   calibration=calibration, cams=config.cams, start_view=None, views=None,
                                   frames=config.frames, fusion=FusionConfig() if config.fuse else None, tta=1,
                                   labels=labels, overwrite=True, matte_side=config.matte_side)
            result = run_infer(request, progress=no_progress)
    except Exception as exc:  # noqa: BLE001 - any failure of one take is that take's, never the batch's
        log.warning("take %s failed: %s", take.name, _one_line(exc))
        return TakeResult(take=take.name, status=FAILED, seconds=time.perf_counter() - start,
                          cpu_seconds=time.process_time() - cpu, error=_one_line(exc))
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    write_text(folder / RECORD, json.dumps({"take": take.name, "status": DONE, "frames": result.frames,
                                            "seconds": seconds, "cpu_seconds": cpu, "config": config.to_dict(),
                                            "labels": labels is not None, "capture": str(take.path),
                                            "software": f"semvol {__version__}"}, indent=1))
    return TakeResult(take=take.name, status=DONE, frames=result.frames, seconds=seconds, cpu_seconds=cpu,
                      output=str(folder / RESULT))


@contextmanager
def batch_client(*, workers: int = 2, scheduler: str | None = None) -> Iterator[Client]:
    """A Dask client: of the cluster at ``scheduler`` (``tcp://HOST:8786``), else of a ``LocalCluster``
    of ``workers`` worker processes with one thread each (closed when the block ends)."""
    if scheduler is not None:
        with Client(scheduler) as client:
            yield client
        return
    if workers < 1:
        raise ConfigError(f"--workers {workers}: give 1 or more")
    with dask.config.set(WORKER_CONFIG), \
            LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        yield client


def _run_on(client: Client, todo: Sequence[Take], out: Path, config: BatchConfig,
            advance: Callable[[int], None]) -> dict[str, TakeResult]:
    """Each take of ``todo`` as one task on ``client``; their results as they finish."""
    token = uuid.uuid4().hex[:8]
    futures = {client.submit(run_take, take, out, config, key=f"semvol-take-{token}-{take.name}", pure=False): take
               for take in todo}
    results = {}
    for future in as_completed(futures):
        take = futures[future]
        try:
            results[take.name] = future.result()
        except Exception as exc:  # noqa: BLE001 - the task itself was lost (its workers kept dying)
            results[take.name] = TakeResult(take=take.name, status=FAILED, error=_one_line(exc))
        advance(1)
    return results


def run_batch(session: Path, out: Path, *, config: BatchConfig, client: Client | None = None, workers: int = 2,
              scheduler: str | None = None, advance: Callable[[int], None] | None = None) -> BatchSummary:
    """Run every take of ``session`` not finished yet into ``out`` and write the summary (module notes).

    Parameters
    ----------
    session : Path
        A session folder (:func:`~semvol_cli.io.session.discover_takes`).
    out : Path
        The output folder (made if missing; finished takes in it are kept).
    config : BatchConfig
    client : distributed.Client, optional
        Run on this client; otherwise one of :func:`batch_client` (``workers``, ``scheduler``),
        started only when some take is left to run.
    advance : callable, optional
        Called with 1 as each take is settled (finished before, run, failed).
    """
    start = time.perf_counter()
    out = Path(out)
    takes = discover_takes(session)
    step = advance or (lambda n: None)
    results: dict[str, TakeResult] = {}
    todo = []
    for take in takes:
        settled = (TakeResult(take=take.name, status=NOT_RUN, error=take.problem) if take.problem
                   else finished_take(take, out, config))
        if settled is None:
            todo.append(take)
        else:
            results[take.name] = settled
            step(1)
    log.info("%s: %d take(s), %d to run, %d finished before", session, len(takes), len(todo),
             sum(r.status == CACHED for r in results.values()))
    if todo:
        out.mkdir(parents=True, exist_ok=True)
        with nullcontext(client) if client is not None else batch_client(workers=workers, scheduler=scheduler) as c:
            results.update(_run_on(c, todo, out, config, step))
    ordered = tuple(results[t.name] for t in takes)
    wall = time.perf_counter() - start
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "summary.csv", summary_csv(ordered))
    write_text(out / "summary.md", summary_markdown(ordered, wall_s=wall, session=Path(session)))
    counts = {s: sum(r.status == s for r in ordered) for s in (DONE, CACHED, FAILED, NOT_RUN)}
    return BatchSummary(results=ordered, wall_s=wall, csv=out / "summary.csv", markdown=out / "summary.md",
                        counts=counts)


#: the summary's columns
COLUMNS = ("take", "status", "frames", "seconds", "cpu_seconds", "frames_per_s", "output", "error")


def _row(r: TakeResult) -> list[str]:
    fps = r.frames_per_s
    return [r.take, r.status, str(r.frames), f"{r.seconds:.1f}", f"{r.cpu_seconds:.1f}",
            "" if fps is None else f"{fps:.2f}", r.output, r.error]


def summary_csv(results: Sequence[TakeResult]) -> str:
    """The summary as CSV (:data:`COLUMNS`, one row per take)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    writer.writerows(_row(r) for r in results)
    return buf.getvalue()


def summary_markdown(results: Sequence[TakeResult], *, wall_s: float, session: Path) -> str:
    """The summary as a Markdown table, with the counts and the times of the batch."""
    numeric = ("frames", "seconds", "cpu_seconds", "frames_per_s")
    lines = [f"# semvol batch: {session}", "", "| " + " | ".join(COLUMNS) + " |",
             "|" + "|".join("---:" if c in numeric else "---" for c in COLUMNS) + "|"]
    for r in results:
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in _row(r)) + " |")
    counts = ", ".join(f"{sum(r.status == s for r in results)} {s}" for s in (DONE, CACHED, FAILED, NOT_RUN))
    ran = sum(r.seconds for r in results if r.status in (DONE, FAILED))
    lines += ["", f"{len(results)} take(s): {counts}. Wall {wall_s:.1f} s; the takes run now took {ran:.1f} s "
              "together (one after the other they would take about that long)."]
    return "\n".join(lines) + "\n"
