"""Data-parallel training under ``torchrun``: the process group, the rank's share of an epoch, rank-0 work.

``semvol train`` started by ``torchrun`` (``WORLD_SIZE > 1``, with ``RANK``, ``LOCAL_RANK``,
``MASTER_ADDR`` and ``MASTER_PORT`` in the environment) runs one process per device:

* :func:`setup` joins the process group from the environment -- NCCL on CUDA (device
  ``cuda:LOCAL_RANK``), gloo on the CPU -- plus a gloo *control* group with a long timeout for
  the host-side waits (rank 0 building pairs, validating, saving) and small object broadcasts;
  ranks other than 0 log warnings only;
* :func:`global_batches` and :meth:`DistContext.share`: every rank draws the same permutation and
  rotation angles from the epoch's seeded generator, cuts it into *global* batches of
  ``world_size x batch`` samples (the last ``len % world_size`` samples of the permutation are
  left out, so that every rank gets as many samples, in as many steps) and takes its strided
  share ``global_batch[rank::world_size]``;
* :func:`wrap_for_phase`: the networks trained in a phase in ``DistributedDataParallel`` (the
  gradients of every backward pass are averaged over the ranks before the optimiser steps);
* :func:`prepare_model`: on CUDA the BatchNorm layers become :class:`~torch.nn.SyncBatchNorm`
  (statistics over the global batch); gloo has none, so on the CPU each rank normalises over its
  own share and the running statistics are rank 0's (DDP broadcasts them at every forward);
* :func:`main_first`: rank 0 runs a block (checks, pair stores) while the others wait, and a
  failure on rank 0 is raised on every rank.

In a single process (no ``torchrun``, or ``WORLD_SIZE=1``) :func:`setup` returns a context of one
rank and nothing here communicates.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import timedelta
from typing import Any

import torch
import torch.distributed as dist
from torch import nn

from semvol_cli.errors import ConfigError, ParameterError, SemvolError

__all__ = ["DistContext", "PhaseNets", "global_batches", "main_first", "prepare_model", "resolve_device", "setup",
           "shutdown", "wrap_for_phase"]

log = logging.getLogger(__name__)

#: how long ranks wait for rank 0 at a host-side wait (pair stores of a large dataset take hours)
WAIT_TIMEOUT = timedelta(hours=24)
ENV_VARS = ("RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


def resolve_device(name: str) -> torch.device:
    """``auto`` -> CUDA when available, else CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name not in ("cpu", "cuda") and not name.startswith("cuda:"):
        raise ConfigError(f"--device {name!r}: choose auto, cpu or cuda (or cuda:N)")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError("--device cuda: no CUDA device is available here; use --device cpu or auto")
    return torch.device(name)


@dataclass(frozen=True, kw_only=True)
class DistContext:
    """Where this process stands in a data-parallel run.

    Attributes
    ----------
    rank, world_size, local_rank : int
        ``0, 1, 0`` in a single process.
    device : torch.device
        ``cuda:LOCAL_RANK`` for a CUDA run under ``torchrun``.
    backend : str or None
        ``nccl`` or ``gloo``; None in a single process.
    sync_batchnorm : bool
        BatchNorm statistics over the global batch (:class:`torch.nn.SyncBatchNorm`, CUDA only).
    """

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    backend: str | None = None
    sync_batchnorm: bool = False
    control: Any = field(default=None, repr=False, compare=False)

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def share(self, items: Sequence) -> list:
        """This rank's strided share ``items[rank::world_size]`` of a global batch."""
        return list(items[self.rank::self.world_size])

    def barrier(self) -> None:
        if self.distributed:
            dist.barrier(group=self.control)

    def broadcast(self, obj: Any = None) -> Any:
        """Rank 0's ``obj`` on every rank (a picklable object; the others pass anything)."""
        if not self.distributed:
            return obj
        box = [obj if self.is_main else None]
        dist.broadcast_object_list(box, src=0, group=self.control)
        return box[0]

    def mean(self, values: dict[str, float]) -> dict[str, float]:
        """Average of ``values`` over the ranks (every rank passes the same keys)."""
        if not self.distributed or not values:
            return dict(values)
        keys = list(values)
        t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64)
        dist.all_reduce(t, group=self.control)
        return {k: float(v) / self.world_size for k, v in zip(keys, t.tolist(), strict=True)}

    def sync_module(self, module: nn.Module) -> None:
        """Rank 0's parameters and buffers (BatchNorm statistics) on every rank, in place."""
        if self.distributed:
            with torch.no_grad():
                for t in [*module.parameters(), *module.buffers()]:
                    dist.broadcast(t, src=0)

    def info(self) -> dict[str, Any]:
        """What ``config.json`` records of a distributed run."""
        return {"world_size": self.world_size, "backend": self.backend, "sync_batchnorm": self.sync_batchnorm}


_context: DistContext | None = None  # the context of this process, once set up
_owned = False  # whether setup() initialised the process group (and shutdown() destroys it)


def _env_int(name: str) -> int:
    text = os.environ.get(name, "")
    try:
        return int(text)
    except ValueError:
        raise ConfigError(f"environment {name}={text!r}: expected an integer (start the command with torchrun)") \
            from None


def setup(device: str = "auto") -> DistContext:
    """Join the process group that ``torchrun`` describes in the environment (once per process).

    Parameters
    ----------
    device : str
        ``auto``, ``cpu`` or ``cuda`` (``--device``): CUDA runs use NCCL on ``cuda:LOCAL_RANK``,
        CPU runs gloo. A process group that the caller initialised is used as it is.

    Returns
    -------
    DistContext
        Of one rank when ``WORLD_SIZE`` is unset or 1 (then nothing is initialised).
    """
    global _context, _owned
    if _context is not None:
        return _context
    world = _env_int("WORLD_SIZE") if "WORLD_SIZE" in os.environ else 1
    dev = resolve_device(device)
    if world <= 1:
        return DistContext(device=dev)
    if not dist.is_available():
        raise ConfigError(f"WORLD_SIZE={world} but this torch build has no torch.distributed")
    missing = [v for v in ENV_VARS if v not in os.environ]
    if missing:
        raise ConfigError(f"WORLD_SIZE={world} but {', '.join(missing)} not set: start the command with torchrun")
    rank, local_rank = _env_int("RANK"), _env_int("LOCAL_RANK")
    if dev.type == "cuda":
        if local_rank >= torch.cuda.device_count():
            raise ConfigError(f"LOCAL_RANK {local_rank} but {torch.cuda.device_count()} CUDA device(s) here: "
                              "start at most that many processes per node (--nproc-per-node)")
        dev = torch.device("cuda", local_rank)
        torch.cuda.set_device(dev)
    if dist.is_initialized():
        if dist.get_world_size() != world:
            raise ConfigError(f"the process group has {dist.get_world_size()} ranks but WORLD_SIZE={world}")
        backend = str(dist.get_backend())
    else:
        backend = "nccl" if dev.type == "cuda" else "gloo"
        dist.init_process_group(backend=backend, init_method="env://", rank=rank, world_size=world)
        _owned = True
    control = dist.new_group(backend="gloo", timeout=WAIT_TIMEOUT)
    _context = DistContext(rank=dist.get_rank(), world_size=world, local_rank=local_rank, device=dev,
                           backend=backend, sync_batchnorm=dev.type == "cuda", control=control)
    if _context.rank != 0:
        logging.getLogger("semvol_cli").setLevel(logging.WARNING)
    log.info("distributed: %d processes, backend %s, rank 0 on %s", world, backend, dev)
    return _context


def shutdown() -> None:
    """Forget the context; destroy the process group if :func:`setup` initialised it.

    No collective: safe in a ``finally`` after a failure on this rank alone (``torchrun`` then
    stops the others).
    """
    global _context, _owned
    if _context is not None and _owned and dist.is_initialized():
        dist.destroy_process_group()
    elif _context is not None and _context.control is not None and dist.is_initialized():
        dist.destroy_process_group(_context.control)
    _context, _owned = None, False


@contextmanager
def main_first(device: str = "auto") -> Iterator[DistContext]:
    """Rank 0 runs the block first; the other ranks run it after rank 0 has finished it.

    Use it for work that writes shared files (rank 0 writes, the others then find them complete and
    only read them). An exception on rank 0 is raised on the other ranks too (a
    :class:`~semvol_cli.errors.SemvolError` as itself, anything else as ``RuntimeError``), so no
    rank is left waiting.
    """
    ctx = setup(device)
    if not ctx.distributed:
        yield ctx
        return
    if not ctx.is_main:
        failure = ctx.broadcast()
        if failure is not None:
            kind, message = failure
            raise kind(message) if isinstance(kind, type) and issubclass(kind, SemvolError) else \
                RuntimeError(f"rank 0 failed: {message}")
        yield ctx
        return
    try:
        yield ctx
    except BaseException as exc:
        kind = type(exc) if isinstance(exc, SemvolError) else None
        ctx.broadcast((kind, str(exc).splitlines()[0] if str(exc) else type(exc).__name__))
        raise
    ctx.broadcast(None)


def global_batches(order: Sequence[int], batch: int, world_size: int = 1) -> list[list[int]]:
    """Cut an epoch's sample order into global batches of ``world_size x batch`` samples.

    The last ``len(order) % world_size`` samples are left out, so that the strided shares
    ``global_batch[rank::world_size]`` of all ranks have equal lengths in every step (a different
    few samples each epoch, as the order changes). With one rank: ``order`` in batches of
    ``batch``, the last one shorter.

    Parameters
    ----------
    order : sequence of int
        The epoch's permutation of the sample indices.
    batch : int
        Samples per rank and step.
    world_size : int

    Returns
    -------
    list of list of int
    """
    if batch < 1 or world_size < 1:
        raise ConfigError(f"global_batches: batch and world_size must be >= 1, got {batch} and {world_size}")
    usable = len(order) - len(order) % world_size
    step = batch * world_size
    return [list(order[i:min(i + step, usable)]) for i in range(0, usable, step)]


class _EncoderJoints:
    """``.joints(x)`` through the DDP-wrapped encoder (what :func:`encoder_pretrain_step` calls)."""

    def __init__(self, encoder: nn.Module) -> None:
        self.encoder = encoder

    def joints(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder(x).joints


@dataclass(frozen=True, kw_only=True)
class PhaseNets:
    """The networks the update steps of one phase call (the model's own, or DDP wrappers of them)."""

    config: Any
    generator: Any
    discriminator: Any
    temporal: Any


def prepare_model(model: nn.Module, ctx: DistContext) -> nn.Module:
    """Convert the BatchNorm layers to :class:`~torch.nn.SyncBatchNorm` when ``ctx.sync_batchnorm``.

    The parameters and buffers stay the same tensors (optimisers built before remain valid) and
    keep their ``state_dict`` names.
    """
    if ctx.distributed and ctx.sync_batchnorm:
        for name, child in list(model.named_children()):
            model.add_module(name, nn.SyncBatchNorm.convert_sync_batchnorm(child))
    return model


def wrap_for_phase(model, phase: str, ctx: DistContext, *, adversarial: bool = True):
    """The networks of ``phase`` for the update steps: ``model`` itself in a single process.

    Under DDP each network trained in the phase is wrapped on its own, so that every backward pass
    averages exactly its gradients: ``encoder`` the encoder (the steps call ``generator.joints``),
    ``gan`` the generator and the discriminator, ``lstm`` the LSTM. In ``gan`` the
    discriminator's forward runs on the target and the detached fake before its backward, and on
    the fake again with its parameters frozen for the generator's adversarial term: that backward
    fires none of the discriminator's gradient hooks, so no reduction is left pending and no
    parameter is marked ready twice. Every parameter of a wrapped network takes a gradient in its
    backward, so ``find_unused_parameters`` is not needed.
    """
    if not ctx.distributed:
        return model
    from torch.nn.parallel import DistributedDataParallel as DDP

    def wrap(m: nn.Module) -> nn.Module:
        if ctx.device.type == "cuda":
            return DDP(m, device_ids=[ctx.device.index], output_device=ctx.device.index)
        return DDP(m)

    if phase == "encoder":
        return PhaseNets(config=model.config, generator=_EncoderJoints(wrap(model.generator.encoder)),
                         discriminator=None, temporal=None)
    if phase == "gan":
        return PhaseNets(config=model.config, generator=wrap(model.generator),
                         discriminator=wrap(model.discriminator) if adversarial else model.discriminator,
                         temporal=None)
    if phase == "lstm":
        return PhaseNets(config=model.config, generator=None, discriminator=None, temporal=wrap(model.temporal))
    raise ParameterError(f"unknown phase {phase!r}")
