"""``estimate_psm`` without a ``LimbTracker`` (its fresh per-call tracker) on one call holding two people.

Real shipped H36M S9 cameras (with their distortion) and the builtin motion; the second person is the first
scaled by 0.85 about the pelvis (every limb 15 % shorter, 1.5-7 cm). A tracker that kept the first person's
firm lengths pulled the second's exact joints cm off (issue 15: 17.9 mm on the paper suite's exact maps).
Also: the batched paths an evaluator takes (the PSM with a tracker, heatmap triangulation) equal per-set calls.
"""

import numpy as np

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.geometry.triangulation import triangulate
from mvpose_ros.core.heatmaps.maps import apply_affine, argmax_subpixel, crop_affine, invert_affine, render_gaussians
from mvpose_ros.core.heatmaps.views import HeatmapViews
from mvpose_ros.core.pose3d.limb_online import LimbTracker
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.core.pose3d.pictorial import RpsmConfig, estimate_psm
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.io.synthetic import load_motion


def _two_people(step, first, second):
    """(rig, poses (F, J, 3), image uv (F, V, J, 2), crops (F, V, 2, 3)): ``first`` frames of the builtin motion,
    then ``second`` of it scaled by 0.85 about the pelvis, every ``step``-th frame.
    """
    rig = load_shipped_rig("h36m_S9")
    motion = load_motion("builtin").joints[::step][:first + second]
    pelvis = motion[:, H36M17.root:H36M17.root + 1]
    poses = motion.copy()
    poses[first:] = pelvis[first:] + 0.85 * (motion[first:] - pelvis[first:])
    uv = np.moveaxis(rig.project(poses), 0, 1)  # (F, V, J, 2) image px
    lo, hi = uv.min(axis=2), uv.max(axis=2)
    affine = crop_affine((lo + hi) / 2, 1.25 * np.max(hi - lo, axis=-1), (64, 64))
    return rig, poses, uv, affine


def _maps(uv, affine, jitter_px, seed=3):
    """64 px heatmaps (sigma 2 px, amplitude 1) of the image points ``uv``, jittered by ``jitter_px`` (std)."""
    noisy = uv + np.random.default_rng(seed).normal(scale=jitter_px, size=uv.shape) if jitter_px else uv
    return render_gaussians(apply_affine(affine, noisy), 64, 64, 2.0, np.ones(uv.shape[:3]))


def _mpjpe_mm(joints, poses):
    return 1000 * float(np.mean(np.linalg.norm(joints - poses, axis=-1)))


def test_exact_maps_of_two_people_in_one_call_stay_exact():
    rig, poses, uv, affine = _two_people(13, 10, 6)
    maps = _maps(uv, affine, 0.0)
    result = estimate_psm(maps, HeatmapViews.from_rig(rig, affine), LimbPriors.default().lengths, RpsmConfig())
    assert _mpjpe_mm(result.history[0], poses) < 0.5  # the robust start is exact
    assert _mpjpe_mm(result.joints, poses) <= 2.0
    assert _mpjpe_mm(result.joints[10:], poses[10:]) <= 2.0  # the second person too


def test_jittered_maps_of_two_people_rpsm_at_or_below_triangulation():
    rig, poses, uv, affine = _two_people(5, 30, 20)  # the tracker firms up on 30 frames, then the person changes
    maps = _maps(uv, affine, 5.0, seed=4)
    result = estimate_psm(maps, HeatmapViews.from_rig(rig, affine), LimbPriors.default().lengths, RpsmConfig())
    peak_uv, peak = argmax_subpixel(maps)
    tri = triangulate(apply_affine(invert_affine(affine), peak_uv), rig, peak)
    assert _mpjpe_mm(result.joints, poses) <= _mpjpe_mm(tri, poses)


def test_limb_tracker_restarts_for_another_person_but_not_for_noise():
    motion = load_motion("builtin").joints[:240]
    rng = np.random.default_rng(8)
    support = np.full(motion.shape[:2], 4)
    tracker = LimbTracker(LimbPriors.default())
    for frame in motion[:200]:  # one person, 1 cm of noise per coordinate, frame by frame as a node feeds it
        tracker.update(frame[None] + rng.normal(scale=0.01, size=(1, *frame.shape)), support[:1])
    assert tracker.restarts == 0
    pelvis = motion[200:, H36M17.root:H36M17.root + 1]
    other = pelvis + 0.85 * (motion[200:] - pelvis)
    for frame in other:
        tracker.update(frame[None] + rng.normal(scale=0.01, size=(1, *frame.shape)), support[:1])
    assert tracker.restarts == 1
    truth = H36M17.bone_lengths(other).mean(axis=0)
    assert np.all(np.abs(tracker.estimate().lengths - truth) < 0.01)  # the second person's, not the first's


def test_limb_tracker_without_the_change_test_keeps_the_first_person():
    motion = load_motion("builtin").joints[:80]
    pelvis = motion[40:, H36M17.root:H36M17.root + 1]
    other = pelvis + 0.85 * (motion[40:] - pelvis)
    support = np.full((40, H36M17.num_joints), 4)
    tracker = LimbTracker(LimbPriors.default(), change_z=None)
    tracker.update(motion[:40], support)
    tracker.update(other, support)
    assert tracker.restarts == 0 and tracker.counts.min() == 80


def test_psm_with_a_tracker_in_one_batch_equals_frame_by_frame_calls():
    rig, poses, uv, affine = _two_people(13, 10, 6)
    maps = _maps(uv, affine, 5.0)
    config, priors = RpsmConfig(passes=0), LimbPriors.default()
    batch = estimate_psm(maps, HeatmapViews.from_rig(rig, affine), priors, config, tracker=LimbTracker(priors))
    tracker = LimbTracker(priors)
    single = [estimate_psm(maps[f], HeatmapViews.from_rig(rig, affine[f]), priors, config, tracker=tracker)
              for f in range(len(maps))]
    np.testing.assert_allclose(batch.joints, np.stack([s.joints for s in single]), atol=1e-12)
    np.testing.assert_allclose(batch.std, np.stack([s.std for s in single]), rtol=1e-9)
    assert np.ptp(batch.std[:, 3]) > 0  # the tolerance changes over the frames (the priors, then measured)


def test_batched_heatmap_triangulation_equals_the_per_set_call():
    from mvpose_ros.core.geometry.camera import CameraRig
    from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth
    from mvpose_ros.core.pose3d.estimate import estimate_pose, triangulate_heatmaps

    rig = load_shipped_rig("h36m_S9")
    poses = load_motion("builtin").joints[::40][:5]
    grids = [heatmap_camera(camera, 80, 80) for camera in rig]
    maps = np.stack([render_ground_truth(pose, grids, 2.0) for pose in poses])  # (F, V, J, h, w)
    maps[1, 2] = np.nan  # a view missing in frame 1
    maps[3, :, 4] = 0.0  # a joint no view saw in frame 3
    joints, confidence = triangulate_heatmaps(maps, CameraRig(tuple(grids)), RpsmConfig())
    for f in range(len(poses)):
        one, one_confidence = estimate_pose(maps[f], grids, "triangulation", RpsmConfig(), None)
        np.testing.assert_allclose(joints[f], one, atol=1e-9, equal_nan=True)
        np.testing.assert_allclose(np.clip(confidence[f], 0, 1), one_confidence, atol=1e-6)
    assert np.all(np.isnan(joints[3, 4])) and np.all(np.isfinite(joints[1]))
