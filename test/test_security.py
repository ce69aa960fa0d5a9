"""Untrusted files never run code and never make mvpose write (or read) outside the folders it was given.

Source-tree checks (by syntax tree, not by text, so that comments and strings do not count) plus
behavioural checks with real malicious files: pickles whose ``__reduce__`` would create a marker file,
YAML with python tags, object arrays in .npz, and names such as ``../../escape`` in rigs, annotations
and bag metadata.
"""

import ast
import functools
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from mvpose_ros.cli import main
from mvpose_ros.core.calibration import load_rig, save_rig
from mvpose_ros.core.calibration.camera_info_yaml import load_camera_info_rig, save_camera_info_dir
from mvpose_ros.core.fusion.checkpoints import import_official, load_checkpoint, read_checkpoint
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.core.safe_load import child_path, load_npz, relative_path, restricted_unpickle
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_reader import BagReader
from mvpose_ros.io.h36m import convert_h36m, load_annotations
from mvpose_ros.io.synthetic import load_motion

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fuzz_binary_files import RIG_YAML, h36m_records, make_bag  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SOURCES = sorted(p for folder in ("mvpose_ros", "bench", "launch") for p in (REPO / folder).rglob("*.py"))


# ------------------------------------------------------------------ source tree
@functools.cache
def _nodes() -> tuple[tuple[Path, ast.AST], ...]:
    """Every syntax-tree node of the source tree, with its file (parsed once)."""
    return tuple((path, node) for path in SOURCES
                 for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))))


def _calls(name: str, attr: str):
    """(file, line, call) for every ``name.attr(...)`` call in the source tree."""
    for path, node in _nodes():
        func = getattr(node, "func", None)
        if (isinstance(node, ast.Call) and isinstance(func, ast.Attribute) and func.attr == attr
                and isinstance(func.value, ast.Name) and func.value.id == name):
            yield path.relative_to(REPO), node.lineno, node


def _keyword(call: ast.Call, name: str):
    for keyword in call.keywords:
        if keyword.arg == name:
            return keyword.value
    return None


def test_the_source_tree_is_scanned():
    assert len(SOURCES) > 50
    assert any(True for _ in _calls("torch", "load")), "no torch.load found: the scan itself is broken"


def test_every_torch_load_is_weights_only():
    bad = [(str(f), line) for f, line, call in _calls("torch", "load")
           if not (isinstance(_keyword(call, "weights_only"), ast.Constant)
                   and _keyword(call, "weights_only").value is True)]
    assert not bad, f"torch.load without weights_only=True: {bad}"


def test_yaml_is_only_loaded_safely():
    bad = [(str(f), line, attr) for attr in ("load", "load_all", "unsafe_load", "unsafe_load_all", "full_load",
                                             "full_load_all")
           for f, line, _ in _calls("yaml", attr)]
    assert not bad, f"yaml loads that can build Python objects (use yaml.safe_load): {bad}"
    text_hits = [str(p.relative_to(REPO)) for p in SOURCES if "yaml.Loader" in p.read_text(encoding="utf-8")
                 or "UnsafeLoader" in p.read_text(encoding="utf-8")]
    assert not text_hits, f"unsafe YAML loader classes named in {text_hits}"


def test_np_load_never_allows_pickle():
    bad = [(str(f), line) for f, line, call in _calls("np", "load")
           if _keyword(call, "allow_pickle") is not None
           and not (isinstance(_keyword(call, "allow_pickle"), ast.Constant)
                    and _keyword(call, "allow_pickle").value is False)]
    bad += [(str(f), line) for f, line, call in _calls("numpy", "load") if _keyword(call, "allow_pickle") is not None]
    assert not bad, f"np.load with allow_pickle other than False: {bad}"


def test_plain_unpickling_only_in_safe_load():
    allowed = {Path("mvpose_ros/core/safe_load.py")}
    bad = [(str(f), line, attr) for attr in ("load", "loads", "Unpickler") for f, line, _ in _calls("pickle", attr)
           if f not in allowed]
    bad += [(str(f), line, "marshal/shelve/dill/joblib") for mod in ("marshal", "shelve", "dill", "joblib")
            for attr in ("load", "loads", "open") for f, line, _ in _calls(mod, attr)]
    assert not bad, f"unpickling outside mvpose_ros/core/safe_load.py: {bad}"


# ------------------------------------------------------------------ payloads
class _Payload:
    """Unpickling this creates ``marker`` (the attack); a safe loader must refuse before that."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.mkdir, (str(self.marker),))


def test_malicious_checkpoint_is_refused_and_its_payload_does_not_run(tmp_path):
    marker = tmp_path / "payload_ran"
    path = tmp_path / "evil.pt"
    torch.save({"format_version": 1, "config": {}, "state_dict": {"w": torch.zeros(1)}, "meta": _Payload(marker)},
               path)
    for loader in (read_checkpoint, load_checkpoint, import_official):
        with pytest.raises(MvposeError, match="evil.pt"):
            loader(path)
        assert not marker.exists(), f"{loader.__name__} ran the payload"
    code = main(["import-checkpoint", str(path), str(tmp_path / "out.pt")])
    assert code == 2 and not marker.exists()
    assert not (tmp_path / "out.pt").exists()


def test_malicious_annotation_pickle_is_refused(tmp_path):
    marker = tmp_path / "payload_ran"
    path = tmp_path / "annot.pkl"
    path.write_bytes(pickle.dumps([{"subject": 9, "camera": _Payload(marker)}], protocol=4))
    with pytest.raises(MvposeError, match="posix.mkdir|os.mkdir|refusing"):
        load_annotations(path)
    assert not marker.exists()
    with pytest.raises(MvposeError):
        convert_h36m(tmp_path, path, tmp_path / "bag")
    assert not marker.exists() and not (tmp_path / "bag").exists()


@pytest.mark.parametrize("module, name", [("builtins", "eval"), ("builtins", "exec"), ("os", "system"),
                                          ("subprocess", "Popen"), ("numpy", "load"), ("builtins", "getattr")])
def test_restricted_unpickler_refuses_every_other_global(module, name):
    data = b"\x80\x04c" + module.encode() + b"\n" + name.encode() + b"\n."  # GLOBAL opcode, then STOP
    with pytest.raises(MvposeError, match=f"{module}.{name}"):
        restricted_unpickle(data, "test pickle")


def test_restricted_unpickler_still_reads_numpy_records():
    records = [{"a": np.arange(6.0).reshape(2, 3), "b": np.float32(2.5), "c": [1, (2, 3)], "d": "text"}]
    back = restricted_unpickle(pickle.dumps(records, protocol=2), "test pickle")
    np.testing.assert_array_equal(back[0]["a"], records[0]["a"])
    assert back[0]["b"] == np.float32(2.5) and back[0]["c"] == [1, (2, 3)]


@pytest.mark.parametrize("where", ["rig", "priors"])
def test_yaml_python_tags_are_refused(tmp_path, where):
    marker = tmp_path / "payload_ran"
    tag = f"!!python/object/apply:os.mkdir ['{marker}']"
    if where == "rig":
        path = tmp_path / "rig.yaml"
        path.write_text(RIG_YAML.read_text().replace("cameras:", f"evil: {tag}\ncameras:", 1))
        with pytest.raises(MvposeError, match="rig.yaml"):
            load_rig(path)
    else:
        path = tmp_path / "priors.yaml"
        path.write_text(f"skeleton: {tag}\nlengths: {{}}\nstd: {{}}\n")
        with pytest.raises(MvposeError, match="priors.yaml"):
            LimbPriors.load(path)
    assert not marker.exists()


def test_object_arrays_in_npz_are_refused(tmp_path):
    path = tmp_path / "motion.npz"
    np.savez(path, joints_3d_mm=np.array([{"evil": 1}], dtype=object))
    with pytest.raises(MvposeError, match="pickle"):
        load_npz(path)
    with pytest.raises(MvposeError, match="motion.npz"):
        load_motion(path)


# ------------------------------------------------------------------ paths from input
EVIL_NAMES = ["../../escape", "/tmp/abs_escape", "..", "a/b", "a\\b", "", "x\0y"]


@pytest.mark.parametrize("name", EVIL_NAMES)
def test_child_path_refuses_names_that_leave_the_folder(tmp_path, name):
    with pytest.raises(MvposeError):
        child_path(tmp_path, name, ".yaml")


def test_child_and_relative_paths_keep_ordinary_names(tmp_path):
    assert child_path(tmp_path, "54138969", ".yaml") == tmp_path / "54138969.yaml"
    assert child_path(tmp_path, "cam 01.v2", ".yaml").parent == tmp_path
    assert relative_path(tmp_path, "s_09/img_000001.jpg") == tmp_path / "s_09" / "img_000001.jpg"
    for bad in ("../x.jpg", "a/../../x.jpg", "/etc/passwd", "C:\\x.jpg", "\\\\server\\x"):
        with pytest.raises(MvposeError):
            relative_path(tmp_path, bad)


def _evil_rig(name: str) -> CameraRig:
    from dataclasses import replace

    rig = load_rig(RIG_YAML)
    return replace(rig, cameras=(replace(rig[0], name=name),) + tuple(rig.cameras[1:]))


def _files_under(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*")}


@pytest.mark.parametrize("name", ["../../escape", "../escape", "sub/../../escape"])
def test_camera_names_cannot_write_outside_the_camera_info_folder(tmp_path, name):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    rig_file = work / "rig.yaml"
    save_rig(_evil_rig(name), rig_file)  # the rig format holds any name; only file names built from it matter
    before = _files_under(tmp_path)
    with pytest.raises(MvposeError, match="file name"):
        save_camera_info_dir(load_rig(rig_file), work / "out")
    code = main(["calib", "convert", str(rig_file), "--out", str(work / "out2"), "--format", "camera_info"])
    assert code == 2
    assert _files_under(tmp_path) == before, "something was written"
    with pytest.raises(MvposeError, match="file name"):
        load_camera_info_rig(work, load_rig(rig_file))


def test_synthetic_bag_with_hostile_camera_names_stays_in_its_folder(tmp_path):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    rig_file = work / "rig.yaml"
    save_rig(_evil_rig("../../escape").scaled(0.05), rig_file)
    before = _files_under(tmp_path)
    code = main(["convert", "synthetic", "--rig", str(rig_file), "--frames", "2", "--out", str(work / "bag"),
                 "--quiet"])
    assert code == 0
    new = _files_under(tmp_path) - before
    assert new and all(p.is_relative_to(work / "bag") for p in new), sorted(map(str, new))


def test_annotation_image_paths_cannot_leave_the_image_folder(tmp_path):
    records = h36m_records(tmp_path)  # writes tmp_path/root/images/*.jpg
    secret = tmp_path / "secret.jpg"
    shutil.copy(next((tmp_path / "root" / "images").iterdir()), secret)  # a real image outside root/images
    original = records[0]["image"]
    records[0]["image"] = "../../secret.jpg"
    path = tmp_path / "annot.pkl"
    path.write_bytes(pickle.dumps(records, protocol=4))
    with pytest.raises(MvposeError, match="relative path"):
        convert_h36m(tmp_path / "root", path, tmp_path / "bag")
    records[0]["image"] = original
    for record in records:  # camera names reach only frame ids and the rig YAML, never file names
        record["camera"]["name"] = f"../../../escape_{record['camera_id']}"
    path.write_bytes(pickle.dumps(records, protocol=4))
    before = _files_under(tmp_path)
    assert convert_h36m(tmp_path / "root", path, tmp_path / "bag") == 2
    new = _files_under(tmp_path) - before
    assert new and all(p.is_relative_to(tmp_path / "bag") for p in new)


def test_bag_metadata_cannot_point_the_reader_outside_the_bag(tmp_path):
    bag = make_bag("sqlite3")(tmp_path)
    storage = next(p for p in bag.iterdir() if p.suffix == ".db3")
    outside = tmp_path / "outside.db3"
    shutil.move(storage, outside)  # a valid storage file, but outside the bag folder
    meta_path = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    meta["rosbag2_bagfile_information"]["relative_file_paths"] = ["../outside.db3"]
    meta_path.write_text(yaml.safe_dump(meta))
    with pytest.raises(MvposeError, match="bag"):
        with BagReader(bag) as reader:
            list(reader.frames())


_CHILD = """
import resource, sys
from mvpose_ros.core.fusion.checkpoints import load_checkpoint
from mvpose_ros.errors import MvposeError
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    load_checkpoint(sys.argv[1])
    print("loaded")
except MvposeError as exc:
    print("refused", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before, exc)
"""


def test_checkpoint_config_asking_for_a_huge_model_is_refused_before_allocating(tmp_path):
    """The config says dense fusion on 48x48 heatmaps (12 x 2304 x 2304 floats, 255 MB); the file holds none of it."""
    from mvpose_ros.core.fusion.model import build_model

    tiny = {"depth": 18, "num_joints": 3, "base_width": 4, "deconv_filters": 8, "deconv_layers": 1}
    state = build_model({"backbone": tiny, "fusion": None}).state_dict()
    config = {"backbone": tiny, "fusion": {"kind": "dense", "num_views": 4, "heatmap_size": [48, 48],
                                           "combination": "fixed", "self_weight": 0.4, "other_weight": 0.2}}
    path = tmp_path / "hostile.pt"
    torch.save({"format_version": 1, "config": config, "state_dict": state, "meta": {}}, path)
    done = subprocess.run([sys.executable, "-c", _CHILD, str(path)], capture_output=True, text=True, timeout=120,
                          cwd=REPO)
    words = done.stdout.split()
    assert words[:1] == ["refused"], done.stdout + done.stderr
    assert "fusion.weight" in done.stdout
    assert int(words[1]) < 100_000, f"peak memory grew by {words[1]} kB before refusing"
