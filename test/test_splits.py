"""Standard train/test splits: Human3.6M by subject, Total Capture by subject and sequence; eval and priors."""

import json

import numpy as np
import pytest

from mvpose_ros.cli import main
from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.evaluation.splits import dataset_of, split_of, totalcapture_sequence
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.synthetic import SyntheticScene, load_motion, write_synthetic_bag


def test_h36m_split_by_subject():
    assert [split_of("h36m", s) for s in ("S1", "S5", "S6", "S7", "S8")] == ["train"] * 5
    assert [split_of("h36m", s) for s in ("S9", "S11", "s_09", "S11_walking")] == ["test"] * 4
    assert split_of("h36m", "S2") is None and split_of("h36m", "") is None


def test_totalcapture_split_by_subject_and_sequence():
    train = [("S1", "rom1"), ("S2", "walking3"), ("S3", "freestyle2"), ("s3", "acting 2"), ("S1", "ROM3")]
    test = [("S1", "walking2"), ("S4", "freestyle3"), ("S5", "acting3"), ("s2_acting3", "")]
    assert [split_of("totalcapture", s, a) for s, a in train] == ["train"] * len(train)
    assert [split_of("totalcapture", s, a) for s, a in test] == ["test"] * len(test)
    neither = [("S4", "acting1"), ("S1", "acting4"), ("S6", "walking2"), ("S1", "")]
    assert [split_of("totalcapture", s, a) for s, a in neither] == [None] * len(neither)
    assert totalcapture_sequence("TC_S3_rom2_cam1", "bag") == ("S3", "rom2")
    with pytest.raises(MvposeError, match="split is defined for datasets"):
        split_of("generic", "S1")


def test_dataset_from_the_converters_source_text():
    assert dataset_of({"source": "Human3.6M release (Walking 1.cdf)"}) == "h36m"
    assert dataset_of({"source": "Human3.6M (h36m_validation.pkl)"}) == "h36m"
    assert dataset_of({"source": "Total Capture (s1)"}) == "totalcapture"
    assert dataset_of({"source": "videos a.mp4"}) is None and dataset_of({}) is None
    assert dataset_of({"source": "synthetic render of Human3.6M S11 walking_1"}) is None


@pytest.fixture(scope="module")
def h36m_bags(tmp_path_factory):
    """Three tiny bags: S1 (train, 3 frames), S9 (test, 2 frames) and an unlabelled one (2 frames)."""
    root = tmp_path_factory.mktemp("split_bags")
    rig = load_shipped_rig("h36m_S9").scaled(0.1)
    motion = load_motion("builtin")
    scene = SyntheticScene(rig, motion)
    for name, subject, frames, start in (("s1", "S1", 3, 0), ("s9", "S9", 2, 200), ("other", "", 2, 400)):
        meta = {"subject": subject, "action": "Walking"}
        if subject:
            meta["source"] = "Human3.6M release (test)"
        write_synthetic_bag(root / "all" / name, scene, num_frames=frames, stride=1, start=start, metadata=meta)
    return root / "all", motion


def _eval(path, capsys, *options):
    assert main(["eval", "--dataset", "h36m", str(path), "--method", "triangulation", "--json", "--quiet",
                 *options]) == 0
    return json.loads(capsys.readouterr().out)


def test_eval_split_keeps_only_that_split(h36m_bags, capsys):
    root, _ = h36m_bags
    assert _eval(root, capsys)["frames"] == 7
    test = _eval(root, capsys, "--split", "test")
    assert test["frames"] == 2 and test["options"]["split"] == "test" and test["bags"] == [
        str(root / b) for b in ("other", "s1", "s9")]
    assert _eval(root, capsys, "--split", "train")["frames"] == 3
    assert main(["eval", "--dataset", "h36m", str(root / "other"), "--split", "train", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "is in the split (Human3.6M train: subjects S1, S5, S6, S7, S8)" in err and "other" in err
    assert main(["eval", "--dataset", "generic", str(root), "--split", "train", "--quiet"]) == 2
    assert "--split train" in capsys.readouterr().err


def test_priors_from_the_training_split_only(h36m_bags, tmp_path, capsys):
    root, motion = h36m_bags
    out = tmp_path / "train.yaml"
    # The unlabelled bag names no dataset: --split needs --dataset then.
    assert main(["priors", str(root), "--split", "train", "--out", str(out)]) == 2
    assert "give --dataset" in capsys.readouterr().err
    assert main(["priors", str(root / "s1"), str(root / "s9"), "--split", "train", "--out", str(out)]) == 0
    assert "from 3 poses" in capsys.readouterr().err
    expected = LimbPriors.from_poses(motion.joints[0:3])
    np.testing.assert_allclose(LimbPriors.load(out).lengths, expected.lengths, atol=2e-6)  # YAML keeps 1 um
    assert main(["priors", str(root), "--split", "test", "--dataset", "h36m", "--out", str(tmp_path / "t.yaml")]) == 0
    assert "from 2 poses" in capsys.readouterr().err
    assert main(["priors", str(root), "--out", str(tmp_path / "all.yaml")]) == 0  # no split: every bag
    assert "from 7 poses" in capsys.readouterr().err
    assert main(["priors", str(root / "s9"), "--split", "train", "--out", str(tmp_path / "none.yaml")]) == 2
    assert "is in the train split" in capsys.readouterr().err
    assert main(["priors", "--motion", "builtin", "--split", "train", "--out", str(tmp_path / "m.yaml")]) == 2
    assert "--motion" in capsys.readouterr().err
