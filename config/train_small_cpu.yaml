# Small CPU training run of the multi-view pose network (minutes on 2 cores).
#   mvpose train --config config/train_small_cpu.yaml
# Keys and defaults: mvpose_ros/training/train.py (DEFAULTS). Paths are relative to where you run it.
# bench/train_small_model.py trains the committed checkpoint with the same geometry on more clips
# (the shared H36M / CMU / Bandai motion), in stages. The band fusion re-points at every group's crop
# cameras each step (about 1 s per group on 2 cores), so this run takes a few minutes.
output_dir: runs/train_small_cpu
seed: 0
threads: 2
log_every: 10
data:
  source: synthetic          # synthetic (render motion clips through a rig) | bag (mvpose bags)
  rig: h36m:S9               # shipped Human3.6M cameras; or any calibration file
  motions: [builtin]         # .npz clips with joints_3d_mm; e.g. ../shared/data/mocap/h36m_S1_posing_1.npz
  occluders: 4               # pillars hiding joints in some views
  frames_per_motion: 30
  stride: 15
  input_size: 128            # network input, px (square person crop)
  heatmap_size: 32           # heatmap side, px (input / 4)
  sigma: 1.0                 # target Gaussian, heatmap px
  margin: 1.25               # crop side / person extent
  occluded_weight: 1.0       # occluded joints stay labelled (projected ground truth)
  augment: false
model:
  backbone: {depth: 18, base_width: 16, deconv_filters: 32}
  fusion: {kind: epipolar_band, sigma: 1.0, max_sigma: 1.5, cutoff: 2.0, profile_bins: 4}
  init_checkpoint: null
  freeze_backbone: false
optim:
  lr: 1.0e-3
  epochs: 4
  lr_steps: [3]
  lr_factor: 0.1
  batch_size: 2
  loss_before: 1.0
  loss_after: 1.0
