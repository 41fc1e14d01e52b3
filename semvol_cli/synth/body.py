"""A skinned human body: rest mesh, shape variation, forward kinematics, LBS and the 26 joints.

Pure numpy.  The body is the CC0 MakeHuman mesh with the ``cmu_mb`` rig
(:mod:`semvol_cli.io.body`); ``docs/body.md`` explains the conventions, summarised here:

* World frame: metres, Z up, the rest figure faces -Y (x = figure's left), soles at z = 0 and the
  pelvis (head of ``Hips``) above the origin.  The rest pose is the mesh's A-pose.
* Bone ``b`` has a rest head and tail, the means of the vertices its rig spec names (the
  ``joint-*`` cubes) on the current rest mesh, never the rig's ``default_position``.  Its rest
  frame is Blender's: the columns are the bone's x, y, z axes in world coordinates, y along
  head->tail, and x, z from the minimal rotation taking world +Y onto that direction followed by
  ``roll`` radians about it.
* A pose is one **world delta rotation** per bone, ``G_b``: the rotation that takes the bone from
  its rest world orientation to its posed world orientation (identity for all bones = rest pose).
  FK: ``head_root' = head_root + root_translation``; ``head_b' = head_p' + G_p (head_b - head_p)``
  for the parent ``p``; ``tail_b' = head_b' + G_b (tail_b - head_b)``.  Bone lengths and the
  offsets between a bone and its parent are kept.
* Linear-blend skinning: ``v' = sum_b w_vb (G_b (v - head_b) + head_b')`` with the rig's weights
  renormalised to sum 1 per vertex.
* The 26 joints of CONTRACT §4 are bone heads and tails: :func:`joints26`.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from semvol_cli.errors import ModelFileError, ParameterError, ShapeError, check_shape
from semvol_cli.io.body import BONE_NAMES, BodyAssets, load_body_assets
from semvol_cli.joints import JOINT_NAMES, JOINTS26

__all__ = [
    "BONE_NAMES",
    "JOINT_NAMES",
    "JOINTS26",
    "PROPORTION_BONES",
    "BodyModel",
    "bone_frames",
    "joints26",
    "random_shape",
    "rotation_about",
    "rotation_between",
]

log = logging.getLogger(__name__)

#: CONTRACT §4: (joint name, bone, "head" or "tail"), in CSV order
_J_BONE = np.array([BONE_NAMES.index(b) for _, b, _ in JOINTS26])
_J_TAIL = np.array([end == "tail" for _, _, end in JOINTS26])

#: bones whose length each proportion factor scales
PROPORTION_BONES: dict[str, tuple[str, ...]] = {
    "legs": ("LeftUpLeg", "LeftLeg", "RightUpLeg", "RightLeg"),
    "torso": ("Hips", "LowerBack", "Spine", "Spine1", "Neck", "Neck1"),
    "arms": ("LeftArm", "LeftForeArm", "RightArm", "RightForeArm"),
}
#: bones thickened by the full girth factor (perpendicular to the bone); the neck gets half of it
_GIRTH_BONES = (
    "Hips", "LHipJoint", "RHipJoint", "LowerBack", "Spine", "Spine1", "LeftShoulder", "RightShoulder",
    *PROPORTION_BONES["arms"], *PROPORTION_BONES["legs"],
)  # fmt: skip
_HALF_GIRTH_BONES = ("Neck", "Neck1")
#: the pelvis block: scaled as one piece about the Hips head, with a vertical axis
_PELVIS = ("Hips", "LHipJoint", "RHipJoint")
#: plausible ranges of random_shape
SHAPE_RANGES: dict[str, tuple[float, float]] = {
    "height_m": (1.50, 1.95),
    "legs": (0.93, 1.07),
    "torso": (0.94, 1.06),
    "arms": (0.94, 1.06),
    "girth": (0.85, 1.30),
}
#: head size grows as height**_HEAD_ALLOMETRY (adult heads vary much less than stature)
_HEAD_ALLOMETRY = 0.5


def rotation_about(axis: np.ndarray, angle: float | np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation by ``angle`` radians about ``axis`` (..., 3) (right-handed)."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = np.asarray(angle, dtype=np.float64)[..., None, None]
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = np.zeros_like(x)
    k = np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], -2)
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) minimal rotation taking direction ``a`` (..., 3) onto direction ``b`` (..., 3).

    Opposite directions give a half turn about an axis perpendicular to ``a``.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a, b = np.broadcast_arrays(a, b)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)
    zero = np.zeros_like(c)
    k = np.stack(
        [np.stack([zero, -v[..., 2], v[..., 1]], -1), np.stack([v[..., 2], zero, -v[..., 0]], -1),
         np.stack([-v[..., 1], v[..., 0], zero], -1)], -2,
    )  # fmt: skip
    opposite = c < -1.0 + 1e-9
    scale = np.where(opposite, 0.0, 1.0 / np.where(opposite, 1.0, 1.0 + c))
    r = np.eye(3) + k + (k @ k) * scale[..., None, None]
    if np.any(opposite):
        aa = a[opposite]
        helper = np.where(np.abs(aa[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        perp = np.cross(aa, helper)
        r[opposite] = rotation_about(perp, np.pi)
    return r


def bone_frames(heads: np.ndarray, tails: np.ndarray, rolls: np.ndarray) -> np.ndarray:
    """Blender bone frames.

    Parameters
    ----------
    heads, tails : (B, 3) ndarray
        Bone ends in world metres.
    rolls : (B,) ndarray
        Roll about head->tail, radians.

    Returns
    -------
    (B, 3, 3) ndarray
        Columns: the bone's x, y, z axes in world coordinates; y = unit(tail - head), and the
        frame is ``rotation_between(+Y, y) @ rotation_about(+Y, roll)`` (Blender's
        ``vec_roll_to_mat3``, Blender's world being ours: Z up, -Y forward).
    """
    y = np.asarray(tails, dtype=np.float64) - np.asarray(heads, dtype=np.float64)
    base = rotation_between(np.array([0.0, 1.0, 0.0]), y)
    return base @ rotation_about(np.array([0.0, 1.0, 0.0]), np.asarray(rolls, dtype=np.float64))


def joints26(heads: np.ndarray, tails: np.ndarray) -> np.ndarray:
    """The 26 CONTRACT §4 joints from bone heads and tails.

    Parameters
    ----------
    heads, tails : (..., 31, 3) ndarray
        Bone ends in :data:`BONE_NAMES` order, metres.

    Returns
    -------
    (..., 26, 3) ndarray
        Joints in :data:`JOINT_NAMES` order.
    """
    heads = np.asarray(heads)
    tails = np.asarray(tails)
    if heads.shape[-2:] != (len(BONE_NAMES), 3) or tails.shape != heads.shape:
        raise ShapeError(f"joints26: expected heads and tails of shape (..., 31, 3), got {heads.shape}, {tails.shape}")
    return np.where(_J_TAIL[:, None], tails[..., _J_BONE, :], heads[..., _J_BONE, :])


def random_shape(rng: np.random.Generator) -> dict:
    """A random plausible body shape, as keyword arguments of :meth:`BodyModel.shaped`.

    Height uniform in 1.50-1.95 m; leg, torso and arm length factors and girth uniform in
    :data:`SHAPE_RANGES`.  Returns ``{"height_m": float, "proportions": {"legs", "torso",
    "arms"}, "girth": float}`` (plain floats, JSON-serialisable, to be recorded).
    """
    u = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in SHAPE_RANGES.items()}
    return {
        "height_m": u["height_m"],
        "proportions": {k: u[k] for k in PROPORTION_BONES},
        "girth": u["girth"],
    }


def _spec_means(vertices: np.ndarray, specs: tuple[np.ndarray, ...]) -> np.ndarray:
    return np.stack([vertices[idx].mean(axis=0) for idx in specs])


@dataclass(frozen=True, kw_only=True, eq=False)
class BodyModel:
    """A rest body with its rig; arrays are read-only.  Build with :meth:`default` or :meth:`from_assets`.

    Attributes
    ----------
    bone_names : tuple of str
        The 31 bones, :data:`BONE_NAMES` order (parents before children).
    parents : (B,) int ndarray
        Parent index per bone, -1 for the root ``Hips``.
    rolls : (B,) ndarray
        Blender roll per bone, radians.
    head_specs, tail_specs : tuple of (n,) int ndarray
        Indices into ``all_vertices`` whose mean is the bone's head / tail.
    all_vertices : (V, 3) ndarray
        Rest vertices, metres: ``n_body`` body vertices, then the joint-cube vertices.
    all_weights : (V, B) ndarray
        Dense LBS weights, rows summing to 1.
    n_body : int
        Number of body vertices.
    faces : (F, 3) int ndarray
        Body triangles.
    regions : (n_body,) int8 ndarray
        Region label per body vertex (:data:`semvol_cli.io.body.REGION_NAMES`).
    rest_heads, rest_tails : (B, 3) ndarray
        Rest bone ends, metres, from the spec means.
    rest_frames : (B, 3, 3) ndarray
        Rest bone frames (:func:`bone_frames`).
    shape : dict
        The shape parameters this body was made with (``height_m``, ``proportions``, ``girth``).
    """

    bone_names: tuple[str, ...]
    parents: np.ndarray
    rolls: np.ndarray
    head_specs: tuple[np.ndarray, ...]
    tail_specs: tuple[np.ndarray, ...]
    all_vertices: np.ndarray
    all_weights: np.ndarray
    n_body: int
    faces: np.ndarray
    regions: np.ndarray
    rest_heads: np.ndarray
    rest_tails: np.ndarray
    rest_frames: np.ndarray
    shape: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_assets(cls, assets: BodyAssets) -> BodyModel:
        """The neutral body of ``assets``, standing on z = 0 with the pelvis above the origin."""
        names = assets.bone_names
        parents = np.array([names.index(b.parent) if b.parent else -1 for b in assets.bones])
        weights = assets.dense_weights()
        sums = weights.sum(axis=1, keepdims=True)
        if np.any(sums <= 0):
            raise ModelFileError(f"{assets.source}: some vertices have no skinning weight; re-pack the body assets")
        model = cls._build(
            bone_names=names,
            parents=parents,
            rolls=np.array([b.roll for b in assets.bones]),
            head_specs=tuple(b.head.vertex_indices for b in assets.bones),
            tail_specs=tuple(b.tail.vertex_indices for b in assets.bones),
            all_vertices=np.array(assets.vertices, dtype=np.float64),
            all_weights=weights / sums,
            n_body=assets.n_body,
            faces=assets.faces,
            regions=assets.regions,
            shape={},
        )
        return model._with(
            model.all_vertices,
            {"height_m": model.height, "proportions": dict.fromkeys(PROPORTION_BONES, 1.0), "girth": 1.0},
        )

    @classmethod
    def default(cls) -> BodyModel:
        """The neutral body of the packaged assets (cached)."""
        return _default_body()

    @classmethod
    def _build(cls, *, all_vertices: np.ndarray, **kw) -> BodyModel:
        ground = all_vertices[: kw["n_body"], 2].min()
        heads = _spec_means(all_vertices, kw["head_specs"])
        offset = np.array([heads[0, 0], heads[0, 1], ground])
        v = all_vertices - offset
        heads = heads - offset
        tails = _spec_means(v, kw["tail_specs"])
        frames = bone_frames(heads, tails, kw["rolls"])
        arrays = {"all_vertices": v, "rest_heads": heads, "rest_tails": tails, "rest_frames": frames}
        for a in (*arrays.values(), kw["parents"], kw["rolls"], kw["all_weights"]):
            a.flags.writeable = False
        return cls(**arrays, **kw)

    def _with(self, all_vertices: np.ndarray, shape: dict) -> BodyModel:
        return BodyModel._build(
            bone_names=self.bone_names, parents=self.parents, rolls=self.rolls, head_specs=self.head_specs,
            tail_specs=self.tail_specs, all_vertices=all_vertices, all_weights=self.all_weights,
            n_body=self.n_body, faces=self.faces, regions=self.regions, shape=shape,
        )  # fmt: skip

    # ------------------------------------------------------------------ properties
    @property
    def vertices(self) -> np.ndarray:
        """(n_body, 3) rest body vertices, metres."""
        return self.all_vertices[: self.n_body]

    @property
    def weights(self) -> np.ndarray:
        """(n_body, B) LBS weights of the body vertices."""
        return self.all_weights[: self.n_body]

    @property
    def height(self) -> float:
        """Top of head to sole of the rest mesh, metres."""
        z = self.vertices[:, 2]
        return float(z.max() - z.min())

    @property
    def bone_lengths(self) -> np.ndarray:
        """(B,) rest bone lengths, metres."""
        return np.linalg.norm(self.rest_tails - self.rest_heads, axis=1)

    @property
    def rest_joints26(self) -> np.ndarray:
        """(26, 3) rest joints (CONTRACT §4), metres."""
        return joints26(self.rest_heads, self.rest_tails)

    def bone_index(self, name: str) -> int:
        """Index of bone ``name``; raises ParameterError listing the bones if unknown."""
        try:
            return self.bone_names.index(name)
        except ValueError:
            raise ParameterError(f"unknown bone {name!r}; bones are: {', '.join(self.bone_names)}") from None

    def descendants(self, name: str) -> list[int]:
        """Indices of bone ``name`` and of every bone below it."""
        out = [self.bone_index(name)]
        for b in range(len(self.bone_names)):
            if self.parents[b] in out:
                out.append(b)
        return out

    def dominant_vertices(self, bones: tuple[str, ...]) -> np.ndarray:
        """Indices of the body vertices whose largest weight is on one of ``bones``."""
        idx = [self.bone_index(b) for b in bones]
        return np.flatnonzero(np.isin(self.weights.argmax(axis=1), idx))

    # ------------------------------------------------------------------ shape
    def shaped(
        self, height_m: float, *, proportions: Mapping[str, float] | None = None, girth: float = 1.0
    ) -> BodyModel:
        """This body with another height, limb/torso proportions and girth.

        Each bone ``b`` gets a length factor ``l_b`` (``proportions["legs" | "torso" | "arms"]``
        for the bones of :data:`PROPORTION_BONES`, else 1) and a girth factor ``g_b`` (``girth``
        for the torso, pelvis and limbs, ``(1 + girth) / 2`` for the neck, 1 for head, hands
        and feet), giving the linear map ``S_b = g_b I + (l_b - g_b) a a^T`` about its rest
        head, ``a`` its rest direction (vertical for the pelvis block Hips/LHipJoint/RHipJoint,
        which is scaled as one piece).  New heads follow down the tree,
        ``head_c' = head_p' + S_p (head_c - head_p)``, and every vertex (joint cubes included)
        moves by the skinning blend ``v' = sum_b w_vb (head_b' + S_b (v - head_b))``.  The head
        is scaled by ``(height_m / height) ** -0.5`` first, then the whole body uniformly so that
        top of head to sole is exactly ``height_m``; bone ends are then recomputed from the
        cubes of the new mesh (CONTRACT §4).

        Parameters
        ----------
        height_m : float
            Top of head to sole in metres, 1.0-2.5.
        proportions : mapping, optional
            Length factors ``legs``, ``torso``, ``arms`` (each 0.6-1.4; missing keys are 1).
        girth : float
            Thickness factor, 0.6-1.6.

        Returns
        -------
        BodyModel
            The new body; its ``shape`` records the arguments.

        Raises
        ------
        ParameterError
            If a value is out of range or a proportion name is unknown.
        """
        props = dict.fromkeys(PROPORTION_BONES, 1.0)
        for k, v in (proportions or {}).items():
            if k not in PROPORTION_BONES:
                raise ParameterError(f"unknown proportion {k!r}; use {', '.join(PROPORTION_BONES)}")
            props[k] = float(v)
        if not 1.0 <= height_m <= 2.5:
            raise ParameterError(f"body height {height_m} m is outside 1.0-2.5 m; give a human height")
        if not all(0.6 <= v <= 1.4 for v in props.values()) or not 0.6 <= girth <= 1.6:
            raise ParameterError(f"proportions {props} / girth {girth} outside 0.6-1.4 / 0.6-1.6; use milder factors")
        n = len(self.bone_names)
        length = np.ones(n)
        thick = np.ones(n)
        for k, bones in PROPORTION_BONES.items():
            length[[self.bone_index(b) for b in bones]] = props[k]
        thick[[self.bone_index(b) for b in _GIRTH_BONES]] = girth
        thick[[self.bone_index(b) for b in _HALF_GIRTH_BONES]] = 0.5 * (1.0 + girth)
        head = self.bone_index("Head")
        length[head] = thick[head] = (height_m / self.height) ** -_HEAD_ALLOMETRY
        axes = (self.rest_tails - self.rest_heads) / np.maximum(self.bone_lengths, 1e-12)[:, None]
        pelvis = [self.bone_index(b) for b in _PELVIS]
        axes[pelvis] = [0.0, 0.0, 1.0]
        length[pelvis] = length[pelvis[0]]
        thick[pelvis] = thick[pelvis[0]]
        lin = thick[:, None, None] * np.eye(3) + (length - thick)[:, None, None] * axes[:, :, None] * axes[:, None, :]
        lin[pelvis[1:]] = lin[pelvis[0]]  # the hip bones share the Hips head, and move as one block
        heads = self.rest_heads
        new_heads = heads.copy()
        for b in range(1, n):
            p = self.parents[b]
            new_heads[b] = new_heads[p] + lin[p] @ (heads[b] - heads[p])
        mats = np.concatenate([lin.reshape(n, 9), new_heads - np.einsum("bij,bj->bi", lin, heads)], axis=1)
        blended = self.all_weights @ mats
        v = np.einsum("vij,vj->vi", blended[:, :9].reshape(-1, 3, 3), self.all_vertices) + blended[:, 9:]
        z = v[: self.n_body, 2]
        v = v * (height_m / (z.max() - z.min()))
        return self._with(v, {"height_m": float(height_m), "proportions": props, "girth": float(girth)})

    # ------------------------------------------------------------------ pose
    def fk(self, global_rotations: np.ndarray, root_translation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posed bone heads and tails.

        Parameters
        ----------
        global_rotations : (..., B, 3, 3) ndarray
            World delta rotation of each bone from its rest world orientation.
        root_translation : (..., 3) ndarray
            Displacement of the Hips head from its rest position, metres.

        Returns
        -------
        heads, tails : (..., B, 3) ndarray
            Metres.
        """
        g = np.asarray(global_rotations, dtype=np.float64)
        n = len(self.bone_names)
        if g.shape[-3:] != (n, 3, 3):
            raise ShapeError(f"fk: expected global_rotations of shape (..., {n}, 3, 3), got {g.shape}")
        t = np.asarray(root_translation, dtype=np.float64)
        check_shape("root_translation", t, (*g.shape[:-3], 3))
        h0 = self.rest_heads
        heads = np.empty((*g.shape[:-3], n, 3))
        heads[..., 0, :] = h0[0] + t
        for b in range(1, n):
            p = self.parents[b]
            heads[..., b, :] = heads[..., p, :] + g[..., p, :, :] @ (h0[b] - h0[p])
        tails = heads + np.einsum("...bij,bj->...bi", g, self.rest_tails - h0)
        return heads, tails

    def skin(
        self,
        global_rotations: np.ndarray,
        heads: np.ndarray,
        *,
        vertex_indices: np.ndarray | None = None,
        coordinate: int | None = None,
        chunk_bytes: int = 64 << 20,
    ) -> np.ndarray:
        """Linear-blend skinning.

        Parameters
        ----------
        global_rotations : (..., B, 3, 3) ndarray
            As for :meth:`fk`.
        heads : (..., B, 3) ndarray
            Posed bone heads from :meth:`fk`.
        vertex_indices : (K,) int ndarray, optional
            Skin only these body vertices (default: all ``n_body``).
        coordinate : {0, 1, 2}, optional
            Only this coordinate of the posed vertices (2: their heights), the same values in a
            quarter of the time.
        chunk_bytes : int
            Memory bound of the intermediate (leading frames are processed in chunks).

        Returns
        -------
        (..., K, 3) ndarray, or (..., K) with ``coordinate``
            Posed vertices, metres.
        """
        g = np.asarray(global_rotations, dtype=np.float64)
        heads = np.asarray(heads, dtype=np.float64)
        lead = g.shape[:-3]
        n = len(self.bone_names)
        check_shape("heads", heads, (*lead, n, 3))
        idx = np.arange(self.n_body) if vertex_indices is None else np.asarray(vertex_indices)
        w = self.weights[idx]
        rest = self.vertices[idx]
        trans = heads - np.einsum("...bij,bj->...bi", g, self.rest_heads)
        mats = np.concatenate([g.reshape(*lead, n, 9), trans], axis=-1).reshape(-1, n, 12)
        used = np.flatnonzero(w.any(axis=0))  # a few vertices (the feet) hang on a few bones: blend only those
        if len(used) < n:
            w, mats = w[:, used], mats[:, used]
        if coordinate is not None:  # its row of the blended rotation and its translation
            if coordinate not in (0, 1, 2):
                raise ParameterError(f"skin: coordinate={coordinate}; give 0, 1 or 2")
            mats = mats[..., [3 * coordinate, 3 * coordinate + 1, 3 * coordinate + 2, 9 + coordinate]]
        out = np.empty((len(mats), len(idx)) if coordinate is not None else (len(mats), len(idx), 3))
        step = max(1, chunk_bytes // max(1, len(idx) * 12 * 8))
        for s in range(0, len(mats), step):
            blended = w @ mats[s : s + step]
            if coordinate is not None:
                out[s : s + step] = np.einsum("tvj,vj->tv", blended[..., :3], rest) + blended[..., 3]
                continue
            out[s : s + step] = (
                np.einsum("tvij,vj->tvi", blended[..., :9].reshape(*blended.shape[:2], 3, 3), rest) + blended[..., 9:]
            )
        return out.reshape(*lead, *out.shape[1:])

    def pose(
        self, global_rotations: np.ndarray, root_translation: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose the body: ``(vertices (n_body, 3), heads (B, 3), tails (B, 3))`` in metres.

        ``global_rotations`` (B, 3, 3) and ``root_translation`` (3,) as for :meth:`fk`.
        """
        check_shape("global_rotations", global_rotations, (len(self.bone_names), 3, 3))
        heads, tails = self.fk(global_rotations, root_translation)
        return self.skin(global_rotations, heads), heads, tails

    def pose_batch(
        self, global_rotations: np.ndarray, root_translations: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`pose` over T frames: (T, B, 3, 3), (T, 3) -> (T, n_body, 3), (T, B, 3), (T, B, 3).

        Holds all T meshes in memory (T x 13380 x 3 float64, 0.3 MB per frame).
        """
        check_shape("global_rotations", global_rotations, (None, len(self.bone_names), 3, 3))
        heads, tails = self.fk(global_rotations, root_translations)
        return self.skin(global_rotations, heads), heads, tails


@functools.cache
def _default_body() -> BodyModel:
    return BodyModel.from_assets(load_body_assets())
