"""Training samples of the joint refiner (:mod:`semvol_cli.models.refiner`): no mesh, no volume.

The refiner reads only the views' detection rays and an estimate of each joint, so its samples need
neither silhouettes nor a PVH: a window of a random clip on a random body (the joints only), a random
rig and input views, each view's keypoints through the same detector-error model as the volumetric
stream (:func:`~semvol_cli.training.detector_noise.corrupt_keypoints`, leg swaps over all views
included), turned into world rays as ``semvol infer`` turns a labels store's keypoints into rays
(:meth:`~semvol_cli.geometry.camera.Camera.keypoint_rays`), and the **estimate to refine**: the true
joints moved by a model of the volumetric network's errors (:class:`EstimateNoise`). Thousands of
frames a second on one core, against a few for the volumetric stream.

Sample ``i`` is a pure function of ``(seed, i)``, as in :mod:`semvol_cli.training.stream`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from semvol_cli.errors import ParameterError
from semvol_cli.joints import N_JOINTS
from semvol_cli.training.detector_noise import corrupt_keypoints
from semvol_cli.training.motion_library import MotionLibrary
from semvol_cli.training.stream import SampleMaker, StreamConfig, leg_swap_index, view_truth

__all__ = ["EstimateNoise", "RefineSampleMaker", "collate_refine"]

_SIDES_STREAM = 0x51DE


@dataclass(frozen=True, kw_only=True)
class EstimateNoise:
    """How far the estimate a refiner is given lies from the truth (per frame, metres).

    The volumetric network's joints on held-out renders: 60-90 mm mean from 2 views, a few joints
    30 cm off and the legs' sides exchanged in some frames (docs/results.md); the defaults are wider.

    Parameters
    ----------
    shift_m : float
        Standard deviation, per axis, of a shift of the whole body.
    joint_m : (float, float)
        Range of the per-frame standard deviation, per axis, of each joint's own error.
    outlier : float
        Probability, per joint, of a gross error.
    outlier_m : float
        Its largest distance (uniform in a ball).
    leg_swap : float
        Probability, per frame, that the estimate's legs are exchanged (from the hips down).
    """

    shift_m: float = 0.03
    joint_m: tuple[float, float] = (0.015, 0.07)
    outlier: float = 0.06
    outlier_m: float = 0.3
    leg_swap: float = 0.05

    def __post_init__(self) -> None:
        lo, hi = self.joint_m
        if self.shift_m < 0 or not 0 <= lo <= hi or self.outlier_m < 0:
            raise ParameterError(f"estimate noise: shift_m={self.shift_m}, joint_m={self.joint_m}, outlier_m="
                                 f"{self.outlier_m} must be >= 0 (low <= high)", "joint_m")
        for name in ("outlier", "leg_swap"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ParameterError(f"estimate noise: {name}={getattr(self, name)} is a probability; give it in "
                                     "[0, 1]", name)

    def apply(self, truth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``(T, 26, 3)`` true joints -> estimates of the same shape."""
        t = truth.shape[0]
        est = truth.copy()
        swap = rng.random(t) < self.leg_swap
        if swap.any():
            est[swap] = truth[swap][:, leg_swap_index("UpLeg")]
        sd = rng.uniform(*self.joint_m, size=(t, 1, 1))
        est += rng.normal(0.0, self.shift_m, (t, 1, 3)) + rng.standard_normal((t, N_JOINTS, 3)) * sd
        out = rng.random((t, N_JOINTS)) < self.outlier
        if out.any():
            d = rng.standard_normal((int(out.sum()), 3))
            d *= (self.outlier_m * rng.random(len(d)) ** (1 / 3) / np.linalg.norm(d, axis=1))[:, None]
            est[out] += d
        return est


@dataclass(frozen=True, kw_only=True)
class RefineSample:
    """One window of ``T`` frames seen by ``V`` views.

    Attributes
    ----------
    truth, estimate : (T, 26, 3) float32 ndarray
        World metres.
    centres : (V, 3) float32 ndarray
    directions : (T, V, 26, 3) float32 ndarray
        Unit rays of the detections, 0 where missed.
    conf : (T, V, 26) float32 ndarray
        0 where missed.
    info : dict
    """

    truth: np.ndarray
    estimate: np.ndarray
    centres: np.ndarray
    directions: np.ndarray
    conf: np.ndarray
    info: dict = field(default_factory=dict)


class RefineSampleMaker(SampleMaker):
    """The refiner's samples (module docstring); the draws of motion, body, rig and views are those of
    :class:`~semvol_cli.training.stream.SampleMaker`.

    Parameters
    ----------
    config : StreamConfig
        Its motion, body, rig, view-count and detector fields are used (not the grid's, the mattes').
    library : MotionLibrary
    seed : int
    estimate : EstimateNoise
    """

    def __init__(self, config: StreamConfig, library: MotionLibrary, *, seed: int = 0,
                 estimate: EstimateNoise | None = None) -> None:
        super().__init__(config, library, seed=seed)
        self.estimate = estimate or EstimateNoise()

    def refine_sample(self, index: int) -> RefineSample:
        """Sample ``index`` (deterministic)."""
        rng = np.random.default_rng([self.seed, int(index), _SIDES_STREAM])
        for _ in range(10):
            out = self._refine_try(rng, index)
            if out is not None:
                return out
        raise RuntimeError(f"refiner sample {index}: no usable rig in 10 draws")  # pragma: no cover

    def _refine_try(self, rng: np.random.Generator, index: int) -> RefineSample | None:
        c = self.config
        scene = self._scene(rng)
        if scene is None:
            return None
        joints, views, info, layout = scene.joints, scene.views, scene.info, scene.layout
        joint_set = c.detector.draw_joint_set(rng)
        order, _ = self._leg_swap(rng)
        t_count, v_count = joints.shape[0], len(views)
        directions = np.zeros((t_count, v_count, N_JOINTS, 3), dtype=np.float32)
        conf = np.zeros((t_count, v_count, N_JOINTS), dtype=np.float32)
        for t in range(t_count):
            for v, cam in enumerate(views):
                truth, size_px, visible = view_truth(cam, joints[t], order)
                kp = corrupt_keypoints(truth, rng, c.detector, person_px=size_px, joint_set=joint_set,
                                       visible=visible)
                ok = np.isfinite(kp[:, :2]).all(1) & (kp[:, 2] > 0)
                if ok.any():
                    directions[t, v, ok] = cam.keypoint_rays(kp[ok, :2])
                    conf[t, v, ok] = kp[ok, 2]
        estimate = self.estimate.apply(joints, rng)
        info |= {"index": int(index), "views": v_count, "layout": layout, "joint_set": joint_set,
                 "legs_swapped": order is not None}
        return RefineSample(truth=joints.astype(np.float32), estimate=estimate.astype(np.float32),
                            centres=np.stack([cam.center for cam in views]).astype(np.float32),
                            directions=directions, conf=conf, info=info)


def collate_refine(samples: list[RefineSample]) -> dict[str, Any]:
    """Frames of several samples as one batch, the views padded to the most (confidence 0).

    Returns
    -------
    dict of ndarray
        ``truth``, ``estimate`` (N, 26, 3); ``centres`` (N, V, 3); ``directions`` (N, V, 26, 3);
        ``conf`` (N, V, 26), ``N`` the frames of all samples.
    """
    v_max = max(s.centres.shape[0] for s in samples)
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("truth", "estimate", "centres", "directions", "conf")}
    for s in samples:
        t, v = s.conf.shape[:2]
        pad = v_max - v
        out["truth"].append(s.truth)
        out["estimate"].append(s.estimate)
        out["centres"].append(np.repeat(np.pad(s.centres, ((0, pad), (0, 0)))[None], t, axis=0))
        out["directions"].append(np.pad(s.directions, ((0, 0), (0, pad), (0, 0), (0, 0))))
        out["conf"].append(np.pad(s.conf, ((0, 0), (0, pad), (0, 0))))
    return {k: np.concatenate(v) for k, v in out.items()}
