"""The online people filter: less jitter and error on noisy real motion, small lag, causal, NaN-aware."""

import numpy as np
import pytest

from mvpose_ros.core.geometry.triangulation import triangulate
from mvpose_ros.core.people.filtering import FilterConfig, PeopleFilter, PoseFilter
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.synthetic import load_motion, resolve_rig

#: Lag bound (ms) for the default Kalman and MediaPipe's One Euro: bench/results/people_filter.json measured
#: 2-3 ms (Kalman, 3 and 5 px) and 7-8 ms (One Euro) added delay; heavier smoothing (One Euro 0.5 Hz,
#: beta 2) measured 72 ms there and would fail this.
LAG_BOUND_MS = 20.0

MEDIAPIPE = FilterConfig(method="one_euro", min_cutoff_hz=0.1, beta_s_per_m=40.0, derivative_cutoff_hz=1.0)


@pytest.fixture(scope="module")
def clip():
    """The shipped real walking clip (50 fps), truth and a noisy triangulation of it (4 px in 4 H36M views)."""
    motion = load_motion("builtin")
    truth = motion.joints[:300]
    rig = resolve_rig("h36m:S9")
    rng = np.random.default_rng(0)
    uv = np.moveaxis(rig.project(truth), 0, 1)
    uv = uv + rng.normal(0.0, 4.0, uv.shape)
    uv[rng.random(uv.shape[:-1]) < 0.05] = np.nan
    return truth, triangulate(uv, rig), motion.fps


def _filtered(config, points, fps, std=None, parents=None):
    filt = PoseFilter(points.shape[1], config, parents)
    return np.stack([filt.update(k / fps, points[k], None if std is None else std[k])[0] for k in range(len(points))])


def _accel_rms(x, fps):
    return float(np.sqrt(np.nanmean(np.sum((np.diff(x, 2, axis=0) * fps ** 2) ** 2, axis=-1))))


def _lag_ms(out, truth, fps):
    """Delay (ms, 1 ms steps in 0..150) minimising the MPJPE of out(t) against truth(t - d)."""
    t = np.arange(len(truth)) / fps

    def err(d_ms):
        src = np.clip((t - d_ms / 1000) * fps, 0, len(truth) - 1)
        lo = np.minimum(np.floor(src).astype(int), len(truth) - 2)
        w = (src - lo)[:, None, None]
        return np.nanmean(np.linalg.norm(out - ((1 - w) * truth[lo] + w * truth[lo + 1]), axis=-1)[10:])
    return float(min(range(0, 151), key=err))


@pytest.mark.parametrize("config", [FilterConfig(), MEDIAPIPE], ids=["kalman", "one_euro_mediapipe"])
def test_filter_reduces_jitter_with_small_lag(clip, config):
    truth, points, fps = clip
    out = _filtered(config, points, fps)
    assert _accel_rms(out, fps) < 0.7 * _accel_rms(points, fps)
    raw_err = np.nanmean(np.linalg.norm(points - truth, axis=-1)[10:])
    assert np.nanmean(np.linalg.norm(out - truth, axis=-1)[10:]) < raw_err
    assert _lag_ms(out, truth, fps) <= LAG_BOUND_MS
    assert _lag_ms(points, truth, fps) <= 2  # the measure itself: no delay on the unfiltered input


def test_heavy_smoothing_shows_its_lag(clip):
    truth, points, fps = clip
    heavy = _filtered(FilterConfig(method="one_euro", min_cutoff_hz=0.5, beta_s_per_m=2.0), points, fps)
    assert _lag_ms(heavy, truth, fps) > LAG_BOUND_MS  # the lag bound can fail


@pytest.mark.parametrize("config", [FilterConfig(), MEDIAPIPE, FilterConfig(bone_lengths=True)],
                         ids=["kalman", "one_euro", "kalman_bones"])
def test_causal_output_ignores_the_future(clip, config):
    _, points, fps = clip
    changed = points.copy()
    changed[120:] += np.random.default_rng(1).normal(0, 0.2, changed[120:].shape)
    changed[150:160] = np.nan
    a = _filtered(config, points, fps, parents=H36M17.parents)
    b = _filtered(config, changed, fps, parents=H36M17.parents)
    np.testing.assert_array_equal(a[:120], b[:120])
    assert not np.allclose(a[120:], b[120:], equal_nan=True)


def test_nan_joints_are_predicted_then_dropped_then_restarted(clip):
    truth, points, fps = clip
    points = points.copy()
    points[100:104, 13] = np.nan  # 80 ms missing: predicted
    points[200:240, 16] = np.nan  # 800 ms missing: NaN after max_gap_s, restarted after
    points[260:262] = np.nan  # whole sets without a measurement
    filt = PoseFilter(17, FilterConfig(max_gap_s=0.25))
    outs, stds = zip(*(filt.update(k / fps, points[k]) for k in range(len(points))))
    out, std = np.stack(outs), np.stack(stds)
    assert np.isfinite(out[100:104, 13]).all() and (std[103, 13] > std[99, 13])
    assert np.linalg.norm(out[103, 13] - truth[103, 13]) < 0.1
    gap_frames = np.arange(200, 240)
    predicted = gap_frames[np.isfinite(out[200:240, 16]).all(axis=-1)]
    assert predicted.max() <= 200 + 0.25 * fps and np.isnan(out[230:240, 16]).all()
    assert np.isfinite(out[240, 16]).all() and np.linalg.norm(out[240, 16] - points[240, 16]) < 1e-9
    assert np.isfinite(out[260:262]).all()  # two sets: predicted for every joint
    with pytest.raises(MvposeError, match="not after the previous"):
        filt.update(0.0, points[0])


def test_uncertain_joints_move_less_and_outliers_barely(clip):
    truth, points, fps = clip
    filt = PoseFilter(17, FilterConfig(gate_sigma=0.0, measurement_noise="solver"))
    still = truth[0]
    for k in range(25):
        filt.update(k / fps, still)
    offset = still + np.array([0.05, 0.0, 0.0])
    std = np.full(17, 0.01)
    std[5] = 0.2  # joint 5 reported 20x less certain
    out, _ = filt.update(25 / fps, offset, std)
    assert np.linalg.norm(out[5] - still[5]) < 0.2 * np.linalg.norm(out[4] - still[4])
    gated = PoseFilter(17, FilterConfig())
    for k in range(25):
        gated.update(k / fps, still)
    jump = still.copy()
    jump[3] += np.array([0.5, 0.0, 0.0])  # one wrong triangulation, 0.5 m off
    out, _ = gated.update(25 / fps, jump)
    assert np.linalg.norm(out[3] - still[3]) < 0.05 and gated.outliers == 1
    for k in range(26, 50):  # it stays there: after max_gap_s the joint restarts at the new place
        out, _ = gated.update(k / fps, jump)
    assert np.linalg.norm(out[3] - jump[3]) < 0.02


def _step_response(config, std):
    """Joint 0..16 held still for 1 s, then every joint offset 5 cm for one set: each joint's move (m)."""
    filt = PoseFilter(17, config)
    still = np.zeros((17, 3))
    for k in range(25):
        filt.update(k / 25, still, std)
    out, _ = filt.update(1.0, still + np.array([0.05, 0.0, 0.0]), std)
    return np.linalg.norm(out - still, axis=-1)


#: One Euro with a small beta: its per-joint cutoff (the part the std scales) is what sets the step response
SLOW_EURO = {"method": "one_euro", "min_cutoff_hz": 1.0, "beta_s_per_m": 0.5}


@pytest.mark.parametrize("base", [{"method": "kalman"}, SLOW_EURO], ids=["kalman", "one_euro"])
def test_solver_std_weights_each_joint_and_fixed_ignores_it(base):
    std = np.full(17, 0.01)
    std[5] = 0.1  # the solver reports joint 5 ten times less certain
    solver = _step_response(FilterConfig(**base, gate_sigma=0.0, measurement_noise="solver"), std)
    assert solver[5] < 0.6 * solver[4]
    fixed = _step_response(FilterConfig(**base, gate_sigma=0.0, measurement_noise="fixed"), std)
    np.testing.assert_array_equal(fixed, _step_response(FilterConfig(**base, gate_sigma=0.0), None))
    assert np.ptp(fixed) < 1e-12  # every joint alike


def test_solver_std_has_a_floor_and_falls_back_where_it_is_missing():
    floor = FilterConfig(measurement_noise="solver", std_scale=1.0, min_measurement_std_m=0.01, gate_sigma=0.0)
    tiny, at_floor = _step_response(floor, np.full(17, 1e-5)), _step_response(floor, np.full(17, 0.01))
    np.testing.assert_allclose(tiny, at_floor)
    missing = _step_response(FilterConfig(measurement_noise="solver", gate_sigma=0.0), np.full(17, np.nan))
    np.testing.assert_array_equal(missing, _step_response(FilterConfig(gate_sigma=0.0), None))
    scaled = _step_response(FilterConfig(measurement_noise="solver", std_scale=4.0, gate_sigma=0.0),
                            np.full(17, 0.01))
    assert scaled.max() < 0.8 * at_floor.min()  # std x 4: the same step moves it less
    filt = PoseFilter(17, FilterConfig(method="none", measurement_noise="solver"))
    reported = np.linspace(0.001, 0.05, 17)
    _, out_std = filt.update(0.0, np.zeros((17, 3)), reported)
    np.testing.assert_array_equal(out_std, reported)  # unfiltered: the solver's std as given, no floor


def test_bone_lengths_steady_the_skeleton(clip):
    truth, points, fps = clip
    plain = _filtered(FilterConfig(), points, fps)
    bones = _filtered(FilterConfig(bone_lengths=True), points, fps, parents=H36M17.parents)
    parents = np.array(H36M17.parents)
    child = np.flatnonzero(parents >= 0)

    def length_std(x):
        return np.nanmean(np.nanstd(np.linalg.norm(x[50:, child] - x[50:, parents[child]], axis=-1), axis=0))
    assert length_std(bones) < 0.8 * length_std(plain)
    assert np.nanmean(np.linalg.norm(bones - truth, axis=-1)[10:]) < np.nanmean(np.linalg.norm(plain - truth,
                                                                                                axis=-1)[10:])


def test_people_filter_keeps_one_state_per_id_and_forgets(clip):
    truth, points, fps = clip
    people = PeopleFilter(17, FilterConfig(forget_s=0.5))
    moved = points + np.array([2.0, 0.0, 0.0])
    for k in range(20):
        out, std = people.update(k / fps, [4, 7], np.stack([points[k], moved[k]]))
    np.testing.assert_allclose(out[1] - out[0], np.broadcast_to([2.0, 0.0, 0.0], out[0].shape), atol=0.05)
    assert people.ids == [4, 7] and np.isfinite(std).all()
    raw = np.stack([points[20]])
    out, _ = people.update(20 / fps, [-1], raw)
    np.testing.assert_array_equal(out, raw)  # a tentative person passes unfiltered
    people.update(2.0, [4], points[21][None])
    assert people.ids == [4]  # id 7 unseen for over forget_s


def test_config_from_a_graph_section():
    config = FilterConfig.from_mapping({"method": "one_euro", "min_cutoff_hz": 1.0, "beta_s_per_m": 5.0})
    assert config.method == "one_euro" and config.beta_s_per_m == 5.0
    assert FilterConfig.from_mapping(None) == FilterConfig()
    with pytest.raises(MvposeError, match="unknown key.*'cutoff'"):
        FilterConfig.from_mapping({"cutoff": 1.0})
    with pytest.raises(MvposeError, match="'method'"):
        FilterConfig(method="butterworth")
    with pytest.raises(MvposeError, match="'max_gap_s'"):
        FilterConfig(max_gap_s=-1.0)
    with pytest.raises(MvposeError, match="'measurement_noise'"):
        FilterConfig(measurement_noise="confidence")
    with pytest.raises(MvposeError, match="'std_scale' must be > 0"):
        FilterConfig(std_scale=0.0)
    with pytest.raises(MvposeError, match="'measurement_std_m' must be > 0"):
        FilterConfig(measurement_std_m=0.0)
    with pytest.raises(MvposeError, match="parents"):
        PoseFilter(17, FilterConfig(bone_lengths=True))
    with pytest.raises(MvposeError, match=r"\(17, 3\)"):
        PoseFilter(17).update(0.0, np.zeros((16, 3)))
