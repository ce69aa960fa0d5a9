# The people graph on real video: BlazePose's own models, several people per image -> association,
# per-person RPSM, tracking, filter. For a bag from `mvpose convert video`, e.g.
#   mvpose convert video --calibration mvpose_ros/data/rigs/pose2sim_single.yaml \
#       --videos ../shared/data/video/pose2sim_single/cam0{1,2,3,4}.mp4 --out clip_bag
#   mvpose run --config config/graph_real_multi.yaml --bag clip_bag --record clip_out --json
# Sections not given here take their defaults (mvpose_ros/ros/people_params.py); `mvpose run` sets the
# cameras from the bag. Needs the blazepose extra (mediapipe's models, ai-edge-litert).
# `mvpose run` is one process (one core). As separate processes, the 2D stage scales by camera subsets: start
# one people_2d_node per group, each with its own name and `cameras`, e.g.
#   ros2 run mvpose_ros people_2d_node --ros-args -r __node:=people_2d_a -p "cameras:=[cam_0, cam_2]" ...
#   ros2 run mvpose_ros people_2d_node --ros-args -r __node:=people_2d_b -p "cameras:=[cam_1, cam_3]" ...
# (these sections' other values as -p, or a parameter file section per node name); people_node merges their
# set reports (bench/bench_people_speed.py runs it so). On live cameras that may come faster than the graph
# keeps up, add -p max_queue_delay:=0.5 (the 2D nodes drop the same sets) and -p set_timeout:=1.0 to the 2D
# nodes and people_node (5 s below suits the one-process run; README: people_speed_overload.json).
sync_node:
  ros__parameters:
    camera_timeout: 10.0   # s: the in-process graph is one thread; a set's 2D work stalls the others

people_2d_node:
  ros__parameters:
    source: blazepose_multi
    detect_every: 10       # frames between detector runs while everyone is tracked
    max_people: 6
    tile_every: 2          # one tile of the frame every 2 frames: finds small people (the clip's bystander)
    tile_backoff: 4        # each sweep that found nobody new doubles that, up to every 8 frames
    decode_reduction: 2    # JPEGs decoded at half size (960x540): half the decode, the same people found
    set_timeout: 5.0
    camera_timeout: 10.0

people_node:
  ros__parameters:
    method: rpsm
    threshold_px: 48.0     # association gate: 25 px per 1000 px, for 1080x1920 images
    min_confidence: 0.5    # BlazePose visibility below this: the joint is not used
    heatmap_width: 108     # rendered maps of each person's keypoints: 10 image px per cell
    heatmap_height: 192
    sigma: 2.0
    set_timeout: 5.0
    camera_timeout: 10.0
