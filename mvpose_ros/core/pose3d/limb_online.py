"""The person's own limb lengths, estimated online from confidently triangulated frames.

``LimbTracker`` keeps, per limb, the last ``window`` lengths measured between two joints that were each
triangulated from at least ``min_views`` agreeing views (robust triangulation, no ground truth). Its
estimate combines the training priors (mean, and a spread of at least ``prior_floor``: 6 cm, a person's
limbs and a skeleton's joint definitions differ from the training mean by several cm) with the median
of those measurements (its standard error shrinking as 1 / sqrt(n)) as two Gaussians; the tolerance
handed to the pairwise term is that posterior spread plus ``rigid_std`` (joint centres are not fixed
points on a real body). With few or no confident frames the estimate is the priors.
"""

from __future__ import annotations

import numpy as np

from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.errors import MvposeError

__all__ = ["LimbTracker", "LimbEstimate", "row_nanmedian"]

_MAD_TO_STD = 1.4826
_MEDIAN_EFFICIENCY = 1.2533  # standard error of a median over that of a mean, Gaussian samples
_FIRM, _REFRESH = 100, 8  # with >= 100 lengths per limb the estimate is recomputed every 8th update only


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

    priors : ``LimbPriors`` (lengths and std) or (E,) lengths (std then ``prior_floor``).
    """

    def __init__(self, priors: object, skeleton: Skeleton = H36M17, min_views: int = 3, window: int = 1000,
                 prior_floor: float = 0.06, rigid_std: float = 0.008) -> None:
        lengths = np.asarray(getattr(priors, "lengths", priors), dtype=np.float64)
        E = len(skeleton.edges)
        if lengths.shape != (E,) or not np.all(np.isfinite(lengths)) or np.any(lengths <= 0):
            raise MvposeError(f"limb tracker: priors must hold {E} positive lengths, got shape {lengths.shape}")
        std = np.asarray(getattr(priors, "std", np.zeros(E)), dtype=np.float64)
        if min_views < 2 or window < 1 or prior_floor <= 0 or rigid_std < 0:
            raise MvposeError("limb tracker: min_views >= 2, window >= 1, prior_floor > 0 and rigid_std >= 0")
        self.skeleton = skeleton
        self.prior = lengths
        self.prior_std = np.maximum(np.nan_to_num(std), prior_floor)
        self.min_views, self.rigid_std = int(min_views), float(rigid_std)
        self._ring = np.full((E, int(window)), np.nan)  # per limb, the last ``window`` lengths
        self._next = np.zeros(E, dtype=np.int64)  # lengths written per limb so far
        self._cached: LimbEstimate | None = None
        self._updates = 0
        edges = np.array(skeleton.edges, dtype=np.int64).reshape(-1, 2)
        self._parent, self._child = edges[:, 0], edges[:, 1]

    def update(self, joints: np.ndarray, support: np.ndarray) -> None:
        """Add the limbs of (B, J, 3) metres ``joints`` whose two ends have ``support`` (B, J) >= min_views."""
        joints = np.asarray(joints, dtype=np.float64).reshape(-1, self.skeleton.num_joints, 3)
        support = np.asarray(support).reshape(-1, self.skeleton.num_joints)
        length = np.linalg.norm(joints[:, self._child] - joints[:, self._parent], axis=-1)  # (B, E)
        good = (support[:, self._child] >= self.min_views) & (support[:, self._parent] >= self.min_views)
        good &= np.isfinite(length)
        frame, edge = np.nonzero(good)  # frame-major: each limb's lengths in frame order
        if len(edge):
            rank = np.cumsum(good, axis=0)[frame, edge] - 1  # this length's place among its limb's new ones
            self._ring[edge, (self._next[edge] + rank) % self._ring.shape[1]] = length[frame, edge]
            self._next += np.sum(good, axis=0)
        self._updates += 1
        if self._cached is not None and (self._updates % _REFRESH == 0 or np.min(self.counts) < _FIRM):
            self._cached = None

    @property
    def counts(self) -> np.ndarray:
        """(E,) measurements held per limb."""
        return np.minimum(self._next, self._ring.shape[1])

    def estimate(self) -> LimbEstimate:
        """The current lengths and pairwise tolerances (priors where a limb has fewer than 3 measurements)."""
        if self._cached is not None:
            return self._cached
        mean, var = self.prior.copy(), self.prior_std ** 2
        n = self.counts
        some = n >= 3
        if np.any(some):
            values = self._ring[some]
            median = row_nanmedian(values)
            spread = _MAD_TO_STD * row_nanmedian(np.abs(values - median[:, None]))
            error2 = np.maximum((_MEDIAN_EFFICIENCY * spread) ** 2 / n[some], 1e-8)
            post = 1.0 / (1.0 / var[some] + 1.0 / error2)
            mean[some] = post * (mean[some] / var[some] + median / error2)
            var[some] = post
        self._cached = LimbEstimate(mean, np.sqrt(var + self.rigid_std ** 2))
        return self._cached
