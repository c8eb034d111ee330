# The ROS 2 node graph (docs/interfaces.md): the nodes' own parameters, a ROS 2 params file.
#   juggler launch [line|planar|spatial] passes, in this order (later files win):
#   config/graph.yaml, config/<system>.yaml (/**: the system's physics, arm and gains, read by
#   every node), config/cameras.yaml (sim_node: the stereo rig), config/vision.yaml
#   (vision_node), then each --params FILE; then -p system:=... -p law:=... on the command line.
#   With a full ROS 2 install: ros2 run juggler_sim sim_node --ros-args --params-file
#   config/graph.yaml --params-file config/line.yaml  (or ros2 launch juggler_bringup juggler.launch.py)
# Every value is a declared parameter with a range (ros2 param describe /sim_node NAME) and can
# be set at run time (ros2 param set); servo_rate, servo_priority and seed are read-only.
/**:
  ros__parameters:
    system: line                  # line | planar | spatial (fixed at start)
    servo_priority: 20            # SCHED_FIFO priority of the servo loops (0: normal scheduling)
    law: original                 # mirror_law_node: original | modified (planar, spatial); settable at run time
sim_node:
  ros__parameters:
    reference_timeout: 0.05       # [s] older /joint_references: the arm holds its position
    ground_truth_rate: 200.0      # [Hz] /ball/ground_truth (evaluation only)
    marker_rate: 30.0             # [Hz] /markers for RViz and Foxglove
    cameras_enabled: true         # render and publish camera/{left,right}/{image_raw,camera_info}
    relaunch_delay: 1.0           # [s] after a lost ball, a new one appears at the initial state
    release_delay: 3.0            # [s] a new ball is held there until references have flowed this long
    diagnostics_rate: 1.0         # [Hz]
    seed: 0                       # world and camera noise
mirror_law_node:
  ros__parameters:
    estimate_timeout: 0.25        # [s] older /ball/state: the arm goes to its safe pose
    joint_state_timeout: 0.2      # [s] older /joint_states (arm gone): safe pose; 0 disables
    safe_speed: 1.0               # [m/s or rad/s] largest joint speed on the way to the safe pose
    diagnostics_rate: 1.0         # [Hz]
ros2_control_bridge:
  ros__parameters:
    controller: forward_position_controller   # publishes /<controller>/commands
    joints: robot                 # the controller's joints in its order, comma-separated (spatial: yaw,shoulder,roll)
recorder:                         # juggler launch --record (recorder_node)
  ros__parameters:
    priority: 17                  # SCHED_FIFO of its taking thread, its other threads 16 (0: normal):
                                  # below every thread of the control path (servo 20/19, vision 19, image threads 21),
                                  # above the rest of the machine, so DDS histories never overflow
# vision_node: see config/vision.yaml
