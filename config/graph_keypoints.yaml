# The people graph without a detector: every person's ground truth as a detector would report it.
#   mvpose convert synthetic --motion builtin ../shared/data/mocap/h36m_S1_posing_1.npz --out two_bag
#   mvpose run --config config/graph_keypoints.yaml --bag two_bag --json
# The people_node section switches `mvpose run` to the people graph: replay -> sync -> people_2d_node ->
# people_node (association, per-person 3D, tracking, filter) -> /humans_3d/* and /human_pose_3d (longest
# tracked). Sections not given here take their defaults (config/graph.yaml, mvpose_ros/ros/people_params.py);
# `mvpose run` sets the cameras from the bag and the ground-truth topic (/humans_3d/ground_truth, or
# /human_pose_3d/ground_truth for a one-person bag).
people_2d_node:
  ros__parameters:
    source: keypoints      # each view's people from the ground truth, identities removed, order shuffled
    noise_px: 3.0          # Gaussian pixel noise per joint and axis (detector-like)
    missed_joint: 0.05     # chance a joint is missed (NaN, confidence 0)
    spurious: 0.0          # mean spurious people per view and set (a real pose moved 1.5-3 m, one view only)
    seed: 0                # draws depend on (seed, stamp, view) only: a run repeats exactly

people_node:
  ros__parameters:
    method: rpsm           # triangulation | psm | rpsm (on Gaussian maps of each person's own keypoints)
    threshold_px: 25.0     # association gate (image px; 25 suits 1000 px images)
    min_views: 2
    min_confidence: 0.3
    heatmap_width: 64
    heatmap_height: 64
    sigma: 2.0
    people_tracker:        # core.people.tracking.TrackerConfig (m, s)
      gate_m: 0.5
      max_unseen_s: 2.0
      min_hits: 2
    people_filter:         # core.people.filtering.FilterConfig
      method: kalman       # kalman | one_euro | none
      acceleration_noise: 2.0
      gate_sigma: 4.0
