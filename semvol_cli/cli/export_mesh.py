"""``semvol export-mesh``: volume store -> OBJ/PLY meshes per frame (marching cubes)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import OverwriteOpt, handle_errors, progress_bar


def register(app: typer.Typer) -> None:
    app.command("export-mesh")(export_mesh)


@handle_errors
def export_mesh(
    store: Annotated[Path, typer.Argument(help="A PVH store (build-pvh) or a result store (infer).")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Folder to write the meshes into.")],
    format: Annotated[str, typer.Option("--format", "-f", help="obj or ply.")] = "obj",
    channel: Annotated[
        str | None, typer.Option("--channel", help="Channel to mesh (default: the first, occupancy).")
    ] = None,
    level: Annotated[float, typer.Option("--level", help="Iso-level of the probability.")] = 0.5,
    smooth: Annotated[int, typer.Option("--smooth", help="Taubin smoothing iterations (0 = none).")] = 0,
    decimate: Annotated[float, typer.Option("--decimate", help="Fraction of triangles to keep, in (0, 1].")] = 1.0,
    upsample: Annotated[int, typer.Option("--upsample", help="Resample the volume N times finer (trilinear) "
                                                              "before marching cubes: 2 gives 64³ from 32³.")] = 1,
    largest: Annotated[bool, typer.Option("--largest/--all-pieces", help="Keep only the largest piece of each "
                                                                          "mesh (one body, no floaters).")] = False,
    frames: Annotated[str | None, typer.Option("--frames", help="START:STOP[:STEP] of the store's entries.")] = None,
    shape: Annotated[str | None, typer.Option("--shape", help="volume: mesh the store's volume; body (result "
                                                              "stores): the body model's girths around the joints, "
                                                              "one watertight piece; skinned (result stores): the "
                                                              "body model's own surface posed by the joints. "
                                                              "Default: body for results, volume for PVH "
                                                              "stores.")] = None,
    body_voxel: Annotated[float, typer.Option("--body-voxel", help="--shape body: voxel edge in metres "
                                                                   "(0.005-0.1).")] = 0.02,
    point_cache: Annotated[bool, typer.Option("--point-cache", help="--shape skinned: also meshes.pc2, every "
                                                                    "frame's vertices in one point cache (Blender's "
                                                                    "Mesh Cache modifier on a frame's OBJ imported "
                                                                    "with its vertex order).")] = False,
    joints: Annotated[str, typer.Option("--joints", help="--shape body or skinned: the result's joints to shape: "
                                        "final (the default), refined, lstm or raw (as export-joints).")] = "final",
    overwrite: OverwriteOpt = False,
) -> None:
    """Extract a surface per frame by marching cubes, in world metres (CONTRACT §5)."""
    from semvol_cli.pipeline.mesh import export_mesh_frames
    from semvol_cli.volume.body_shape import BodyShapeConfig
    from semvol_cli.volume.mesh import MeshConfig

    cfg = MeshConfig(level=level, smooth_iterations=smooth, decimate=decimate, upsample=upsample, largest=largest)
    export_mesh_frames(store, output, progress=progress_bar, frames=frames, format=format, channel=channel,
                       config=cfg, shape=shape, body=BodyShapeConfig(voxel_m=body_voxel), overwrite=overwrite,
                       point_cache=point_cache, joints=joints)
