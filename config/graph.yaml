# Parameters of the mvpose ROS graph, in ROS 2 parameter-file form:
#   python -m mvpose_ros.ros.nodes.sync_node --ros-args --params-file config/graph.yaml
# Each node reads its own section; descriptions and ranges: `ros2 param describe <node> <name>`
# or mvpose_ros/ros/sync.py (SYNC_PARAMS).
sync_node:
  ros__parameters:
    # camera namespaces: inputs /<cam>/image_raw + /<cam>/camera_info, outputs /<cam>/sync/...
    cameras: ["cam_0", "cam_1", "cam_2", "cam_3"]
    slop: 0.010            # s, largest spread of capture stamps in one set (a third of a 30 Hz period)
    slop_periods: 0.0      # > 0: slop = max(slop, this x the measured frame period); 0.5 for cameras that are
                           # not hardware-synchronized (README "Loosely synchronized rigs")
    queue_size: 10         # messages kept per input while waiting for partners
    min_cameras: 0         # 0 = every camera; e.g. 3 keeps sets flowing when one of 4 goes silent
    camera_timeout: 1.0    # s without messages before a camera is reported 'degraded'
    jump_back: 1.0         # s a stamp may go back before the queues reset (looping bag)
    status_period: 1.0     # s between JSON reports on /sync/status
    input_qos: sensor_data # or 'reliable'
    image_transport: auto  # raw <cam>/image_raw | compressed <cam>/image_raw/compressed | auto: the first to come

# 2D stage (mvpose_ros/ros/graph_params.py FUSION_PARAMS): per set, heatmaps per view.
fusion_node:
  ros__parameters:
    cameras: ["cam_0", "cam_1", "cam_2", "cam_3"]
    rig_file: ""           # empty: the latched /rig/calibration (a bag's rig); or a rig file / shipped rig name
    source: ground_truth   # ground_truth: Gaussians at the projected /human_pose_3d/ground_truth (3D stage alone);
                           # network (checkpoint); blazepose (MediaPipe on each image; pip install .[blazepose])
    corruption: none       # ground_truth source: none | realistic (seeded jitter, occlusion, swap, spurious peak)
    corruption_seed: 0     # draws depend on (seed, capture stamp) only: same as `mvpose eval --seed`
    min_confidence: 0.0    # blazepose source: joints below this visibility get an empty map
    checkpoint: ""         # network source: core.fusion checkpoint (.pt)
    input_width: 256       # network source: the whole image (or the person crop) is resized to this input
    input_height: 256
    crop: whole            # network source: whole | detector (BlazePose person detector) | tracked (previous pose)
    network_fusion: learned  # network source: learned (the checkpoint's layer) | none | sum | max
    box_step: 1.0          # network crops: boxes snap to this many heatmap px (0: exact)
    heatmap_width: 64      # ground_truth / blazepose sources: heatmap grid (px) covering the whole image
    heatmap_height: 64
    sigma: 2.0             # heatmap px
    epipolar: none         # none | sum | max | mean: training-free epipolar fusion on top of the source
    min_cameras: 1         # fewest cameras of a set flushed after set_timeout
    publish_preview: true  # <cam>/heatmaps/preview (rgb8)
    motion_compensation: false  # true: each view's heatmaps moved to the set's time along its own joint tracks
    torch_threads: 1       # torch CPU threads of the process (1: no OpenMP workers spin-waiting on a busy host)
    set_timeout: 0.5       # s before an unfinished set is flushed
    camera_timeout: 1.0    # s of silence before a camera is 'degraded' and not waited for
    status_period: 1.0     # s between JSON reports on /heatmaps/status

# 3D stage (RPSM_PARAMS): heatmaps of a set -> /human_pose_3d, markers, confidence.
rpsm_node:
  ros__parameters:
    cameras: ["cam_0", "cam_1", "cam_2", "cam_3"]
    rig_file: ""
    method: rpsm           # triangulation | psm | rpsm
    limb_priors: ""        # empty: shipped H36M priors (config/limb_priors_h36m.yaml)
    min_views: 2
    world_frame: world
    bins: 16               # PSM grid points per axis at t = 0
    cube_size: 2.0         # m, search cube around the triangulated root
    epsilon: 0.15          # m, limb-length tolerance
    passes: 10             # RPSM refinement passes
    refine_grid: 3
    outside_policy: zero
    unary_floor: 1.0e-6
    peak_method: gaussian
    interpolation: bilinear
    refine_interpolation: bicubic
    torch_threads: 1       # torch CPU threads while estimating
    set_timeout: 0.5
    camera_timeout: 1.0
    status_period: 1.0     # s between JSON reports on /human_pose_3d/status

# Bag playback (REPLAY_PARAMS).
replay_node:
  ros__parameters:
    bag: ""                # rosbag2 folder
    rate: 1.0              # x real time; 0 = as fast as max_in_flight allows
    loop: false
    start_offset: 0.0      # s of bag time skipped at the start
    remap: ""              # "FROM:=TO,FROM2:=TO2"
    topics: ""             # comma-separated; empty = all
    publish_clock: true
    max_in_flight: 0       # 0 = paced by rate only
    frame_topic: ""        # empty: the bag's /cam_0/image_raw, else /cam_0/image_raw/compressed
    wait_subscribers: ""   # "TOPIC=N,..." subscribers to wait for before playing (up to 30 s)
    in_flight_timeout: 2.0
    start_delay: 0.5

# Evaluation (EVAL_PARAMS): MPJPE against ground truth, report at shutdown.
eval_node:
  ros__parameters:
    output_dir: ""         # eval.json + eval.md written here at shutdown (empty: none)
    pose_topic: /human_pose_3d
    ground_truth_topic: /human_pose_3d/ground_truth
    metadata_topic: /dataset/metadata
    status_period: 1.0

# The people graph (mvpose_ros/ros/people_params.py): people_2d_node and people_node take fusion_node's and
# rpsm_node's places. `mvpose run` takes it for a file with a people_node section and no fusion_node or rpsm_node
# section (config/graph_keypoints.yaml, config/graph_real_multi.yaml); these are the defaults.
people_2d_node:
  ros__parameters:
    cameras: ["cam_0", "cam_1", "cam_2", "cam_3"]
    rig_file: ""
    source: keypoints      # keypoints: everyone's ground truth as a detector reports it | blazepose_multi
    ground_truth_topic: /humans_3d/ground_truth   # keypoints: every person, blocks of 17 joints
    noise_px: 0.0          # keypoints: Gaussian pixel noise per joint and axis
    missed_joint: 0.0      # keypoints: chance a joint is missed
    spurious: 0.0          # keypoints: mean spurious people per view and set
    seed: 0
    detect_every: 10       # blazepose_multi: frames between detector runs while everyone is tracked
    max_people: 6
    tile_every: 0          # blazepose_multi: one tile of the frame every N frames (small people; 0: never)
    tile_backoff: 1        # blazepose_multi: empty tile sweeps double the frames between tiles, up to N x tile_every
    min_detection_score: 0.5
    min_pose_score: 0.5
    min_height: 0.1        # blazepose_multi: a new person's share of the image height
    decode_reduction: 1    # blazepose_multi: JPEGs decoded at 1/N size (1, 2, 4, 8); keypoints in full-size px
    num_threads: 1         # blazepose_multi: LiteRT threads (1: one core per process; split cameras over processes)
    max_queue_delay: 0.0   # blazepose_multi: s of queueing above which the 2D nodes drop the same sets (0: never)
    max_queued_sets: 3.0   # ... and above this many times the node's own work per set
    min_cameras: 1
    set_timeout: 0.5
    camera_timeout: 1.0
    status_period: 1.0     # s between JSON reports on /people_2d/status

people_node:
  ros__parameters:
    cameras: ["cam_0", "cam_1", "cam_2", "cam_3"]
    rig_file: ""
    method: rpsm           # per person: triangulation | psm | rpsm (on Gaussian maps of that person's keypoints)
    threshold_px: 25.0     # association gate, image px (25 for 1000 px images; scale with the image size)
    min_views: 2
    min_confidence: 0.3
    heatmap_width: 64      # psm / rpsm: grid of the rendered maps
    heatmap_height: 64
    sigma: 2.0
    world_frame: world
    limb_priors: ""        # psm / rpsm, as rpsm_node
    bins: 16
    cube_size: 2.0
    epsilon: 0.15
    passes: 10
    refine_grid: 3
    outside_policy: zero
    unary_floor: 1.0e-6
    peak_method: gaussian
    interpolation: bilinear
    refine_interpolation: bicubic
    people_tracker:        # core/people/tracking.py TrackerConfig (m, s)
      gate_m: 0.5          # farthest mean joint distance from a track's prediction for a match
      gate_growth_mps: 1.0 # the gate widens this much per second unseen
      max_unseen_s: 2.0    # a confirmed id is kept this long unseen
      tentative_unseen_s: 0.25
      min_hits: 2          # measurements before a track gets its public id
      max_prediction_s: 0.5
      velocity_blend: 0.5
    people_filter:         # core/people/filtering.py FilterConfig
      method: kalman       # kalman | one_euro | none
      acceleration_noise: 2.0
      measurement_std_m: 0.02
      measurement_noise: solver  # solver: R per joint from the 3D stage's std (psm, rpsm) | fixed: measurement_std_m
      std_scale: 2.0       # solver: factor on that std (bench/results/people_filter.json, solver part)
      min_measurement_std_m: 0.005  # solver: floor of that std (m)
      initial_speed_std_mps: 1.0
      gate_sigma: 4.0
      max_gap_s: 0.25
      bone_lengths: false
      forget_s: 2.0
      min_cutoff_hz: 0.1   # one_euro (MediaPipe's world-landmark defaults: 0.1, 40, 1)
      beta_s_per_m: 40.0
      derivative_cutoff_hz: 1.0
    set_timeout: 0.5
    camera_timeout: 1.0
    status_period: 1.0     # s between JSON reports on /humans_3d/status
