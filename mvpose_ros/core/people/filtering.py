"""Online temporal filtering of each tracked person's 3D joints: causal, per joint, NaN-aware.

Two filters, both causal (the output at a stamp depends only on inputs up to that stamp):

- ``one_euro`` (Casiez et al., CHI 2012), per joint and axis: a first-order low-pass whose cutoff
  rises with speed, ``cutoff = min_cutoff_hz + beta * |speed|``, the speed itself low-passed at
  ``derivative_cutoff_hz``. MediaPipe filters BlazePose's metric world landmarks with
  ``min_cutoff 0.1 Hz, beta 40 s/m, derivate_cutoff 1 Hz`` and no value scaling: the anchor here.
- ``kalman``: a constant-velocity Kalman filter per joint (state: position and velocity, the same
  isotropic covariance for x, y, z), driven by white-noise acceleration of spectral density
  ``acceleration_noise ** 2`` (m^2 s^-3), measured with the per-joint std given each set
  (``measurement_std_m`` where none is given). A measurement whose innovation exceeds
  ``gate_sigma`` standard deviations is ignored (an outlier), so one bad triangulation moves
  nothing. Its posterior std is returned as the per-joint uncertainty.

Where the per-joint std comes from is ``measurement_noise``: ``solver`` takes the std the set gives
(the 3D stage's ``PsmResult.std``, times ``std_scale``, at least ``min_measurement_std_m``; a joint
or a set without one, e.g. the triangulation paths, gets ``measurement_std_m``), ``fixed`` uses
``measurement_std_m`` for every joint whatever the set gives (the filter before the solver's std
was fed in). One Euro has no measurement noise; with ``solver`` its ``min_cutoff_hz`` is scaled per
joint by ``measurement_std_m / std`` (clipped to 1/4 .. 4): a noisier joint is smoothed harder.

A NaN joint is no measurement: the filter's prediction (Kalman) or last output (One Euro) stands in
for up to ``max_gap_s``; after that the joint comes out NaN and restarts at its next measurement.
``bone_lengths`` optionally pulls each bone towards its running mean length (over this person's
measured sets), moving both ends by their uncertainty share; this changes the output only, never
the filter state, so it stays causal and cannot drift.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from mvpose_ros.core.people.sections import from_section
from mvpose_ros.errors import MvposeError

__all__ = ["FilterConfig", "PoseFilter", "PeopleFilter", "FILTER_METHODS", "NOISE_SOURCES"]

FILTER_METHODS = ("none", "one_euro", "kalman")
NOISE_SOURCES = ("solver", "fixed")


@dataclass(frozen=True)
class FilterConfig:
    """Filter parameters; a graph.yaml ``people_filter:`` section fills them by these key names.

    method : ``kalman``, ``one_euro`` or ``none``.
    min_cutoff_hz, beta_s_per_m, derivative_cutoff_hz : One Euro (MediaPipe world landmarks: 0.1, 40, 1).
    acceleration_noise : Kalman process noise: square root of the white-noise acceleration's spectral
        density (m s^-2 Hz^-1/2); larger follows faster motion, smaller smooths more.
    measurement_std_m : Kalman measurement std where the set gives none (m).
    initial_speed_std_mps : Kalman velocity std when a joint (re)starts (m/s).
    gate_sigma : Kalman outlier gate: innovation length in its standard deviations (0: no gate).
    max_gap_s : longest time a joint is predicted without a measurement before it comes out NaN.
    bone_lengths : pull bones towards their running mean length (needs ``parents``).
    forget_s : ``PeopleFilter`` drops a person's filter after this long unseen.
    measurement_noise : ``solver`` (the set's per-joint std) or ``fixed`` (``measurement_std_m`` always).
    std_scale : factor on the set's std (``solver``; 2 measured best for the Kalman filter on RPSM output in
        bench_people_filter.py's ``solver`` part); min_measurement_std_m : its floor (m).
    """

    method: str = "kalman"
    min_cutoff_hz: float = 0.1
    beta_s_per_m: float = 40.0
    derivative_cutoff_hz: float = 1.0
    acceleration_noise: float = 2.0
    measurement_std_m: float = 0.02
    initial_speed_std_mps: float = 1.0
    gate_sigma: float = 4.0
    max_gap_s: float = 0.25
    bone_lengths: bool = False
    forget_s: float = 2.0
    measurement_noise: str = "solver"
    std_scale: float = 2.0
    min_measurement_std_m: float = 0.005

    def __post_init__(self) -> None:
        if self.method not in FILTER_METHODS:
            raise MvposeError(f"people_filter: 'method' must be one of {list(FILTER_METHODS)}, got {self.method!r}")
        if self.measurement_noise not in NOISE_SOURCES:
            raise MvposeError(f"people_filter: 'measurement_noise' must be one of {list(NOISE_SOURCES)}, "
                              f"got {self.measurement_noise!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type == "float" and (not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0):
                raise MvposeError(f"people_filter: '{f.name}' must be a finite number >= 0, got {value!r}")
        for name in ("min_cutoff_hz", "derivative_cutoff_hz", "measurement_std_m", "std_scale"):
            if getattr(self, name) <= 0:
                raise MvposeError(f"people_filter: '{name}' must be > 0, got {getattr(self, name)!r}")

    @classmethod
    def from_mapping(cls, section: dict | None) -> FilterConfig:
        """From a graph.yaml ``people_filter:`` section (unknown keys are an error naming them)."""
        return from_section(cls, section, "people_filter")


def _alpha(cutoff_hz: np.ndarray, dt: float) -> np.ndarray:
    """Exponential smoothing factor of a first-order low-pass at ``cutoff_hz`` for a step of ``dt`` s."""
    tau = 1.0 / (2.0 * np.pi * cutoff_hz)
    return 1.0 / (1.0 + tau / dt)


class PoseFilter:
    """One person's filter over (J, 3) joints; ``update`` returns the filtered joints and their std (m)."""

    def __init__(self, num_joints: int, config: FilterConfig | None = None,
                 parents: Sequence[int] | None = None) -> None:
        self.config = config or FilterConfig()
        J = int(num_joints)
        if self.config.bone_lengths and (parents is None or len(parents) != J):
            raise MvposeError(f"people_filter: 'bone_lengths' needs the skeleton's {J} parents")
        self._bones = (np.array([(p, j) for j, p in enumerate(parents) if p >= 0], dtype=int).reshape(-1, 2)
                       if parents is not None else np.zeros((0, 2), dtype=int))
        self._bone_sum = np.zeros(len(self._bones))
        self._bone_count = np.zeros(len(self._bones))
        self._x = np.full((J, 3), np.nan)  # position (Kalman) / filtered value (One Euro)
        self._v = np.zeros((J, 3))  # velocity (Kalman) / filtered derivative (One Euro)
        self._raw = np.full((J, 3), np.nan)  # One Euro: last raw measurement
        self._P = np.zeros((J, 3))  # Kalman covariance terms P00, P01, P11 (isotropic)
        self._seen = np.full(J, -np.inf)  # stamp of each joint's last accepted measurement
        self._stamp = -np.inf
        self._outlier_since = np.full(J, np.inf)  # Kalman: start of each joint's run of outliers
        self.outliers = 0  # measurements the outlier gate down-weighted, for reports

    @property
    def last_stamp(self) -> float:
        return self._stamp

    def update(self, stamp_s: float, joints: np.ndarray, std_m: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """Filtered (J, 3) joints and (J,) std in metres at ``stamp_s``; NaN joints are not measured.

        std_m : (J,) per-joint measurement std in metres (NaN or None: ``measurement_std_m``); used with
        ``measurement_noise: solver`` only.
        Raises MvposeError for a stamp before the previous one or a malformed array.
        """
        J = self._x.shape[0]
        joints = np.asarray(joints, dtype=np.float64)
        if joints.shape != (J, 3):
            raise MvposeError(f"people_filter: joints must be ({J}, 3) metres, got shape {joints.shape}")
        stamp_s = float(stamp_s)
        if not np.isfinite(stamp_s) or stamp_s < self._stamp:
            raise MvposeError(f"people_filter: stamp {stamp_s} s is not after the previous {self._stamp} s")
        cfg = self.config
        std = np.full(J, np.nan) if std_m is None else np.asarray(std_m, dtype=np.float64)
        if std.shape != (J,):
            raise MvposeError(f"people_filter: std_m must be ({J},) metres, got shape {std.shape}")
        given = np.where(np.isfinite(std) & (std > 0), std, cfg.measurement_std_m)  # reported by ``none``
        if cfg.measurement_noise == "solver":
            std = np.maximum(std * cfg.std_scale, cfg.min_measurement_std_m)
        std = np.where(np.isfinite(std) & (std > 0) & (cfg.measurement_noise == "solver"), std,
                       cfg.measurement_std_m)
        dt = stamp_s - self._stamp if np.isfinite(self._stamp) else 0.0
        self._stamp = stamp_s
        measured = np.isfinite(joints).all(axis=1)
        fresh = measured & (stamp_s - self._seen > cfg.max_gap_s)  # first sight, or back after a long gap
        if cfg.method == "none":
            out, out_std = np.where(measured[:, None], joints, np.nan), np.where(measured, given, np.nan)
            self._seen[measured] = stamp_s
        elif cfg.method == "one_euro":
            out, out_std = self._one_euro(joints, std, measured, fresh, dt)
        else:
            out, out_std = self._kalman(joints, std, measured, fresh, dt)
        stale = stamp_s - self._seen > cfg.max_gap_s
        out = np.where(stale[:, None], np.nan, out)
        out_std = np.where(stale, np.nan, out_std)
        if cfg.bone_lengths and len(self._bones):
            out = self._constrain(out, out_std, joints)
        return out, out_std

    def _one_euro(self, z, std, measured, fresh, dt):
        cfg = self.config
        self._x[fresh], self._raw[fresh], self._v[fresh] = z[fresh], z[fresh], 0.0
        step = measured & ~fresh
        if dt > 0 and step.any():
            since = np.maximum(dt, 1e-9)
            speed = (z[step] - self._raw[step]) / since
            self._v[step] += _alpha(np.array(cfg.derivative_cutoff_hz), since) * (speed - self._v[step])
            floor = cfg.min_cutoff_hz * np.clip(cfg.measurement_std_m / std[step], 0.25, 4.0)[:, None]
            cutoff = floor + cfg.beta_s_per_m * np.abs(self._v[step])
            self._x[step] += _alpha(cutoff, since) * (z[step] - self._x[step])
            self._raw[step] = z[step]
        self._seen[fresh | (step if dt > 0 else False)] = self._stamp  # same stamp twice: the first stands
        return self._x.copy(), np.where(np.isfinite(self._x).all(axis=1), std, np.nan)

    def _kalman(self, z, std, measured, fresh, dt):
        cfg = self.config
        P00, P01, P11 = self._P[:, 0], self._P[:, 1], self._P[:, 2]
        if dt > 0:  # predict every live joint
            q = cfg.acceleration_noise ** 2
            self._x += self._v * dt
            P00 += 2 * dt * P01 + dt * dt * P11 + q * dt ** 3 / 3
            P01 += dt * P11 + q * dt * dt / 2
            P11 += q * dt
        R = std ** 2
        S = P00 + R
        innovation = z - self._x
        with np.errstate(invalid="ignore"):
            norm2 = np.sum(innovation ** 2, axis=1) / S  # squared innovation length in its std
        outlier = measured & ~fresh & (norm2 > cfg.gate_sigma ** 2) if cfg.gate_sigma > 0 else np.zeros_like(fresh)
        self._outlier_since[measured & ~outlier] = np.inf
        self._outlier_since[outlier] = np.minimum(self._outlier_since[outlier], self._stamp)
        persistent = outlier & (self._stamp - self._outlier_since > cfg.max_gap_s)  # it really moved
        fresh, outlier = fresh | persistent, outlier & ~persistent
        self._outlier_since[persistent] = np.inf
        self.outliers += int(outlier.sum())
        self._x[fresh], self._v[fresh] = z[fresh], 0.0
        P00[fresh], P01[fresh], P11[fresh] = R[fresh], 0.0, cfg.initial_speed_std_mps ** 2
        step = measured & ~fresh
        with np.errstate(invalid="ignore", divide="ignore"):  # an outlier counts as if its std put it on the gate
            S = np.where(outlier, norm2 * S / max(cfg.gate_sigma, 1e-9) ** 2, P00 + R)
        K0, K1 = np.where(step, P00 / S, 0.0), np.where(step, P01 / S, 0.0)
        self._x += K0[:, None] * np.where(step[:, None], innovation, 0.0)
        self._v += K1[:, None] * np.where(step[:, None], innovation, 0.0)
        P11 -= K1 * P01
        P01 *= 1 - K0
        P00 *= 1 - K0
        self._seen[measured] = self._stamp
        return self._x.copy(), np.sqrt(P00)

    def _constrain(self, out: np.ndarray, std: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """Move each bone's ends along it towards the running mean length (Jacobi step, shares by variance)."""
        a, b = self._bones[:, 0], self._bones[:, 1]
        length = np.linalg.norm(measured[b] - measured[a], axis=1)
        ok = np.isfinite(length)
        self._bone_sum[ok] += length[ok]
        self._bone_count[ok] += 1
        target = np.where(self._bone_count > 0, self._bone_sum / np.maximum(self._bone_count, 1), np.nan)
        vec = out[b] - out[a]
        now = np.linalg.norm(vec, axis=1)
        var_a, var_b = np.nan_to_num(std[a] ** 2, nan=1.0), np.nan_to_num(std[b] ** 2, nan=1.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            fix = ((target - now) / now)[:, None] * vec  # grows the bone by this vector
            share_b = (var_b / (var_a + var_b))[:, None]
        usable = np.isfinite(fix).all(axis=1)
        move = np.zeros_like(out)
        count = np.zeros(len(out))
        np.add.at(move, b[usable], share_b[usable] * fix[usable])
        np.add.at(move, a[usable], -(1 - share_b[usable]) * fix[usable])
        np.add.at(count, b[usable], 1)
        np.add.at(count, a[usable], 1)
        return out + move / np.maximum(count, 1)[:, None]


class PeopleFilter:
    """A ``PoseFilter`` per track id; filters of people unseen for ``forget_s`` are dropped."""

    def __init__(self, num_joints: int, config: FilterConfig | None = None,
                 parents: Sequence[int] | None = None) -> None:
        self.config = config or FilterConfig()
        self._num_joints, self._parents = int(num_joints), parents
        self._filters: dict[int, PoseFilter] = {}

    @property
    def ids(self) -> list[int]:
        return sorted(self._filters)

    def update(self, stamp_s: float, ids: Sequence[int], poses: np.ndarray, std_m: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """Filtered (P, J, 3) poses and (P, J) std for one set; ids < 0 (tentative) pass unfiltered."""
        poses = np.asarray(poses, dtype=np.float64).reshape(len(ids), self._num_joints, 3)
        out = poses.copy()
        out_std = np.full(poses.shape[:2], np.nan) if std_m is None else np.array(std_m, dtype=np.float64)
        for p, track in enumerate(ids):
            if track < 0:
                continue
            filt = self._filters.setdefault(int(track), PoseFilter(self._num_joints, self.config, self._parents))
            out[p], out_std[p] = filt.update(stamp_s, poses[p], None if std_m is None else out_std[p])
        self._filters = {k: f for k, f in self._filters.items() if stamp_s - f.last_stamp <= self.config.forget_s}
        return out, out_std
