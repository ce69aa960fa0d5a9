"""`mvpose priors`: limb-length priors from the shipped motion clip and from a bag's ground truth."""

import numpy as np
import pytest

from mvpose_ros.cli import main
from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.io.bag_writer import BagWriter
from mvpose_ros.io.synthetic import load_motion


def test_priors_from_builtin_motion(tmp_path):
    out = tmp_path / "priors.yaml"
    assert main(["priors", "--motion", "builtin", "--out", str(out), "--min-std", "0.004"]) == 0
    priors = LimbPriors.load(out)
    bones = H36M17.bone_lengths(load_motion("builtin").joints)
    np.testing.assert_allclose(priors.lengths, bones.mean(axis=0), atol=2e-6)  # file keeps micrometres
    assert np.all(priors.std >= 0.004 - 1e-9)
    assert 0.35 < priors.length("r_hip-r_knee") < 0.5  # a thigh, in metres


def test_priors_from_bag_ground_truth(tmp_path):
    rig = CameraRig((Camera(K=[[20.0, 0, 8], [0, 20.0, 8], [0, 0, 1]], R=np.eye(3), t=[0, 0, 5.0],
                            width=16, height=16, name="c"),))
    joints = load_motion("builtin").joints[:5]
    bag = tmp_path / "bag"
    with BagWriter(bag, rig) as writer:
        for k, pose in enumerate(joints):
            writer.write_frame(k + 1, [np.zeros((16, 16, 3), np.uint8)], pose)
    out = tmp_path / "priors.yaml"
    assert main(["priors", "--bag", str(bag), "--out", str(out)]) == 0
    np.testing.assert_allclose(LimbPriors.load(out).lengths, H36M17.bone_lengths(joints).mean(axis=0), atol=2e-6)


def test_priors_needs_a_source(tmp_path, capsys):
    assert main(["priors", "--out", str(tmp_path / "p.yaml")]) == 2
    assert "--motion" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["priors"])
