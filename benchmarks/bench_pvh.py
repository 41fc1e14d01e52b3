"""Benchmark of the PVH core against a straightforward reference, in the same run.

For 64^3 voxels x {2, 4, 8} cameras x {1, 3} channels at 1920x1080 (8-camera ring, lens
distortion on), it times

* ``semvol``: :class:`semvol_cli.volume.pvh.PVHBuilder` (precomputed per-camera projection terms
  and distortion tables, ``cv2.remap`` sampling), and
* ``reference``: dense projection of every voxel with the full distortion model, then
  ``torch.nn.functional.grid_sample`` per camera and frame (what one writes first),

on the same mattes and moving per-frame grids, checks that both agree, and prints frames/s,
voxel-projections/s (voxels x cameras x frames / s: the effective rate, as semvol skips voxels
that an earlier view has already carved), the speed ratio and the process's peak memory.

Then it times what ``semvol build-pvh --semantic`` adds (:class:`~semvol_cli.volume.semantic.
SemanticPVHBuilder`, real use: occupancy + 10 part channels, or + the dual label channel), from
label images that cut the same mattes into horizontal bands of ten joints: the per-view planes
(label smoothing) and the build, against the occupancy alone.

Run: ``python benchmarks/bench_pvh.py [--frames 20] [--resolution 64]``
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np


def ring(n: int, size=(1920, 1080)):
    from semvol_cli.geometry.camera import Camera

    w, h = size
    cams = []
    for k in range(n):
        a = 2 * np.pi * k / n
        eye = np.array([4.0 * np.cos(a), 4.0 * np.sin(a), 1.8 + 0.3 * np.sin(3 * a)])
        f = np.array([0.0, 0.0, 1.0]) - eye
        f /= np.linalg.norm(f)
        r = np.cross(f, [0.0, 0.0, 1.0])
        r /= np.linalg.norm(r)
        d = np.cross(f, r)
        rot = np.stack([r, d, f])
        k_mat = np.array([[1400.0, 0, w / 2 - 0.5], [0, 1400.0, h / 2 - 0.5], [0, 0, 1]])
        cams.append(Camera(name=f"cam_{k + 1:02d}", size=size, matrix=k_mat,
                           distortions=np.array([-0.12, 0.04, 0.0005, -0.0004, 0.0]),
                           rotation=rot, translation=-rot @ eye))
    return cams


def mattes_for(cams, channels: int, seed: int = 0):
    """Smooth soft mattes (uint8) of a capsule-ish blob, plus texture so sampling matters."""
    import cv2

    rng = np.random.default_rng(seed)
    out = []
    for cam in cams:
        pts = np.stack([rng.normal(0, 0.15, 4000), rng.normal(0, 0.12, 4000),
                        rng.uniform(0.05, 1.75, 4000)], 1)
        uv, _ = cam.project(pts)
        img = np.zeros((cam.height, cam.width), np.float32)
        ok = cam.in_image(uv)
        for u, v in uv[ok].astype(int):
            cv2.circle(img, (int(u), int(v)), 18, 1.0, -1)
        img = cv2.GaussianBlur(img, (0, 0), 3)
        chans = [img] + [img * cv2.GaussianBlur(rng.uniform(0.3, 1.0, img.shape).astype(np.float32), (0, 0), 2)
                         for _ in range(channels - 1)]
        stack = np.stack(chans, -1) if channels > 1 else chans[0]
        out.append(np.clip(stack * 255, 0, 255).astype(np.uint8))
    return out


class TorchReference:
    """Dense per-frame projection of every voxel + grid_sample."""

    def __init__(self, cams, images):
        import torch

        self.torch = torch
        self.cams = cams
        self.imgs = []
        for img in images:
            t = torch.from_numpy(img.astype(np.float32) / 255.0)
            t = t[None, None] if t.ndim == 2 else t.permute(2, 0, 1)[None]
            self.imgs.append(t.contiguous())

    def build(self, grid):
        torch = self.torch
        pts = torch.from_numpy(grid.points().reshape(-1, 3).astype(np.float32))
        acc = None
        for cam, img in zip(self.cams, self.imgs, strict=True):
            r = torch.from_numpy(cam.rotation.astype(np.float32))
            t = torch.from_numpy(cam.translation.astype(np.float32))
            pc = pts @ r.T + t
            z = pc[:, 2].clamp_min(1e-6)
            x, y = pc[:, 0] / z, pc[:, 1] / z
            k1, k2, p1, p2, k3 = (float(v) for v in cam.distortions)
            r2 = x * x + y * y
            radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
            xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
            yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
            k = cam.matrix
            u = float(k[0, 0]) * xd + float(k[0, 1]) * yd + float(k[0, 2])
            v = float(k[1, 1]) * yd + float(k[1, 2])
            g = torch.stack([u / (cam.width - 1) * 2 - 1, v / (cam.height - 1) * 2 - 1], -1)
            g = torch.where((pc[:, 2:3] > 0), g, torch.full_like(g, -3.0))
            s = torch.nn.functional.grid_sample(img, g.view(1, 1, -1, 2), mode="bilinear",
                                                padding_mode="zeros", align_corners=True)[0, :, 0]
            acc = s if acc is None else acc * s
        return acc.reshape((-1,) + grid.shape).numpy()


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    import torch

    from semvol_cli.volume.grid import GridConfig
    from semvol_cli.volume.pvh import PVHBuilder, as_planes

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-semantic", action="store_true", help="skip the semantic-channel table")
    args = ap.parse_args()
    torch.set_num_threads(2)
    cams8 = ring(8)
    cfg = GridConfig(size_m=2.2, resolution=args.resolution)
    rng = np.random.default_rng(1)
    # a performer walking across the capture area at 1.4 m/s filmed at 60 fps, with 5 mm of
    # frame-to-frame jitter in the located centre
    start, step = np.array([-0.3, -0.2, 0.95]), np.array([1.4, 0.5, 0.0]) / np.hypot(1.4, 0.5) * 1.4 / 60
    centres = [start + k * step + rng.normal(0, 0.005, 3) for k in range(args.frames)]
    grids = [cfg.grid_at(c) for c in centres]
    nvox = args.resolution**3
    print(f"PVH benchmark: {args.resolution}^3 voxels, 1920x1080 mattes, {args.frames} frames, "
          f"torch {torch.__version__} ({torch.get_num_threads()} threads)")
    print(f"{'cams':>4} {'ch':>3} | {'semvol fps':>10} {'Mproj/s':>8} | {'ref fps':>8} {'Mproj/s':>8} | "
          f"{'speed-up':>8} | {'max |diff|':>10} {'p99.9':>8}")
    for n in (2, 4, 8):
        for ch in (1, 3):
            cams = cams8[:n] if n == 8 else [cams8[i] for i in range(n)]
            images = mattes_for(cams, ch)
            fast = PVHBuilder(cams)
            ref = TorchReference(cams, images)
            images = [as_planes(im) for im in images]  # channels stored as planes, as the stores hold them
            fast.build(grids[0], images)  # warm-up (tables are built in __init__)
            ref.build(grids[0])
            # alternate the two, several rounds, and keep each one's best round: robust to other
            # load on the machine
            tf, tr = [], []
            for _ in range(args.rounds):
                t0 = time.perf_counter()
                outs = [fast.build(g, images) for g in grids]
                tf.append((time.perf_counter() - t0) / len(grids))
                t0 = time.perf_counter()
                refs = [ref.build(g) for g in grids]
                tr.append((time.perf_counter() - t0) / len(grids))
            t_fast, t_ref = min(tf), min(tr)
            diff = np.abs(np.stack(outs) - np.stack(refs))
            print(f"{n:>4} {ch:>3} | {1 / t_fast:>10.1f} {nvox * n / t_fast / 1e6:>8.1f} | "
                  f"{1 / t_ref:>8.1f} {nvox * n / t_ref / 1e6:>8.1f} | {t_ref / t_fast:>7.1f}x | "
                  f"{diff.max():>10.4f} {np.percentile(diff, 99.9):>8.5f}")
    if not args.no_semantic:
        semantic_table(cams8, grids, args.rounds)
    print(f"peak RSS of this process: {peak_rss_mib():.0f} MiB")


def band_labels(matte: np.ndarray) -> np.ndarray:
    """Labels of ten joints (one per group) in horizontal bands over the matte's foreground."""
    from semvol_cli.joints import JOINT_GROUPS, JOINT_NAMES

    codes = np.array([JOINT_NAMES.index(js[0]) + 1 for _, js in JOINT_GROUPS], np.uint8)
    rows = np.flatnonzero((matte >= 128).any(axis=1))
    band = np.clip((np.arange(matte.shape[0]) - rows[0]) * len(codes) // max(np.ptp(rows), 1), 0, len(codes) - 1)
    return np.where(matte >= 128, codes[band][:, None], 0).astype(np.uint8)


def semantic_table(cams8, grids, rounds: int) -> None:
    from semvol_cli.volume.semantic import SemanticConfig, SemanticPVHBuilder

    print("\nsemantic channels (SemanticPVHBuilder; planes = per-view label smoothing, ms per frame)")
    print(f"{'cams':>4} {'form':>6} {'combine':>8} {'ch':>3} | {'planes ms':>9} {'build ms':>9} {'fps':>6} | "
          f"{'occupancy-only fps':>18}")
    for n in (2, 4, 8):
        cams = cams8[:n]
        mattes = mattes_for(cams, 1)
        labels = [band_labels(m) for m in mattes]
        occ_only = SemanticPVHBuilder(cams)
        t_occ = np.inf
        for _ in range(rounds):
            t0 = time.perf_counter()
            for g in grids:
                occ_only.build(g, mattes)
            t_occ = min(t_occ, time.perf_counter() - t0)
        for form, combine in (("parts", "mean"), ("parts", "product"), ("dual", "mean")):
            b = SemanticPVHBuilder(cams, semantic=SemanticConfig(form=form, combine=combine))
            best_p, best_b = np.inf, np.inf
            for _ in range(rounds):
                t0 = time.perf_counter()
                planes = [b.planes(g, mattes, labels) for g in grids]
                t1 = time.perf_counter()
                for g, pl in zip(grids, planes, strict=True):
                    b.build_from_planes(g, mattes, pl)
                t2 = time.perf_counter()
                best_p, best_b = min(best_p, t1 - t0), min(best_b, t2 - t1)
            k = len(grids)
            print(f"{n:>4} {form:>6} {combine:>8} {len(b.channel_names):>3} | {best_p / k * 1e3:>9.1f} "
                  f"{best_b / k * 1e3:>9.1f} {k / (best_p + best_b):>6.1f} | {k / t_occ:>18.1f}")


if __name__ == "__main__":
    main()
