# Parameters of the mvpose ROS graph, in ROS 2 parameter-file form:
#   python -m mvpose_ros.ros.nodes.sync_node --ros-args --params-file config/graph.yaml
# Each node reads its own section; descriptions and ranges: `ros2 param describe <node> <name>`
# or mvpose_ros/ros/sync.py (SYNC_PARAMS).
sync_node:
  ros__parameters:
    # camera namespaces: inputs /<cam>/image_raw + /<cam>/camera_info, outputs /<cam>/sync/...
    cameras: ["cam_0", "cam_1", "cam_2", "cam_3"]
    slop: 0.010            # s, largest spread of capture stamps in one set (a third of a 30 Hz period)
    queue_size: 10         # messages kept per input while waiting for partners
    min_cameras: 0         # 0 = every camera; e.g. 3 keeps sets flowing when one of 4 goes silent
    camera_timeout: 1.0    # s without messages before a camera is reported 'degraded'
    jump_back: 1.0         # s a stamp may go back before the queues reset (looping bag)
    status_period: 1.0     # s between JSON reports on /sync/status
    input_qos: sensor_data # or 'reliable'
