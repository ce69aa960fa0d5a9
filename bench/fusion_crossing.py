"""Issue 18: can a fusion that rewards the crossing of two other views' epipolar lines beat epipolar Sum?

    nice -n 10 .venv/bin/python bench/fusion_crossing.py [--work DIR] [--steps 600] [--no-rpsm]

Same data and frozen backbone as ``bench/fusion_experiments.py`` (its caches in ``--work``: 643 training
groups, the held-out ``h36m_S11_walking_1`` clip, 120 groups). Per group the Sum and Max transfers of
every other view onto every target view are computed once (``EpipolarFusion.warp`` with each group's
own crop cameras, maps clamped at 0), and from them per-pixel features of the target view: its own
map, the mean Sum / Max transfer, products of pairs of other views' Max / Sum transfers (high only
where two lines cross: the projection of the point two views triangulate), own x transfer, the
product of all three. Combiners fitted on those (softmax cross-entropy against the target Gaussian,
Adam, cosine schedule, 1 thread): ``loglin`` = softmax over pixels of sum_f w[j, f] * log(eps + f)
+ v[j, f] * f (a product of experts, per joint), ``gate`` adds weights that grow with the own map's
peak (an unconfident own view defers to the others). Also measured: the best any gate between Sum
and a pair-crossing map could do (per joint-view oracle), how many single-view misses are left/right
swaps and in how many views of a group the same leg is swapped, a training-free relabelling of each
view's left/right joints to the labelling the 4 views triangulate most consistently, and MPJPE after
the RPSM for Single / Sum / Max / the best combiner. Writes ``bench/results/fusion_crossing.json``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fusion_experiments as fe  # noqa: E402
from _common import environment  # noqa: E402

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.core.evaluation.metrics import head_size_from_joints  # noqa: E402
from mvpose_ros.core.fusion.geometric import EpipolarFusion  # noqa: E402
from mvpose_ros.core.geometry.triangulation import triangulate  # noqa: E402
from mvpose_ros.core.heatmaps.maps import apply_affine, argmax_subpixel, invert_affine  # noqa: E402
from mvpose_ros.core.pose3d.estimate import estimate_pose  # noqa: E402
from mvpose_ros.core.pose3d.limb_priors import LimbPriors  # noqa: E402
from mvpose_ros.core.pose3d.pictorial import RpsmConfig  # noqa: E402
from mvpose_ros.core.skeleton import H36M17  # noqa: E402
from mvpose_ros.io.synthetic import SyntheticScene, load_motion, place_occluders  # noqa: E402
from mvpose_ros.training.dataset import MultiViewDataset  # noqa: E402
from mvpose_ros.training.fusion_fit import dataset_targets  # noqa: E402

OUT = fe.ROOT / "bench" / "results" / "fusion_crossing.json"
PAIRS = list(itertools.combinations(range(3), 2))  # pairs of a target's 3 other views
FEATURES = ("own", "sum_mean", "max_mean", "maxpair_mean", "maxpair_max", "sumpair_mean", "sumpair_max",
            "own_x_max_mean", "own_x_max_max", "max_prod", "sum_max", "max_max")
NAMES = H36M17.joint_names
LR_PAIRS = [(NAMES.index("l_" + n), NAMES.index("r_" + n)) for n in ("hip", "knee", "ankle", "shoulder", "elbow",
                                                                     "wrist")]
#: name -> (features, gate): the combiners fitted.
VARIANTS = {
    "loglin_own_sum": (("own", "sum_mean"), False),
    "loglin_own_sum_pairs": (("own", "sum_mean", "maxpair_mean", "maxpair_max"), False),
    "loglin_own_sum_pairs_gate": (("own", "sum_mean", "maxpair_mean", "maxpair_max"), True),
    "loglin_all_gate": (FEATURES, True),
}


# ----------------------------------------------------------------------------- transfers and features
def transfers(work: Path, name: str, data: MultiViewDataset, maps: torch.Tensor) -> dict[str, torch.Tensor]:
    """{'sum', 'max'}: (N, V, V-1, J, h, w) float16 transfers of each group's other views (own crop cameras)."""
    path = work / f"tr_{name}.pt"
    if path.is_file():
        return torch.load(path, weights_only=True)
    out = {}
    for reduce in ("sum", "max"):
        layer = EpipolarFusion(data.num_views, maps.shape[-2:], reduce=reduce)
        parts = []
        with torch.no_grad():
            for i in range(len(data)):
                layer.set_cameras(data.heatmap_cameras(i))
                parts.append(layer.warp(maps[i:i + 1].clamp(min=0)).half())
        out[reduce] = torch.cat(parts)
    torch.save(out, path)
    return out


def features(own: torch.Tensor, sums: torch.Tensor, maxes: torch.Tensor) -> torch.Tensor:
    """Own maps (B, V, J, h, w), transfers (B, V, 3, J, h, w) -> (B, V, J, F, h, w) in ``FEATURES`` order."""
    own, sums, maxes = own.clamp(min=0), sums.float() / 2.5, maxes.float()  # a line integral of a peak ~2.5 px
    maxpair = torch.stack([maxes[:, :, k] * maxes[:, :, m] for k, m in PAIRS], 2)
    sumpair = torch.stack([sums[:, :, k] * sums[:, :, m] for k, m in PAIRS], 2)
    f = [own, sums.mean(2), maxes.mean(2), maxpair.mean(2), maxpair.amax(2), sumpair.mean(2), sumpair.amax(2),
         own * maxes.mean(2), (own[:, :, None] * maxes).amax(2), maxes.prod(2), sums.amax(2), maxes.amax(2)]
    return torch.stack(f, 3)


def all_features(maps: torch.Tensor, tr: dict) -> torch.Tensor:
    return torch.cat([features(maps[k:k + 16], tr["sum"][k:k + 16], tr["max"][k:k + 16]).half()
                      for k in range(0, len(maps), 16)])


class LogLinearCombiner(torch.nn.Module):
    """Fused logits = sum_f w[j, f] log(eps + f) + v[j, f] f (+ gate: the same again times the own peak)."""

    def __init__(self, picks: list[int], joints: int, gate: bool, eps: float = 0.01):
        super().__init__()
        self.picks, self.gate, self.eps = picks, gate, eps
        self.w = torch.nn.Parameter(torch.zeros(joints, 2 * len(picks)))
        self.g = torch.nn.Parameter(torch.zeros(joints, 2 * len(picks)), requires_grad=gate)
        with torch.no_grad():
            self.w[:, 0] = 2.0  # start at own ** 2

    def forward(self, feats: torch.Tensor, peak: torch.Tensor) -> torch.Tensor:
        x = feats[:, :, :, self.picks].float()
        x = torch.cat([torch.log(x.clamp(min=0) + self.eps), x], 3)
        w = self.w + (self.g * peak[..., None] if self.gate else 0.0)
        return (x * w[..., None, None]).sum(3)


def spatial_ce(logits: torch.Tensor, target: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    logp = torch.log_softmax(logits.flatten(-2), -1)
    mass = target.flatten(-2).clamp(min=0)
    mass = mass / mass.sum(-1, keepdim=True).clamp(min=1e-12)
    return ((-(mass * logp).sum(-1)) * weight).sum() / weight.sum().clamp(min=1e-12)


def fit(picks: list[int], gate: bool, feats: torch.Tensor, peaks: torch.Tensor, targets: torch.Tensor,
        weights: torch.Tensor, steps: int, lr: float = 3e-2, batch: int = 8, seed: int = 0):
    torch.manual_seed(seed)
    model = LogLinearCombiner(picks, feats.shape[2], gate)
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    gen, tick, losses = torch.Generator().manual_seed(seed), time.perf_counter(), []
    for step in range(steps):
        pick = torch.randint(len(feats), (batch,), generator=gen)
        loss = spatial_ce(model(feats[pick], peaks[pick]), targets[pick], weights[pick])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        if step % 100 == 0 or step == steps - 1:
            losses.append(round(float(loss.detach()), 4))
    return model.eval(), time.perf_counter() - tick, losses


def combine(model: LogLinearCombiner, feats: torch.Tensor, peaks: torch.Tensor) -> torch.Tensor:
    """Fused maps: the spatial softmax of the logits, scaled to a peak of 1 (a heatmap for argmax and the RPSM)."""
    with torch.no_grad():
        logits = torch.cat([model(feats[k:k + 16], peaks[k:k + 16]) for k in range(0, len(feats), 16)])
        p = torch.softmax(logits.flatten(-2), -1).reshape(logits.shape)
        return p / p.amax((-2, -1), keepdim=True).clamp(min=1e-12)


# ----------------------------------------------------------------------------- diagnostics
def hits(data: MultiViewDataset, maps: torch.Tensor, joints: np.ndarray | None = None) -> np.ndarray:
    """(N, V, J) whether each peak is within 0.5 head sizes of the truth (of ``joints``' truth if given)."""
    uv, _ = argmax_subpixel(maps.detach().float().numpy())
    pred = apply_affine(invert_affine(data.heatmap_affines), uv)
    truth = data.keypoints_2d if joints is None else data.keypoints_2d[:, :, joints]
    head = head_size_from_joints(data.keypoints_2d)
    return np.nan_to_num(np.linalg.norm(pred - truth, axis=-1), nan=np.inf) <= 0.5 * head[..., None]


def masks(data: MultiViewDataset) -> tuple[np.ndarray, np.ndarray]:
    truth = data.keypoints_2d
    valid = np.isfinite(truth).all(-1) & np.isfinite(head_size_from_joints(truth))[..., None]
    return valid, valid & ~data.visibility


def crossing_bound(data: MultiViewDataset, own: torch.Tensor, tr: dict, summed: torch.Tensor) -> dict:
    """JDR of pair-crossing maps, and of a per joint-view oracle choosing between Sum and them (a gate's bound)."""
    valid, hidden = masks(data)
    maxes = tr["max"].float()
    maxpair = torch.stack([maxes[:, :, k] * maxes[:, :, m] for k, m in PAIRS], 2)
    hit_sum, hit_own = hits(data, summed), hits(data, own)
    out = {}
    for name, maps in (("maxpair_max", maxpair.amax(2)), ("maxpair_sum", maxpair.sum(2))):
        h = hits(data, maps)
        best = hit_sum | h
        out[name] = {"all": round(float(h[valid].mean()), 4), "occluded": round(float(h[hidden].mean()), 4),
                     "oracle_gate_with_sum_all": round(float(best[valid].mean()), 4),
                     "oracle_gate_with_sum_occluded": round(float(best[hidden].mean()), 4)}
    # the two right other views' own crossing, where exactly two other views are right and the own view is wrong
    others = [[v for v in range(data.num_views) if v != u] for u in range(data.num_views)]
    right = np.stack([hit_own[:, others[u]] for u in range(data.num_views)], 1)  # (N, V, 3, J)
    pair_hits = np.stack([hits(data, maxpair[:, :, p]) for p in range(len(PAIRS))], 2)
    two = right.sum(2) == 2
    which = np.zeros(two.shape, dtype=int)
    for p, (k, m) in enumerate(PAIRS):
        which[right[:, :, k] & right[:, :, m] & two] = p
    oracle_pair = np.take_along_axis(pair_hits, which[:, :, None], 2)[:, :, 0]
    for name, mask in (("all", valid), ("occluded", hidden)):
        sel = mask & two & ~hit_own
        out[f"own_wrong_two_others_right_{name}"] = {
            "entries": int(sel.sum()), "sum": round(float(hit_sum[sel].mean()), 3),
            "crossing_of_the_two_right_views": round(float(oracle_pair[sel].mean()), 3)}
    return out


def swap_diagnosis(data: MultiViewDataset, own: torch.Tensor) -> dict:
    """How many single-view misses are left/right swaps, and in how many views of a group a joint pair is swapped."""
    valid, hidden = masks(data)
    partner = np.arange(data.num_joints)
    for a, b in LR_PAIRS:
        partner[a], partner[b] = b, a
    hit, at_partner = hits(data, own), hits(data, own, partner)
    swapped = at_partner & ~hit
    out = {f"single_misses_{name}": {"misses": int((mask & ~hit).sum()),
                                     "at_the_partner_joints_truth": int((mask & swapped).sum()),
                                     "on_left_right_joints": int((mask & ~hit & (partner != np.arange(
                                         data.num_joints))).sum())}
           for name, mask in (("all", valid), ("occluded", hidden))}
    out["groups_by_views_swapped"] = {
        NAMES[a][2:]: [int((count == k).sum()) for k in range(data.num_views + 1)]
        for a, b in LR_PAIRS for count in [(swapped[:, :, a] | swapped[:, :, b]).sum(1)]}
    return out


def per_joint(data: MultiViewDataset, maps: torch.Tensor) -> dict[str, float]:
    """Single-view JDR of each joint (is a miss the backbone's fit or its generalization?)."""
    hit, (valid, _) = hits(data, maps), masks(data)
    return {NAMES[j]: round(float(hit[..., j][valid[..., j]].mean()), 3) for j in range(data.num_joints)}


def consistent_flips(data: MultiViewDataset, own: torch.Tensor, cap: float = 3.0) -> np.ndarray:
    """(N, V, 6) bool: swap a view's left/right joints where the other labelling triangulates more consistently.

    Per group and left/right pair every labelling of the V views is triangulated (peaks, weighted DLT); the cost
    is the peak-weighted reprojection error in heatmap px, capped at ``cap``. Of the best labelling and its
    global complement (same cost) the one flipping fewer views is kept (ties: the less confident flipped).
    """
    V = data.num_views
    uv, peak = argmax_subpixel(own.numpy())
    pts = apply_affine(invert_affine(data.heatmap_affines), uv)
    conf = np.clip(peak, 1e-3, None)
    scale = np.abs(invert_affine(data.heatmap_affines)[..., 0, 0])  # image px per heatmap px (N, V)
    labels = np.array([(0,) + s for s in itertools.product((0, 1), repeat=V - 1)])  # (L, V)
    a, b = np.array([p[0] for p in LR_PAIRS]), np.array([p[1] for p in LR_PAIRS])
    flip = labels[None, :, :, None, None].astype(bool)
    obs = np.stack([np.where(flip, pts[:, None, :, b], pts[:, None, :, a]),
                    np.where(flip, pts[:, None, :, a], pts[:, None, :, b])], -2)  # (N, L, V, 6, 2, 2)
    w = np.stack([np.where(flip[..., 0], conf[:, None, :, b], conf[:, None, :, a]),
                  np.where(flip[..., 0], conf[:, None, :, a], conf[:, None, :, b])], -1)  # (N, L, V, 6, 2)
    N, L = obs.shape[:2]
    rig = data.rigs[0]
    flat = obs.reshape(N, L, V, 12, 2)
    X = triangulate(flat, rig, w.reshape(N, L, V, 12))
    proj = np.stack([cam.project(X) for cam in rig], 2)
    err = np.minimum(np.nan_to_num(np.linalg.norm(proj - flat, axis=-1) / scale[:, None, :, None], nan=cap), cap)
    cost = (w.reshape(N, L, V, 12) * err).reshape(N, L, V, 6, 2).sum((2, 4))  # (N, L, 6)
    best = labels[np.argmin(cost, 1)]  # (N, 6, V)
    comp = 1 - best
    pair_conf = (conf[:, :, a] + conf[:, :, b]).transpose(0, 2, 1)
    use_comp = (comp.sum(-1) < best.sum(-1)) | ((comp.sum(-1) == best.sum(-1)) &
                                                ((best * pair_conf).sum(-1) > (comp * pair_conf).sum(-1)))
    return np.where(use_comp[..., None], comp, best).astype(bool).transpose(0, 2, 1)


def swap_joints(x: torch.Tensor, flips: np.ndarray) -> torch.Tensor:
    """Maps x (N, V, J, ...) with each view's left/right joints exchanged where flips (N, V, 6)."""
    x = x.clone()
    for k, (a, b) in enumerate(LR_PAIRS):
        m = torch.from_numpy(flips[:, :, k]).reshape(*flips.shape[:2], *([1] * (x.ndim - 3)))
        xa, xb = x[:, :, a].clone(), x[:, :, b].clone()
        x[:, :, a], x[:, :, b] = torch.where(m, xb, xa), torch.where(m, xa, xb)
    return x


def relabelled_sum(own: torch.Tensor, sums: torch.Tensor, flips: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """(Sum of the relabelled maps (0.4 own + 0.2 per other view), the relabelled own maps)."""
    V = own.shape[1]
    moved = sums.float().clone()
    for u in range(V):
        for k, v in enumerate([v for v in range(V) if v != u]):
            moved[:, u, k] = swap_joints(sums[:, u, k][:, None].float(), flips[:, v:v + 1])[:, 0]
    relabelled = swap_joints(own, flips)
    return 0.4 * relabelled + 0.2 * moved.sum(2), relabelled


# ----------------------------------------------------------------------------- 3D
def truth_3d(groups: int) -> np.ndarray:
    rig = load_shipped_rig("h36m_S9")
    motion = load_motion(fe.SHARED / f"{fe.HELD_OUT}.npz")
    scene = SyntheticScene(rig, motion, place_occluders(4, motion, rig, seed=100))
    return motion.joints[scene.frame_indices(groups, max(1, motion.num_frames // groups))]


def mpjpe_rpsm(data: MultiViewDataset, maps: torch.Tensor, gt: np.ndarray) -> float:
    """Mean per-joint error (mm) of the RPSM (default config, 1 thread) on each group's crop-grid cameras."""
    config, priors = RpsmConfig(torch_threads=1), LimbPriors.default()
    m = maps.detach().float().clamp(min=0).numpy()
    err = [np.linalg.norm(estimate_pose(m[i], data.heatmap_cameras(i), "rpsm", config, priors)[0] - gt[i], axis=-1)
           for i in range(len(data))]
    return round(float(np.nanmean(err)) * 1000, 1)


def unseen_rig(work: Path, tr_dir: Path, model, runs: list[dict], best: str, steps: int, fitted: tuple) -> dict:
    """The best combiner, fitted on the H36M rig, on the unseen Pose2Sim rig (its inputs are rig-independent)."""
    test = fe.unseen_groups(work)
    maps = fe.cached_maps(work, "unseen", model.backbone, test)
    tr = transfers(tr_dir, "unseen", test, maps)
    out = {"Single": fe.scores(test, maps)}
    for reduce in ("sum", "max"):
        path = work / f"unseen_{reduce}.pt"
        fused = torch.load(path, weights_only=True) if path.is_file() else fe.per_group_fusion(test, maps, reduce)
        out[reduce.capitalize()] = fe.scores(test, fused)
    feature_names, gate = VARIANTS[best]
    comb, _, _ = fit([FEATURES.index(f) for f in feature_names], gate, *fitted, steps)
    out[best] = fe.scores(test, combine(comb, all_features(maps, tr), maps.clamp(min=0).amax((-2, -1))))
    print("unseen rig", out, flush=True)
    return {"rig": "pose2sim_single", "clip": "h36m_S11_walking_1 walked in place", "groups": len(test), **out}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", default="/tmp/mvpose_fusion_exp", help="fusion_experiments cache folder")
    parser.add_argument("--transfers", default=None, help="folder of the transfer caches (default: --work)")
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--no-rpsm", action="store_true", help="skip the MPJPE after RPSM")
    args = parser.parse_args()
    torch.set_num_threads(1)
    work = Path(args.work)
    tr_dir = Path(args.transfers) if args.transfers else work
    t0 = time.perf_counter()
    model = fe.load_checkpoint(fe.CHECKPOINT)
    train, test = fe.train_groups(work), fe.held_out_groups(work)
    maps_tr = fe.cached_maps(work, "train_occ4", model.backbone, train)
    maps_te = fe.cached_maps(work, "held_out", model.backbone, test)
    tr_tr, tr_te = transfers(tr_dir, "train_occ4", train, maps_tr), transfers(tr_dir, "held_out", test, maps_te)
    feats_tr, feats_te = all_features(maps_tr, tr_tr), all_features(maps_te, tr_te)
    peaks_tr, peaks_te = maps_tr.clamp(min=0).amax((-2, -1)), maps_te.clamp(min=0).amax((-2, -1))
    targets, weights = dataset_targets(train)
    own_te = maps_te.clamp(min=0)
    summed = fe.per_group_fusion(test, maps_te, "sum")
    methods = {"Single": own_te, "Sum": summed, "Max": fe.per_group_fusion(test, maps_te, "max")}
    prep_s = time.perf_counter() - t0
    print(f"prepared in {prep_s:.0f} s", flush=True)
    runs = []
    for name, (feature_names, gate) in VARIANTS.items():
        picks = [FEATURES.index(f) for f in feature_names]
        comb, seconds, losses = fit(picks, gate, feats_tr, peaks_tr, targets, weights, args.steps)
        fused = combine(comb, feats_te, peaks_te)
        methods[name] = fused
        runs.append({"name": name, "features": list(feature_names), "gate": gate, "steps": args.steps,
                     "parameters": int(sum(p.numel() for p in comb.parameters() if p.requires_grad)),
                     "train_s": round(seconds, 1), "losses": losses, "learned": fe.scores(test, fused)})
        print(json.dumps(runs[-1]), flush=True)
    flips = consistent_flips(test, own_te)
    relabel_sum, relabel_own = relabelled_sum(own_te, tr_te["sum"], flips)
    methods["relabel_lr+Sum"] = relabel_sum
    table = {k: fe.scores(test, v) for k, v in methods.items()}
    table["relabel_lr (own maps only)"] = fe.scores(test, relabel_own)
    best = max(VARIANTS, key=lambda n: table[n]["all"])
    unseen = unseen_rig(work, tr_dir, model, runs, best, args.steps, (feats_tr, peaks_tr, targets, weights))
    if not args.no_rpsm:
        gt = truth_3d(len(test))
        # control: the Sum maps scaled to a peak of 1 as the combiner's are (is a gain the map's scale?)
        methods["Sum, peak scaled to 1"] = summed.clamp(min=0) / summed.amax((-2, -1), keepdim=True).clamp(min=1e-12)
        table["Sum, peak scaled to 1"] = fe.scores(test, methods["Sum, peak scaled to 1"])
        for name in ("Single", "Sum", "Sum, peak scaled to 1", "Max", best, "relabel_lr+Sum"):
            table[name]["mpjpe_rpsm_mm"] = mpjpe_rpsm(test, methods[name], gt)
            print(name, table[name], flush=True)
    result = {"script": "bench/fusion_crossing.py",
              "data": "643 training groups (6 clips, H36M rig, 4 occluders), held-out h36m_S11_walking_1 120 groups "
                      "(8160 joint-views, 267 occluded); shipped backbone frozen; JDR @ 0.5 head size, pooled",
              "table": table, "runs": runs, "crossing_bound": crossing_bound(test, own_te, tr_te, summed),
              "swaps": swap_diagnosis(test, own_te),
              "swaps_training_groups": swap_diagnosis(train, maps_tr.clamp(min=0)),
              "single_jdr_per_joint_training_groups": per_joint(train, maps_tr),
              "relabel_flipped_share": round(float(flips.mean()), 3), "unseen_rig": unseen,
              "prep_s": round(prep_s, 1), "total_s": round(time.perf_counter() - t0, 1), **environment()}
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    for name, row in table.items():
        print(f"{name:32s} all {row['all']:.3f} occluded {row['occluded']:.3f} "
              f"{row.get('mpjpe_rpsm_mm', '')}")


if __name__ == "__main__":
    main()
