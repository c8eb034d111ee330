# The vision node (juggler_vision.vision_node): stereo images -> /ball/state, /ball/detection.
# ROS 2 params file: vision_node --ros-args --params-file config/vision.yaml. Only what the
# graph sets differently from the defaults: every default (the rig's pose, detection, pairing,
# the Kalman filter, several balls) lives once, in the node's table (docs/conventions.md, "Where
# a default lives"); `juggler params spatial --node vision_node` prints them all with their
# units, ranges and meanings. See docs/vision.md.
vision_node:
  ros__parameters:
    priority: 19                  # SCHED_FIFO priority of the node's threads (default 0: normal scheduling), below the servo loops' 20
    processing_priority: 21       # the camera thread (take, pair, detect, filter, publish): above the servo loops
