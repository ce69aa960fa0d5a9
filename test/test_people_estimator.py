"""core.people.estimator (association -> per-person 3D -> tracking -> filter) and the people scores, without ROS,
on real motion through the real H36M cameras; synthetic scenes of several people (io.synthetic)."""

import numpy as np
import pytest

from mvpose_ros.core.evaluation.people_metrics import PeopleScore, match_people
from mvpose_ros.core.people.estimator import PeopleEstimator
from mvpose_ros.core.people.filtering import FilterConfig
from mvpose_ros.core.people.simulated_detections import on_path, view_detections
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.synthetic import SyntheticScene, load_motion, place_people, resolve_rig

RIG = resolve_rig("h36m:S9")


def two_people(frames=40):
    """The shipped walk and the same walk 250 frames later, on two straight paths 1.2 m apart (25 fps)."""
    clip = load_motion().joints
    a = on_path(clip[0:2 * frames:2], (-0.6, -0.8), (-0.6, 0.8))
    b = on_path(clip[250:250 + 2 * frames:2], (0.6, 0.8), (0.6, -0.8))
    return np.stack([a, b], axis=1)  # (F, 2, J, 3)


def run(estimator, people, seed=0, **noise):
    rng = np.random.default_rng(seed)
    score = PeopleScore()
    for f, pp in enumerate(people):
        found = view_detections(RIG, pp, rng, **noise)
        out = estimator(f / 25.0, found.points, found.confidences, RIG)
        keep = out.confirmed
        score.add(pp, out.joints[keep], out.ids[keep])
    return score.summary(), out


@pytest.mark.parametrize("method", ["triangulation", "rpsm"])
def test_two_people_keep_their_ids_and_errors_of_one_alone(method):
    people = two_people()
    both, _ = run(PeopleEstimator(method, priors=LimbPriors.default()), people, noise_px=3.0, missed_joint=0.05)
    alone, _ = run(PeopleEstimator(method, priors=LimbPriors.default()), people[:, :1], noise_px=3.0,
                   missed_joint=0.05)
    assert both["persons_gt"] == 2 and both["id_switches"] == 0 and both["false_person_frames"] == 0
    assert both["missed_person_frames"] <= 2  # the first set: tracks are tentative until their second hit
    assert max(both["persons_mpjpe_mm"]) < 40.0
    assert both["persons_mpjpe_mm"][0] <= 1.2 * alone["persons_mpjpe_mm"][0]


def test_the_3d_stage_std_reaches_the_filter_and_triangulation_falls_back():
    people = two_people(8)
    raw = FilterConfig(method="none", measurement_noise="solver")
    _, rpsm = run(PeopleEstimator("rpsm", people_filter=raw, priors=LimbPriors.default()), people, noise_px=3.0)
    std = rpsm.std[rpsm.confirmed]
    assert np.isfinite(std).all() and np.ptp(std) > 1e-3  # the RPSM's own std, per joint, unfloored
    _, tri = run(PeopleEstimator("triangulation", people_filter=raw), people, noise_px=3.0)
    np.testing.assert_array_equal(tri.std[tri.confirmed], raw.measurement_std_m)  # none from triangulation
    filtered = {noise: run(PeopleEstimator("rpsm", people_filter=FilterConfig(measurement_noise=noise),
                                           priors=LimbPriors.default()), people, noise_px=3.0)[1]
                for noise in ("solver", "fixed")}
    assert not np.allclose(filtered["solver"].joints, filtered["fixed"].joints)


def test_spurious_people_and_hidden_views_make_no_false_person():
    people = two_people(30)
    summary, out = run(PeopleEstimator("triangulation"), people, noise_px=3.0, spurious=1.0)
    assert summary["id_switches"] == 0 and summary["false_person_frames"] == 0
    assert summary["missed_person_frames"] <= 2 and out.longest >= 0 and out.views.shape == (2, 4)


def test_a_stamp_back_in_time_restarts_tracks_and_filters():
    people = two_people(6)
    est = PeopleEstimator("triangulation")
    rng = np.random.default_rng(1)
    for stamp in (0.0, 0.04, 0.08, 0.0, 0.04):
        found = view_detections(RIG, people[0], rng, noise_px=1.0)
        out = est(stamp, found.points, found.confidences, RIG)
    assert est.restarts == 1 and sorted(out.ids.tolist()) == [0, 1]  # ids from 0 again after the loop


def test_nobody_and_a_crowd_of_ten_do_not_break_it():
    est = PeopleEstimator("triangulation")
    empty = est(0.0, [np.zeros((0, 17, 2))] * 4, [np.zeros((0, 17))] * 4, RIG)
    assert empty.joints.shape == (0, 17, 3) and empty.longest == -1 and len(empty.confirmed) == 0
    clip = load_motion().joints[:3]
    crowd = np.stack([on_path(clip, (x, y), (x, y)) for x in (-1.2, -0.4, 0.4, 1.2) for y in (-0.9, 0.0, 0.9)][:10],
                     axis=1)
    rng = np.random.default_rng(2)
    for f, pp in enumerate(crowd):
        found = view_detections(RIG, pp, rng, noise_px=2.0)
        out = est(0.04 * (f + 1), found.points, found.confidences, RIG)
    assert len(out.ids) <= 10 and np.isfinite(out.joints).any()
    with pytest.raises(MvposeError, match="one"):
        est(1.0, [np.zeros((0, 17, 2))] * 3, [np.zeros((0, 17))] * 3, RIG)


def test_people_score_counts_switches_misses_and_false_people():
    a, b = np.zeros((17, 3)), np.full((17, 3), 2.0)
    score = PeopleScore(gate_m=0.5)
    score.add(np.stack([a, b]), np.stack([b + 0.01, a + 0.01]), np.array([7, 3]))  # matched across the order
    score.add(np.stack([a, b]), np.stack([a, b + 1.0]), np.array([3, 7]))  # a: id 3 after 3 (ok); b too far: missed
    score.add(np.stack([a, b]), np.stack([a, b, a + 5.0]), np.array([9, 7, 8]))  # a switches 3 -> 9; a false one
    s = score.summary()
    assert s["persons_gt"] == 2 and s["id_switches"] == 1
    assert s["missed_person_frames"] == 1 and s["false_person_frames"] == 2  # the far b, the one 5 m off
    assert s["persons_matched_frames"] == [3, 2] and s["persons_mpjpe_mm"][0] == pytest.approx(np.sqrt(3) * 10 / 3)
    assert list(match_people(np.stack([a, b]), np.zeros((0, 17, 3)), 0.5)) == [-1, -1]
    with pytest.raises(MvposeError, match="ids"):
        score.add(np.stack([a]), np.stack([a]), np.array([1, 2]))


def test_place_people_keeps_the_first_and_everyone_apart_and_in_view():
    walk = load_motion()
    other = load_motion()  # the same walk: it must go elsewhere
    placed = place_people([walk, other], RIG)
    assert np.array_equal(placed[0].joints, walk.joints)
    gap = np.linalg.norm(placed[0].joints[:, 0, :2] - placed[1].joints[:, 0, :2], axis=-1)
    assert gap.min() >= 0.8 and placed[1].num_frames == walk.num_frames
    scene = SyntheticScene(RIG.scaled(0.1), walk, others=(placed[1],))
    frame = next(scene.frames(1))
    assert frame.people_3d.shape == (2, 17, 3) and frame.people_2d.shape == (4, 2, 17, 2)
    assert np.array_equal(frame.joints_3d, walk.joints[0])
    with pytest.raises(MvposeError, match="no place"):
        place_people([walk, other], RIG, gap_m=5.0)


def test_two_people_hugging_stay_two_with_their_ids():
    clip = load_motion().joints
    people = np.stack([on_path(clip[0:60:2], (-0.15, -0.5), (-0.15, 0.5)),
                       on_path(clip[250:310:2], (0.15, -0.5), (0.15, 0.5))], axis=1)  # pelvises 0.3 m apart
    summary, _ = run(PeopleEstimator("triangulation"), people, noise_px=3.0, missed_joint=0.05)
    assert summary["id_switches"] == 0 and summary["false_person_frames"] == 0
    assert summary["missed_person_frames"] <= 2 and max(summary["persons_mpjpe_mm"]) < 30.0


def test_a_person_leaving_the_views_is_published_while_two_views_see_them():
    person = on_path(load_motion().joints[0:100:2], (0.0, 0.0), (4.0, 0.0))[:, None]  # walks out to the side
    est, rng = PeopleEstimator("triangulation"), np.random.default_rng(0)
    for f, pp in enumerate(person):
        found = view_detections(RIG, pp, rng, noise_px=3.0)
        out = est(f / 25.0, found.points, found.confidences, RIG)
        views = sum(len(p) for p in found.points)
        if views < 2:
            assert len(out.ids) == 0  # one view cannot place anybody
        elif f > 1:
            assert list(out.ids) == [0]


def test_a_camera_that_sees_nobody_for_half_a_minute_changes_no_id():
    clip = load_motion().joints
    frames = 300  # 30 s at 10 Hz, the clip played forth and back
    walk = np.concatenate([clip, clip[::-1]])[np.arange(frames) * 5 % 1000]
    people = np.stack([on_path(walk, (-0.6, -0.3), (-0.6, 0.3)), on_path(walk[::-1], (0.6, 0.3), (0.6, -0.3))],
                      axis=1)
    est, rng, seen = PeopleEstimator("triangulation"), np.random.default_rng(3), set()
    for f, pp in enumerate(people):
        found = view_detections(RIG, pp, rng, noise_px=2.0)
        found.points[2], found.confidences[2] = np.zeros((0, 17, 2)), np.zeros((0, 17))  # camera 2: nobody
        out = est(f / 10.0, found.points, found.confidences, RIG)
        seen |= set(out.ids.tolist())
    assert seen <= {-1, 0, 1} and sorted(out.ids.tolist()) == [0, 1] and not out.views[:, 2].any()
