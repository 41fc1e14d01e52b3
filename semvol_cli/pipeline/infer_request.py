"""What ``semvol infer`` asks, parsed and checked, and its one run: a PVH store, or a capture folder
whose mattes, labels and PVH are made first, through the model (:mod:`semvol_cli.pipeline.infer`).

:meth:`InferRequest.from_options` refuses a bad option value in one line naming its flag;
:func:`run_infer` loads the model and writes the result store.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from semvol_cli.errors import ConfigError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.fusion import AUTO, FUSION_SIDES, FusionConfig
from semvol_cli.geometry.sanity import rig_target
from semvol_cli.io.atomic import output_lock, work_dir
from semvol_cli.io.capture import Capture, load_capture
from semvol_cli.io.refiner_file import load_refiner
from semvol_cli.io.stores import check_output_path, open_typed
from semvol_cli.models.augment import check_quarter_turns
from semvol_cli.pipeline.fuse import check_labels_views
from semvol_cli.pipeline.infer import (
    InferResult,
    LoadedModel,
    build_capture_pvh,
    frames_at_once,
    infer_store,
    load_trained,
    model_pvh_options,
)
from semvol_cli.pipeline.mattes import AUTO_SIDE, auto_matte_side, parse_matte_side
from semvol_cli.pipeline.pvh import check_pvh_size
from semvol_cli.pipeline.pvh_people import PeopleExclusion, every_person, people_outputs
from semvol_cli.pipeline.selection import choose_views, parse_frames
from semvol_cli.profiling import stage
from semvol_cli.progress import Progress
from semvol_cli.resources import MemoryBudget

__all__ = ["InferRequest", "parse_fuse_weight", "person_requests", "run_infer", "run_infer_people"]

log = logging.getLogger(__name__)


def parse_fuse_weight(text: str) -> float | str:
    """``--fuse-weight``: ``auto`` or a number > 0."""
    if text.strip().lower() == AUTO:
        return AUTO
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"--fuse-weight {text!r}: give a number > 0 (per m²) or {AUTO}") from None
    if not value > 0 or value == float("inf"):
        raise ConfigError(f"--fuse-weight {text!r}: give a number > 0 (per m²) or {AUTO}")
    return value


@dataclass(frozen=True, kw_only=True)
class InferRequest:
    """A checked ``semvol infer`` request (``semvol_cli.api.infer`` makes one from Python values).

    The views (``cams``, ``start_view``, ``views``) and ``frames`` stay the option text:
    :func:`run_infer` resolves them against the capture (a PVH store has its own).
    ``fusion`` is None with ``--no-fuse``. ``matte_side`` is a number of pixels (0: full resolution)
    or ``"auto"`` (:func:`~semvol_cli.pipeline.mattes.auto_matte_side`, resolved against the capture's
    calibration). Made, it has checked the output path (first), ``tta`` and ``matte_side``.
    ``people`` (``--people-joints``) holds every person's joints CSV: :func:`run_infer_people` writes
    one result store per person (:func:`person_requests`), ``output`` names them and is not itself written.
    ``refine`` is True for the packaged joint refiner, a path for a refiner file, False for none.
    """

    input: Path
    output: Path
    model: Path | None
    device: str
    calibration: Path | None
    cams: int | None
    start_view: str | None
    views: str | None
    frames: str | None
    fusion: FusionConfig | None
    tta: int
    labels: Path | None
    overwrite: bool
    matte_side: int | str = AUTO_SIDE
    budget: MemoryBudget = field(default_factory=MemoryBudget.from_option)
    exclude: PeopleExclusion | None = None
    people: tuple[Path, ...] = ()
    refine: bool | Path = True

    def __post_init__(self) -> None:
        if self.people and self.exclude is not None:
            raise ConfigError(f"--people-joints {self.people[0]}: give either every person's joints (--people-joints) "
                              "or the subject's and the others' (--subject-joints, --other-joints), not both")
        if not self.people:
            check_output_path(self.output, overwrite=self.overwrite, folder=True, replaces="store:result")
        check_quarter_turns(self.tta, name="--tta")
        if parse_matte_side(self.matte_side) != self.matte_side:
            raise ConfigError(f"--matte-side {self.matte_side!r}: give {AUTO_SIDE!r} or a number of pixels as an int")

    @classmethod
    def from_options(cls, *, input: Path, output: Path, model: Path | None, cams: int | None,
                     start_view: str | None, views: str | None, frames: str | None, device: str,
                     calibration: Path | None, fuse: bool, fuse_weight: str, fuse_agree: float, smooth_s: float,
                     fuse_sides: str, gap_fill_s: float, lone_ray_m: float, tta: int, labels: Path | None,
                     overwrite: bool, matte_side: int | str = AUTO_SIDE, max_memory: float | None = None,
                     subject_joints: Path | None = None, other_joints: Sequence[Path] = (),
                     people_joints: Sequence[Path] = (), refine: bool = True,
                     refiner: Path | None = None) -> InferRequest:
        """Parse and check the option values (each error names its flag)."""
        if fuse_sides not in FUSION_SIDES:
            raise ConfigError(f"--fuse-sides {fuse_sides!r}: choose {' or '.join(FUSION_SIDES)}")
        if refiner is not None and not refine:
            raise ConfigError("--refiner with --no-refine: give one of them")
        if refiner is not None:
            load_refiner(Path(refiner))  # a missing or foreign file refused before any stage runs
        fusion = (FusionConfig(prior_weight=parse_fuse_weight(fuse_weight), agree_m=fuse_agree, smooth_s=smooth_s,
                               sides=fuse_sides, gap_fill_s=gap_fill_s, lone_ray_m=lone_ray_m) if fuse else None)
        return cls(input=input, output=output, model=model, device=device, calibration=calibration, cams=cams,
                   start_view=start_view, views=views, frames=frames, fusion=fusion, tta=tta, labels=labels,
                   overwrite=overwrite, matte_side=parse_matte_side(matte_side),
                   budget=MemoryBudget.from_option(max_memory),
                   exclude=PeopleExclusion.from_options(subject_joints, other_joints),
                   people=tuple(Path(p) for p in people_joints),
                   refine=Path(refiner) if refiner is not None else bool(refine))


def _infer_pvh_store(request: InferRequest, loaded: LoadedModel, progress: Progress) -> InferResult:
    """The model on a PVH store: no view or frame choice applies."""
    if request.cams is not None or request.views is not None:
        raise ConfigError("--cams/--views apply to a capture folder; a PVH store already has its views")
    if request.exclude is not None:
        raise ConfigError("--subject-joints/--other-joints apply to a capture folder; for a PVH store, give them "
                          "to `semvol build-pvh`")
    if request.frames is not None:
        raise ConfigError("--frames applies to a capture folder; a PVH store already has its frames (build "
                          "one of fewer with `semvol build-pvh --frames`)")
    src, meta = open_typed(request.input, "pvh", arrays=("pvh",))
    n = src["frame_index"].shape[0]
    if request.labels is not None and request.fusion is not None:
        check_labels_views(request.labels, list(meta.cameras))
    with progress("infer", n) as advance:
        return infer_store(request.input, request.output, loaded=loaded, overwrite=request.overwrite,
                           advance=advance, fusion=request.fusion, labels=request.labels,
                           calibration=request.calibration, turns=request.tta, budget=request.budget,
                           refine=request.refine)


def _infer_capture(request: InferRequest, loaded: LoadedModel, progress: Progress) -> InferResult:
    """The model on a capture folder: its PVH (and labels) made first in a temporary folder beside the output."""
    frames, labels, output, fusion = request.frames, request.labels, request.output, request.fusion
    sel = None if frames is None else (lambda n: parse_frames(frames, n))
    with stage("read+decode"):
        opened = load_capture(request.input, calibration=request.calibration, frames=sel)
    with opened as cap:
        fps, n = cap.fps, len(cap.frames)
        if request.exclude is not None:
            request.exclude.check_frames(cap.frames, take=request.input, frame_count=cap.frame_count)
        chosen = choose_views(cap.rig, request.cams, request.start_view, request.views, default=2)
        if labels is not None and fusion is not None:
            check_labels_views(labels, chosen)
        grid, _ = model_pvh_options(loaded)  # the PVH the capture's views make, before any of it is made
        cams = [cap.rig[name] for name in chosen]
        check_pvh_size(grid.resolution, loaded.model.config.in_channels, cameras=len(cams),
                       image_px=max(int(c.size[0]) * int(c.size[1]) for c in cams), budget=request.budget)
        with output_lock(output), work_dir(output) as tmp:  # one writer for the whole run, not only its last step
            pvh = build_capture_pvh(cap, chosen, Path(tmp), loaded=loaded, progress=progress,
                                    label_for_fusion=fusion is not None and labels is None, user_labels=labels,
                                    matte_side=_matte_side(request.matte_side, cap, cams, grid.voxel_size),
                                    budget=request.budget, exclude=request.exclude)
            made = Path(tmp) / "labels.zarr"
            with progress("infer", n) as advance:
                return infer_store(pvh, output, loaded=loaded, overwrite=request.overwrite, fps=fps,
                                   advance=advance, fusion=fusion, labels=labels or (made if made.exists() else None),
                                   rig=cap.rig, turns=request.tta, budget=request.budget, refine=request.refine)


def _matte_side(option: int | str, cap: Capture, cams: list[Camera], voxel_m: float) -> int:
    """The long side (px, 0: full resolution) the mattes of ``cams`` are computed at for ``--matte-side``."""
    if option != AUTO_SIDE:
        return int(option)
    side = auto_matte_side(cams, voxel_m, point=rig_target(list(cap.rig)))
    log.info("--matte-side auto: %s (%.0f mm voxels)", f"mattes at {side} px" if side else "mattes at full resolution",
             1000 * voxel_m)
    return side


def _load(request: InferRequest) -> LoadedModel:
    with stage("load model"):
        loaded = load_trained(request.model, device=request.device)
    frames_at_once(loaded, request.budget)  # a model one frame of which does not fit, before any work
    return loaded


def run_infer(request: InferRequest, *, progress: Progress) -> InferResult:
    """Load the model and write the result store of ``request.input`` (a PVH store or a capture folder)."""
    if request.people:
        raise ConfigError("--people-joints writes one result store per person: run it with run_infer_people")
    loaded = _load(request)
    if (request.input / "zarr.json").is_file():
        return _infer_pvh_store(request, loaded, progress)
    return _infer_capture(request, loaded, progress)


def person_requests(request: InferRequest) -> list[InferRequest]:
    """One request per person of ``request.people``: that person the subject, the others excluded, the
    result store named after its CSV (:func:`~semvol_cli.pipeline.pvh_people.people_outputs`); every
    output path checked before any work.

    Raises
    ------
    ConfigError
        Fewer than two people, two CSVs of the same name, or a PVH store as the input.
    OutputExistsError
        A person's result store exists without ``overwrite``.
    """
    if (request.input / "zarr.json").is_file():
        raise ConfigError("--people-joints applies to a capture folder; for a PVH store, build one per person "
                          "with `semvol build-pvh --subject-joints`")
    return [dataclasses.replace(request, output=out, exclude=exclude, people=())
            for out, exclude in zip(people_outputs(request.output, request.people), every_person(request.people),
                                    strict=True)]


def run_infer_people(request: InferRequest, *, progress: Progress) -> list[InferResult]:
    """``semvol infer --people-joints``: a result store per person of a capture folder, each person in turn
    the subject (the others cleared from the mattes and painted over in the labeller's frames).

    The model is loaded once; each store is written atomically as :func:`run_infer` writes one, so
    a run stopped at the second person leaves the first person's store whole and no other.
    """
    requests = person_requests(request)
    loaded = _load(request)
    return [_infer_capture(r, loaded, progress) for r in requests]
