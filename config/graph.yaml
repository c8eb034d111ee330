# The ROS 2 node graph (docs/interfaces.md), a ROS 2 params file: only what the graph sets
# differently from its nodes' defaults. Every default lives once, in the node's parameter table
# (docs/conventions.md, "Where a default lives"); `juggler params SYSTEM` prints every node's
# parameters with their values, units, ranges and meanings, as a params file to edit.
#   juggler launch [line|planar|spatial] passes, in this order (later files win):
#   config/graph.yaml, config/<system>.yaml (/**: the system's physics, arm and gains, read by
#   every node), config/cameras.yaml (sim_node, camera_node: the stereo rig), config/vision.yaml
#   (vision_node), then each --params FILE; then -p system:=... -p law:=... and each --set.
#   With a full ROS 2 install: ros2 run juggler_sim sim_node --ros-args --params-file
#   config/graph.yaml --params-file config/line.yaml  (or ros2 launch juggler_bringup juggler.launch.py)
# Every value is a declared parameter with a range (ros2 param describe /sim_node NAME) and can
# be set at run time (ros2 param set); servo_rate, servo_priority and seed are read-only.
# test_config_files.py: every name here is declared by the node it addresses, every value is
# valid, and none repeats its default.
/**:
  ros__parameters:
    servo_priority: 20            # SCHED_FIFO priority of the servo loops (default 0: normal scheduling)
recorder:                         # juggler launch --record (recorder_node)
  ros__parameters:
    priority: 17                  # SCHED_FIFO of its taking thread, its other threads 16 (default 0):
                                  # below every thread of the control path (servo 20/19, vision 19, image threads 21),
                                  # above the rest of the machine, so DDS histories never overflow
