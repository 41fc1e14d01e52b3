"""The ``infer`` stage: a PVH store (or a capture) + a trained model -> a ``result`` store.

Store layout (format 1, stage ``"result"``)::

    result.zarr/
      volume       (t, c, z, y, x) float32  refined occupancy (the generator's sigmoid output)
      joints_raw   (t, 26, 3) float64       joints read from the bottleneck, world metres
      joints       (t, 26, 3) float64       the same after the temporal LSTM (causal window T)
      origin       (t, 3) float64           world centre of voxel [0, 0, 0] (NaN where absent)
      present      (t,) bool
      frame_index  (t,) int64
      attrs["semvol"]: the PVH store's (channel_names, voxel_size_m, grid_shape, cameras, ...) plus
                       model {path, config, phases_done}, source_pvh, fps

Absent frames keep zeros and NaN joints; the LSTM smooths each run of consecutive present frames
on its own. ``semvol export-mesh`` and ``semvol export-joints`` read it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.errors import ConfigError, StoreError

__all__ = ["DEFAULT_MODEL", "InferResult", "LoadedModel", "infer_store", "load_trained", "resolve_model_path"]

log = logging.getLogger(__name__)

#: the packaged default model (not shipped yet)
DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "data" / "models" / "volumetric_default.pt"
#: frames run through the generator at once
CHUNK = 16


@dataclass(frozen=True, kw_only=True)
class LoadedModel:
    model: Any  # VolumetricModel, in eval mode
    path: Path
    grid: dict[str, Any]
    pvh: dict[str, Any]
    phases_done: tuple[str, ...]
    device: Any


@dataclass(frozen=True, kw_only=True)
class InferResult:
    path: Path
    frames: int
    present: int


def resolve_model_path(model: Path | None) -> Path:
    """``--model``: a run folder (its ``model.pt``), a ``.pt`` file, or the packaged default."""
    from semvol_cli.stages.train import MODEL_FILE

    if model is None:
        if DEFAULT_MODEL.is_file():
            return DEFAULT_MODEL
        raise ConfigError("no trained model: pass --model RUN_DIR (train one with `semvol train DATASET -o RUN_DIR`; "
                          "no packaged default model ships yet)")
    model = Path(model)
    if model.is_dir():
        if not (model / MODEL_FILE).is_file():
            raise ConfigError(f"{model} has no {MODEL_FILE}; give a `semvol train` run folder that finished an epoch")
        return model / MODEL_FILE
    if not model.is_file():
        raise ConfigError(f"--model {model} does not exist; give a `semvol train` run folder or its model.pt")
    return model


def load_trained(model: Path | None, *, device: str = "auto") -> LoadedModel:
    """Load a trained model (:func:`resolve_model_path`) onto ``device`` in eval mode."""
    import torch

    from semvol_cli.models import ModelConfig, build_model
    from semvol_cli.stages.train import resolve_device

    path = resolve_model_path(model)
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds
        raise ConfigError(f"{path} is not a semvol model file ({type(exc).__name__}); give a `semvol train` "
                          "run folder") from None
    if not isinstance(data, dict) or data.get("kind") not in ("semvol-volumetric-model", "semvol-checkpoint"):
        raise ConfigError(f"{path} is not a semvol model file; give a `semvol train` run folder")
    dev = resolve_device(device)
    net = build_model(ModelConfig.from_dict(data["config"]))
    net.load_state_dict(data["model"])
    net.to(dev).eval()
    return LoadedModel(model=net, path=path, grid=dict(data["grid"]), pvh=dict(data.get("pvh") or {}),
                       phases_done=tuple(data.get("phases_done", ())), device=dev)


def _segments(present: np.ndarray) -> list[tuple[int, int]]:
    out, start = [], None
    for i, p in enumerate(list(present) + [False]):
        if p and start is None:
            start = i
        elif not p and start is not None:
            out.append((start, i))
            start = None
    return out


def infer_store(pvh_path: Path, out: Path, *, loaded: LoadedModel, overwrite: bool = False,
                fps: float | None = None, advance: Callable[[int], None] | None = None) -> InferResult:
    """Run the model on every frame of a PVH store and write a result store (module notes).

    Parameters
    ----------
    pvh_path : Path
        A ``pvh`` store on the model's grid (resolution and cube size) and channels.
    out : Path
    loaded : LoadedModel
    fps : float, optional
        Recorded for ``export-joints --format trc``.
    advance : callable, optional
        Called with the number of frames done after each chunk.
    """
    import torch

    from semvol_cli.io.stores import create_store, open_store, semvol_attrs
    from semvol_cli.models import denormalize_joints, smooth_sequence

    src = open_store(pvh_path, stage="pvh")
    block = semvol_attrs(src)
    net = loaded.model
    cfg = net.config
    res = int(loaded.grid["resolution"])
    if tuple(block["grid_shape"]) != (res,) * 3 or abs(float(block["grid_size_m"]) - loaded.grid["size_m"]) > 1e-6:
        raise StoreError(f"{pvh_path}: its grid ({block['grid_size_m']} m, {block['grid_shape']}) is not the model's "
                         f"({loaded.grid['size_m']} m, {res}³); rebuild it with --size {loaded.grid['size_m']} "
                         f"--resolution {res}")
    names = list(block["channel_names"])
    if len(names) < cfg.in_channels:
        raise StoreError(f"{pvh_path} has {len(names)} channel(s) but the model reads {cfg.in_channels}; build the "
                         "PVH with the model's channels")
    pv = src["pvh"]
    origin = np.asarray(src["origin"][:])
    present = np.asarray(src["present"][:])
    frames = np.asarray(src["frame_index"][:])
    n = len(frames)
    vs = float(block["voxel_size_m"])
    keep = {k: v for k, v in block.items() if k not in ("format", "stage", "complete", "software")}
    attrs = keep | {"channel_names": names[:cfg.out_channels], "source_pvh": str(pvh_path), "fps": fps,
                    "model": {"path": str(loaded.path), "config": cfg.to_dict(),
                              "phases_done": list(loaded.phases_done)},
                    "joints_units": "world metres (x, y, z), Z up; NaN where absent"}
    raw = np.full((n, cfg.n_joints, 3), np.nan)
    with create_store(out, stage="result", overwrite=overwrite, attrs=attrs) as g:
        g_res = g.create_array("volume", shape=(n, cfg.out_channels, res, res, res),
                               chunks=(1, 1, res, res, res), dtype="float32", fill_value=0.0,
                               dimension_names=("t", "c", "z", "y", "x"))
        norm = np.full((n, cfg.n_joints, 3), np.nan)
        with torch.no_grad():
            for b0 in range(0, n, CHUNK):
                b1 = min(n, b0 + CHUNK)
                sel = np.flatnonzero(present[b0:b1]) + b0
                if len(sel):
                    x = torch.from_numpy(np.asarray(pv[b0:b1, :cfg.in_channels], dtype=np.float32)[sel - b0])
                    o = net.generator(x.to(loaded.device))
                    vol = np.zeros((b1 - b0, cfg.out_channels, res, res, res), dtype=np.float32)
                    vol[sel - b0] = o.volume.cpu().numpy()
                    g_res[b0:b1] = vol
                    norm[sel] = o.joints.cpu().double().numpy()
                if advance:
                    advance(b1 - b0)
        smooth = np.full_like(norm, np.nan)
        half = vs * res / 2.0
        for s0, s1 in _segments(present):
            seg_o = torch.from_numpy(origin[s0:s1])
            offsets = (seg_o + vs * (res - 1) / 2.0) / half
            sm = smooth_sequence(net.temporal.double().cpu(), torch.from_numpy(norm[s0:s1]), offsets=offsets)
            smooth[s0:s1] = denormalize_joints(sm, seg_o, vs, res).numpy()
            raw[s0:s1] = denormalize_joints(torch.from_numpy(norm[s0:s1]), seg_o, vs, res).numpy()
        net.temporal.float().to(loaded.device)
        for name, data, dims in (("joints_raw", raw, ("t", "joint", "xyz")), ("joints", smooth, ("t", "joint", "xyz")),
                                 ("origin", origin, ("t", "xyz")), ("present", present, ("t",)),
                                 ("frame_index", frames, ("t",))):
            g.create_array(name, shape=data.shape, chunks=data.shape if n else (1,) * data.ndim, dtype=data.dtype,
                           dimension_names=dims)[:] = data
    log.info("read %s (%d frames, %d with a subject); wrote %s", pvh_path, n, int(present.sum()), out)
    return InferResult(path=Path(out), frames=n, present=int(present.sum()))
