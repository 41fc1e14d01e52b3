"""``semvol demo``: the whole foundation pipeline on the bundled example capture."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from semvol_cli.cli._common import OverwriteOpt, console, handle_errors, progress_bar

if TYPE_CHECKING:
    from semvol_cli.geometry.rig import Rig
    from semvol_cli.pipeline.mesh import MeshExportResult


def register(app: typer.Typer) -> None:
    app.command("demo")(demo)
    app.command("example-capture")(example_capture)


def bundled_capture() -> Path:
    """Path of the example capture shipped inside the package."""
    from importlib.resources import files

    return Path(str(files("semvol_cli") / "data" / "example_capture"))


@handle_errors
def demo(
    output: Annotated[Path, typer.Option("--output", "-o", help="Folder for the demo's stores and meshes.")] = Path(
        "semvol-demo"
    ),
    cams: Annotated[int, typer.Option("--cams", help="Neighbouring views to build the PVH from.")] = 2,
    overwrite: OverwriteOpt = False,
) -> None:
    """Run mattes -> build-pvh -> export-mesh, then the packaged network (infer, joints CSV, refined meshes), on
    the bundled example capture."""
    from semvol_cli.errors import ConfigError
    from semvol_cli.io.capture import load_capture
    from semvol_cli.io.stores import check_output_path

    check_output_path(output, overwrite=overwrite, folder=True)
    src = bundled_capture()
    with load_capture(src, frames=slice(0, 1)) as cap:
        if not 2 <= cams <= len(cap.rig):
            raise ConfigError(f"--cams {cams}: give 2 to {len(cap.rig)} views (the example has {len(cap.rig)} "
                              "cameras; the network needs 2 or more)")
    made = not output.exists()
    output.mkdir(parents=True, exist_ok=True)
    try:
        _demo(src, output, cams)
    except BaseException:
        if made:  # a failed or interrupted demo leaves nothing that looks like its output
            import shutil

            shutil.rmtree(output, ignore_errors=True)
        raise
    console.print(f"done: {output}")


def _demo(src: Path, output: Path, cams: int) -> None:
    """The demo's stages, into ``output``."""
    from semvol_cli.imaging.mattes import MatteConfig
    from semvol_cli.io.capture import load_capture
    from semvol_cli.pipeline.mattes import write_mattes_store

    with load_capture(src) as cap:
        mattes_path = output / "mattes.zarr"
        with progress_bar("mattes", len(cap.frames)) as advance:
            write_mattes_store(cap, mattes_path, config=MatteConfig(), overwrite=True, advance=advance)
        rig = cap.rig
    results = {n: _demo_pvh(src, rig, mattes_path, output, n, frames=len(cap.frames)) for n in sorted({cams, len(rig)})}
    for n, res in results.items():
        console.print(f"{n} views: {len(res.written)} meshes in {res.path}")
    _demo_network(src, output, cams)


def _demo_pvh(src: Path, rig: Rig, mattes_path: Path, output: Path, n: int, *, frames: int) -> MeshExportResult:
    """The PVH of ``n`` neighbouring views of ``rig`` from the demo's mattes, and its meshes."""
    from semvol_cli.pipeline.mesh import export_meshes
    from semvol_cli.pipeline.pvh import PVHStoreConfig, build_pvh_store

    pvh_path = output / f"pvh_{n}cams.zarr"
    with progress_bar(f"build-pvh ({n} views)", frames) as advance:
        build_pvh_store(rig, mattes_path, pvh_path, PVHStoreConfig(views=rig.neighbours(n).names), overwrite=True,
                        advance=advance, capture_path=str(src))
    with progress_bar(f"export-mesh ({n} views)", frames) as advance:
        return export_meshes(pvh_path, output / f"meshes_{n}cams", format="obj", overwrite=True, advance=advance)


def _demo_network(src: Path, output: Path, cams: int) -> None:
    """The packaged volumetric model on ``cams`` views: result store, joints CSV, refined meshes."""
    from semvol_cli.io.capture import load_capture
    from semvol_cli.pipeline.export_joints import export_joints
    from semvol_cli.pipeline.infer import DEFAULT_MODEL, build_capture_pvh, infer_store, load_trained
    from semvol_cli.pipeline.mesh import export_meshes

    if not DEFAULT_MODEL.is_file():
        console.print("no packaged volumetric model in this install: skipped infer (see docs/training.md)")
        return
    loaded = load_trained(None)
    result = output / "result.zarr"
    with load_capture(src) as cap:
        views = list(cap.rig.neighbours(cams).names)
        work = output / "infer"
        if work.exists():  # the demo's own work folder, from an earlier run into this output
            import shutil

            shutil.rmtree(work)
        work.mkdir()
        pvh = build_capture_pvh(cap, views, work, loaded=loaded, progress=progress_bar)
        with progress_bar(f"infer ({cams} views)", len(cap.frames)) as advance:
            infer_store(pvh, result, loaded=loaded, overwrite=True, fps=cap.fps, advance=advance, rig=cap.rig)
    joints = export_joints(result, output / "joints.csv", overwrite=True)
    with progress_bar("export-mesh (body)", len(cap.frames)) as advance:
        res = export_meshes(result, output / "meshes_body", format="obj", overwrite=True, advance=advance)
    with progress_bar("export-mesh (refined volume)", len(cap.frames)) as advance:
        vol = export_meshes(result, output / "meshes_refined", format="obj", overwrite=True, advance=advance,
                            shape="volume")
    console.print(f"network ({cams} views): joints in {joints}, {len(res.written)} body meshes in {res.path}, "
                  f"{len(vol.written)} meshes of the refined volume in {vol.path}")


@handle_errors
def example_capture(
    dest: Annotated[Path, typer.Argument(help="Folder to copy the bundled example capture into.")],
    overwrite: OverwriteOpt = False,
) -> None:
    """Copy the bundled example capture out, to run the stages on it by hand."""
    import shutil

    from semvol_cli.io.atomic import atomic_dir
    from semvol_cli.pipeline.synth import check_capture_dest

    check_capture_dest(dest, overwrite)  # --overwrite replaces only a capture folder
    with atomic_dir(dest) as tmp:  # the old capture goes only once the new one is complete
        shutil.copytree(bundled_capture(), tmp, dirs_exist_ok=True)
    console.print(f"wrote {dest}")
