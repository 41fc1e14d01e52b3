"""Benchmark of the dual-loss GAN volumetric network: training and inference throughput.

For each preset it times, on CUDA when present and otherwise on the CPU with ``--threads``
threads (2 by default: the CPU preset's target machine),

* ``train``: one full alternating step (:func:`semvol_cli.models.train_step`): generator forward,
  discriminator update on real/fake, generator update on dual loss + adversarial term; plus the
  random rotation of input, target and joints (``--no-augment`` to leave it out);
* ``pretrain``: one encoder-only joint-loss step (the paper's first phase);
* ``infer``: generator forward in eval mode without gradients, and the LSTM's sliding window
  over the joints of the same frames,

on random volumes, and prints samples/s, ms per step and the model's parameter counts.

Run: ``python benchmarks/bench_model.py [--presets cpu,paper] [--steps 10] [--threads 2]``
"""

from __future__ import annotations

import argparse
import resource
import time

import torch


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _time(fn, steps: int, warmup: int, device: torch.device) -> float:
    """Median seconds of ``fn()`` over ``steps`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        fn()
    _sync(device)
    times = []
    for _ in range(steps):
        t = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t)
    times.sort()
    return times[len(times) // 2]


def bench(preset: str, device: torch.device, batch: int, steps: int, augment: bool) -> dict[str, float]:
    from semvol_cli.models import (
        build_model,
        encoder_pretrain_step,
        make_optimizers,
        random_vertical_rotation,
        smooth_sequence,
        train_step,
    )

    model = build_model(preset, seed=0).to(device)
    cfg = model.config
    g = torch.Generator().manual_seed(0)
    shape = (batch, cfg.in_channels, cfg.grid, cfg.grid, cfg.grid)
    inputs = torch.rand(shape, generator=g).to(device)
    target = (torch.rand((batch, cfg.out_channels, *shape[2:]), generator=g) > 0.7).float().to(device)
    joints = (0.5 * (2 * torch.rand(batch, cfg.n_joints, 3, generator=g) - 1)).to(device)
    opts = make_optimizers(model)
    rot = torch.Generator().manual_seed(1)

    def step():
        x, y, j = inputs, target, joints
        if augment:
            x, y, j, _ = random_vertical_rotation(x, y, j, generator=rot)
        train_step(model, opts, x, y, j)

    model.train()
    t_train = _time(step, steps, 2, device)
    t_pre = _time(lambda: encoder_pretrain_step(model, opts.generator, inputs, joints), steps, 2, device)
    model.eval()

    @torch.no_grad()
    def infer():
        return model.generator(inputs)

    t_inf = _time(infer, steps, 2, device)
    seq = joints.repeat(max(1, 64 // batch), 1, 1)[:64]
    t_lstm = _time(lambda: smooth_sequence(model.temporal, seq), steps, 2, device)
    counts = model.parameter_counts()
    return {"train_sps": batch / t_train, "train_ms": 1e3 * t_train, "pretrain_sps": batch / t_pre,
            "infer_fps": batch / t_inf, "lstm_fps": seq.shape[0] / t_lstm, "generator_M": counts["generator"] / 1e6,
            "discriminator_M": counts["discriminator"] / 1e6, "temporal_M": counts["temporal"] / 1e6,
            "total_M": counts["total"] / 1e6}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="cpu,paper")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2, help="CPU threads when there is no GPU")
    ap.add_argument("--batch", type=int, default=0, help="batch size (default: the preset's; 2 for paper on CPU)")
    ap.add_argument("--no-augment", action="store_true")
    args = ap.parse_args()

    from semvol_cli.models import get_preset

    if torch.cuda.is_available():
        device = torch.device("cuda")
        where = torch.cuda.get_device_name(device)
        torch.backends.cudnn.benchmark = True
    else:
        device = torch.device("cpu")
        torch.set_num_threads(args.threads)
        where = f"CPU, {torch.get_num_threads()} threads"
    print(f"model benchmark on {where}, torch {torch.__version__}, median of {args.steps} steps"
          f"{'' if args.no_augment else ', rotation augmentation on'}")
    print(f"{'preset':>6} {'batch':>5} | {'train smp/s':>11} {'ms/step':>8} | {'pretrain smp/s':>14} | "
          f"{'infer fps':>9} {'lstm fps':>9} | {'params G/D/LSTM (M)':>20}")
    for name in args.presets.split(","):
        cfg = get_preset(name)
        batch = args.batch or (cfg.batch_size if device.type == "cuda" or name == "cpu" else 2)
        r = bench(name, device, batch, args.steps, not args.no_augment)
        print(f"{name:>6} {batch:>5} | {r['train_sps']:>11.1f} {r['train_ms']:>8.0f} | {r['pretrain_sps']:>14.1f} | "
              f"{r['infer_fps']:>9.1f} {r['lstm_fps']:>9.0f} | "
              f"{r['generator_M']:>6.2f}/{r['discriminator_M']:.2f}/{r['temporal_M']:.2f}")
        if name == "cpu" and device.type == "cpu":
            print(f"       -> 30 minutes of training: {r['train_sps'] * 1800:,.0f} samples "
                  f"({r['train_sps'] * 1800 / batch:,.0f} steps of {batch})")
    print(f"peak RSS of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
