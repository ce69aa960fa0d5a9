"""The people graph end to end (``mvpose run`` with a ``people_node`` section) on synthetic scenes.

Scene: the shipped Human3.6M walking clip (S11) and a second person from the shared mocap
(``h36m_S1_posing_1`` by default; the shipped clip again where ../shared is missing), placed by
``io.synthetic.place_people`` (0.8 m apart at every frame, in all four views), rendered through
subject S9's four real Human3.6M cameras (1000 x 1002 px) into a bag; each person also alone, in a
bag of the same frames and place. The 2D stage is the ``keypoints`` source of
``config/graph_keypoints.yaml`` (identities removed, order shuffled per view, 3 px noise, 5 %
missed joints, seeded by stamp and view: the same draws for a person alone and in company), the 3D
stage ``people_node`` with each method (``rpsm`` also with each ``people_filter.measurement_noise``:
``fixed`` weights every joint alike, ``solver`` by the RPSM's per-joint std; triangulation has no std,
so both are the same there). Per run: the summary's ``persons_mpjpe_mm``,
``id_switches``, missed / false person-frames, sets/s and latency; ``ratio_to_alone`` = a person's
MPJPE in the scene over the same person's alone.

Targets (issue 16): MPJPE per person within 1.2x of the same motion alone, 0 id switches, <= 2 %
missed or false person-frames.

Run: ``.venv/bin/python bench/bench_people_graph.py [FRAMES] [STRIDE]`` (default 100 frames, stride 2 of
the 50 Hz clip = 25 Hz). Writes ``bench/results/people_graph.json``.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402

from mvpose_ros.io.synthetic import SyntheticScene, load_motion, place_people, resolve_rig, write_synthetic_bag
from mvpose_ros.ros.graph import run_graph

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data" / "mocap"
KEYS = ("persons_gt", "persons_mpjpe_mm", "mpjpe_mm", "id_switches", "missed_person_frames", "false_person_frames",
        "poses_per_s", "latency_ms_median", "frames_in", "poses_out")


def _head() -> str:
    git = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=REPO)
    return git.stdout.strip()


#: run name -> (method, people_filter overrides)
VARIANTS = {"triangulation": ("triangulation", {}),
            "rpsm_fixed": ("rpsm", {"measurement_noise": "fixed"}),
            "rpsm_solver": ("rpsm", {"measurement_noise": "solver", "std_scale": 1.0}),
            "rpsm_solver_scale2": ("rpsm", {"measurement_noise": "solver", "std_scale": 2.0})}


def config_for(name: str, folder: Path) -> Path:
    method, overrides = VARIANTS[name]
    config = yaml.safe_load((REPO / "config" / "graph_keypoints.yaml").read_text())
    params = config["people_node"]["ros__parameters"]
    params["method"] = method
    params["people_filter"] = {**params.get("people_filter", {}), **overrides}
    path = folder / f"people_{name}.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


def main(frames: int = 100, stride: int = 2) -> dict:
    rig = resolve_rig("h36m:S9")
    second = SHARED / "h36m_S1_posing_1.npz"
    motions = [load_motion(), load_motion(second if second.exists() else "builtin")]
    placed = place_people(motions, rig)
    result = {"head": _head(), "frames": frames, "stride": stride, "people": [m.name for m in placed],
              "config": "config/graph_keypoints.yaml", "runs": {}}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        bags = {"together": SyntheticScene(rig, placed[0], others=tuple(placed[1:]))}
        bags |= {f"alone_{k}": SyntheticScene(rig, m) for k, m in enumerate(placed)}
        for name, scene in bags.items():
            write_synthetic_bag(folder / name, scene, num_frames=frames, stride=stride)
        for method in VARIANTS:
            config = config_for(method, folder)
            runs = {name: run_graph(config, folder / name, domain_id=170) for name in bags}
            out = {name: {k: run.get(k) for k in KEYS} for name, run in runs.items()}
            together = out["together"]["persons_mpjpe_mm"]
            alone = [out[f"alone_{k}"]["persons_mpjpe_mm"][0] for k in range(len(placed))]
            out["ratio_to_alone"] = [t / a for t, a in zip(together, alone)]
            gt_frames = runs["together"]["people"]["person_frames_gt"]
            out["missed_share"] = out["together"]["missed_person_frames"] / gt_frames
            out["false_share"] = out["together"]["false_person_frames"] / gt_frames
            result["runs"][method] = out
            print(method, out, flush=True)
    write_result(REPO / "bench" / "results" / "people_graph.json", result)
    return result


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
