"""Benchmark of ``build_pair_store`` (training/pairs.py): one capture's pair store, with the time split by step.

It builds the pair store of one ``semvol synth`` capture (the semantic ``parts`` store of the
none/dual/parts comparison by default: 2-camera inputs from 2 start views, 32^3, cpm labels) and
prints the wall-clock time of each step, measured by wrapping the stage functions:

* ``mattes``: ``write_mattes_store`` (decode + soft mattes + store);
* ``labels``: ``write_label_store``, split into ``decode`` (the frames), ``cpm network`` (the
  passes), ``cpm rest`` (crop, peaks, belief maps on the frame grid), ``labels`` (Eq. 1 from the
  maps, ``_label_one``) and ``store`` (matte reads and label writes: the remainder);
* ``pvh``: every ``build_pvh_store``, split into ``semantic build`` (``SemanticPVHBuilder.build``:
  occupancy + planes + part channels) and the remainder (locate, store reads and writes);
* ``copy``: quantising the PVHs into the pair store;
* ``remove``: ``shutil.rmtree`` of the intermediate stores (one folder per chunk: the disk's speed).

``--cpm-threads`` sets the labeller's torch threads (``torch``: whatever torch has, the behaviour
before the labeller got its own default of 1); ``--work`` puts the intermediate stores in another
folder (e.g. ``/dev/shm``) to separate the file-system costs. The load average is printed: on a
shared machine the figures move with it.

Run: ``python benchmarks/bench_pairs.py CAPTURE [--semantic parts] [--cpm-threads 1|torch] [--work DIR]``
"""

from __future__ import annotations

import argparse
import functools
import os
import shutil
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


class Timer:
    """Wall-clock seconds per key, accumulated by wrapping functions in place."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._undo: list[tuple[object, str, object]] = []

    def wrap(self, owner: object, name: str, key: str) -> None:
        func = getattr(owner, name)

        @functools.wraps(func)
        def timed(*args, **kwargs):
            t = time.perf_counter()
            try:
                return func(*args, **kwargs)
            finally:
                self.seconds[key] += time.perf_counter() - t
                self.calls[key] += 1

        self._undo.append((owner, name, func))
        setattr(owner, name, timed)

    def wrap_iterator(self, owner: object, name: str, key: str) -> None:
        func = getattr(owner, name)

        @functools.wraps(func)
        def timed(*args, **kwargs):
            it = iter(func(*args, **kwargs))
            while True:
                t = time.perf_counter()
                try:
                    item = next(it)
                except StopIteration:
                    return
                finally:
                    self.seconds[key] += time.perf_counter() - t
                yield item

        self._undo.append((owner, name, func))
        setattr(owner, name, timed)

    def restore(self) -> None:
        for owner, name, func in reversed(self._undo):
            setattr(owner, name, func)
        self._undo.clear()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("capture", type=Path, help="a `semvol synth` capture folder (with joints3d.csv)")
    ap.add_argument("--semantic", default="parts", choices=["none", "dual", "parts"])
    ap.add_argument("--detector", default="cpm")
    ap.add_argument("--cams", type=int, nargs="+", default=[2])
    ap.add_argument("--starts", type=int, default=2)
    ap.add_argument("--resolution", type=int, default=32)
    ap.add_argument("--cpm-threads", default="1", help="torch threads of the cpm labeller, or 'torch'")
    ap.add_argument("--work", type=Path, default=None, help="folder for the intermediate stores")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import torch

    from semvol_cli.detectors import cpm
    from semvol_cli.pipeline import label
    from semvol_cli.training import pairs
    from semvol_cli.volume import semantic

    cfg = pairs.PairsConfig(cams=tuple(args.cams), starts=args.starts, resolution=args.resolution,
                            semantic=args.semantic, detector=args.detector)
    threads = None if args.cpm_threads == "torch" else int(args.cpm_threads)
    make = pairs.make_labeller  # the stages are wrapped where build_pair_store looks them up

    def make_labeller(name, **kw):
        backend = make(name, **kw)
        if isinstance(backend, cpm.CPMDetector):
            backend.threads = threads
        return backend

    timer = Timer()
    pairs.make_labeller = make_labeller
    for owner, name, key in ((pairs, "write_mattes_store", "mattes"), (pairs, "write_label_store", "labels"),
                             (cpm.CPMDetector, "detect", "cpm detect"), (cpm.CPMPredictor, "maps", "cpm network"),
                             (label, "_label_one", "labels (Eq. 1)"), (pairs, "build_pvh_store", "pvh"),
                             (semantic.SemanticPVHBuilder, "build", "semantic build"),
                             (pairs, "_copy_quantized", "copy"), (shutil, "rmtree", "remove")):
        timer.wrap(owner, name, key)
    timer.wrap_iterator(label, "_frames_lockstep", "decode")
    print(f"load average {os.getloadavg()[0]:.2f}; torch threads {torch.get_num_threads()}, cpm labeller "
          f"threads {args.cpm_threads}; {cfg.to_dict()}")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            source = pairs.PairSource(capture=args.capture, name=args.capture.name)
            out = Path(tmp) / f"{source.name}.zarr"
            work = args.work / f".bench_pairs_{os.getpid()}" if args.work else None
            t = time.perf_counter()
            pairs.build_pair_store(source, out, config=cfg, work=work)
            total = time.perf_counter() - t
            s = defaultdict(float, timer.seconds)  # before the temporary folder goes
            calls = dict(timer.calls)
    finally:
        timer.restore()
        pairs.make_labeller = make
    rows = [("mattes", s["mattes"]),
            ("labels", s["labels"]),
            ("  decode", s["decode"]),
            ("  cpm network", s["cpm network"]),
            ("  cpm rest (crop, peaks, maps)", s["cpm detect"] - s["cpm network"]),
            ("  labels (Eq. 1)", s["labels (Eq. 1)"]),
            ("  store (mattes, writes)", s["labels"] - s["decode"] - s["cpm detect"] - s["labels (Eq. 1)"]),
            (f"pvh ({calls.get('pvh', 0)} stores)", s["pvh"]),
            ("  semantic build", s["semantic build"]),
            ("  locate, store reads, writes", s["pvh"] - s["semantic build"]),
            ("copy", s["copy"]),
            ("remove intermediates", s["remove"]),
            ("other", total - s["mattes"] - s["labels"] - s["pvh"] - s["copy"] - s["remove"])]
    for name, sec in rows:
        print(f"  {name:34s} {sec:7.2f} s")
    print(f"  {'total':34s} {total:7.2f} s   (load average now {os.getloadavg()[0]:.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
