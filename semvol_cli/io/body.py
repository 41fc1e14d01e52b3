"""The CC0 MakeHuman body files: base mesh, ``cmu_mb`` rig and skinning weights.

Two layouts of the same data are read (``docs/body.md``):

* the **source** folder ``shared/body/`` (``base.obj``, ``rig.cmu_mb.json``,
  ``weights.cmu_mb.json``; ``shared/body/FORMAT.md`` describes them), and
* the **packaged** copy ``semvol_cli/data/body/`` (``body.npz`` beside an unchanged
  ``rig.cmu_mb.json``), written by :func:`save_body_assets` (``examples/pack_body_assets.py``).
  The installed tool reads only this one.

Both give identical :class:`BodyAssets`.  Only the ``body`` group (base.obj vertices 0-13379)
and the 125 ``joint-*`` cubes (1000 vertices) are kept; helper geometry is dropped.

World frame (CONTRACT §2): metres, Z up.  The OBJ is in decimetres, Y up, the figure facing +Z
with x the figure's left; the rotation ``(x, y, z)_obj -> (x, -z, y)`` (+90 deg about x) and a
factor 0.1 make it Blender's frame: **the figure faces -Y**, x is still the figure's left.  No
translation is applied: the soles are at about z = -0.82 m, the pelvis near the origin.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from semvol_cli.errors import SemvolError

__all__ = [
    "BONE_NAMES",
    "PACKAGED_BODY_DIR",
    "REGION_NAMES",
    "BodyAssetsError",
    "BodyAssets",
    "BoneSpec",
    "JointSpec",
    "load_body_assets",
    "save_body_assets",
]

log = logging.getLogger(__name__)

PACKAGED_BODY_DIR = Path(__file__).resolve().parents[1] / "data" / "body"
RIG_FILE = "rig.cmu_mb.json"
WEIGHTS_FILE = "weights.cmu_mb.json"
OBJ_FILE = "base.obj"
PACKED_FILE = "body.npz"
#: number of vertices of the ``body`` group of base.obj (indices 0-13379)
N_BODY = 13380
#: OBJ decimetres to metres
_DM = 0.1

#: the 31 bones of the rig in CMU MotionBuilder BVH depth-first order (parents before children)
BONE_NAMES: tuple[str, ...] = (
    "Hips",
    "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
    "RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
    "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase", "LeftHandFinger1", "LThumb",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightFingerBase", "RightHandFinger1", "RThumb",
)  # fmt: skip

#: body-region labels of :attr:`BodyAssets.regions` (index = label), e.g. for clothing colours
REGION_NAMES: tuple[str, ...] = (
    "head", "neck", "torso", "pelvis", "upper_arm", "forearm", "hand", "thigh", "shin", "foot",
)  # fmt: skip
_BONE_REGION = {
    "Head": "head", "Neck": "neck", "Neck1": "neck",
    "LowerBack": "torso", "Spine": "torso", "Spine1": "torso", "LeftShoulder": "torso", "RightShoulder": "torso",
    "Hips": "pelvis", "LHipJoint": "pelvis", "RHipJoint": "pelvis",
    "LeftArm": "upper_arm", "RightArm": "upper_arm", "LeftForeArm": "forearm", "RightForeArm": "forearm",
    "LeftHand": "hand", "LeftFingerBase": "hand", "LeftHandFinger1": "hand", "LThumb": "hand",
    "RightHand": "hand", "RightFingerBase": "hand", "RightHandFinger1": "hand", "RThumb": "hand",
    "LeftUpLeg": "thigh", "RightUpLeg": "thigh", "LeftLeg": "shin", "RightLeg": "shin",
    "LeftFoot": "foot", "LeftToeBase": "foot", "RightFoot": "foot", "RightToeBase": "foot",
}  # fmt: skip


class BodyAssetsError(SemvolError, ValueError):
    """The body files are missing, incomplete or inconsistent."""


@dataclass(frozen=True, kw_only=True, eq=False)
class JointSpec:
    """Where a bone end sits on the rest mesh: the mean of some vertices.

    Attributes
    ----------
    vertex_indices : (n,) int ndarray
        Indices into :attr:`BodyAssets.vertices` (the 8 vertices of a cube, or listed vertices).
    cube : str or None
        Name of the ``joint-*`` cube (rig strategy ``CUBE``); None for strategy ``MEAN``.
    """

    vertex_indices: np.ndarray
    cube: str | None


@dataclass(frozen=True, kw_only=True, eq=False)
class BoneSpec:
    """One rig bone: name, parent, head/tail specs and Blender roll (radians about head->tail)."""

    name: str
    parent: str | None
    head: JointSpec
    tail: JointSpec
    roll: float


@dataclass(frozen=True, kw_only=True, eq=False)
class BodyAssets:
    """The body files as arrays (read-only).

    Attributes
    ----------
    vertices : (V, 3) float64 ndarray
        Rest (A-pose) vertices in metres, Z up, figure facing -Y, x = figure's left.  The first
        ``n_body`` (13380) are the body group in base.obj order; the remaining 1000 are the joint
        cube vertices (base.obj 13606-14597, 19150-19157, ascending).
    base_index : (V,) int64 ndarray
        base.obj vertex index (0-based) of every vertex.
    n_body : int
        Number of body vertices.
    faces : (F, 3) int64 ndarray
        Triangles of the body group (each quad ``a b c d`` split into ``a b c`` and ``a c d``),
        counter-clockwise seen from outside.
    regions : (n_body,) int8 ndarray
        Body-region label per body vertex (index into :data:`REGION_NAMES`), from the bone with
        the largest skinning weight.
    cubes : dict of str to (8,) int64 ndarray
        Vertex indices of each ``joint-*`` cube.
    bones : tuple of BoneSpec
        The 31 bones in :data:`BONE_NAMES` order.
    weight_vertex, weight_bone : (N,) int64 ndarray
        Sparse LBS weights: vertex index and bone index (into ``bones``) of each entry.
    weight_value : (N,) float64 ndarray
        The weight of each entry, in (0, 1] (per-vertex sums 0.9999-1).
    source : Path
        The folder read.
    """

    vertices: np.ndarray
    base_index: np.ndarray
    n_body: int
    faces: np.ndarray
    regions: np.ndarray
    cubes: dict[str, np.ndarray]
    bones: tuple[BoneSpec, ...]
    weight_vertex: np.ndarray
    weight_bone: np.ndarray
    weight_value: np.ndarray
    source: Path

    @property
    def bone_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.bones)

    def dense_weights(self) -> np.ndarray:
        """(V, B) float64 dense weight matrix (as stored, not renormalised)."""
        w = np.zeros((len(self.vertices), len(self.bones)))
        np.add.at(w, (self.weight_vertex, self.weight_bone), self.weight_value)
        return w


def _obj_to_world(obj: np.ndarray) -> np.ndarray:
    """(N, 3) OBJ decimetres, Y up, facing +Z -> (N, 3) metres, Z up, facing -Y."""
    return np.stack([obj[:, 0], -obj[:, 2], obj[:, 1]], axis=1) * _DM


def _world_to_obj(world: np.ndarray) -> np.ndarray:
    return np.stack([world[:, 0], world[:, 2], -world[:, 1]], axis=1) / _DM


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    groups: list[str] = []
    group = ""
    with open(path, encoding="utf-8") as f:
        for line in f:
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("g "):
                group = line.split()[1]
            elif line.startswith("f "):
                face = [int(t.split("/")[0]) - 1 for t in line.split()[1:]]
                if len(face) != 4:
                    raise BodyAssetsError(f"{path}: expected quads only, found a face of {len(face)} vertices")
                faces.append(face)
                groups.append(group)
    return np.asarray(verts, dtype=np.float64), np.asarray(faces, dtype=np.int64), groups


def _triangulate(quads: np.ndarray) -> np.ndarray:
    tri = np.empty((2 * len(quads), 3), dtype=np.int64)
    tri[0::2] = quads[:, [0, 1, 2]]
    tri[1::2] = quads[:, [0, 2, 3]]
    return tri


def _regions(n_body: int, wv: np.ndarray, wb: np.ndarray, ww: np.ndarray) -> np.ndarray:
    dense = np.zeros((n_body, len(BONE_NAMES)))
    keep = wv < n_body
    np.add.at(dense, (wv[keep], wb[keep]), ww[keep])
    lut = np.array([REGION_NAMES.index(_BONE_REGION[b]) for b in BONE_NAMES], dtype=np.int8)
    return lut[dense.argmax(axis=1)]


def _read_rig(path: Path) -> dict:
    try:
        rig = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise BodyAssetsError(f"{path}: cannot read the rig ({exc}); restore it from shared/body") from None
    if set(rig) != set(BONE_NAMES):
        raise BodyAssetsError(f"{path}: expected the 31 cmu_mb bones, got {len(rig)}; use rig.cmu_mb.json")
    return rig


def _assemble(
    *,
    source: Path,
    obj_vertices: np.ndarray,
    base_index: np.ndarray,
    quads: np.ndarray,
    cubes: dict[str, np.ndarray],
    rig: dict,
    wv: np.ndarray,
    wb: np.ndarray,
    ww: np.ndarray,
) -> BodyAssets:
    """Common tail of both readers; all indices already refer to the kept vertices."""
    to_local = {int(b): i for i, b in enumerate(base_index)}

    def spec(s: dict, bone: str) -> JointSpec:
        if s["strategy"] == "CUBE":
            if s["cube_name"] not in cubes:
                raise BodyAssetsError(f"{source}: bone {bone} needs cube {s['cube_name']}, absent; re-pack the body")
            return JointSpec(vertex_indices=_frozen(cubes[s["cube_name"]]), cube=s["cube_name"])
        idx = np.array([to_local[int(i)] for i in s["vertex_indices"]], dtype=np.int64)
        return JointSpec(vertex_indices=_frozen(idx), cube=None)

    bones = tuple(
        BoneSpec(
            name=name,
            parent=rig[name]["parent"] or None,
            head=spec(rig[name]["head"], name),
            tail=spec(rig[name]["tail"], name),
            roll=float(rig[name]["roll"]),
        )
        for name in BONE_NAMES
    )
    return BodyAssets(
        vertices=_frozen(_obj_to_world(obj_vertices)),
        base_index=_frozen(base_index.astype(np.int64)),
        n_body=N_BODY,
        faces=_frozen(_triangulate(quads.astype(np.int64))),
        regions=_frozen(_regions(N_BODY, wv, wb, ww)),
        cubes={k: _frozen(v.astype(np.int64)) for k, v in cubes.items()},
        bones=bones,
        weight_vertex=_frozen(wv.astype(np.int64)),
        weight_bone=_frozen(wb.astype(np.int64)),
        weight_value=_frozen(ww.astype(np.float64)),
        source=source,
    )


def _load_source(root: Path) -> BodyAssets:
    obj_v, quads, groups = _read_obj(root / OBJ_FILE)
    groups_a = np.asarray(groups)
    body_q = quads[groups_a == "body"]
    if not np.array_equal(np.unique(body_q), np.arange(N_BODY)):
        raise BodyAssetsError(f"{root / OBJ_FILE}: the body group is not vertices 0-{N_BODY - 1}; use hm08 base.obj")
    cube_base = {g: np.unique(quads[groups_a == g]) for g in sorted(set(groups)) if g.startswith("joint-")}
    cube_all = np.unique(np.concatenate(list(cube_base.values())))
    base_index = np.concatenate([np.arange(N_BODY), cube_all])
    lut = np.full(len(obj_v), -1, dtype=np.int64)
    lut[base_index] = np.arange(len(base_index))
    rig = _read_rig(root / RIG_FILE)
    try:
        weights = json.loads((root / WEIGHTS_FILE).read_text(encoding="utf-8"))["weights"]
    except (OSError, ValueError, KeyError) as exc:
        raise BodyAssetsError(f"{root / WEIGHTS_FILE}: cannot read the weights ({exc}); restore it") from None
    wv_l, wb_l, ww_l = [], [], []
    for j, name in enumerate(BONE_NAMES):
        entries = np.asarray(weights.get(name, []), dtype=np.float64).reshape(-1, 2)
        local = lut[entries[:, 0].astype(np.int64)]
        keep = local >= 0
        wv_l.append(local[keep])
        wb_l.append(np.full(keep.sum(), j))
        ww_l.append(entries[keep, 1])
    wv, wb, ww = np.concatenate(wv_l), np.concatenate(wb_l), np.concatenate(ww_l)
    order = np.lexsort((wb, wv))
    return _assemble(
        source=root,
        obj_vertices=obj_v[base_index],
        base_index=base_index,
        quads=body_q,
        cubes={g: lut[v] for g, v in cube_base.items()},
        rig=rig,
        wv=wv[order],
        wb=wb[order],
        ww=ww[order],
    )


def _load_packed(root: Path) -> BodyAssets:
    try:
        with np.load(root / PACKED_FILE, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise BodyAssetsError(
            f"{root / PACKED_FILE}: unreadable ({exc}); re-run examples/pack_body_assets.py"
        ) from None
    if tuple(str(b) for b in data["bone_names"]) != BONE_NAMES:
        raise BodyAssetsError(f"{root / PACKED_FILE}: unexpected bone list; re-run examples/pack_body_assets.py")
    cubes = {str(n): idx.astype(np.int64) for n, idx in zip(data["cube_names"], data["cube_vertices"], strict=True)}
    return _assemble(
        source=root,
        obj_vertices=data["obj_vertices_e4"].astype(np.float64) / 1e4,
        base_index=data["base_index"].astype(np.int64),
        quads=data["quads"].astype(np.int64),
        cubes=cubes,
        rig=_read_rig(root / RIG_FILE),
        wv=data["weight_vertex"].astype(np.int64),
        wb=data["weight_bone"].astype(np.int64),
        ww=data["weight_value"].astype(np.float64),
    )


def load_body_assets(root: Path | None = None) -> BodyAssets:
    """Read the body mesh, rig and weights.

    Parameters
    ----------
    root : Path, optional
        A folder with ``body.npz`` + ``rig.cmu_mb.json`` (packaged layout) or with ``base.obj``,
        ``rig.cmu_mb.json`` and ``weights.cmu_mb.json`` (``shared/body`` layout).  Default: the
        copy packaged with semvol (:data:`PACKAGED_BODY_DIR`).

    Returns
    -------
    BodyAssets

    Raises
    ------
    BodyAssetsError
        If the folder holds neither layout, or a file is unreadable or inconsistent.
    """
    root = PACKAGED_BODY_DIR if root is None else Path(root)
    if (root / PACKED_FILE).is_file():
        return _load_packed(root)
    if (root / OBJ_FILE).is_file():
        return _load_source(root)
    raise BodyAssetsError(
        f"{root}: no {PACKED_FILE} or {OBJ_FILE} here; point to shared/body or the packaged semvol_cli/data/body"
    )


def save_body_assets(assets: BodyAssets, folder: Path, *, rig_source: Path) -> Path:
    """Write ``assets`` in the packaged layout (``body.npz`` + a copy of ``rig_source``).

    Vertices are stored as the OBJ's own decimal values times 10^4 (int32, exact); weights as
    float64.  Returns the path of ``body.npz``.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    obj = _world_to_obj(assets.vertices) * 1e4
    obj_e4 = np.rint(obj).astype(np.int32)
    if np.abs(obj - obj_e4).max() > 1e-3:
        raise BodyAssetsError("base.obj coordinates have more than 4 decimals; the packed format cannot hold them")
    names = sorted(assets.cubes)
    tri = assets.faces.reshape(-1, 2, 3)
    quads = np.concatenate([tri[:, 0, :], tri[:, 1, 2:]], axis=1)
    tmp = folder / f".{PACKED_FILE}.partial.npz"
    np.savez_compressed(
        tmp,
        obj_vertices_e4=obj_e4,
        base_index=assets.base_index.astype(np.int32),
        quads=quads.astype(np.uint16),
        cube_names=np.array(names),
        cube_vertices=np.stack([assets.cubes[n] for n in names]).astype(np.uint16),
        bone_names=np.array(BONE_NAMES),
        weight_vertex=assets.weight_vertex.astype(np.uint16),
        weight_bone=assets.weight_bone.astype(np.uint8),
        weight_value=assets.weight_value,
    )
    os.replace(tmp, folder / PACKED_FILE)
    (folder / RIG_FILE).write_bytes(Path(rig_source).read_bytes())
    log.info("packed body assets into %s", folder)
    return folder / PACKED_FILE
