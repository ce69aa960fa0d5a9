"""The person's own limb lengths, estimated online from confidently triangulated frames.

``LimbTracker`` keeps, per limb, the last ``window`` lengths measured between two joints that were each
triangulated from at least ``min_views`` agreeing views (robust triangulation, no ground truth). Its
estimate combines the training priors (mean, and a spread of at least ``prior_floor``: 6 cm, a person's
limbs and a skeleton's joint definitions differ from the training mean by several cm) with the median
of those measurements (its standard error shrinking as 1 / sqrt(n)) as two Gaussians; the tolerance
handed to the pairwise term is that posterior spread plus ``rigid_std`` (joint centres are not fixed
points on a real body). With few or no confident frames the estimate is the priors.

A tracker follows one person, but its caller may not know when the person changes (a node's rig, or
``estimate_psm`` without a tracker, which makes one per call, given clips of several people). Each frame is
scored by how unlike the lengths held its confident limbs are (the mean over them of z^2, clipped at 9, z =
(l - median) / spread: ~1 for the same person), and a one-sided cumulative sum of score - ``change_z``
(CUSUM) flags a run of unlike frames: when it passes ``change_sum`` the measurements restart from the frames
since the sum last was 0 (another person's). On the detector-like rows of ``bench_rpsm_accuracy.py`` one
person's frames score 1.0 at the median and 4.8 at most (4 rows, 56 trackers of 20 frames: no restart; every
row's MPJPE unchanged); 15 % shorter limbs score 4-6 with 5 px noise (``test_rpsm_without_tracker``), and
the paper suite's changes of skeleton (Bandai -> CMU -> H36M) restart at their first (exact maps) or second
frame (5 px noise). Without this, a firm estimate (tolerance ~ ``rigid_std``) of one person pulls the next
person's exact limbs cm off (``rpsm_accuracy.json``'s clips of three skeletons in one call: 17.9 mm on exact
maps, 0.00 with it). A subtler change (7 % shorter limbs, 1-3 cm, score ~2-3 with 5 px noise) goes unseen
and costs ~2 mm.
"""

from __future__ import annotations

import numpy as np

from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.errors import MvposeError

__all__ = ["LimbTracker", "LimbEstimate", "row_nanmedian"]

_MAD_TO_STD = 1.4826
_MEDIAN_EFFICIENCY = 1.2533  # standard error of a median over that of a mean, Gaussian samples
_FIRM, _REFRESH = 100, 8  # with >= 100 lengths per limb the estimate is recomputed every 8th update only
_MIN_TESTED = 4  # a frame with fewer confident limbs on held limbs is never taken for another person
_MIN_HELD = 5  # a limb is tested once it holds this many lengths (their spread is then worth using)
_CLIP = 9.0  # one wrong limb (3 sigma) counts no more than this towards a change


def row_nanmedian(values: np.ndarray) -> np.ndarray:
    """Median of each row of a 2D array, ignoring NaN (NaN for an all-NaN row), in a few whole-array calls.

    ``np.nanmedian`` along an axis loops over the rows in Python; this sorts once (NaN sort last).
    """
    ordered = np.sort(values, axis=1)
    n = np.count_nonzero(np.isfinite(values), axis=1)
    lo = np.clip((n - 1) // 2, 0, values.shape[1] - 1)[:, None]
    hi = np.clip(n // 2, 0, values.shape[1] - 1)[:, None]
    median = 0.5 * (np.take_along_axis(ordered, lo, axis=1) + np.take_along_axis(ordered, hi, axis=1))[:, 0]
    return np.where(n > 0, median, np.nan)


class LimbEstimate:
    """Limb lengths (E,) and the pairwise tolerance std (E,), metres, in ``skeleton.edges`` order."""

    def __init__(self, lengths: np.ndarray, std: np.ndarray) -> None:
        self.lengths = np.asarray(lengths, dtype=np.float64)
        self.std = np.asarray(std, dtype=np.float64)


class LimbTracker:
    """Online limb lengths of one person (see the module docstring). Not thread-safe.

    priors : ``LimbPriors`` (lengths and std) or (E,) lengths (std then ``prior_floor``). change_z,
    change_sum : the change test (module docstring); change_z None: the person never changes.
    """

    def __init__(self, priors: object, skeleton: Skeleton = H36M17, min_views: int = 3, window: int = 1000,
                 prior_floor: float = 0.06, rigid_std: float = 0.008, change_z: float | None = 2.0,
                 change_sum: float = 4.0) -> None:
        lengths = np.asarray(getattr(priors, "lengths", priors), dtype=np.float64)
        E = len(skeleton.edges)
        if lengths.shape != (E,) or not np.all(np.isfinite(lengths)) or np.any(lengths <= 0):
            raise MvposeError(f"limb tracker: priors must hold {E} positive lengths, got shape {lengths.shape}")
        std = getattr(priors, "std", None)  # a bare array's .std is numpy's method, not a spread
        std = np.zeros(E) if std is None or callable(std) else np.asarray(std, dtype=np.float64)
        if min_views < 2 or window < 1 or prior_floor <= 0 or rigid_std < 0 or change_sum <= 0 or not (
                change_z is None or change_z > 0):
            raise MvposeError("limb tracker: min_views >= 2, window >= 1, prior_floor > 0, rigid_std >= 0, "
                              "change_z > 0 (or None) and change_sum > 0")
        self.skeleton = skeleton
        self.prior = lengths
        self.prior_std = np.maximum(np.nan_to_num(std), prior_floor)
        self.min_views, self.rigid_std = int(min_views), float(rigid_std)
        self._ring = np.full((E, int(window)), np.nan)  # per limb, the last ``window`` lengths
        self._next = np.zeros(E, dtype=np.int64)  # lengths written per limb so far
        self._cached: LimbEstimate | None = None
        self._updates = 0
        self.change_z, self.change_sum = change_z, float(change_sum)
        self._cusum, self._since = 0.0, []  # the change test's sum, and the (1, E) lengths since it left 0
        self._median = self._scale = np.full(E, np.nan)  # of the held lengths, with the estimate
        self.restarts = 0  # times the measurements restarted for another person
        edges = np.array(skeleton.edges, dtype=np.int64).reshape(-1, 2)
        self._parent, self._child = edges[:, 0], edges[:, 1]

    def update(self, joints: np.ndarray, support: np.ndarray) -> None:
        """Add the limbs of (B, J, 3) metres ``joints`` whose two ends have ``support`` (B, J) >= min_views.

        Frames are taken in order; a run of frames unlike the lengths held restarts them (module docstring).
        """
        joints = np.asarray(joints, dtype=np.float64).reshape(-1, self.skeleton.num_joints, 3)
        support = np.asarray(support).reshape(-1, self.skeleton.num_joints)
        length = np.linalg.norm(joints[:, self._child] - joints[:, self._parent], axis=-1)  # (B, E)
        good = (support[:, self._child] >= self.min_views) & (support[:, self._parent] >= self.min_views)
        good &= np.isfinite(length)
        length = np.where(good, length, np.nan)
        if self.change_z is None or (self._cusum == 0 and not np.any(self._unlike(length) > self.change_z)):
            self._add(length)  # the common case: the whole batch at once
        else:
            for row in length[:, None]:  # frame by frame, each against the lengths held then
                score = self._unlike(row)[0]
                self._cusum = max(0.0, self._cusum + np.nan_to_num(score) - self.change_z)
                self._since = self._since + [row] if self._cusum > 0 else []
                self._add(row)
                if self._cusum > self.change_sum:  # another person since the sum last left 0: restart from there
                    self._ring[:] = np.nan
                    self._next[:] = 0
                    self._add(np.concatenate(self._since))
                    self._cusum, self._since = 0.0, []
                    self.restarts += 1
        self._updates += 1
        if self._cached is not None and (self._updates % _REFRESH == 0 or np.min(self.counts) < _FIRM):
            self._cached = None

    def _add(self, length: np.ndarray) -> None:
        """Write the finite entries of (B, E) ``length`` into the rings, frame-major."""
        good = np.isfinite(length)
        frame, edge = np.nonzero(good)  # frame-major: each limb's lengths in frame order
        if len(edge):
            rank = np.cumsum(good, axis=0)[frame, edge] - 1  # this length's place among its limb's new ones
            self._ring[edge, (self._next[edge] + rank) % self._ring.shape[1]] = length[frame, edge]
            self._next += np.sum(good, axis=0)
            self._cached = None if np.min(self.counts) < _FIRM else self._cached

    def _unlike(self, length: np.ndarray) -> np.ndarray:
        """(B,) how unlike the lengths held each frame of (B, E) lengths (NaN: not confident) is: the mean over
        its tested limbs of z^2 clipped at ``_CLIP`` (z = (l - median) / scale; one person: ~1), NaN where fewer
        than ``_MIN_TESTED`` limbs can be tested.
        """
        self._held()  # refreshes the held lengths' median and scale
        z2 = np.minimum(((length - self._median) / self._scale) ** 2, _CLIP)
        tested = np.isfinite(z2)
        with np.errstate(invalid="ignore"):
            score = np.sum(np.where(tested, z2, 0.0), axis=1) / np.sum(tested, axis=1)
        return np.where(np.sum(tested, axis=1) >= _MIN_TESTED, score, np.nan)

    @property
    def counts(self) -> np.ndarray:
        """(E,) measurements held per limb."""
        return np.minimum(self._next, self._ring.shape[1])

    def estimate(self) -> LimbEstimate:
        """The current lengths and pairwise tolerances (priors where a limb has fewer than 3 measurements)."""
        return self._held()

    def _held(self) -> LimbEstimate:
        """The estimate from the lengths held (cached), with their median and scale for ``_unlike``."""
        if self._cached is not None:
            return self._cached
        mean, var = self.prior.copy(), self.prior_std ** 2
        n = self.counts
        some = n >= 3
        self._median, self._scale = np.full(len(n), np.nan), np.full(len(n), np.nan)
        tested = n[some] >= _MIN_HELD
        if np.any(some):
            values = self._ring[some, :max(1, min(int(self._next.max()), self._ring.shape[1]))]  # the filled part
            median = row_nanmedian(values)
            spread = _MAD_TO_STD * row_nanmedian(np.abs(values - median[:, None]))
            error2 = np.maximum((_MEDIAN_EFFICIENCY * spread) ** 2 / n[some], 1e-8)
            post = 1.0 / (1.0 / var[some] + 1.0 / error2)
            mean[some] = post * (mean[some] / var[some] + median / error2)
            var[some] = post
            # a new length's spread about the held median: the lengths' own, that median's, joint-centre play
            self._median[some] = np.where(tested, median, np.nan)
            self._scale[some] = np.sqrt(spread ** 2 + error2 + self.rigid_std ** 2)
        self._cached = LimbEstimate(mean, np.sqrt(var + self.rigid_std ** 2))
        return self._cached
