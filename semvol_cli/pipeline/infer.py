"""The ``infer`` stage: a PVH store (or a capture) + a trained model -> a ``result`` store.

Store layout (format 1, stage ``"result"``)::

    result.zarr/
      volume       (t, c, z, y, x) float32  refined occupancy (the generator's sigmoid output), stored as
                                            uint8 255 p (:mod:`semvol_cli.io.codecs`; older stores float32)
      joints_raw   (t, 26, 3) float64       joints read from the bottleneck, world metres
      joints_lstm  (t, 26, 3) float64       the same after the temporal LSTM (causal window T)
      joints_refined (t, 26, 3) float64     joints_lstm placed again from the views' detection rays by the
                                            joint refiner (:mod:`semvol_cli.models.refiner`), smoothed;
                                            joints_lstm where there is no refiner or no detections
      joints       (t, 26, 3) float64       the final joints: joints_lstm fused with the views' 2D
                                            detections and smoothed (:mod:`semvol_cli.pipeline.fuse`),
                                            or joints_lstm itself where there are none
      origin       (t, 3) float64           world centre of voxel [0, 0, 0] (NaN where absent)
      present      (t,) bool
      frame_index  (t,) int64
      attrs["semvol"]: the PVH store's (channel_names, voxel_size_m, grid_shape, cameras, ...) plus
                       model {path, config, phases_done}, source_pvh, fps, fusion {applied, ...},
                       refiner {applied, path, views, labels, smooth_frames} or {applied: false, reason}

Absent frames keep zeros and NaN joints; the LSTM smooths each run of consecutive present frames
on its own. The fusion reads the labels store the PVH's semantic channels were made from (or the
one given) and the capture's calibration; a store made before the fusion existed has ``joints``
= the LSTM's and no ``joints_lstm``. ``semvol export-mesh`` and ``semvol export-joints`` read it.

The model's PVH options (``pvh`` of ``model.pt``, copied from its training pairs: combine,
outside, ``semantic`` {form, combine, ...} and, with semantic channels, ``labels`` {detector, ...})
say how its input is made. :func:`build_capture_pvh` makes it from a capture (mattes, labels of
the chosen views by the same labeller, PVH); :func:`infer_store` refuses a PVH store made
otherwise, naming the ``build-pvh`` options that make the right one (:func:`rebuild_hint`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from semvol_cli.errors import ModelFileError, NoSubjectError, StoreError
from semvol_cli.geometry.fusion import FusionConfig, segments, smooth_joints
from semvol_cli.imaging.mattes import MatteConfig
from semvol_cli.io.capture import load_capture
from semvol_cli.io.codecs import array_options, create_unit_volume
from semvol_cli.io.model_file import MODEL_FILE, read_model_file
from semvol_cli.io.refiner_file import load_refiner
from semvol_cli.io.schema import PVHMeta
from semvol_cli.io.stores import create_store, lstm_joints_name, open_typed, recorded_path
from semvol_cli.models import build_model, denormalize_joints, quarter_turn_average, smooth_sequence
from semvol_cli.models.augment import check_quarter_turns
from semvol_cli.models.inference import inference_generator
from semvol_cli.models.refiner import refine_sequence
from semvol_cli.pipeline.fuse import (
    ASSUMED_FPS,
    DetectionRays,
    check_labels_views,
    detection_rays,
    fuse_with_labels,
    labels_for_fusion,
    sided_rays,
)
from semvol_cli.pipeline.label import write_label_store
from semvol_cli.pipeline.labellers import DEFAULT_LABELLER, make_labeller
from semvol_cli.pipeline.mattes import write_mattes_store
from semvol_cli.pipeline.plates import read_plate_guide
from semvol_cli.pipeline.pvh import PVHStoreConfig, build_pvh_store
from semvol_cli.pipeline.pvh_people import OthersBlanked, PeopleExclusion
from semvol_cli.profiling import stage
from semvol_cli.resources import GIB, MemoryBudget
from semvol_cli.training.distributed import resolve_device
from semvol_cli.volume.grid import GridConfig
from semvol_cli.volume.pvh import PVHConfig
from semvol_cli.volume.semantic import SemanticConfig, SemanticForm

if TYPE_CHECKING:
    from semvol_cli.geometry.rig import Rig
    from semvol_cli.io.capture import Capture

__all__ = ["DEFAULT_MODEL", "InferResult", "LoadedModel", "build_capture_pvh", "frames_at_once", "infer_store",
           "load_trained", "lstm_joints_name", "model_labeller", "model_pvh_options", "model_semantic",
           "network_memory_bytes", "rebuild_hint", "resolve_model_path"]

#: ``progress(description, total)`` -> a context manager giving ``advance(n)`` (or None)
Progress = Callable[[str, int], AbstractContextManager[Callable[[int], None] | None]]

log = logging.getLogger(__name__)

#: the packaged default model (``cpu`` preset, occupancy + ``parts`` input; docs/training.md,
#: "The shipped default model")
DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "data" / "models" / "volumetric_default.pt"
#: the packaged joint refiner (:mod:`semvol_cli.models.refiner`), used by default where it exists
DEFAULT_REFINER = DEFAULT_MODEL.with_name("refiner_default.pt")
#: Gaussian smoothing of the refined joints' tracks, standard deviation in seconds (the fusion's default)
REFINED_SMOOTH_S = 0.067
#: frames run through the generator at once (on 2 CPU threads the default model's forward took 99, 86 and
#: 84 CPU ms/frame in batches of 16, 32 and 64; the joints move by float rounding only, < 1e-6 m)
CHUNK = 32


@dataclass(frozen=True, kw_only=True)
class LoadedModel:
    model: Any  # VolumetricModel, in eval mode
    path: Path
    grid: dict[str, Any]
    pvh: dict[str, Any]
    phases_done: tuple[str, ...]
    device: Any
    cams: tuple[int, ...] = ()  # input camera counts of its training pairs (empty: not recorded)
    #: the generator folded for inference on the CPU (:func:`~semvol_cli.models.inference.inference_generator`),
    #: which :func:`infer_store` runs; None: the generator itself (``model.generator``, also what trains)
    inference: Any = None

    @property
    def network(self) -> Any:
        """What :func:`infer_store` runs: :attr:`inference`, or the plain generator without one."""
        return self.model.generator if self.inference is None else self.inference


@dataclass(frozen=True, kw_only=True)
class InferResult:
    path: Path
    frames: int
    present: int


def resolve_model_path(model: Path | None) -> Path:
    """``--model``: a run folder (its ``model.pt``), a ``.pt`` file, or the packaged default."""
    if model is None:
        if DEFAULT_MODEL.is_file():
            return DEFAULT_MODEL
        raise ModelFileError("no trained model: pass --model RUN_DIR (train one with `semvol train DATASET -o "
                             "RUN_DIR`; the packaged default model is missing from this install)")
    model = Path(model)
    if model.is_dir():
        if not (model / MODEL_FILE).is_file():
            raise ModelFileError(f"{model} has no {MODEL_FILE}; give a `semvol train` run folder that finished an "
                                 "epoch")
        return model / MODEL_FILE
    if not model.is_file():
        raise ModelFileError(f"--model {model} does not exist; give a `semvol train` run folder or its model.pt")
    return model


def load_trained(model: Path | None, *, device: str = "auto", fast: bool = True) -> LoadedModel:
    """Load a trained model (:func:`resolve_model_path`) onto ``device`` in eval mode.

    With ``fast`` on the CPU, :attr:`LoadedModel.inference` is the generator folded for inference
    (batch normalisations folded, channels-last; 1.6 x fewer CPU ms/frame for the default model, the
    same joints within 1e-6 m: docs/performance.md), which :func:`infer_store` runs; ``fast=False``
    (or a GPU) runs the plain generator. ``model`` is the plain model either way.
    """
    path = resolve_model_path(model)
    data = read_model_file(path)
    dev = resolve_device(device)
    config = data.config
    loaded_pvh = dict(data.pvh)
    semantic = _semantic_of(loaded_pvh)
    made = ["occupancy", *semantic.channel_names()]
    # a model trained on some of the pairs' channels (`TrainOptions.channels`) records them in its grid
    reads = list(data.grid.get("channel_names") or made)
    if "semantic" in loaded_pvh and (config.in_channels != len(reads) or not set(reads) <= set(made)):
        raise ModelFileError(f"{path}: the model reads {config.in_channels} channel(s) ({', '.join(reads)}) but its "
                             f"PVH options (--semantic {semantic.form.value}) make {', '.join(made)}; the file is "
                             "inconsistent, retrain it")
    bad = [k for k, v in data.weights.items() if torch.is_tensor(v) and v.is_floating_point()
           and not bool(torch.isfinite(v).all())]
    if bad:
        raise ModelFileError(f"{path}: {len(bad)} weight tensor(s) are not finite (e.g. {bad[0]}): a diverged run; "
                             "train it again with a lower learning rate")
    net = build_model(config)
    try:
        net.load_state_dict(data.weights)
    except RuntimeError as exc:  # missing, unexpected or mis-shaped weights
        raise ModelFileError(f"{path}: its weights do not fit its own config ({str(exc).splitlines()[0]}); the file "
                             "is damaged or hand-edited: retrain it") from None
    net.to(dev).eval()
    fold = fast and dev.type == "cpu"
    return LoadedModel(model=net, path=path, grid=dict(data.grid), pvh=loaded_pvh,
                       phases_done=data.training.phases_done, device=dev, cams=data.training.cams,
                       inference=inference_generator(net.generator) if fold else None)


def _semantic_of(pvh: dict[str, Any]) -> SemanticConfig:
    return SemanticConfig.from_dict(pvh.get("semantic") or {"form": "none"})


def model_semantic(loaded: LoadedModel) -> SemanticConfig:
    """The semantic channel options the model was trained with (form ``none`` for older models)."""
    return _semantic_of(loaded.pvh)


def model_labeller(loaded: LoadedModel) -> str | None:
    """The labeller of the model's semantic channels (:mod:`semvol_cli.pipeline.labellers`), None without."""
    if model_semantic(loaded).form is SemanticForm.NONE:
        return None
    return str((loaded.pvh.get("labels") or {}).get("detector") or "cpm")


def _channel_names(loaded: LoadedModel) -> list[str]:
    names = loaded.grid.get("channel_names") or ["occupancy", *model_semantic(loaded).channel_names()]
    return list(names)[:loaded.model.config.in_channels]


def rebuild_hint(loaded: LoadedModel) -> str:
    """The ``semvol build-pvh`` options that make a PVH store this model reads."""
    opts = [f"--size {loaded.grid['size_m']:g}", f"--resolution {int(loaded.grid['resolution'])}"]
    if loaded.pvh.get("combine"):
        opts += [f"--combine {loaded.pvh['combine']}", f"--outside {loaded.pvh.get('outside', 'empty')}"]
    sem = model_semantic(loaded)
    labeller = model_labeller(loaded)
    if labeller is None:
        return f"`semvol build-pvh {' '.join(opts)}`"
    opts += [f"--semantic {sem.form.value}", f"--semantic-combine {sem.combine.value}", "--labels LABELS"]
    made = (f"LABELS from `semvol label --detector {labeller} --mattes MATTES`" if labeller != "truth" else
            "LABELS of the ground-truth 2D joints")
    return f"`semvol build-pvh {' '.join(opts)}` ({made}), or give the capture folder to `semvol infer`"


def _check_pvh_store(block: PVHMeta, path: Path, loaded: LoadedModel) -> None:
    """Refuse a PVH store on another grid, with other channels or made with other options."""
    res = int(loaded.grid["resolution"])
    hint = rebuild_hint(loaded)
    if block.grid_shape != (res,) * 3 or abs(block.grid_size_m - loaded.grid["size_m"]) > 1e-6:
        raise StoreError(f"{path}: its grid ({block.grid_size_m} m, {list(block.grid_shape)}) is not the model's "
                         f"({loaded.grid['size_m']} m, {res}³); rebuild it with {hint}")
    names, want = list(block.channel_names), _channel_names(loaded)
    problems = []
    if not set(want) <= set(names):
        problems.append(f"channels {', '.join(names)} (the model reads {', '.join(want)})")
    sem = model_semantic(loaded)
    if sem.form is not SemanticForm.NONE:
        have = block.semantic
        if (have.get("form"), have.get("combine")) != (sem.form.value, sem.combine.value) and not problems:
            problems.append(f"semantic {have.get('form')}/{have.get('combine')} (the model's: "
                            f"{sem.form.value}/{sem.combine.value})")
    have_pvh, want_pvh = block.pvh, loaded.pvh
    for key in ("combine", "outside"):
        if key in want_pvh and key in have_pvh and have_pvh[key] != want_pvh[key]:
            problems.append(f"--{key} {have_pvh[key]} (the model's: {want_pvh[key]})")
    if problems:
        raise StoreError(f"{path} has {'; '.join(problems)}; rebuild it with {hint}")


def model_pvh_options(loaded: LoadedModel) -> tuple[GridConfig, PVHConfig]:
    """The grid (cube size, resolution) and PVH options of the model's training inputs, which a PVH
    store it reads must be built with (:func:`build_capture_pvh`, ``benchmarks/pose2sim_agreement.py``)."""
    grid = GridConfig(size_m=float(loaded.grid["size_m"]), resolution=int(loaded.grid["resolution"]))
    return grid, PVHConfig.from_dict(loaded.pvh) if loaded.pvh.get("combine") else PVHConfig()


def model_reads_keypoints(loaded: LoadedModel) -> bool:
    """Whether the model's semantic channels are made from keypoints (a streamed-samples model), so
    that any detector's labels store feeds them (:func:`build_capture_pvh`)."""
    return (loaded.pvh.get("labels") or {}).get("from") == "keypoints"


def network_memory_bytes(config: Any, frames: int) -> int:
    """Estimated memory of the generator on ``frames`` volumes at once: its input, its output twice (the
    quarter turns' sum) and every encoder and decoder map (float32; encoder maps stay for the skips).

    Parameters
    ----------
    config : ModelConfig
        ``grid``, ``in_channels``, ``out_channels``, ``enc_filters``, ``dec_filters``, ``strides``.
    frames : int
    """
    voxels = int(config.grid) ** 3
    per = (config.in_channels + 2 * config.out_channels) * voxels
    shrink, sizes = 1, []
    for stride in config.strides:
        shrink *= int(stride)
        sizes.append(voxels // shrink ** 3)
    per += sum(f * v for f, v in zip(config.enc_filters, sizes, strict=True))
    per += sum(f * v for f, v in zip(config.dec_filters, reversed(sizes), strict=True))
    return int(frames * per * 4)


def frames_at_once(loaded: LoadedModel, budget: MemoryBudget) -> int:
    """Frames the generator takes at once: :data:`CHUNK`, halved until :func:`network_memory_bytes` fits
    ``budget`` on the CPU (a GPU's memory is its own).

    Raises
    ------
    ConfigError
        When one frame does not fit.
    """
    if str(loaded.device).startswith("cuda"):
        return CHUNK
    cfg, chunk = loaded.model.config, CHUNK
    while chunk > 1 and not budget.fits(network_memory_bytes(cfg, chunk)):
        chunk //= 2
    budget.refuse(network_memory_bytes(cfg, chunk), what=f"the model {loaded.path.name} on one {cfg.grid}³ frame",
                  change="run it on a GPU (--device cuda) or choose a smaller model (--model)")
    return chunk


def build_capture_pvh(cap: Capture, views: Sequence[str], work: Path, *, loaded: LoadedModel,
                      progress: Progress | None = None, label_for_fusion: bool = False,
                      user_labels: Path | None = None, matte_side: int = 0,
                      budget: MemoryBudget | None = None, exclude: PeopleExclusion | None = None) -> Path:
    """The PVH store the model reads, made from a capture in ``work``: mattes of ``views``, their
    labels by the model's labeller when it has semantic channels, and their PVH on the model's
    grid with its options.

    Parameters
    ----------
    cap : Capture
    views : sequence of str
        The cameras to use.
    work : Path
        A folder for the intermediate stores (``mattes.zarr``, ``labels.zarr``, ``pvh.zarr``, and
        ``mattes_guided.zarr`` where plates were estimated without the user's labels).
    loaded : LoadedModel
    progress : callable, optional
        ``progress(description, total)``: a context manager giving ``advance(n)`` per step.
    label_for_fusion : bool
        Label the views with the default detector (``work / "labels.zarr"``) for the fusion of the
        joints even when the model has no semantic channels.
    user_labels : Path, optional
        The user's own labels store (``--labels``). A model whose channels are made from keypoints
        (:func:`model_reads_keypoints`) reads its keypoints for its semantic channels, and the
        model's labeller is not run. A camera without a clean plate has it estimated with these
        detections left out of the median (:func:`~semvol_cli.pipeline.plates.guided_plate`); without
        them, with the labeller's (the mattes are made twice: the labeller's crops need the first).
    matte_side : int
        Compute and store the mattes with the long side of the images reduced to this many pixels, and
        make the PVH (and the label images it samples) at that size (0: full resolution;
        :func:`~semvol_cli.pipeline.mattes.write_mattes_store`).
    budget : MemoryBudget, optional
        The memory each step may take (default: a share of the available memory).
    exclude : PeopleExclusion, optional
        Other people cleared from the mattes and painted over by the clean plate in the frames the
        labeller sees (:class:`~semvol_cli.pipeline.pvh_people.OthersBlanked`), so that its
        detections, the PVH and the fusion see the subject alone (:mod:`~semvol_cli.pipeline.pvh_people`).

    Returns
    -------
    Path
        ``work / "pvh.zarr"``.
    """
    def steps(description: str, total: int):
        return progress(description, total) if progress else nullcontext(None)

    work = Path(work)
    views, n = list(views), len(cap.frames)
    mattes = work / "mattes.zarr"
    guide = None if user_labels is None else read_plate_guide(user_labels, cap, views)  # performer left out
    with steps("mattes", n) as advance:
        first = write_mattes_store(cap, mattes, config=MatteConfig(), cameras=views, advance=advance,
                                   max_side=matte_side, budget=budget, plate_guide=guide, exclude=exclude)
    labeller = model_labeller(loaded)
    labels = made = None
    from_keypoints = labeller is not None and model_reads_keypoints(loaded)
    if from_keypoints and user_labels is not None:
        labels, labeller = Path(user_labels), None
        log.info("semantic channels from the keypoints of %s", labels)
    if labeller is not None or (label_for_fusion and labels is None):
        name = labeller or DEFAULT_LABELLER
        made = work / "labels.zarr"
        backend = make_labeller(name, capture_root=cap.root)
        if exclude is not None:  # the labeller sees the subject alone, its crops and the fusion too
            backend = OthersBlanked(backend, exclude=exclude, rig=cap.rig, plate=cap.clean_plate)
        with steps(f"label ({name})", n) as advance:
            write_label_store(cap, mattes, made, backend=backend,
                              cameras=views, advance=advance,
                              max_memory=None if budget is None or budget.limit is None else budget.limit / GIB)
        if labeller is not None:
            labels = made
            _warn_other_weights(loaded, open_typed(labels, "labels")[1].detector)
    if guide is None and first.estimated_plates and made is not None:
        mattes = work / "mattes_guided.zarr"
        with steps("mattes (plates without the performer)", n) as advance:
            write_mattes_store(cap, mattes, config=MatteConfig(), cameras=views, advance=advance,
                               max_side=matte_side, budget=budget, exclude=exclude,
                               plate_guide=read_plate_guide(made, cap, views))
        log.info("no clean plate for %s: plates estimated again with %s's detections left out (%s)",
                 ", ".join(first.estimated_plates), made.name, mattes)
    grid, pvh_cfg = model_pvh_options(loaded)
    pvh = work / "pvh.zarr"
    with steps(f"build-pvh ({len(views)} views)", n) as advance:
        config = PVHStoreConfig(views=views, grid_config=grid, pvh_config=pvh_cfg, labels_path=labels,
                                semantic=model_semantic(loaded), labels_from_keypoints=from_keypoints,
                                exclude=exclude)  # recorded (people_mask); the mattes are cleared already
        build_pvh_store(cap.rig, mattes, pvh, config, advance=advance, capture_path=str(cap.root),
                        made_from=cap.provenance, budget=budget)
    return pvh


def _warn_other_camera_count(block: PVHMeta, path: Path, loaded: LoadedModel) -> None:
    """A warning when the PVH has another number of views than the model's training inputs."""
    n = len(block.cameras)
    if loaded.cams and n and n not in loaded.cams:
        trained = "/".join(map(str, loaded.cams))
        log.warning("%s has %d views but %s was trained on %s-camera inputs only: its joints and refined volume "
                    "may be worse than with %s views (with more views, mesh the input PVH itself; docs/results.md)",
                    path, n, loaded.path.name, trained, trained)


def _warn_other_weights(loaded: LoadedModel, used: dict[str, Any]) -> None:
    trained = (loaded.pvh.get("labels") or {}).get("sha256")
    if trained and used.get("sha256") and used["sha256"] != trained:
        log.warning("the model was trained on labels of %s weights %s (sha256 %.12s), these come from %s "
                    "(sha256 %.12s); its semantic channels may differ", used.get("name"),
                    loaded.pvh["labels"].get("model"), trained, used.get("model"), used["sha256"])


def infer_store(pvh_path: Path, out: Path, *, loaded: LoadedModel, overwrite: bool = False,
                fps: float | None = None, advance: Callable[[int], None] | None = None,
                fusion: FusionConfig | None = FusionConfig(), labels: Path | None = None,
                rig: Rig | None = None, calibration: Path | None = None, turns: int = 1,
                budget: MemoryBudget | None = None, refine: bool | Path = True) -> InferResult:
    """Run the model on every frame of a PVH store and write a result store (module notes).

    Parameters
    ----------
    pvh_path : Path
        A ``pvh`` store on the model's grid (resolution and cube size), with its channels and PVH
        options (refused otherwise, with the ``build-pvh`` options to rebuild it).
    out : Path
    loaded : LoadedModel
    fps : float, optional
        Recorded for ``export-joints --format trc``.
    advance : callable, optional
        Called with the number of frames done after each chunk.
    fusion : FusionConfig or None
        How ``joints`` fuses the LSTM's joints with the views' 2D detections; None writes the
        LSTM's (``semvol infer --no-fuse``).
    labels : Path, optional
        The labels store of the detections (default: the one the PVH's semantic channels were
        made from; without one, ``joints`` is the LSTM's and the log says so).
    rig : Rig, optional
        The capture's calibration sized as the labelled frames (default: the calibration of the
        capture the PVH store records).
    calibration : Path, optional
        Without ``rig``: the calibration file of the recorded capture, if not its own.
    turns : int
        Test-time augmentation: the network's volume and joints averaged over this many quarter
        turns of the input about the vertical (1 to 4; :func:`~semvol_cli.models.quarter_turn_average`),
        ``turns`` times the network's time.
    budget : MemoryBudget, optional
        The memory the run may take (default: a share of the available memory): on the CPU the
        generator takes fewer frames at once to fit (:func:`network_memory_bytes`), and a model whose
        one frame does not fit is refused before any frame runs.
    refine : bool or Path
        Place the LSTM's joints again from the views' detection rays with the joint refiner
        (:mod:`semvol_cli.models.refiner`): True, the packaged one where it exists; a path, that
        refiner file; False, not (``joints_refined`` is then the LSTM's). The fusion starts from
        the LSTM's joints either way (from the refined ones it was 0.4-0.8 mm worse, docs/model.md).
    """
    turns = check_quarter_turns(turns, name="--tta")
    refiner = _load_refiner(refine)

    src, block = open_typed(pvh_path, "pvh", arrays=("pvh",))
    net = loaded.model
    cfg = net.config
    res = int(loaded.grid["resolution"])
    present = np.asarray(src["present"][:])
    if present.size and not present.any():  # before the model's checks: no model makes a subject out of nothing
        raise NoSubjectError(f"{pvh_path}: no subject in any of its {present.size} frame(s) (build-pvh found none), "
                             "nothing to infer; check the mattes and the calibration (`semvol inspect`), then run "
                             "`semvol build-pvh` again")
    _check_pvh_store(block, Path(pvh_path), loaded)
    chunk = frames_at_once(loaded, budget or MemoryBudget.from_option())
    _warn_other_camera_count(block, Path(pvh_path), loaded)
    if fusion is not None and labels is not None:  # refuse a wrong --labels before the network runs
        check_labels_views(labels, list(block.cameras))
    names = list(block.channel_names)
    reads = [names.index(c) for c in _channel_names(loaded)]  # the model's channels, by name
    prefix = reads == list(range(len(reads)))
    pv = src["pvh"]
    origin = np.asarray(src["origin"][:])
    frames = np.asarray(src["frame_index"][:])
    n = len(frames)
    _check_origins(Path(pvh_path), present, origin, frames)
    vs = block.voxel_size_m
    attrs = block.stage_attrs() | {"channel_names": [names[i] for i in reads][:cfg.out_channels],
                    "source_pvh": recorded_path(pvh_path), "fps": fps,
                    "model": {"path": str(loaded.path), "config": cfg.to_dict(),
                              "phases_done": list(loaded.phases_done), "quarter_turns": turns},
                    "joints_units": "world metres (x, y, z), Z up; NaN where absent"}
    with create_store(out, stage="result", overwrite=overwrite, attrs=attrs) as g:
        g_res = create_unit_volume(g, "volume", shape=(n, cfg.out_channels, res, res, res),
                                   chunks=(1, 1, res, res, res), dimension_names=("t", "c", "z", "y", "x"))
        norm = np.full((n, cfg.n_joints, 3), np.nan)
        with torch.no_grad():
            for b0 in range(0, n, chunk):
                b1 = min(n, b0 + chunk)
                sel = np.flatnonzero(present[b0:b1]) + b0
                if len(sel):
                    with stage("read stores"):
                        block_in = pv[b0:b1, :len(reads)] if prefix else np.asarray(pv[b0:b1])[:, reads]
                        x_np = np.asarray(block_in, dtype=np.float32)[sel - b0]
                    if not np.isfinite(x_np).all():
                        first = int(frames[sel[np.flatnonzero(~np.isfinite(x_np).reshape(len(sel), -1).all(1))[0]]])
                        raise StoreError(f"{pvh_path}: frame {first} has values that are not finite (NaN or "
                                         "infinite); the store is damaged: build it again with `semvol build-pvh`")
                    x = torch.from_numpy(x_np)
                    with stage("network"):
                        volume, joints = quarter_turn_average(loaded.network, x.to(loaded.device), turns)
                        vol = np.zeros((b1 - b0, cfg.out_channels, res, res, res), dtype=np.float32)
                        vol[sel - b0] = volume.cpu().numpy()
                        norm[sel] = joints.cpu().double().numpy()
                    with stage("write"):
                        g_res[b0:b1] = vol
                if advance:
                    advance(b1 - b0)
        with stage("lstm"):
            raw, smooth = _world_joints(loaded, norm, origin, present, vs, res)
        # the labels store's rays that the refiner and the fusion read, read and sided once for both
        detections = (None if refiner is None and fusion is None else
                      _detections(block, frames, smooth, labels=labels, rig=rig, calibration=calibration,
                                  fusion=fusion))
        with stage("refine"):
            refined, refine_record = _refined_joints(refiner, smooth, frames, detections, fps=fps)
        with stage("fusion"):
            final, record = _final_joints(smooth, frames, fusion=fusion, detections=detections, fps=fps)
        g.attrs["semvol"] = {**dict(g.attrs["semvol"]), "fusion": record, "refiner": refine_record}
        with stage("write"):
            _write_frame_arrays(g, (("joints_raw", raw, ("t", "joint", "xyz")),
                                    ("joints_lstm", smooth, ("t", "joint", "xyz")),
                                    ("joints_refined", refined, ("t", "joint", "xyz")),
                                    ("joints", final, ("t", "joint", "xyz")),
                                    ("origin", origin, ("t", "xyz")), ("present", present, ("t",)),
                                    ("frame_index", frames, ("t",))))
    log.info("read %s (%d frames, %d with a subject); wrote %s", pvh_path, n, int(present.sum()), out)
    return InferResult(path=Path(out), frames=n, present=int(present.sum()))


def _check_origins(pvh_path: Path, present: np.ndarray, origin: np.ndarray, frames: np.ndarray) -> None:
    """A :class:`StoreError` if a present frame's ``(3,)`` grid origin (of ``(t, 3)``) is not finite."""
    bad = np.flatnonzero(present & ~np.all(np.isfinite(origin), axis=-1))
    if bad.size:
        more = f" and {bad.size - 1} more" if bad.size > 1 else ""
        raise StoreError(f"{pvh_path}: the grid origin of frame {int(frames[bad[0]])}{more} is not finite; the "
                         "store is damaged: build it again with `semvol build-pvh`")


def _write_frame_arrays(group: Any, arrays: Sequence[tuple[str, np.ndarray, tuple[str, ...]]]) -> None:
    """Write the per-frame arrays ``(name, data, dimension names)`` of a result store, each in one chunk."""
    for name, data, dims in arrays:
        # float arrays read NaN ("absent") where a chunk file is lost, not a joint at the world origin
        fill = np.nan if np.issubdtype(data.dtype, np.floating) else 0
        chunks = data.shape if data.shape[0] else (1,) * data.ndim
        group.create_array(name, shape=data.shape, chunks=chunks, dtype=data.dtype, fill_value=fill,
                           dimension_names=dims, **array_options())[:] = data


def _world_joints(loaded: LoadedModel, norm: np.ndarray, origin: np.ndarray, present: np.ndarray, vs: float,
                  res: int) -> tuple[np.ndarray, np.ndarray]:
    """World joints of the network (``joints_raw``) and after the LSTM over each run of present frames
    (``joints_lstm``), from its normalised ``(t, 26, 3)`` joints and the grids' origins."""
    net = loaded.model
    raw, smooth = np.full_like(norm, np.nan), np.full_like(norm, np.nan)
    half = vs * res / 2.0
    for s0, s1 in segments(present):
        seg_o = torch.from_numpy(origin[s0:s1])
        offsets = (seg_o + vs * (res - 1) / 2.0) / half
        sm = smooth_sequence(net.temporal.double().cpu(), torch.from_numpy(norm[s0:s1]), offsets=offsets)
        smooth[s0:s1] = denormalize_joints(sm, seg_o, vs, res).numpy()
        raw[s0:s1] = denormalize_joints(torch.from_numpy(norm[s0:s1]), seg_o, vs, res).numpy()
    net.temporal.float().to(loaded.device)
    return raw, smooth


def _load_refiner(refine: bool | Path) -> tuple[Any, Path] | None:
    """The refiner ``infer_store``'s ``refine`` asks for, and its file (None: no refinement)."""
    if refine is False:
        return None
    path = DEFAULT_REFINER if refine is True else Path(refine)
    if refine is True and not path.is_file():
        return None
    # channels-last 3D convolutions: 42 -> 26 ms a frame from 2 views on one core, the same joints to 1e-7 m
    return load_refiner(path)[0].to(memory_format=torch.channels_last_3d), path


@dataclass(frozen=True, kw_only=True)
class _Detections:
    """What the refiner and the fusion read, found once for both (:func:`_detections`)."""

    labels: Path | None  # the labels store
    rig: Rig | None = None  # the capture's calibration
    reason: str | None = None  # why they cannot be used (None if they can)
    rays: DetectionRays | None = None  # its rays of the result's views, sided by the LSTM's joints
    sides: dict[str, Any] | None = None  # sided_rays' record


def _detections(block: PVHMeta, frames: np.ndarray, prior: np.ndarray, *, labels: Path | None, rig: Rig | None,
                calibration: Path | None, fusion: FusionConfig | None) -> _Detections:
    """The labels store (the given one, else the one the PVH's channels were made from) and its rays of the
    result's views at ``frames``, with the views' limb chains the ``(T, 26, 3)`` LSTM joints ``prior``
    exchange exchanged (:func:`~semvol_cli.pipeline.fuse.sided_rays` by ``fusion``'s sides, the default's
    without a fusion), read once for the refiner and the fusion; or why they cannot be used.

    Where the fusion is on and the user gave the labels or the calibration file, a missing calibration
    raises (:func:`_recorded_rig`)."""
    given = labels is not None
    labels = Path(labels) if given else labels_for_fusion(block)
    if labels is None:
        return _Detections(labels=None, reason="no labels store")
    if rig is None:
        required = fusion is not None and (given or calibration is not None)
        rig = _recorded_rig(block, required=required, calibration=calibration)
        if rig is None:
            return _Detections(labels=labels, reason="the capture's calibration was not found")
    rays, sides = sided_rays(detection_rays(labels, rig=rig, views=list(block.cameras), frames=frames), prior,
                             rig=rig, config=fusion)
    return _Detections(labels=labels, rig=rig, rays=rays, sides=sides)


def _refined_joints(refiner: tuple[Any, Path] | None, smooth: np.ndarray, frames: np.ndarray,
                    detections: _Detections | None, *, fps: float | None = None) -> tuple[np.ndarray, dict[str, Any]]:
    """``joints_refined`` of the result store (the LSTM's where no refiner or no detections) and its record.

    ``detections``: :func:`_detections`' answer, whose rays have the views' limb chains the LSTM's joints
    exchange exchanged as the fusion reads them (2-view renders 70.4 -> 69.3 mm). The refiner places each
    frame's joints on its own; its tracks are then smoothed with a Gaussian of :data:`REFINED_SMOOTH_S`
    seconds (at ``fps``, else :data:`~semvol_cli.pipeline.fuse.ASSUMED_FPS`), continued as straight lines
    beyond a run's ends (a steady motion is not held back there).
    """
    if refiner is None or detections is None:
        return smooth, {"applied": False, "reason": "no refiner (--no-refine, or none packaged)"}
    if detections.reason is not None:
        return smooth, {"applied": False, "reason": detections.reason}
    model, path = refiner
    labels, rays = detections.labels, detections.rays
    refined = refine_sequence(model, smooth, rays.centres, rays.directions, rays.keypoints[..., 2])
    step = float(np.median(np.diff(frames))) if len(frames) > 1 else 1.0
    sigma = REFINED_SMOOTH_S * float(fps or ASSUMED_FPS) / max(step, 1.0)
    refined = smooth_joints(refined, sigma, ends="line")
    moved = np.linalg.norm(refined - smooth, axis=-1)
    log.info("joints refined from the rays of %s (%s): moved %.0f mm on average", labels, ", ".join(rays.views),
             float(np.nanmean(moved)) * 1000 if np.isfinite(moved).any() else 0.0)
    return refined, {"applied": True, "path": str(path), "views": list(rays.views), "labels": str(labels),
                     "smooth_frames": round(sigma, 3), "sides": detections.sides}


def _final_joints(smooth: np.ndarray, frames: np.ndarray, *, fusion: FusionConfig | None,
                  detections: _Detections | None, fps: float | None) -> tuple[np.ndarray, dict[str, Any]]:
    """``joints`` of the result store and the ``fusion`` record of its attrs (``detections``: :func:`_detections`')."""
    if fusion is None or detections is None:
        log.info("joints: the LSTM's (fusion with the 2D detections switched off)")
        return smooth, {"applied": False, "reason": "switched off (--no-fuse)"}
    if detections.labels is None:
        log.info("joints: the LSTM's (the PVH records no 2D detections to fuse with; pass --labels LABELS)")
    if detections.reason is not None:
        return smooth, {"applied": False, "reason": detections.reason}
    res = fuse_with_labels(smooth, frames, labels=detections.labels, rig=detections.rig, views=detections.rays.views,
                           config=fusion, fps=fps, sided=(detections.rays, detections.sides))
    return res.joints, {"applied": True, **res.record}


def _recorded_rig(block: PVHMeta, *, required: bool, calibration: Path | None = None) -> Rig | None:
    """The calibration of the capture a PVH store records, sized as its frames (None if gone)."""
    capture = block.capture
    if not capture or not Path(capture).is_dir():
        msg = (f"the PVH store records no capture folder ({capture or 'none'}) whose calibration the fusion "
               "with the 2D detections needs")
        if required:
            raise StoreError(f"{msg}; run `semvol infer` on the capture folder instead")
        log.warning("joints: the LSTM's, not fused: %s", msg)
        return None
    with load_capture(Path(capture), calibration=calibration, frames=slice(0, 1)) as cap:
        return cap.rig
