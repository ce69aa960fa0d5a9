# The graph on real video: BlazePose heatmaps -> RPSM, for a bag from `mvpose convert video`, e.g.
#   mvpose convert video --calibration mvpose_ros/data/rigs/pose2sim_single.yaml \
#       --videos ../shared/data/video/pose2sim_single/cam0{1,2,3,4}.mp4 --out clip_bag
#   mvpose run --config config/graph_real_video.yaml --bag clip_bag --record clip_out
#   mvpose quality clip_out --input clip_bag --json --out clip_quality
# Sections not given here take their defaults (config/graph.yaml, mvpose_ros/ros/graph_params.py);
# `mvpose run` sets the cameras from the bag. Needs MediaPipe: pip install .[blazepose]
# The in-process graph (mvpose run) is one thread: while BlazePose runs on a set (~0.25 s for 4 views,
# seconds on a loaded CPU) no message is taken, so cameras must not be judged silent that soon.
sync_node:
  ros__parameters:
    camera_timeout: 10.0   # s (default 1.0): a longer stall than that drops the set ('silent')

fusion_node:
  ros__parameters:
    source: blazepose      # MediaPipe BlazePose (full model, static image mode) on each decoded image
    min_confidence: 0.5    # joints with lower BlazePose visibility get an empty map (as bench/bench_real_clip.py)
    heatmap_width: 108     # grid covering the whole 1080x1920 portrait image: 10 image px per cell
    heatmap_height: 192
    sigma: 2.0             # heatmap px (20 image px)
    epipolar: none         # sum: epipolar fusion; use a coarser grid then (e.g. 54x96, sigma 1)
    set_timeout: 5.0       # s: BlazePose takes ~0.06 s per image on a CPU core; sets must not be flushed early
    camera_timeout: 10.0
    publish_preview: true

rpsm_node:
  ros__parameters:
    method: rpsm           # triangulation | psm | rpsm
    bins: 16
    cube_size: 2.0         # m around the triangulated root
    passes: 10
    set_timeout: 5.0
    camera_timeout: 10.0

replay_node:
  ros__parameters:
    in_flight_timeout: 10.0  # s: the first sets wait for MediaPipe to load
