# The graph on live cameras: camera nodes (OpenCV: V4L2 devices, RTSP/HTTP streams or video files at their
# rate) -> sync -> BlazePose heatmaps -> RPSM. Run it in one process with
#   mvpose live --config config/graph_live.yaml --rig RIG --cameras /dev/video0 /dev/video2 ...
# (the i-th source is cam_<i> and stands for the i-th rig camera, or name them with --rig-cameras), or as
# separate nodes: camera_node --ros-args --params-file config/graph_live.yaml -p source:=/dev/video0 \
#   -p camera:=cam_0 -p rig_file:=RIG, and the graph nodes with -p rig_file:=RIG.
# Sections not given here take their defaults (config/graph.yaml, mvpose_ros/ros/graph_params.py,
# mvpose_ros/ros/camera_source.py). Needs MediaPipe: pip install .[blazepose]
camera_node:
  ros__parameters:
    jpeg_quality: 90          # published /<cam>/image_raw/compressed
    real_rate: true           # video files are played at their own frame rate (capture stamps at that rate)
    # at_end: reopen          # (default) a stream that drops is reopened; mvpose live stops video files at
                              # their end unless at_end is set here
    reconnect_min: 0.1        # s, first reconnection delay, doubling per failed attempt ...
    reconnect_max: 5.0        # s ... up to this
    stall_timeout: 2.0        # s without a frame: logged as a stall; a stream is reopened at twice this
    resolution_policy: scale  # another size, same aspect ratio: camera_info scaled; another aspect ratio: refused

sync_node:
  ros__parameters:
    # USB and network cameras are not hardware-synchronized: each captures on its own clock. The slop
    # follows the measured frame period: half a period groups views up to just under half a period apart
    # (33 ms apart at 30 fps) and never a view of the next frame; 10 ms is the floor.
    slop: 0.010
    slop_periods: 0.5
    queue_size: 4             # live: keep the newest frames; older ones are dropped while the 2D stage is busy
    min_cameras: 0            # 0 = every camera; e.g. 3 keeps sets flowing when one of 4 cameras drops out
    camera_timeout: 10.0      # s: the in-process graph is one thread; BlazePose on a set takes a while
    input_qos: sensor_data

fusion_node:
  ros__parameters:
    rig_file: ""              # mvpose live sets it to --rig; with separate nodes pass -p rig_file:=RIG (or
                              # publish the rig on /rig/calibration)
    source: blazepose         # the pretrained detector (MediaPipe BlazePose, static image mode) on each view
    min_confidence: 0.5       # joints with lower BlazePose visibility get an empty map
    heatmap_width: 72         # grid covering the whole image, in its aspect ratio: here 1080 x 1920 portrait
    heatmap_height: 128       # (15 px cells; e.g. 160 x 120 for a 640 x 480 webcam)
    sigma: 2.0
    epipolar: none
    motion_compensation: false  # true: each view's heatmaps moved to the set's time along its joint tracks
                              # (measured on rendered heatmaps only: bench/results/loose_sync.json)
    set_timeout: 5.0
    camera_timeout: 10.0
    publish_preview: true

rpsm_node:
  ros__parameters:
    rig_file: ""              # as fusion_node
    method: rpsm
    bins: 16
    cube_size: 2.0
    passes: 10
    set_timeout: 5.0
    camera_timeout: 10.0
