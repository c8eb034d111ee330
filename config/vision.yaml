# The vision node (juggler_vision.vision_node): stereo images -> /ball/state, /ball/detection.
# ROS 2 params file: vision_node --ros-args --params-file config/vision.yaml. Units in the comments;
# every parameter is declared with its range (ros2 param describe /vision_node NAME). See docs/vision.md.
vision_node:
  ros__parameters:
    # --- where the rig is: pose of the reference (left optical) frame in the world, as tf would
    # give it. These match config/cameras.yaml (left centre = rig_center - baseline/2 along x).
    rig_position: [0.15, -2.4, 0.9]                                          # [m]
    rig_orientation: [-0.7564082538787267, 0.0, 0.0, 0.6540998039016185]    # quaternion x, y, z, w
    pair_tolerance: 0.002         # [s] left and right stamps closer than this are one stereo pair
    prediction_horizon: 0.0       # [s] /ball/state is for exposure + this (0: the exposure)
    diagnostics_period: 1.0       # [s]
    priority: 19                  # SCHED_FIFO priority of the node's threads (0: normal scheduling), below the servo loops' 20
    processing_priority: 21       # the camera thread (take, pair, detect, filter, publish): above the servo loops
    # --- detection (grey levels, pixels)
    threshold: 40.0               # brightness above the local background that makes a blob
    min_blob_area: 3              # [px]
    max_blob_area: 40000          # [px]
    max_candidates: 4             # brightest blobs kept per image
    window_sigmas: 5.0            # attention window half-size in predicted pixel std
    window_min_half_size: 12      # [px]
    window_max_half_size: 80      # [px]
    # --- pairing
    ball_radius: 0.02             # [m]
    max_reprojection_error: 2.0   # [px] off the epipolar geometry beyond this
    size_tolerance: 0.2           # relative blob-size mismatch allowed while acquiring
    min_visible_fraction: 0.85    # less of the ball's image area visible: occluded, not used
    # --- Kalman filter
    acceleration_noise: 1.0e-8    # [m^2/s^3] q; the simulator is exactly ballistic, a real ball (drag) needs ~0.1
    pixel_sigma: 0.15             # [px] centroid noise (the simulator's centroid_jitter)
    gate_probability: 0.9999      # chi-square gate, 3 dof (d^2 < 21.1)
    initial_velocity_sigma: 4.0   # [m/s]
    impact_velocity_sigma: 3.0    # [m/s]
    max_velocity_change: 8.0      # [m/s] of a bounce; larger jumps are outliers
    confirm_updates: 3
    max_rejections: 4
    min_impact_interval: 0.1      # [s]
    lost_timeout: 0.3             # [s]
    # --- several balls (the two-juggle; docs/vision.md "Two balls", docs/interfaces.md "Two balls")
    balls: 1                      # balls tracked (read-only); 1: ball/state as ever, >= 2: ball_<i>/state per ball
    contact_margin: 3.0           # [px] predicted images closer than the sum of their radii plus this: neither ball updated
    claim_radius: 0.1             # [m] horizontal radius around a track's prediction: nothing outside given to it, no birth inside
    ball_set_positions: [0.45, -0.12, 0.8, 0.45, 0.12, 0.8]   # [m] x, y, z per ball: a new track takes the identity whose set point is nearest
