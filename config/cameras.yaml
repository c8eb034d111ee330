# The simulated stereo rig (juggler_sim.cameras): a parallel pinhole pair, mono8 images of the lit
# ball on a dark background. ROS 2 params file: the sim node triggers the exposures (it sends the
# scene at each instant on sim/exposure/{paddle,ball}); the camera node renders and publishes
# camera/{left,right}/{image_raw,camera_info}. Also `juggler sim closed_loop --config config/cameras.yaml`.
# Only what the graph sets differently from the defaults: every default (the rig's pose, its
# image size and noise) lives once, in the camera node's table (docs/conventions.md, "Where a
# default lives"); `juggler params spatial --node camera_node` prints them all. See docs/vision.md.
# If you move the rig (rig_center, rig_look_at, baseline), set rig_position / rig_orientation of
# vision_node to the pose of the left optical frame (what tf would give on a full ROS install)
# in config/vision.yaml: test_vision_config checks that the two agree.
camera_node:
  ros__parameters:
    priority: 19                       # SCHED_FIFO priority of the node's threads (default 0: normal scheduling)
    render_priority: 21                # the render thread: above the servo loops' 20 (docs/interfaces.md, Timing)
