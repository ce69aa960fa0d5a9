"""Fuzz categories for binary and dataset files: npz, bags, Human3.6M annotation pickles, checkpoints.

Each ``make_*`` writes one clean file in its true format; each ``*_structured``
damages a copy structurally (through the project's own safe readers, never a
plain unpickle); the readers are the project's (see ``fuzz_cases``).
"""

from __future__ import annotations

import contextlib
import io
import pickle
import shutil
import sys
from pathlib import Path

import numpy as np

from mvpose_ros.errors import MvposeError

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fuzz_mutators import mutate_tree  # noqa: E402

_REPO = Path(__file__).resolve().parents[1]
RIG_YAML = _REPO / "mvpose_ros" / "data" / "rigs" / "h36m_S9.yaml"


def _npz_structured(data: bytes, rng) -> bytes:
    """One array of the archive replaced by a wrong shape, dtype, NaNs, an object array or removed."""
    with np.load(io.BytesIO(data), allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    key = sorted(arrays)[int(rng.integers(len(arrays)))]
    op = int(rng.integers(7))
    value = arrays[key]
    if op == 0:
        del arrays[key]
    elif op == 1:
        arrays[key] = value.reshape(-1)[: max(value.size - 1, 0)]
    elif op == 2 and value.dtype.kind == "f":
        flat = value.astype(np.float64).copy().reshape(-1)
        flat[rng.integers(0, max(flat.size, 1), size=min(flat.size, 5))] = rng.choice([np.nan, np.inf, -1e30])
        arrays[key] = flat.reshape(value.shape)
    elif op == 3:
        arrays[key] = np.array(["text"])
    elif op == 4:
        arrays[key] = np.array([{"a": 1}], dtype=object)  # needs pickle: must be refused
    elif op == 5:
        arrays[key] = np.zeros((0,) + value.shape[1:], dtype=value.dtype)
    else:
        arrays[key] = value.astype(np.complex64) if value.dtype.kind in "fi" else np.float64(1.0)
    out = io.BytesIO()
    np.savez(out, **arrays)
    return out.getvalue()


def _make_motion(folder: Path) -> Path:
    from mvpose_ros.io.synthetic import BUILTIN_MOTION

    return Path(shutil.copy(BUILTIN_MOTION, folder / "motion.npz"))


def _load_motion(path: Path, work: Path):
    from mvpose_ros.io.synthetic import load_motion

    return load_motion(path)


def make_lift(folder: Path) -> Path:
    from mvpose_ros.core.calibration import load_rig
    from mvpose_ros.io.synthetic import load_motion

    rig = load_rig(RIG_YAML)
    joints = load_motion("builtin").joints[:3]
    uv = np.moveaxis(rig.project(joints), 0, 1)  # (F, V, J, 2)
    path = folder / "lift.npz"
    np.savez(path, keypoints_2d=uv, confidences=np.ones(uv.shape[:3]), K=np.stack([c.K for c in rig]),
             dist=np.stack([c.dist for c in rig]), R=np.stack([c.R for c in rig]), t=np.stack([c.t for c in rig]),
             image_sizes=np.array([[c.width, c.height] for c in rig]), keypoints_3d_gt=joints)
    return path


def _run_lift(path: Path, work: Path):
    """``mvpose lift`` on the file; exit 2 (user error) is clean, exit 1 (the CLI's internal error) a crash.

    The CLI turns any exception into one line and an exit code, so the code is what tells them apart.
    """
    from mvpose_ros.cli import main

    stderr = io.StringIO()
    with contextlib.redirect_stderr(stderr):
        code = main(["lift", str(path), "--method", "triangulate", "--out", str(work / "out.npz")])
    if code == 2:
        raise MvposeError(stderr.getvalue().strip())
    if code != 0:
        raise RuntimeError(f"exit code {code}: {stderr.getvalue().strip()}")


# bags --------------------------------------------------------------------------------
def _tiny_rig():
    from mvpose_ros.core.geometry.camera import Camera, CameraRig

    K = [[40.0, 0, 12], [0, 40.0, 8], [0, 0, 1]]
    front = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    side = np.array([[0.0, 1, 0], [0, 0, -1], [-1, 0, 0]])
    return CameraRig((Camera(K=K, R=front, t=[0, 0, 3.0], width=24, height=16, name="front"),
                      Camera(K=K, R=side, t=[0, 0, 3.0], width=24, height=16, name="side")))


def make_bag(storage: str):
    def make(folder: Path) -> Path:
        from mvpose_ros.io.bag_writer import BagWriter

        rig, rng = _tiny_rig(), np.random.default_rng(0)
        path = folder / f"bag_{storage}"
        with BagWriter(path, rig, storage=storage, with_2d=True) as writer:
            for k in range(3):
                images = [rng.integers(0, 256, (16, 24, 3), dtype=np.uint8) for _ in rig]
                writer.write_frame(10**9 + k * 10**7, images, rng.normal(size=(17, 3)),
                                   rng.uniform(0, 20, (2, 17, 2)), metadata={"k": k})
        return path

    return make


def _read_bag(path: Path, work: Path):
    from mvpose_ros.io.bag_reader import BagReader

    with BagReader(path) as reader:
        return [f.stamp_ns for f in reader.frames()]


# H36M annotation pickle --------------------------------------------------------------
def h36m_records(folder: Path) -> list[dict]:
    import cv2

    from mvpose_ros.core.calibration import load_rig

    rig = load_rig(RIG_YAML).scaled(0.02)
    images = folder / "root" / "images"
    images.mkdir(parents=True)
    joints = np.random.default_rng(0).normal([0, 0, 1.0], 0.3, (17, 3))
    records = []
    for image_id in (1, 2):
        for cam_id, cam in enumerate(rig):
            name = f"s_09_act_02_subact_01_ca_0{cam_id + 1}_{image_id:06d}.jpg"
            cv2.imwrite(str(images / name), np.full((cam.height, cam.width, 3), 90, np.uint8))
            records.append({
                "image": name, "subject": 9, "action": 2, "subaction": 1, "image_id": image_id,
                "camera_id": cam_id, "joints_2d": cam.project(joints), "joints_vis": np.ones((17, 3)),
                "joints_3d_camera": cam.world_to_camera(joints) * 1000.0,
                "camera": {"R": cam.R, "T": (cam.center * 1000.0).reshape(3, 1), "fx": cam.K[0, 0],
                           "fy": cam.K[1, 1], "cx": cam.K[0, 2], "cy": cam.K[1, 2],
                           "k": cam.dist[:3].reshape(3, 1), "p": cam.dist[3:].reshape(2, 1), "name": cam.name},
            })
    return records


def _make_annotation(folder: Path) -> Path:
    path = folder / "annotation.pkl"
    path.write_bytes(pickle.dumps(h36m_records(folder), protocol=4))
    return path


def _records_structured(data: bytes, rng) -> bytes:
    """The records with one field deleted or replaced (arrays become lists in the copy, both are valid)."""
    import tempfile

    from mvpose_ros.io.h36m import load_annotations

    with tempfile.NamedTemporaryFile(suffix=".pkl") as handle:  # decoded by the restricted unpickler only
        handle.write(data)
        handle.flush()
        records = load_annotations(handle.name)

    def plain(value):
        if isinstance(value, np.ndarray):
            return value.tolist()
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        return value

    mutated = mutate_tree([plain(r) for r in records], rng)
    return pickle.dumps(mutated, protocol=int(rng.integers(2, 6)))


def _convert_h36m(path: Path, work: Path):
    from mvpose_ros.io.h36m import convert_h36m

    root = path.parent / "root"
    return convert_h36m(root, path, work / "bag", max_frames=2)


# checkpoints ---------------------------------------------------------------------------
_TINY = {"depth": 18, "num_joints": 3, "base_width": 4, "deconv_filters": 8, "deconv_layers": 1}


def make_checkpoint(folder: Path) -> Path:
    from mvpose_ros.core.fusion.checkpoints import save_checkpoint
    from mvpose_ros.core.fusion.model import build_model

    path = folder / "model.pt"
    save_checkpoint(path, build_model({"backbone": _TINY, "fusion": None}), meta={"note": "fuzz"})
    return path


def _checkpoint_structured(data: bytes, rng) -> bytes:
    """The payload with one field or tensor deleted, replaced or reshaped, saved again by torch."""
    import torch

    payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    op = int(rng.integers(5))
    state = payload["state_dict"]
    keys = sorted(state)
    key = keys[int(rng.integers(len(keys)))]
    if op == 0:
        del state[key]
    elif op == 1:
        state[key] = state[key].reshape(-1)[:-1] if state[key].numel() else torch.zeros(2)
    elif op == 2:
        state["extra.weight"] = torch.zeros(3)
    elif op == 3:
        payload["config"] = mutate_tree(payload["config"], rng)
    else:
        payload = mutate_tree({k: v for k, v in payload.items() if k != "state_dict"}, rng)
        if isinstance(payload, dict):
            payload["state_dict"] = state
    out = io.BytesIO()
    torch.save(payload, out)
    return out.getvalue()


def _make_official(folder: Path) -> Path:
    """A bare SimpleBaselines state_dict, as the official backbone-only files hold."""
    import torch

    from mvpose_ros.core.fusion.model import build_model

    path = folder / "official.pth"
    torch.save(build_model({"backbone": _TINY, "fusion": None}).backbone.state_dict(), path)
    return path


def _official_structured(data: bytes, rng) -> bytes:
    """The state_dict with one tensor deleted, reshaped, renamed or replaced by a non-tensor."""
    import torch

    state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    keys = sorted(state)
    key = keys[int(rng.integers(len(keys)))]
    op = int(rng.integers(4))
    if op == 0:
        del state[key]
    elif op == 1:
        state[key] = state[key].reshape(-1)[:-1] if state[key].numel() else torch.zeros(2)
    elif op == 2:
        state["aggre_layer.aggre.0.weight"] = torch.zeros(int(rng.integers(1, 20)), 16)
    else:
        state[key] = [1.0, 2.0]
    out = io.BytesIO()
    torch.save(state, out)
    return out.getvalue()


def _load_checkpoint(path: Path, work: Path):
    from mvpose_ros.core.fusion.checkpoints import load_checkpoint

    return load_checkpoint(path)


def _import_official(path: Path, work: Path):
    from mvpose_ros.core.fusion.checkpoints import import_official

    return import_official(path, num_views=4)
