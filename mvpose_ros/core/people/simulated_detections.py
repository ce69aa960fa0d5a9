"""Several people as a detector would report them: real motion placed in a room, seen through a rig.

For tests and benchmarks of association, tracking and filtering without a detector: each person's
motion (J, 3 joints per frame, metres) is resampled to one rate, its own walk removed and replaced
by a chosen straight path (so people can be placed apart, or made to cross), then projected into
every view with pixel noise, missed joints, hidden views, spurious people and a shuffled order per
view (identities removed, as a detector gives them).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.errors import MvposeError

__all__ = ["resample_motion", "on_path", "ViewDetections", "view_detections", "turned_rig"]


def resample_motion(joints: np.ndarray, fps: float, rate_hz: float, duration_s: float) -> np.ndarray:
    """(F', J, 3) joints at ``rate_hz`` for ``duration_s``, linearly interpolated; the clip plays forward
    then backward as often as needed (continuous, no jump at its ends).
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or len(joints) < 2 or fps <= 0 or rate_hz <= 0:
        raise MvposeError(f"resample_motion: need (F >= 2, J, 3) joints and positive rates, got {joints.shape}")
    t = np.arange(int(round(duration_s * rate_hz))) / rate_hz * fps  # in source frames
    period = 2 * (len(joints) - 1)
    t = np.mod(t, period)
    t = np.where(t > len(joints) - 1, period - t, t)
    lo = np.minimum(np.floor(t).astype(int), len(joints) - 2)
    w = (t - lo)[:, None, None]
    return (1 - w) * joints[lo] + w * joints[lo + 1]


def on_path(joints: np.ndarray, start_xy: Sequence[float], end_xy: Sequence[float], root: int = 0) -> np.ndarray:
    """The motion walking in place (its root's horizontal path removed) moved from ``start_xy`` to
    ``end_xy`` at constant speed over its frames (world metres, Z up).
    """
    joints = np.asarray(joints, dtype=np.float64)
    path = np.linspace(np.asarray(start_xy, dtype=np.float64), np.asarray(end_xy, dtype=np.float64), len(joints))
    out = joints.copy()
    out[..., :2] += (path - joints[:, root, :2])[:, None, :]
    return out


@dataclass(frozen=True)
class ViewDetections:
    """One set as a detector reports it: per view (K_v, J, 2) pixels, (K_v, J) confidences, and the
    true person of each detection (-1: spurious), the order shuffled per view.
    """

    points: list[np.ndarray]
    confidences: list[np.ndarray]
    truth: list[np.ndarray]


def view_detections(rig: CameraRig, people: np.ndarray, rng: np.random.Generator, noise_px: float = 3.0,
                    missed_joint: float = 0.05, hidden: np.ndarray | None = None, spurious: float = 0.0,
                    min_joints_in_image: int = 6) -> ViewDetections:
    """Detections of people (P, J, 3) metres in every view of ``rig``.

    noise_px : Gaussian pixel noise per joint and axis. missed_joint : chance a joint is missed (NaN,
    confidence 0). hidden : (P, V) True where a person is not detected in a view (occluded, out of
    it). spurious : mean number of spurious detections per view (Poisson), each a real pose of one of
    the people moved 1.5 to 3 m sideways, seen in that view only. A person with fewer than
    ``min_joints_in_image`` joints inside a view's image is not detected there.
    """
    people = np.asarray(people, dtype=np.float64).reshape(-1, *np.shape(people)[-2:])
    P, J = people.shape[:2]
    V = len(rig)
    hidden = np.zeros((P, V), dtype=bool) if hidden is None else np.asarray(hidden, dtype=bool)
    uv = rig.project(people) if P else np.zeros((V, 0, J, 2))  # (V, P, J, 2)
    points, confs, truth = [], [], []
    for v, cam in enumerate(rig):
        pts, who = [uv[v, p] for p in range(P) if not hidden[p, v]], [p for p in range(P) if not hidden[p, v]]
        for _ in range(rng.poisson(spurious) if P and spurious > 0 else 0):
            angle, dist = rng.uniform(0, 2 * np.pi), rng.uniform(1.5, 3.0)
            ghost = people[rng.integers(P)] + np.array([np.cos(angle) * dist, np.sin(angle) * dist, 0.0])
            pts.append(cam.project(ghost))
            who.append(-1)
        kept_pts, kept_conf, kept_who = [], [], []
        for p_uv, w in zip(pts, who):
            inside = cam.in_image(p_uv) & np.isfinite(p_uv).all(axis=-1)
            if inside.sum() < min_joints_in_image:
                continue
            noisy = p_uv + rng.normal(0.0, noise_px, p_uv.shape)
            ok = inside & (rng.random(J) >= missed_joint)
            kept_pts.append(np.where(ok[:, None], noisy, np.nan))
            kept_conf.append(np.where(ok, rng.uniform(0.6, 1.0, J), 0.0))
            kept_who.append(w)
        order = rng.permutation(len(kept_pts))
        points.append(np.array(kept_pts, dtype=np.float64).reshape(-1, J, 2)[order])
        confs.append(np.array(kept_conf, dtype=np.float64).reshape(-1, J)[order])
        truth.append(np.array(kept_who, dtype=int)[order])
    return ViewDetections(points, confs, truth)


def turned_rig(rig: CameraRig, angle_rad: float, centre_xy: Sequence[float] = (0.0, 0.0),
               suffix: str = "_turned") -> CameraRig:
    """``rig`` turned about the vertical axis through ``centre_xy`` (a second ring of cameras, e.g. 4 -> 8)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    shift = np.array([centre_xy[0], centre_xy[1], 0.0])
    cams = []
    for cam in rig:
        R = cam.R @ turn.T  # world -> turned world is ``turn``; undo it before the old pose
        centre = turn @ (cam.center - shift) + shift
        cams.append(replace(cam, R=R, t=-R @ centre, name=cam.name + suffix, frame_id=""))
    return CameraRig(tuple(cams), rig.world_frame)
