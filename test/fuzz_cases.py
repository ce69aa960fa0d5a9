"""Seeded fuzz cases for every file reader: real files in their true formats, then damaged.

Shared by ``test/test_fuzz_*.py`` (few cases) and ``bench/fuzz_readers.py`` (many).
A *category* builds one clean file once (``make(folder) -> path``), damages a copy
per case with a seeded mutator, and runs the project's reader on it. Every case
must end as a success or an ``MvposeError``; anything else (another exception
type, a hang past the timeout) is a crash.

Mutations (``fuzz_mutators``): byte flips, truncation, inserted and zeroed bytes, foreign content;
for structured formats (YAML, JSON, TOML, XML, pickle, npz) also field deletion
and replacement of one value by NaN, inf, a string, None, a negative, a huge
number, an empty or a wrong-length list, or a nested container.
"""

from __future__ import annotations

import json
import shutil
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fuzz_binary_files import (  # noqa: E402
    _checkpoint_structured,
    _convert_h36m,
    _import_official,
    _load_checkpoint,
    _load_motion,
    _make_annotation,
    _make_motion,
    _make_official,
    _npz_structured,
    _official_structured,
    _read_bag,
    _records_structured,
    _run_lift,
    make_bag,
    make_checkpoint,
    make_lift,
)
from fuzz_mutators import (  # noqa: E402
    BYTE_MUTATORS,
    Outcome,
    mutate_tokens,
    mutate_tree,
    mutate_xml,
    run_case,
    toml_text,
    truncate,
)

__all__ = ["Category", "CATEGORIES", "Outcome", "run_case", "run_category", "SHARED"]

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
_REPO = Path(__file__).resolve().parents[1]
RIG_YAML = _REPO / "mvpose_ros" / "data" / "rigs" / "h36m_S9.yaml"
PRIORS_YAML = _REPO / "config" / "limb_priors_h36m.yaml"
QUALISYS = SHARED / "data" / "video" / "pose2sim_single" / "Calib.qca.txt"
H36M_JSON = SHARED / "data" / "cameras" / "h36m_cameras.json"
BONES_JSON = SHARED / "data" / "cameras" / "h36m_bone_lengths.json"


# --------------------------------------------------------------------------- categories
@dataclass
class Category:
    """One reader under fuzz.

    make(folder) -> clean file path (written once; its name is kept, readers dispatch on it);
    read(path, workdir) runs the reader; structured(data, rng) -> structurally damaged bytes, used
    for 60 % of the cases (the rest, and all when None, use ``BYTE_MUTATORS``); needs: a path that
    must exist, else the category is skipped.
    """

    name: str
    make: Callable[[Path], Path]
    read: Callable[[Path, Path], object]
    structured: Callable[[bytes, np.random.Generator], bytes] | None = None
    needs: Path | None = None

    def available(self) -> bool:
        return self.needs is None or self.needs.exists()


def _yaml_structured(data: bytes, rng) -> bytes:
    return yaml.safe_dump(mutate_tree(yaml.safe_load(data), rng), sort_keys=False).encode()


def _json_structured(data: bytes, rng) -> bytes:
    return json.dumps(mutate_tree(json.loads(data), rng)).encode()


def _toml_structured(data: bytes, rng) -> bytes:
    import tomllib

    doc = mutate_tree(tomllib.loads(data.decode()), rng)
    return toml_text(doc if isinstance(doc, dict) else {"x": doc}).encode()


def _tokens_structured(data: bytes, rng) -> bytes:
    return mutate_tokens(data.decode(), rng).encode()


def _xml_structured(data: bytes, rng) -> bytes:
    return mutate_xml(data.decode("ascii"), rng).encode()


# rig YAML, camera_info YAML, TOML -------------------------------------------------
def _make_rig(folder: Path) -> Path:
    return Path(shutil.copy(RIG_YAML, folder / "rig.yaml"))


def _load_rig(path: Path, work: Path):
    from mvpose_ros.core.calibration import load_rig

    return load_rig(path)


def _make_camera_info(folder: Path) -> Path:
    from mvpose_ros.core.calibration import load_rig
    from mvpose_ros.core.calibration.camera_info_yaml import save_camera_info_yaml

    return save_camera_info_yaml(load_rig(RIG_YAML)[0], folder / "camera.yaml")


def _load_camera_info(path: Path, work: Path):
    from mvpose_ros.core.calibration.camera_info_yaml import camera_from_camera_info_yaml

    return camera_from_camera_info_yaml(path, R=np.eye(3), t=np.array([0.0, 0.0, 4.0]))


def _make_toml(folder: Path) -> Path:
    from mvpose_ros.core.calibration import load_rig, save_rig

    rig = load_rig(QUALISYS) if QUALISYS.exists() else load_rig(_REPO / "mvpose_ros/data/rigs/pose2sim_single.yaml")
    return save_rig(rig, folder / "calib.toml")[0]


def _make_totalcapture(folder: Path) -> Path:
    from mvpose_ros.core.calibration import load_rig

    lines = []
    rig = load_rig(RIG_YAML)
    lines.append(f"{len(rig)} 1")
    for c in rig:
        lines += [f"0 {c.height - 1} 0 {c.width - 1}", f"{c.K[0, 0]:.6f} {c.K[1, 1]:.6f} {c.K[0, 2]:.6f} "
                  f"{c.K[1, 2]:.6f}", f"{c.dist[0]:.6f}"]
        lines += [" ".join(f"{v:.7f}" for v in row) for row in c.R]
        lines.append(" ".join(f"{v:.7f}" for v in c.t))
    path = folder / "calibration.cal"
    path.write_text("\n".join(lines) + "\n")
    return path


def _make_qualisys(folder: Path) -> Path:
    return Path(shutil.copy(QUALISYS, folder / "Calib.qca.txt"))


def _make_h36m(folder: Path) -> Path:
    return Path(shutil.copy(H36M_JSON, folder / "cameras.json"))


def _load_h36m(path: Path, work: Path):
    from mvpose_ros.core.calibration import load_rig

    return load_rig(path, subject="S9")


# limb priors, bone lengths, motion -------------------------------------------------
def _make_priors(folder: Path) -> Path:
    return Path(shutil.copy(PRIORS_YAML, folder / "priors.yaml"))


def _load_priors(path: Path, work: Path):
    from mvpose_ros.core.pose3d.limb_priors import LimbPriors

    return LimbPriors.load(path)


def _make_bones(folder: Path) -> Path:
    return Path(shutil.copy(BONES_JSON, folder / "bones.json"))


def _load_bones(path: Path, work: Path):
    from mvpose_ros.core.pose3d.limb_priors import LimbPriors

    return LimbPriors.from_bone_length_file(path)


def _make_gt(folder: Path) -> Path:
    rng = np.random.default_rng(0)
    names = ["Hips", "Spine", "Spine1", "Spine2", "Spine3", "Neck", "Head", "RightShoulder", "RightArm",
             "RightForeArm", "RightHand", "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "RightUpLeg",
             "RightLeg", "RightFoot", "LeftUpLeg", "LeftLeg", "LeftFoot"]
    lines = ["\t".join(names)]
    lines += ["\t".join(" ".join(f"{v:.4f}" for v in rng.normal(0, 20, 3)) for _ in names) for _ in range(4)]
    path = folder / "gt_skel_gbl_pos.txt"
    path.write_text("\n".join(lines) + "\n")
    return path


def _load_gt(path: Path, work: Path):
    from mvpose_ros.io.totalcapture import load_gt_positions

    return load_gt_positions(path)


def _make_train_config(folder: Path) -> Path:
    return Path(shutil.copy(_REPO / "config" / "train_small_cpu.yaml", folder / "train.yaml"))


def _load_train_config(path: Path, work: Path):
    from mvpose_ros.training.train import load_train_config

    return load_train_config(path)


CATEGORIES: dict[str, Category] = {c.name: c for c in [
    Category("rig_yaml", _make_rig, _load_rig, _yaml_structured),
    Category("camera_info_yaml", _make_camera_info, _load_camera_info, _yaml_structured),
    Category("toml", _make_toml, _load_rig, _toml_structured),
    Category("totalcapture_cal", _make_totalcapture, _load_rig, _tokens_structured),
    Category("totalcapture_gt", _make_gt, _load_gt, _tokens_structured),
    Category("qualisys", _make_qualisys, _load_rig, _xml_structured, needs=QUALISYS),
    Category("h36m_json", _make_h36m, _load_h36m, _json_structured, needs=H36M_JSON),
    Category("limb_priors_yaml", _make_priors, _load_priors, _yaml_structured),
    Category("train_config_yaml", _make_train_config, _load_train_config, _yaml_structured),
    Category("bone_lengths_json", _make_bones, _load_bones, _json_structured, needs=BONES_JSON),
    Category("motion_npz", _make_motion, _load_motion, _npz_structured),
    Category("lift_npz", make_lift, _run_lift, _npz_structured),
    Category("bag_sqlite3", make_bag("sqlite3"), _read_bag, None),
    Category("bag_mcap", make_bag("mcap"), _read_bag, None),
    Category("h36m_annotation", _make_annotation, _convert_h36m, _records_structured),
    Category("checkpoint", make_checkpoint, _load_checkpoint, _checkpoint_structured),
    Category("checkpoint_official", _make_official, _import_official, _official_structured),
]}


def _storage_file(bag: Path) -> Path:
    return next(p for p in sorted(bag.iterdir()) if p.name != "metadata.yaml")


def _damage(category: Category, clean: Path, case_dir: Path, rng: np.random.Generator) -> Path:
    """A damaged copy of ``clean`` under ``case_dir`` (bags: the storage file or metadata.yaml)."""
    if clean.is_dir():  # a bag: damage the storage file, or metadata.yaml as YAML
        target = case_dir / clean.name
        shutil.copytree(clean, target)
        if rng.random() < 0.3:
            victim = target / "metadata.yaml"
            data = victim.read_bytes()
            victim.write_bytes(_yaml_structured(data, rng) if rng.random() < 0.7 else
                               BYTE_MUTATORS[int(rng.integers(len(BYTE_MUTATORS)))](data, rng))
        else:
            victim = _storage_file(target)
            victim.write_bytes(BYTE_MUTATORS[int(rng.integers(len(BYTE_MUTATORS)))](victim.read_bytes(), rng))
        return target
    for sibling in clean.parent.iterdir():  # images folders etc. that the reader needs beside the file
        if sibling.is_dir() and not (case_dir / sibling.name).exists():
            (case_dir / sibling.name).symlink_to(sibling)
    data = clean.read_bytes()
    if category.structured is not None and rng.random() < 0.6:
        try:
            damaged = category.structured(data, rng)
        except (ValueError, TypeError, KeyError, IndexError):  # a mutation this format cannot express
            damaged = truncate(data, rng)
    else:
        damaged = BYTE_MUTATORS[int(rng.integers(len(BYTE_MUTATORS)))](data, rng)
    target = case_dir / clean.name
    target.write_bytes(damaged)
    return target


def run_category(category: Category, folder: Path, cases: int, seed: int = 0,
                 timeout_s: float = 10.0) -> dict:
    """Run ``cases`` damaged copies; returns counts {tried, ok, clean, crash, hang, crashes: [...]}."""
    clean_dir = folder / "clean"
    clean_dir.mkdir(parents=True, exist_ok=True)
    clean = category.make(clean_dir)
    base = run_case(lambda: category.read(clean, _fresh(folder / "clean_run")), timeout_s)
    counts = {"tried": 0, "ok": 0, "clean": 0, "crash": 0, "hang": 0, "crashes": [], "clean_file": base.kind}
    rng = np.random.default_rng(seed)
    for case in range(cases):
        case_dir = _fresh(folder / f"case_{case}")
        target = _damage(category, clean, case_dir, rng)
        outcome = run_case(lambda t=target, w=case_dir / "work": category.read(t, _fresh(w)), timeout_s)
        counts["tried"] += 1
        counts[outcome.kind] += 1
        if outcome.kind in ("crash", "hang"):
            counts["crashes"].append({"case": case, "seed": seed, "what": outcome.detail})
        shutil.rmtree(case_dir, ignore_errors=True)
    return counts


def _fresh(path: Path) -> Path:
    shutil.rmtree(path, ignore_errors=True)
    path.mkdir(parents=True)
    return path

