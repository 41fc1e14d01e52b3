"""A 2D-detector error model: what a pose detector does to the true 2D joints (pure numpy).

The network's semantic channels are built from 2D keypoints (:mod:`semvol_cli.imaging.joint_maps`).
At inference those come from a detector (the built-in cpm, or OpenPose, MMPose, RTMPose,
BlazePose imported), and every detector errs in the same ways, by different amounts:

* **jitter**, proportional to the person's size in the image, larger at the extremities;
* **misses**: joints reported with confidence 0 (occlusion, motion blur);
* **left/right swaps** of a whole view (a back view read as a front view) or of one limb pair;
* **outliers**: a joint put on the wrong body part, far from the truth;
* **joint sets**: OpenPose BODY_25, COCO-17 and HALPE-26 measure only some of the 26 joints,
  semvol derives the others (:mod:`semvol_cli.imaging.joint_sets`) with lower confidence and
  leaves the toes of COCO-17 out.

:func:`corrupt_keypoints` draws one view's errors from :class:`DetectorNoise`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semvol_cli.errors import ConfigError, ShapeError
from semvol_cli.imaging.joint_sets import DERIVED_CONFIDENCE, get_joint_set
from semvol_cli.joints import JOINT_NAMES

__all__ = ["DetectorNoise", "SWAP", "corrupt_keypoints", "joint_set_masks"]

N = len(JOINT_NAMES)


def _swap_index() -> np.ndarray:
    idx = np.arange(N)
    for i, name in enumerate(JOINT_NAMES):
        if name.startswith("Left"):
            idx[i] = JOINT_NAMES.index("Right" + name[4:])
        elif name.startswith("Right"):
            idx[i] = JOINT_NAMES.index("Left" + name[5:])
    return idx


#: joint index of each joint's mirror (left <-> right), itself for the centre line
SWAP = _swap_index()
_ARM = {"Left": [i for i, n in enumerate(JOINT_NAMES) if n.startswith("Left") and i >= 16],
        "Right": [i for i, n in enumerate(JOINT_NAMES) if n.startswith("Right") and i >= 16]}
_LEG = {"Left": [i for i, n in enumerate(JOINT_NAMES) if n.startswith("Left") and i < 16],
        "Right": [i for i, n in enumerate(JOINT_NAMES) if n.startswith("Right") and i < 16]}
#: extremities: wrists, knuckles, ankles and toes
_EXTREMITY = np.isin(np.arange(N), [JOINT_NAMES.index(n) for n in JOINT_NAMES
                                     if n.endswith(("Hand", "HandEnd", "Foot", "ToeBase", "ToeEnd", "HeadEnd"))])


def joint_set_masks(name: str) -> tuple[np.ndarray, np.ndarray]:
    """Which of the 26 joints a joint set measures, and which semvol derives from the others.

    Returns
    -------
    measured, derived : (26,) bool ndarray
        A joint neither measured nor derived is missing from that detector's output.
    """
    desc = get_joint_set(name).describe()
    measured = np.zeros(N, dtype=bool)
    derived = np.zeros(N, dtype=bool)
    for i, j in enumerate(JOINT_NAMES):
        how = desc[j]
        if how == "missing":
            continue
        simple = "*" not in how.split(" else ")[0] and not how.split(" else ")[0].startswith("_")
        (measured if simple else derived)[i] = True
    return measured, derived


@dataclass(frozen=True, kw_only=True)
class DetectorNoise:
    """Ranges and probabilities of a detector's errors (per view).

    The defaults cover what ``benchmarks/fit_error_models.py`` measured (docs/training.md): the
    built-in cpm on held-out renders, jitter 1.7-1.8 % of the person's size, extremities x0.84-1.0,
    1.6-5 % outliers, 0.2-1.6 % misses, 0-2 % limb-pair swaps; OpenPose on the real Pose2Sim take
    against the 4-view triangulation, jitter 0.9 %, extremities x0.96, 0.3 % outliers, 3.7 % misses.
    Swaps are drawn more often than measured after the sides are resolved over all cameras: with 2
    views, fewer are caught.

    Parameters
    ----------
    jitter : (float, float)
        Per-view standard deviation of the joint noise, as a fraction of the person's size
        in pixels (:func:`semvol_cli.imaging.joint_maps.person_scale_px`).
    extremity_factor : float
        How much more the wrists, knuckles, ankles, toes and head top jitter.
    miss : (float, float)
        Per-view range of the share of joints missed (confidence 0).
    swap_view : float
        Probability that a view's left and right are swapped as a whole.
    swap_limb : float
        Probability, per view, that one limb pair (the arms or the legs) is swapped.
    outlier : float
        Probability, per joint, of a gross error.
    outlier_size : (float, float)
        Its distance, as a fraction of the person's size.
    confidence : (float, float)
        Range of the confidence of a joint that is found.
    joint_sets : tuple of (str, float)
        Detector joint sets and their probabilities (``semvol26`` = the built-in cpm's 26).
    """

    jitter: tuple[float, float] = (0.005, 0.035)
    extremity_factor: float = 1.0
    miss: tuple[float, float] = (0.0, 0.06)
    swap_view: float = 0.03
    swap_limb: float = 0.03
    outlier: float = 0.03
    outlier_size: tuple[float, float] = (0.08, 0.4)
    confidence: tuple[float, float] = (0.35, 1.0)
    joint_sets: tuple[tuple[str, float], ...] = (("semvol26", 0.4), ("body25", 0.2), ("body25b", 0.1),
                                                 ("coco17", 0.15), ("halpe26", 0.15))

    def __post_init__(self) -> None:
        for name in ("swap_view", "swap_limb", "outlier"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"detector noise: {name} is a probability, got {getattr(self, name)}")
        for name, (a, b) in (("jitter", self.jitter), ("miss", self.miss), ("outlier_size", self.outlier_size),
                             ("confidence", self.confidence)):
            if not 0.0 <= a <= b:
                raise ConfigError(f"detector noise: {name} {(a, b)} must be >= 0, low <= high")
        total = sum(p for _, p in self.joint_sets)
        if not self.joint_sets or total <= 0:
            raise ConfigError("detector noise: give at least one joint set with a positive probability")
        for name, _ in self.joint_sets:
            get_joint_set(name)

    @classmethod
    def clean(cls) -> DetectorNoise:
        """A perfect detector of the 26 joints (tests, upper bounds)."""
        z = (0.0, 0.0)
        return cls(jitter=z, miss=z, swap_view=0.0, swap_limb=0.0, outlier=0.0, confidence=(1.0, 1.0),
                   joint_sets=(("semvol26", 1.0),))

    def draw_joint_set(self, rng: np.random.Generator) -> str:
        """One joint set, by the probabilities of :attr:`joint_sets`."""
        p = np.array([w for _, w in self.joint_sets], dtype=np.float64)
        return self.joint_sets[int(rng.choice(len(p), p=p / p.sum()))][0]


def corrupt_keypoints(truth: np.ndarray, rng: np.random.Generator, noise: DetectorNoise, *, person_px: float,
                      joint_set: str = "semvol26", visible: np.ndarray | None = None) -> np.ndarray:
    """One view's detected keypoints from the true 2D joints.

    Parameters
    ----------
    truth : (26, 2) ndarray
        True projections, pixels (NaN: behind the camera).
    rng : numpy.random.Generator
    noise : DetectorNoise
    person_px : float
        The person's size in this image, pixels.
    joint_set : str
        The detector's joint set (:data:`~semvol_cli.imaging.joint_sets.JOINT_SETS`).
    visible : (26,) bool ndarray, optional
        Joints inside the image; the others are missed.

    Returns
    -------
    (26, 3) float64 ndarray
        ``x, y`` in pixels and confidence; confidence 0 (and NaN position) where missed.
    """
    t = np.asarray(truth, dtype=np.float64)
    if t.shape != (N, 2):
        raise ShapeError(f"corrupt_keypoints: expected truth (26, 2), got {t.shape}")
    s = max(float(person_px), 4.0)
    sigma = rng.uniform(*noise.jitter) * s * np.where(_EXTREMITY, noise.extremity_factor, 1.0)
    kp = t + rng.standard_normal((N, 2)) * sigma[:, None]
    conf = rng.uniform(*noise.confidence, N)
    out_mask = rng.random(N) < noise.outlier
    if out_mask.any():
        ang = rng.uniform(0, 2 * np.pi, out_mask.sum())
        r = rng.uniform(*noise.outlier_size, out_mask.sum()) * s
        kp[out_mask] += np.stack([np.cos(ang), np.sin(ang)], axis=1) * r[:, None]
        conf[out_mask] *= 0.6
    if rng.random() < noise.swap_view:
        kp, conf = kp[SWAP], conf[SWAP]
    elif rng.random() < noise.swap_limb:
        limb = _ARM if rng.random() < 0.5 else _LEG
        a, b = limb["Left"], limb["Right"]
        kp[a + b] = kp[b + a]
        conf[a + b] = conf[b + a]
    measured, derived = joint_set_masks(joint_set)
    conf = np.where(derived, np.minimum(conf, DERIVED_CONFIDENCE), conf)
    kp[derived] += rng.standard_normal((int(derived.sum()), 2)) * 0.5 * sigma[derived, None]
    found = (measured | derived) & (rng.random(N) >= rng.uniform(*noise.miss)) & np.isfinite(t).all(axis=1)
    if visible is not None:
        found &= np.asarray(visible, dtype=bool)
    kp[~found] = np.nan
    conf[~found] = 0.0
    return np.concatenate([kp, conf[:, None]], axis=1)
