"""Cameras that are not hardware-synchronized: per-camera offsets and jitter, up to half a frame period.

Pure parts (interpolated ground truth, a slop that follows the frame rate, sets sampling ground truth at
each camera's capture stamp, poses matched to the ground truth at their stamp), then the whole graph
(`mvpose run`) on a synthetic bag rewritten with per-camera offsets and jitter (``io.bag_retime``).
"""

import numpy as np
import pytest

from mvpose_ros.core.timing.interpolation import SampleTrack, interpolate
from mvpose_ros.core.timing.sync_policy import ApproximateTimePolicy, slop_for_period
from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.eval_report import PoseMatches
from mvpose_ros.ros.stamp_sets import SampledPairs, StampAssembler, read_set_report

MS = 1_000_000


def test_a_track_blends_the_two_samples_around_a_stamp_and_never_across_a_gap():
    track = SampleTrack(max_samples=4, max_gap=0.15)
    for k in (0, 1, 2, 4):  # 10 Hz with sample 3 missing: 200 ms gap
        track.add(k * 100 * MS, np.array([k, 2.0 * k, np.nan]))
    assert track.at(100 * MS)[:2].tolist() == [1.0, 2.0]  # on a sample: that sample
    np.testing.assert_allclose(track.at(125 * MS)[:2], [1.25, 2.5])
    assert np.isnan(track.at(125 * MS)[2])  # NaN stays NaN
    assert track.at(300 * MS) is None  # inside the gap
    assert track.at(450 * MS) is None and track.covers(400 * MS) and not track.covers(401 * MS)
    assert track.at(-10 * MS) is None
    # off the ends by up to ``hold``: extrapolated from the two end samples (here 2 and 4 are a gap apart: held)
    np.testing.assert_allclose(track.at(-10 * MS, hold=0.02)[:2], [-0.1, -0.2])
    assert track.at(420 * MS, hold=0.05)[:2].tolist() == [4.0, 8.0]
    assert track.edge_interval(-1) == pytest.approx(0.1) and track.edge_interval(500 * MS) == pytest.approx(0.2)
    assert track.add(500 * MS, np.zeros(3)) == [0] and track.oldest == 100 * MS  # bounded: the oldest goes
    assert track.add(300 * MS, np.ones(3)) == [100 * MS] and track.stamps[1] == 300 * MS  # out of order: in place
    assert track.add(-5 * 10**9, np.ones(3)) == [200 * MS, 300 * MS, 400 * MS, 500 * MS]  # 5 s back: a restart
    assert track.stamps == [-5 * 10**9]
    assert interpolate(5, 0, np.zeros(2), 10, np.ones(3)).shape == (2,)  # shapes differ: the nearer sample
    with pytest.raises(MvposeError, match="max_gap"):
        SampleTrack(max_gap=0)


def offsets_and_jitter(cameras, frames, period_ns, offsets_ms, jitter_ms, seed=0):
    rng = np.random.default_rng(seed)
    base = 10**12 + np.arange(frames) * period_ns
    return [[int(b + (offsets_ms[c] + rng.uniform(-jitter_ms, jitter_ms)) * MS) for b in base] for c in range(cameras)]


def feed_round_robin(policy, stamps, skip=()):
    sets = []
    order = sorted((s, c) for c, row in enumerate(stamps) for k, s in enumerate(row) if (c, k) not in skip)
    for stamp, cam in order:  # arrival in capture order, as from real cameras
        sets += policy.add(cam, stamp, (cam, stamp))
    return sets


def test_slop_follows_the_frame_rate_and_groups_views_up_to_half_a_period_apart():
    period = 100 * MS  # 10 fps; camera clocks up to 40 ms apart, +-3 ms jitter: spreads below half a period
    stamps = offsets_and_jitter(4, 40, period, [0, 15, 30, 40], 3)
    fixed = ApproximateTimePolicy(4, slop=0.010)
    assert len(feed_round_robin(fixed, stamps)) == 0  # a 10 ms slop never groups them
    follow = ApproximateTimePolicy(4, slop=0.010, slop_periods=0.5)
    sets = feed_round_robin(follow, stamps)
    assert len(sets) == 40 and follow.period_ns == pytest.approx(period, abs=6 * MS)
    assert follow.slop_ns == pytest.approx(50 * MS, abs=3 * MS)
    for k, s in enumerate(sets):  # each set holds frame k of every camera, never a neighbour's
        assert s.stamps_ns == tuple(row[k] for row in stamps)
    assert slop_for_period(1 / 30, 0.5, 0.010) == pytest.approx(1 / 60)
    assert slop_for_period(1 / 200, 0.5, 0.010) == 0.010  # the fixed slop is the floor
    with pytest.raises(MvposeError, match="slop_periods"):
        ApproximateTimePolicy(4, 0.01, slop_periods=0.6)


def test_a_lost_frame_of_one_camera_costs_that_one_set_only():
    stamps = offsets_and_jitter(4, 30, 100 * MS, [0, 15, 30, 40], 3, seed=1)
    policy = ApproximateTimePolicy(4, slop=0.010, slop_periods=0.5)
    sets = feed_round_robin(policy, stamps, skip={(2, 10), (0, 20)})
    frames = [next(k for k, s in enumerate(stamps[1]) if s == st.stamps_ns[1]) for st in sets]
    assert frames == [k for k in range(30) if k not in (10, 20)]
    for k, s in zip(frames, sets):
        assert s.stamps_ns == tuple(row[k] for row in stamps)


def test_sets_sample_ground_truth_at_each_cameras_capture_stamp():
    a = StampAssembler(["a", "b"], ("info",), timeout=0.5, camera_timeout=10.0, sampled=("gt",))
    report = read_set_report('{"stamp_ns": 1000, "cameras": ["a", "b"], "capture_stamps_ns": {"a": 1000, "b": 1030}}',
                             "/sync/sets")
    a.add(900, None, "gt", np.array([0.0]), 0.0)
    a.add(1000, None, "gt", np.array([1.0]), 0.0)  # ground truth at 100 ns intervals, off the cameras' clock
    assert a.expect(report.stamp_ns, report.cameras, 0.0, report.capture_ns) == []
    assert a.add(1000, "a", "info", "ia", 0.0) == [] and a.add(1000, "b", "info", "ib", 0.0) == []  # b waits
    done = a.add(1100, None, "gt", np.array([2.0]), 0.01)  # a sample after b's capture: the set is out
    assert [s.stamp_ns for s in done] == [1000]
    assert done[0].globals["gt"]["a"].tolist() == [1.0] and done[0].globals["gt"]["b"].tolist() == pytest.approx([1.3])
    # the last set of a stream: flushed, extrapolated up to half an interval past the last sample
    a.expect(1100, ["a", "b"], 0.02, {"a": 1120, "b": 1190})
    a.add(1100, "a", "info", "ia", 0.02)
    a.add(1100, "b", "info", "ib", 0.02)
    flushed = a.poll(0.2) + a.poll(0.4) + a.poll(0.6)
    assert [s.stamp_ns for s in flushed] == [1100] and set(flushed[0].cameras) == {"a"}  # b is 90 ns past: out
    assert flushed[0].globals["gt"]["a"].tolist() == pytest.approx([2.2])


def test_poses_match_the_ground_truth_at_their_stamp():
    pairs = SampledPairs(max_waiting=10, max_gap=0.15)
    assert pairs.add("pose", 0, "p-early") == []  # before any sample: waits
    assert pairs.add("gt", 10 * MS, np.array([1.0])) == []  # ... then is before the first one by 10 ms: unmatched
    assert pairs.unmatched == {"pose": 1, "gt": 0}
    assert pairs.add("pose", 40 * MS, "p40") == []  # waits for a later sample
    done = pairs.add("gt", 110 * MS, np.array([2.0]))
    assert [(s, v.tolist(), b) for s, _, v, b in done] == [(40 * MS, pytest.approx([1.3]), (10 * MS, 110 * MS))]
    pairs.add("gt", 210 * MS, np.array([3.0]))
    pairs.add("gt", 410 * MS, np.array([5.0]))  # a 200 ms gap in the ground truth
    assert pairs.add("pose", 300 * MS, "p300") == [] and pairs.unmatched["pose"] == 2  # inside the gap
    late = pairs.add("pose", 450 * MS, "p450")
    assert late == [] and pairs.finish()[0][2].tolist() == [5.0]  # 40 ms past the last (hold: 200/2 ms): held
    assert pairs.unmatched == {"pose": 2, "gt": 1}  # the sample at 210 ms no pose used
    matches = PoseMatches(max_waiting=10)
    matches.set_action("walk")
    for k in range(3):
        matches.add("gt", k * 100 * MS, np.full((17, 3), float(k)))
    matches.add("pose", 150 * MS, np.full((17, 3), 1.5 + 0.010))
    assert matches.report()["mpjpe_mm"] == pytest.approx(10.0 * np.sqrt(3), abs=1e-3)
    assert matches.matched[0][3] == "walk"


def test_views_move_to_the_set_time_along_their_own_tracks():
    from mvpose_ros.core.heatmaps.maps import argmax_subpixel, render_gaussians
    from mvpose_ros.core.timing.motion_compensation import ViewMotion

    def view(t):  # 3 joints moving at (20, -10), (0, 0) and (5, 5) px/s on a 48 x 48 grid
        uv = np.array([[10.0, 30.0], [24.0, 24.0], [30.0, 12.0]]) + t * np.array([[20.0, -10.0], [0, 0], [5, 5]])
        return render_gaussians(uv[None], 48, 48, 2.0)[0], uv

    motion = ViewMotion(max_gap=0.5, max_shift=2.0)
    first, _ = view(0.0)
    assert np.array_equal(motion(["a"], first[None], [0], -40 * MS)[0], first)  # no track yet: as captured
    now, _ = view(0.1)
    moved = motion(["a"], now[None], [100 * MS], 60 * MS)[0]  # captured 40 ms after the set's time
    _, want = view(0.06)
    np.testing.assert_allclose(argmax_subpixel(moved)[0], want, atol=0.05)
    assert motion.shifted == 2  # the still joint is not warped
    jump, _ = view(0.2)
    jump[0] = np.roll(jump[0], 20, axis=1)  # a peak that jumped 20 px (a swap): not motion, left alone
    kept = motion(["a"], jump[None], [200 * MS], 160 * MS)[0]
    assert np.array_equal(kept[0], jump[0])
    with pytest.raises(MvposeError, match="max_shift"):
        ViewMotion(max_shift=0)


# -- the whole graph on a bag whose cameras are off each other's clock ---------------------------------------


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    pytest.importorskip("rclpy", reason="rclpy is not installed")
    from rosbags.rosbag2 import Reader, Writer

    from mvpose_ros.io.bag_retime import retime_cameras
    from mvpose_ros.io.synthetic import SyntheticScene, load_motion, resolve_rig, write_synthetic_bag

    folder = tmp_path_factory.mktemp("loose")
    scene = SyntheticScene(resolve_rig("h36m:S9").scaled(0.25), load_motion())
    write_synthetic_bag(folder / "sync", scene, num_frames=20, stride=5, image_format="raw")  # 10 fps
    shifted = retime_cameras(folder / "sync", folder / "loose", [0.0, 0.003, 0.005, 0.007], 0.002, seed=1)
    assert shifted["/cam_3/camera_info"] == 20 and "/human_pose_3d/ground_truth" not in shifted
    retime_cameras(folder / "sync", folder / "wide", [0.0, 0.015, 0.030, 0.040], 0.003, seed=2)
    with Reader(folder / "wide") as reader, Writer(folder / "wide_lost", version=Writer.VERSION_LATEST) as writer:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest,
                                             offered_qos_profiles=c.ext.offered_qos_profiles)
                 for c in reader.connections}
        lost = sorted(t for c, t, _ in reader.messages() if c.topic == "/cam_2/image_raw")[10]
        for conn, stamp, raw in reader.messages():
            if not (conn.topic.startswith("/cam_2/") and stamp == lost):  # cam_2 loses frame 10
                writer.write(conns[conn.id], stamp, raw)
    follow = folder / "follow.yaml"
    follow.write_text("sync_node:\n  ros__parameters:\n    slop_periods: 0.5\n")
    (folder / "compensate.yaml").write_text(follow.read_text() + "fusion_node:\n  ros__parameters:\n"
                                            "    motion_compensation: true\n")
    with pytest.raises(MvposeError, match="already exists"):
        retime_cameras(folder / "sync", folder / "loose", [0.0] * 4)
    return folder


def run(bag, config, monkeypatch, name):
    from test_graph_run import free_domain

    from mvpose_ros.ros.graph import run_graph

    free_domain(monkeypatch, name)
    import os

    return run_graph(config, bag, domain_id=int(os.environ["ROS_DOMAIN_ID"]))


def test_offsets_and_jitter_inside_the_slop_lose_no_pose(bags, monkeypatch):
    from test_sync_node import REPO

    synced = run(bags / "sync", REPO / "config" / "graph.yaml", monkeypatch, "loose_a")
    loose = run(bags / "loose", REPO / "config" / "graph.yaml", monkeypatch, "loose_b")
    assert synced["poses_out"] == loose["poses_out"] == 20 and loose["eval"]["frames"] == 20
    assert loose["eval"]["unmatched"] == {"pose": 0, "gt": 0}
    assert 0 < loose["latency_ms_median"] <= loose["latency_ms_p95"]  # each pose timed from its frame's play time
    assert loose["sync"]["last_skew_s"] > 0.004 and synced["sync"]["last_skew_s"] == 0
    # the 3D stage fuses views up to ~9 ms apart: a few mm more than the synchronized rig, not lost poses
    assert synced["mpjpe_mm"] < 1.0 and loose["mpjpe_mm"] < synced["mpjpe_mm"] + 5.0


def test_views_half_a_period_apart_with_a_lost_frame(bags, monkeypatch):
    wide = run(bags / "wide", bags / "follow.yaml", monkeypatch, "loose_c")
    assert wide["poses_out"] == 20 and wide["sync"]["slop_s"] == pytest.approx(0.05, abs=0.004)
    compensated = run(bags / "wide", bags / "compensate.yaml", monkeypatch, "loose_e")
    assert compensated["poses_out"] == 20 and compensated["mpjpe_mm"] < 0.5 * wide["mpjpe_mm"]  # views moved
    lost = run(bags / "wide_lost", bags / "follow.yaml", monkeypatch, "loose_d")
    assert lost["poses_out"] == 19 and lost["sync"]["sets_dropped"] == {"no_match": 1}
    assert lost["eval"]["unmatched"] == {"pose": 0, "gt": 0}


def test_latency_is_timed_from_the_frame_of_each_pose():
    pytest.importorskip("rclpy", reason="rclpy is not installed")
    from mvpose_ros.ros.graph import frame_latencies_ms

    sent = {1000 * MS: 10.0, 1100 * MS: 10.1, 1200 * MS: 10.2}  # the frame topic's stamps, played at these times
    received = {1000 * MS: 10.05, 1097 * MS: 10.2, 1300 * MS: 11.0}  # a pose stamped 3 ms before its frame's
    assert frame_latencies_ms(received, sent, within_ns=50 * MS) == pytest.approx([50.0, 100.0])
