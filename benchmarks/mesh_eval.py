"""The body shape as a user gets it: the refined 2-camera volume and mesh against the true body.

For each capture folder with a ground-truth occupancy (``ground_truth/occupancy.zarr``, written by
``semvol synth capture``) and a 2-camera result store of ``semvol infer`` made on it, builds the
2-camera PVH of the same views and the all-camera PVH on its grids (``semvol build-pvh
--grid-like``), both resampled onto the result's grids, and prints, per capture and mesh option set:

* volume MSE of the refined volume and of the 2-camera PVH against the all-camera PVH, and
  their ratio (issue 18's target: refined ≤ 25 % of the input's); and, per voxel of the result's
  grids, the MSE of every volume (the capsule body of the joints box-averaged onto the grids) against
  the all-camera PVH and against the true occupancy;
* for meshes of the refined volume, of the capsule body around the result's joints
  (``export-mesh --shape body``, 2 cm voxels), of the 2-camera PVH and of the all-camera PVH
  (marching cubes at 0.5 as ``semvol export-mesh`` does): pieces, the largest piece's share of the enclosed volume,
  height error against the true body's, and the mean surface distance to the true body (both
  directions, from 4 000 points sampled on each surface).

The true body is the ground-truth occupancy (fractions of 32³ voxels of 6.9 cm, supersampled 2×)
meshed at 0.5: finer detail than a voxel is not in it, so distances under ~15 mm are not resolved.

Run: ``python benchmarks/mesh_eval.py CAPTURE=RESULT.zarr ... [--mattes-dir DIR] [--step 4]``
where the mattes store of CAPTURE is ``DIR/CAPTURE_NAME/mattes.zarr`` (the layout of
``benchmarks/heldout_eval.py``'s output) or made here.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import trimesh
from scipy.ndimage import map_coordinates
from scipy.spatial import cKDTree

from semvol_cli.io.stores import open_store, semvol_attrs
from semvol_cli.synth.body import BodyModel
from semvol_cli.synth.ground_truth import occupancy_of
from semvol_cli.volume.body_shape import body_occupancy, bone_radii, size_scale
from semvol_cli.volume.grid import VoxelGrid
from semvol_cli.volume.mesh import MeshConfig, extract_mesh
from semvol_cli.volume.skinned_body import performer_body, skinned_vertices

#: the option sets compared: export-mesh's defaults, and the recommended body-shape options
OPTION_SETS = {"default": MeshConfig(),
               "upsample2_largest_smooth10": MeshConfig(upsample=2, largest=True, smooth_iterations=10)}
#: the volumes compared: the network's refined volume, the capsule body of the result's joints
#: (``export-mesh --shape body``), the body model's surface posed by them (``--shape skinned``),
#: the 2-camera PVH and the all-camera PVH
KINDS = ("refined", "body", "skinned", "pvh2", "pvh_all")
POINTS = 4000


def _semvol(*args) -> None:
    cmd = [sys.executable, "-m", "semvol_cli", *map(str, args)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")


def _grid(origin: np.ndarray, attrs: dict) -> VoxelGrid:
    return VoxelGrid(origin=np.asarray(origin, dtype=np.float64), voxel_size=float(attrs["voxel_size_m"]),
                     shape=tuple(attrs["grid_shape"]))


def _resample(volume: np.ndarray, src: VoxelGrid, dst: VoxelGrid) -> np.ndarray:
    """``volume`` on ``src`` sampled trilinearly at the voxel centres of ``dst`` (0 outside)."""
    nz, ny, nx = dst.shape
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    world = dst.origin + dst.voxel_size * np.stack([i, j, k], axis=-1)
    idx = (world - src.origin) / src.voxel_size  # (x, y, z) voxel coordinates of src
    coords = np.stack([idx[..., 2], idx[..., 1], idx[..., 0]])
    return map_coordinates(volume.astype(np.float32), coords, order=1, mode="constant", cval=0.0)


def _box_mean(volume: np.ndarray, src: VoxelGrid, dst: VoxelGrid, sub: int = 3) -> np.ndarray:
    """``volume`` on ``src`` averaged over each voxel of ``dst`` (``sub``³ trilinear samples per voxel,
    0 outside): the occupied share of each of ``dst``'s voxels, as a PVH or the true occupancy holds it."""
    fine = VoxelGrid(origin=dst.origin - dst.voxel_size * (sub - 1) / (2 * sub), voxel_size=dst.voxel_size / sub,
                     shape=tuple(n * sub for n in dst.shape))
    v = _resample(volume, src, fine)
    nz, ny, nx = dst.shape
    return v.reshape(nz, sub, ny, sub, nx, sub).mean(axis=(1, 3, 5))


def _skinned(vols: dict[str, list]) -> tuple[np.ndarray, np.ndarray]:
    """The body model at the take's size posed by the result's joints: (T, V, 3) vertices, (F, 3) faces."""
    body, _ = performer_body(BodyModel.default(), np.stack(vols["joints"]))
    return skinned_vertices(np.stack(vols["joints"]), body), body.faces


def _volume_mses(vols: dict[str, list], radii: np.ndarray) -> dict[str, dict[str, float]]:
    """Mean squared error (occupancy fractions, per voxel of the result's grids) of each volume kind
    against the all-camera PVH and against the true occupancy; the body shape box-averaged onto the grids."""
    errs: dict[str, dict[str, list]] = {k: {"pvh_all": [], "truth": []} for k in KINDS}
    for t, grid in enumerate(vols["grid"]):
        true_vol, true_grid = vols["truth"][t]
        truth = _box_mean(true_vol, true_grid, grid, sub=2)
        made = body_occupancy(vols["joints"][t], radii)
        on_grid = {"refined": vols["refined"][t], "pvh2": vols["pvh2"][t], "pvh_all": vols["pvh_all"][t],
                   "body": np.zeros_like(truth) if made is None else _box_mean(made[0], made[1], grid),
                   "skinned": occupancy_of(vols["skinned"][0][t], vols["skinned"][1], grid, supersample=3)}
        for k, v in on_grid.items():
            errs[k]["pvh_all"].append(float(np.mean((v - vols["pvh_all"][t]) ** 2)))
            errs[k]["truth"].append(float(np.mean((v - truth) ** 2)))
    return {k: {ref: float(np.mean(e)) for ref, e in d.items()} for k, d in errs.items()}


def _surface_distance(a, b, rng: np.random.Generator) -> float:
    pa = a.sample(POINTS, seed=int(rng.integers(2**31)))
    pb = b.sample(POINTS, seed=int(rng.integers(2**31)))
    return 0.5 * (cKDTree(pb).query(pa)[0].mean() + cKDTree(pa).query(pb)[0].mean())


def _mesh_stats(mesh, truth, rng: np.random.Generator) -> dict[str, float]:
    if mesh is None:
        return {"pieces": 0, "largest_share": 0.0, "height_err": 1.0, "surface_mm": float("nan")}
    pieces = mesh.split(only_watertight=False)
    sizes = np.array([abs(p.volume) if p.is_watertight else 0.0 for p in pieces])
    share = float(sizes.max() / sizes.sum()) if sizes.sum() > 0 else 1.0 / len(pieces)
    height = np.ptp(mesh.vertices[:, 2])
    true_h = np.ptp(truth.vertices[:, 2])
    return {"pieces": len(pieces), "largest_share": share, "height_err": float(abs(height - true_h) / true_h),
            "surface_mm": 1000 * _surface_distance(mesh, truth, rng)}


def _volumes(cap: Path, result: Path, work: Path, mattes: Path) -> dict[str, list]:
    res = open_store(result, stage="result")
    attrs = semvol_attrs(res)
    views = list(attrs["cameras"])
    n_all = sum(1 for line in (cap / "calibration.toml").read_text().splitlines() if line.startswith("name ="))
    pvh2, pvh_all = work / "pvh2.zarr", work / "pvh_all.zarr"
    if not pvh2.exists():
        _semvol("build-pvh", cap, "--mattes", mattes, "--views", ",".join(views), "-o", pvh2)
    if not pvh_all.exists():
        _semvol("build-pvh", cap, "--mattes", mattes, "--cams", n_all, "--grid-like", pvh2, "-o", pvh_all)
    truth = open_store(cap / "ground_truth" / "occupancy.zarr", stage="occupancy")
    t_attrs = semvol_attrs(truth)
    t_index = {int(f): i for i, f in enumerate(truth["frame_index"][:])}
    out: dict[str, list] = {"frames": [], "refined": [], "pvh2": [], "pvh_all": [], "truth": [], "grid": [],
                            "joints": []}
    p2, pa = open_store(pvh2, stage="pvh"), open_store(pvh_all, stage="pvh")
    p_attrs = semvol_attrs(p2)
    p_index = {int(f): i for i, f in enumerate(p2["frame_index"][:])}
    for t, f in enumerate(np.asarray(res["frame_index"][:])):
        if not res["present"][t] or int(f) not in t_index or int(f) not in p_index:
            continue
        grid = _grid(res["origin"][t], attrs)
        ti, pi = t_index[int(f)], p_index[int(f)]
        p_grid = _grid(p2["origin"][pi], p_attrs)  # the all-camera PVH is on the same grids (--grid-like)
        out["frames"].append(int(f))
        out["grid"].append(grid)
        out["refined"].append(np.asarray(res["volume"][t, 0], dtype=np.float32))
        out["joints"].append(np.asarray(res["joints"][t], dtype=np.float64))
        out["pvh2"].append(_resample(np.asarray(p2["pvh"][pi, 0]), p_grid, grid))
        out["pvh_all"].append(_resample(np.asarray(pa["pvh"][pi, 0]), p_grid, grid))
        out["truth"].append((np.asarray(truth["occupancy"][ti], dtype=np.float32) / 255.0,
                             _grid(truth["origin"][ti], t_attrs)))
    return out


def evaluate(cap: Path, result: Path, mattes: Path | None, step: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if mattes is None:
            mattes = work / "mattes.zarr"
            _semvol("mattes", cap, "-o", mattes)
        vols = _volumes(cap, result, work, mattes)
    rng = np.random.default_rng(0)
    mse_ref = [float(np.mean((r - a) ** 2)) for r, a in zip(vols["refined"], vols["pvh_all"], strict=True)]
    mse_in = [float(np.mean((p - a) ** 2)) for p, a in zip(vols["pvh2"], vols["pvh_all"], strict=True)]
    row = {"capture": cap.name, "result": str(result), "frames": len(vols["frames"]),
           "mse_refined": float(np.mean(mse_ref)), "mse_pvh2": float(np.mean(mse_in))}
    row["mse_ratio"] = row["mse_refined"] / row["mse_pvh2"]
    body = BodyModel.default()
    radii = bone_radii(body.rest_joints26, body.vertices) * size_scale(np.stack(vols["joints"]), body.rest_joints26)
    vols["skinned"] = _skinned(vols)
    row["volume_mse"] = _volume_mses(vols, radii)
    for name, config in OPTION_SETS.items():
        stats: dict[str, list] = {k: [] for k in KINDS}
        for t in range(0, len(vols["frames"]), step):
            true_vol, true_grid = vols["truth"][t]
            truth = extract_mesh(true_vol, true_grid)  # the same truth for every option set
            if truth is None:
                continue
            for k in stats:
                if k == "skinned":
                    stats[k].append(_mesh_stats(trimesh.Trimesh(vols[k][0][t], vols[k][1], process=False), truth,
                                                rng))
                    continue
                made = body_occupancy(vols["joints"][t], radii) if k == "body" else (vols[k][t], vols["grid"][t])
                mesh = None if made is None else extract_mesh(made[0], made[1], config)
                stats[k].append(_mesh_stats(mesh, truth, rng))
        row[name] = {k: {m: float(np.nanmean([s[m] for s in v])) for m in v[0]} for k, v in stats.items() if v}
    return row


def _print(rows: list[dict]) -> None:
    print("| capture | mesh options | volume | pieces | largest share | height error | surface mm |")
    print("|---|---|---|---:|---:|---:|---:|")
    for r in rows:
        for name in OPTION_SETS:
            for k, s in r[name].items():
                print(f"| {r['capture']} | {name} | {k} | {s['pieces']:.1f} | {100 * s['largest_share']:.0f} % | "
                      f"{100 * s['height_err']:.1f} % | {s['surface_mm']:.1f} |")
    print()
    print("| capture | frames | MSE refined vs all-camera PVH | MSE 2-camera PVH | ratio |")
    print("|---|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['capture']} | {r['frames']} | {r['mse_refined']:.4f} | {r['mse_pvh2']:.4f} | "
              f"{r['mse_ratio']:.2f} |")
    print()
    print("| capture | MSE vs all-camera PVH: " + " / ".join(KINDS[:-1]) + " | MSE vs true occupancy: "
          + " / ".join(KINDS) + " |")
    print("|---|---|---|")
    for r in rows:
        m = r["volume_mse"]
        print(f"| {r['capture']} | " + " / ".join(f"{m[k]['pvh_all']:.4f}" for k in KINDS[:-1]) + " | "
              + " / ".join(f"{m[k]['truth']:.4f}" for k in KINDS) + " |")
    for ref in ("pvh_all", "truth"):
        means = {k: np.mean([r["volume_mse"][k][ref] for r in rows]) for k in KINDS}
        print(f"mean MSE vs {ref}: " + ", ".join(f"{k} {v:.4f}" for k, v in means.items()) +
              "; over the 2-camera PVH's: " + ", ".join(f"{k} {means[k] / means['pvh2']:.2f}" for k in KINDS))
    for name in OPTION_SETS:
        for k in KINDS:
            vals = [r[name][k] for r in rows if k in r[name]]
            if vals:
                print(f"mean {name} {k}: " + ", ".join(f"{m} {np.mean([v[m] for v in vals]):.3g}" for m in vals[0]))
    print(f"mean MSE ratio (refined / 2-camera PVH): {np.mean([r['mse_ratio'] for r in rows]):.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pairs", nargs="+", help="CAPTURE=RESULT.zarr")
    ap.add_argument("--mattes-dir", type=Path, help="DIR/CAPTURE_NAME/mattes.zarr holds each capture's mattes")
    ap.add_argument("--step", type=int, default=4, help="mesh every STEP-th frame")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args()
    rows = []
    for pair in args.pairs:
        cap, result = (Path(p) for p in pair.split("=", 1))
        mattes = args.mattes_dir / cap.name / "mattes.zarr" if args.mattes_dir else None
        rows.append(evaluate(cap, result, mattes if mattes and mattes.exists() else None, args.step))
        print(f"{cap.name}: done", flush=True)
    _print(rows)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
