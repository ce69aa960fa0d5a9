"""Offline evaluation: table layouts, label mapping, corruption, and agreement with the ROS graph."""

import numpy as np
import pytest

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.evaluation.methods import (
    H36M_COLUMNS,
    PASS_STEPS,
    EvalOptions,
    EvalResult,
    evaluate,
    h36m_column,
    h36m_table,
    merge_results,
    passes_table,
    summary,
    totalcapture_labels,
    totalcapture_table,
)
from mvpose_ros.core.heatmaps.corruption import Corruption, left_right_pairs, render_corrupted
from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_reader import BagReader
from mvpose_ros.io.synthetic import SyntheticScene, load_motion, write_synthetic_bag

ACTIONS = ("Directions 1", "TakingPhoto", "WalkingDog 2")


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """Three small synthetic bags (S9 cameras, 150 px images), one H36M action name each."""
    root = tmp_path_factory.mktemp("eval_bags")
    scene = SyntheticScene(load_shipped_rig("h36m_S9").scaled(0.15), load_motion("builtin"))
    for k, action in enumerate(ACTIONS):
        write_synthetic_bag(root / f"bag{k}", scene, num_frames=6, stride=9, start=60 * k,
                            metadata={"subject": "S9", "action": action})
    return root


def _frames(path):
    with BagReader(path) as reader:
        return list(reader.frames()), reader.rig


@pytest.fixture(scope="module")
def clean_and_corrupted(bags):
    priors = LimbPriors.default()
    results = {}
    for name, corruption in (("clean", Corruption()), ("corrupted", Corruption.realistic(seed=3))):
        parts = []
        for k in range(len(ACTIONS)):
            frames, rig = _frames(bags / f"bag{k}")
            parts.append(evaluate(frames, rig, EvalOptions(corruption=corruption), priors))
        results[name] = merge_results(parts)
    return results


@pytest.mark.parametrize("name, column", [
    ("Directions 1", "Direction"), ("Discussion", "Discuss"), ("Eating 2", "Eating"), ("Greeting", "Greet"),
    ("Phoning 1", "Phone"), ("TakingPhoto", "Photo"), ("Photo 1", "Photo"), ("Posing", "Posing"),
    ("Purchases 1", "Purchase"), ("Sitting 2", "Sitting"), ("SittingDown", "SittingDown"), ("Smoking", "Smoke"),
    ("Waiting 1", "Wait"), ("WalkingDog", "WalkDog"), ("WalkDog 1", "WalkDog"), ("Walking 1", "Walking"),
    ("WalkTogether 2", "WalkTogether"), ("walking_together", "WalkTogether"), ("Juggling", None),
])
def test_h36m_action_names_map_to_table1_columns(name, column):
    assert h36m_column(name) == column


@pytest.mark.parametrize("subject, action, expected", [
    ("S4", "acting3", ("S4", "A3")), ("", "s1_walking2", ("S1", "W2")), ("subject5", "FS3", ("S5", "FS3")),
    ("S2", "rom1", ("S2", None)), ("S12", "walking2", (None, "W2")),
])
def test_totalcapture_labels(subject, action, expected):
    assert totalcapture_labels(subject, action) == expected


def _result(actions, subjects, offsets_m):
    """An EvalResult whose every joint is off by offsets_m[f] (along x) in frame f: known MPJPE per frame."""
    F, J = len(actions), H36M17.num_joints
    gt = np.random.default_rng(0).normal(size=(F, J, 3))
    pred = gt + np.asarray(offsets_m)[:, None, None] * np.array([1.0, 0, 0])
    return EvalResult(H36M17, np.arange(F), gt, {"rpsm": pred}, None, np.array(actions, dtype=object),
                      np.array(subjects, dtype=object), np.zeros((F, 2, J, 2)), np.zeros((F, 2, J, 2)),
                      np.ones((F, 2)), np.ones((F, 2, J), bool), {})


def test_table1_layout_and_averages_from_known_errors():
    result = _result(["Directions 1", "Directions 2", "Smoking", "Juggling"], ["S9"] * 4, [0.01, 0.03, 0.05, 0.5])
    row, unmapped = h36m_table(result, "rpsm")
    assert list(row) == list(H36M_COLUMNS) + ["Average"]
    assert row["Direction"] == pytest.approx(20.0) and row["Smoke"] == pytest.approx(50.0)
    assert row["Average"] == pytest.approx(35.0)  # mean over the columns present, not over frames
    assert row["Eating"] is None and unmapped == ["Juggling"]


def test_totalcapture_layout_from_known_errors():
    result = _result(["walking2", "acting3", "freestyle3", "acting3"], ["S1", "S2", "S4", "S5"],
                     [0.01, 0.02, 0.04, 0.08])
    table = totalcapture_table(result, "rpsm")
    assert list(table) == ["S1,2,3", "S4,5", "Mean"]
    assert table["S1,2,3"] == pytest.approx({"W2": 10.0, "FS3": None, "A3": 20.0})
    assert table["S4,5"] == pytest.approx({"W2": None, "FS3": 40.0, "A3": 80.0})
    assert table["Mean"] == pytest.approx(37.5)


def test_clean_heatmaps_give_near_exact_triangulation_and_rpsm_far_below_the_psm(clean_and_corrupted):
    result = clean_and_corrupted["clean"]
    assert result.num_frames == 6 * len(ACTIONS)
    s = summary(result, "h36m", EvalOptions())
    mm = {m: v["mpjpe_mm"] for m, v in s["methods"].items()}
    assert mm["triangulation"] < 1.0
    assert mm["rpsm"] < 0.3 * mm["psm"]
    assert list(s["passes_mm"]) == [str(t) for t in PASS_STEPS]
    passes = list(s["passes_mm"].values())
    # the RPSM starts from the robust triangulation (issue 15), so pass 0 is already near exact on clean maps,
    # far below the PSM's 16^3 grid alone, and no pass makes it worse
    assert passes[-1] == pytest.approx(mm["rpsm"])
    assert passes[0] < 1.0 < 0.3 * mm["psm"]
    assert all(b <= a + 1e-6 for a, b in zip(passes, passes[1:]))
    assert s["jdr_percent"]["Average"] == 100.0
    row = s["table1_mm"]["rpsm"]
    assert all(row[c] is not None for c in ("Direction", "Photo", "WalkDog"))
    assert sum(v is not None for v in row.values()) == 4  # three actions + Average
    assert s["unmapped_actions"] == []


def test_corruption_hurts_triangulation_more_than_rpsm(clean_and_corrupted):
    clean, bad = (summary(clean_and_corrupted[k], "generic", EvalOptions()) for k in ("clean", "corrupted"))
    mm = {m: v["mpjpe_mm"] for m, v in bad["methods"].items()}
    assert all(np.isfinite(v) for v in mm.values())
    assert mm["rpsm"] < mm["triangulation"]
    assert mm["triangulation"] > 10 * clean["methods"]["triangulation"]["mpjpe_mm"]
    assert bad["jdr_percent"]["Average"] < 100.0
    assert list(bad["per_action_mm"]["rpsm"]) == list(ACTIONS) + ["Average"]


def test_passes_table_needs_rpsm(bags):
    frames, rig = _frames(bags / "bag0")
    result = evaluate(frames, rig, EvalOptions(methods=("triangulation",)), LimbPriors.default())
    assert result.history is None and passes_table(result) == {}
    with pytest.raises(MvposeError, match="methods"):
        EvalOptions(methods=("dlt",))
    with pytest.raises(MvposeError, match="ground truth"):
        evaluate([], rig, EvalOptions(), LimbPriors.default())


def test_corruption_is_seeded_by_stamp_and_none_equals_the_graph_source():
    rig = load_shipped_rig("h36m_S9")
    joints = load_motion("builtin").joints[100]
    grids = [heatmap_camera(c, 64, 64) for c in rig]
    clean = render_corrupted(joints, list(rig), (64, 64), 2.0, Corruption(), 5)
    np.testing.assert_array_equal(clean, render_ground_truth(joints, grids, 2.0))
    c = Corruption.realistic(seed=1)
    a, b = (render_corrupted(joints, list(rig), (64, 64), 2.0, c, 10**9) for _ in range(2))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, render_corrupted(joints, list(rig), (64, 64), 2.0, c, 2 * 10**9))
    swapped = render_corrupted(joints, list(rig), (64, 64), 2.0, Corruption(swap=1.0), 7)
    pairs = left_right_pairs()
    changed = [v for v in range(4) if not np.allclose(swapped[v], clean[v])]
    assert len(changed) == 1
    np.testing.assert_allclose(swapped[changed[0]][pairs[:, 0]], clean[changed[0]][pairs[:, 1]])
    occluded = render_corrupted(joints, list(rig), (64, 64), 2.0, Corruption(occlude=1.0), 7)
    assert np.sum(occluded.max(axis=(-2, -1)) == 0) == 1
    with pytest.raises(MvposeError, match="swap"):
        Corruption(swap=1.5)


def test_offline_numbers_match_the_ros_graph(bags):
    pytest.importorskip("rclpy")
    from mvpose_ros.ros.graph import run_graph

    frames, rig = _frames(bags / "bag1")
    offline = evaluate(frames, rig, EvalOptions(methods=("rpsm",)), LimbPriors.default())
    graph = run_graph(None, bags / "bag1", None, 2)
    assert graph["poses_out"] == len(frames)
    expected = summary(offline, "generic", EvalOptions())["methods"]["rpsm"]["mpjpe_mm"]
    assert graph["mpjpe_mm"] == pytest.approx(expected, abs=0.01)


def test_keypoint_source_matches_the_projected_ground_truth(bags):
    frames, rig = _frames(bags / "bag2")
    priors = LimbPriors.default()
    by_source = {src: summary(evaluate(frames, rig, EvalOptions(source=src), priors), "generic", EvalOptions())
                 for src in ("ground_truth", "keypoints")}
    for method in ("triangulation", "psm", "rpsm"):
        a, b = (by_source[s]["methods"][method]["mpjpe_mm"] for s in ("ground_truth", "keypoints"))
        assert b == pytest.approx(a, abs=0.05)
    for frame in frames:
        frame.keypoints_2d = None
    with pytest.raises(MvposeError, match="keypoints_2d_gt"):
        evaluate(frames, rig, EvalOptions(source="keypoints"), priors)
    with pytest.raises(MvposeError, match="source"):
        EvalOptions(source="detector")


def test_table1_from_real_h36m_clips(shared_dir, tmp_path):
    """Real H36M motion (S1 posing, S11 sitting) through the real S9 cameras lands in its Table 1 columns."""
    rig = load_shipped_rig("h36m_S9").scaled(0.1)
    parts = []
    for clip, action in (("h36m_S1_posing_1", "Posing 1"), ("h36m_S11_sitting_1", "Sitting 1")):
        scene = SyntheticScene(rig, load_motion(shared_dir / "data" / "mocap" / f"{clip}.npz"))
        write_synthetic_bag(tmp_path / clip, scene, num_frames=4, stride=50, metadata={"action": action})
        frames, bag_rig = _frames(tmp_path / clip)
        parts.append(evaluate(frames, bag_rig, EvalOptions(corruption=Corruption.realistic()), LimbPriors.default()))
    s = summary(merge_results(parts), "h36m", EvalOptions())
    for method, row in s["table1_mm"].items():
        present = {c for c, v in row.items() if v is not None}
        assert present == {"Posing", "Sitting", "Average"}, method
        assert row["Average"] == pytest.approx((row["Posing"] + row["Sitting"]) / 2, abs=0.01)
