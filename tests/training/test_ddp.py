"""Data-parallel training: rank sharding, rank-0 work, and ``torchrun`` with 2 CPU processes (gloo).

The end-to-end test checks an exact property. DDP averages the gradients of the ranks, and each
rank's BatchNorm layers (gloo: no SyncBatchNorm) normalise over that rank's own share of the
global batch. So 2 processes with a per-rank batch of 2 must give the weights of one process with
a batch of 4 whose BatchNorm layers see the two shares separately (the reference below runs each
BatchNorm network on ``batch[0::2]`` and ``batch[1::2]`` and keeps the running statistics of
share 0, those that DDP broadcasts from rank 0). Without the gradient all-reduce, with another
sharding, or with other rotation angles per sample, the weights differ by about a learning rate.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from semvol_cli.errors import ConfigError, OutputExistsError
from semvol_cli.models import ModelConfig, build_model
from semvol_cli.training import distributed
from semvol_cli.training import train as train_stage
from semvol_cli.training.distributed import DistContext, global_batches, main_first
from semvol_cli.training.pairs import build_pairs
from semvol_cli.training.train import TrainOptions, train

WORLD = 2


@pytest.mark.parametrize(("n", "batch", "world"), [(12, 2, 2), (11, 2, 2), (13, 3, 4), (7, 4, 1), (5, 1, 3)])
def test_rank_shares_cover_the_order_once_with_equal_lengths(n, batch, world):
    order = torch.randperm(n, generator=torch.Generator().manual_seed(n)).tolist()
    batches = global_batches(order, batch, world)
    shares = [[b[r::world] for b in batches] for r in range(world)]
    # every rank takes the same number of steps, of the same sizes
    assert len({tuple(len(b) for b in s) for s in shares}) == 1
    assert all(len(b) == batch for b in shares[0][:-1]) and 1 <= len(shares[0][-1]) <= batch
    # together they hold the order exactly once, less the last n % world samples
    flat = sorted(i for s in shares for b in s for i in b)
    assert flat == sorted(order[:n - n % world])
    assert [i for b in batches for i in b] == order[:n - n % world]


def test_one_rank_keeps_the_single_process_batches():
    order = list(range(10))
    assert global_batches(order, 4, 1) == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9]]
    with pytest.raises(ConfigError):
        global_batches(order, 0, 2)


def test_a_single_process_has_one_rank_and_communicates_nothing(monkeypatch):
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    ctx = distributed.setup("cpu")
    assert (ctx.rank, ctx.world_size, ctx.distributed, ctx.is_main) == (0, 1, False, True)
    assert ctx.broadcast({"a": 1}) == {"a": 1} and ctx.mean({"loss": 2.0}) == {"loss": 2.0}
    assert ctx.share([5, 6, 7]) == [5, 6, 7]
    with main_first("cpu") as same:
        assert not same.distributed
    monkeypatch.setenv("WORLD_SIZE", "2")
    for var in distributed.ENV_VARS:
        monkeypatch.delenv(var, raising=False)
    with pytest.raises(ConfigError, match="torchrun"):
        distributed.setup("cpu")


class _Rank(DistContext):
    """A rank of a 2-process run whose broadcasts are recorded (rank 0) or canned (others)."""

    def broadcast(self, obj=None):
        if self.is_main:
            self.control.append(obj)
            return obj
        return self.control[0]


def test_a_failure_of_rank_0_is_raised_on_every_rank(monkeypatch):
    sent: list = []
    monkeypatch.setattr(distributed, "_context", _Rank(rank=0, world_size=2, control=sent))
    with pytest.raises(OutputExistsError), main_first():
        raise OutputExistsError("run/ already holds a run")
    assert sent == [(OutputExistsError, "run/ already holds a run")]
    ran = []
    monkeypatch.setattr(distributed, "_context", _Rank(rank=1, world_size=2, control=sent))
    with pytest.raises(OutputExistsError, match="already holds"), main_first():
        ran.append(1)
    assert not ran  # the other ranks do not run the block after rank 0 failed
    monkeypatch.setattr(distributed, "_context", _Rank(rank=1, world_size=2, control=[(None, "disk full")]))
    with pytest.raises(RuntimeError, match="rank 0 failed: disk full"), main_first():
        pass
    monkeypatch.setattr(distributed, "_context", _Rank(rank=1, world_size=2, control=[None]))
    with main_first():
        ran.append(1)
    assert ran == [1]


def _take(value, r: int):
    if isinstance(value, torch.Tensor):
        return value[r::WORLD]
    if isinstance(value, tuple):
        return tuple(_take(v, r) for v in value)
    return value


def _interleave(outs: list):
    first = outs[0]
    if isinstance(first, torch.Tensor):
        return torch.stack(outs, dim=1).reshape(-1, *first.shape[1:])
    fields = [_interleave([o[i] for o in outs]) for i in range(len(first))]
    return type(first)(*fields) if hasattr(first, "_fields") else tuple(fields)


def _per_rank_batchnorm(module: torch.nn.Module) -> None:
    """In training mode, run ``module`` on each rank's share of the batch, as the DDP ranks do."""
    forward = module.forward

    def split_forward(*args):
        if not module.training:
            return forward(*args)
        owners = [m for m in module.modules() if m._buffers]
        kept = [dict(m._buffers) for m in owners]
        for m in owners:  # share 1 updates copies of the running statistics, dropped afterwards
            m._buffers.update({k: b.clone() for k, b in m._buffers.items() if b is not None})
        out1 = forward(*_take(args, 1))
        for m, k in zip(owners, kept, strict=True):
            m._buffers.update(k)
        out0 = forward(*_take(args, 0))  # rank 0's running statistics stay, as DDP broadcasts them
        return _interleave([out0, out1])

    module.forward = split_forward


def _launch(*args, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("WORLD_SIZE", "RANK", "LOCAL_RANK")}
    env |= {"OMP_NUM_THREADS": "1", "CUDA_VISIBLE_DEVICES": ""}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", str(WORLD), "--standalone",
           "-m", "semvol_cli", "train", *map(str, args)]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=240)


@pytest.mark.slow
def test_torchrun_two_processes_match_one_process_of_the_global_batch(captures, tiny_model_config, pairs_config,
                                                                      tmp_path, monkeypatch):
    if not torch.distributed.is_available() or not torch.distributed.is_gloo_available():
        pytest.skip("torch.distributed with gloo is not available")
    data = captures[0].parent
    model_json = tmp_path / "tiny.json"
    model_json.write_text(json.dumps(tiny_model_config.to_dict()))
    run = tmp_path / "run"
    common = ["-o", run, "--model-json", model_json, "--epochs", "1", "--batch", "2", "--steps-per-epoch", "2",
              "--cams", "2", "--starts", "2", "--seed", "3", "--device", "cpu", "--semantic", "none"]
    # encoder and GAN; rank 0 builds the pairs while rank 1 waits
    first = _launch(data, *common, "--phase", "encoder,gan", cwd=tmp_path)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    assert sorted(p.name for p in run.iterdir()) == ["checkpoint.pt", "config.json", "curves.png", "history.csv",
                                                     "model.pt", "pairs"]
    assert sorted(p.name for p in (run / "pairs").iterdir()) == ["cap1.zarr", "cap2.zarr"]
    meta = json.loads((run / "config.json").read_text())
    assert meta["distributed"] == {"world_size": 2, "backend": "gloo", "sync_batchnorm": False,
                                   "batch_per_rank": 2, "global_batch": 4}
    # the LSTM after a resume: both ranks load the checkpoint
    second = _launch(data, *common, "--resume", cwd=tmp_path)
    assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]
    assert (run / "history.csv").read_text().count("\n") == 4  # header + one row per phase
    saved = torch.load(run / "model.pt", map_location="cpu", weights_only=True)
    assert saved["phases_done"] == ["encoder", "gan", "lstm"]
    build_model(ModelConfig.from_dict(saved["config"])).load_state_dict(saved["model"])
    ddp_history = torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=True)["history"]

    # one process, global batch 4, BatchNorm per rank share
    stores = build_pairs(data, run / "pairs", config=pairs_config)
    assert stores.built == 0
    real_build = train_stage.build_model

    def build_split(config, *, seed=None):
        model = real_build(config, seed=seed)
        for m in (model.generator.encoder, model.generator.decoder, model.discriminator):
            _per_rank_batchnorm(m)
        return model

    monkeypatch.setattr(train_stage, "build_model", build_split)
    opts = TrainOptions(epochs=(1, 1, 1), batch_size=2 * WORLD, cams=(2,), seed=3, steps_per_epoch=2, device="cpu")
    ref = train(list(stores.stores), tmp_path / "ref", config=tiny_model_config, options=opts)
    want = torch.load(tmp_path / "ref" / "model.pt", map_location="cpu", weights_only=True)["model"]
    assert want.keys() == saved["model"].keys()
    # float sums in another order: ~1e-8, except where Adam divides a gradient near its eps (1e-8)
    # and magnifies the rounding (measured: 3 of 35 322 values beyond 1e-6, the largest 1.6e-5)
    diff = torch.cat([(saved["model"][k].double() - v.double()).abs().flatten() for k, v in want.items()])
    assert diff.max() < tiny_model_config.learning_rate / 20
    assert (diff > 1e-6).float().mean() < 1e-3
    assert [r["steps"] for r in ddp_history] == [r["steps"] for r in ref.history]
    for got, row in zip(ddp_history, ref.history, strict=True):
        for key in ("train_loss", "val_mpjpe_mm"):  # validation: on rank 0, of the whole validation set
            assert got[key] == pytest.approx(row[key], rel=1e-4), (row["phase"], key)
