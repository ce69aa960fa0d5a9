# The paper's recipe (Qiu et al., ICCV 2019; official 320 px ResNet-152 fusion config) on Human3.6M bags
# converted with `mvpose convert h36m` (2D ground truth topics). GPU; multi-GPU with
#   torchrun --nproc_per_node 4 -m mvpose_ros.cli train --config config/train_h36m_paper.yaml
# Training subjects S1 S5 S6 S7 S8; evaluate on S9 S11. List your converted bags under data.bags.
output_dir: runs/h36m_paper
seed: 0
log_every: 100
data:
  source: bag
  bags: []                   # e.g. [bags/S1_Directions_1.bag, bags/S5_Walking_1.bag, ...]
  labels: []                 # or pseudo labels from `mvpose harvest`, one .npz per bag
  input_size: 320
  heatmap_size: 80
  sigma: 2.0
  margin: 1.25
model:
  backbone: {depth: 152, base_width: 64, num_joints: 17}
  # Learned dense fusion: 12 pairs of (80*80)^2 weights (about 2 GB fp32). Official init U(0, 0.1).
  fusion: {kind: dense, combination: fixed, self_weight: 0.4, init: uniform}
  init_checkpoint: null      # e.g. an imported SimpleBaselines backbone (mvpose import-checkpoint)
optim:
  lr: 1.0e-3
  epochs: 30
  lr_steps: [20, 25]
  lr_factor: 0.1
  batch_size: 8
