# The simulated stereo rig (juggler_sim.cameras): a parallel pinhole pair, mono8 images of the lit
# ball on a dark background. ROS 2 params file: the sim node triggers the exposures (it sends the
# scene at each instant on sim/exposure/{paddle,ball}); the camera node renders and publishes
# camera/{left,right}/{image_raw,camera_info}. Also `juggler sim closed_loop --config config/cameras.yaml`
# (which merges both sections). World frame: z up, metres, the arm's base at the origin. See docs/vision.md.
# If you move the rig, update rig_position / rig_orientation in config/vision.yaml (the pose of
# the left optical frame, what tf would give on a full ROS install): test_vision_config checks it.
sim_node:
  ros__parameters:
    frame_rate: 60.0                   # [Hz] exposures at t_k = exposure_offset + k / frame_rate
    exposure_offset: 0.0               # [s] time of the first exposure
camera_node:
  ros__parameters:
    priority: 19                       # SCHED_FIFO priority of the node's threads (0: normal scheduling)
    render_priority: 21                # the render thread: above the servo loops' 20 (docs/interfaces.md, Timing)
    readout_time: 0.0                  # [s] images leave no earlier than exposure + this (0: ideal sensor)
    seed: 0                            # pixel noise, centroid jitter, drops
    image_width: 640                   # [px]
    image_height: 480                  # [px]
    focal_length: 600.0                # [px] fx = fy, principal point at the image centre
    rig_center: [0.45, -2.4, 0.9]      # [m] midpoint of the two optical centres
    rig_look_at: [0.45, 0.0, 0.55]     # [m] both optical axes are parallel to rig_look_at - rig_center
    baseline: 0.6                      # [m] left and right centres, along the cameras' x axis
    ball_radius: 0.02                  # [m] a ping-pong ball
    ball_intensity: 230.0              # grey level of the lit ball
    background_intensity: 20.0         # grey level of the background (and of the dark paddle)
    pixel_noise: 4.0                   # [grey levels] std of the Gaussian pixel noise
    centroid_jitter: 0.15              # [px] std of a random shift of the drawn ball (unmodelled shading, blur)
    clutter_enabled: false             # a second bright ball fixed in the scene
    clutter_position: [0.9, 0.3, 0.8]  # [m]
    clutter_radius: 0.03               # [m]
    drop_probability: 0.0              # probability that an image is lost
