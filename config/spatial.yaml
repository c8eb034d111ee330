# The spatial juggler: a three-joint arm (yaw, shoulder, roll) with a flat paddle.
# ROS 2 params file (every node reads /**); also `juggler sim spatial --config config/spatial.yaml`.
# Units in the comments; kappa0 (default (1-α)/(1+α)) and initial_position (default: the
# target apex) are left out so that they are derived.
/**:
  ros__parameters:
    # --- physics
    gravity: 9.81  # [m/s^2] gravitational acceleration γ (magnitude)
    restitution: 0.8  # normal coefficient of restitution α of ball-paddle impacts (the tangential velocity is kept)
    # --- arm geometry (docs/spatial_juggler.md): shoulder S = (0, 0, shoulder_height), paddle along the arm
    shoulder_height: 0.3  # [m] height of the shoulder S (where the yaw, shoulder and roll axes meet) above the base
    paddle_inner_radius: 0.15  # [m] distance along the arm from S to the paddle's near edge
    paddle_outer_radius: 0.85  # [m] distance along the arm from S to the paddle's far edge
    paddle_width: 0.2  # [m] the paddle's full width across the arm
    joint_lower_limit: [-6.28318530718, -1.2, -0.8]  # [rad] lower position limits (yaw, shoulder, roll)
    joint_upper_limit: [6.28318530718, 1.2, 0.8]  # [rad] upper position limits (yaw, shoulder, roll)
    # --- servo and arm dynamics
    servo_rate: 1000.0  # [Hz] servo (and controller) rate
    servo_bandwidth: 100.0  # [rad/s] servo closed-loop natural frequency ω
    servo_damping: 1.0  # servo damping ratio ζ
    joint_inertia: [0.08, 0.06, 0.004]  # [kg·m^2] inertia of the (yaw, shoulder, roll) joints about their axes
    joint_torque_limit: [20.0, 30.0, 4.0]  # [N·m] torque limits of the (yaw, shoulder, roll) actuators
    joint_velocity_limit: [15.0, 15.0, 15.0]  # [rad/s] velocity limits of the (yaw, shoulder, roll) joints
    arm_mass: 1.0  # [kg] mass of the arm and paddle (gravity load on the shoulder)
    arm_center_of_mass: 0.3  # [m] distance of the arm's centre of mass from the shoulder along the arm
    # --- loss thresholds
    min_apex_height: 0.4  # [m] the juggle is lost when an apex is lower (world z)
    workspace_radius: 2.0  # [m] the ball leaves the workspace beyond this horizontal distance from the base
    workspace_height: 5.0  # [m] the ball leaves the workspace above this
    # --- mirror law: target apex and gains
    apex_height: 0.8  # [m] target apex height above the base (world z)
    apex_radius: 0.5  # [m] target apex's horizontal distance from the base axis
    apex_azimuth: 0.0  # [rad] target apex's azimuth about the base axis (from world x towards y)
    kappa1: 0.04  # [s^2/m^2] κ1: energy feedback gain of k(w) (> 0 stabilises; the vertical eigenvalue is 1 - 2 (1+α) κ1 γ (apex_height - shoulder_height))
    radial_gain: 0.17  # [rad/m] κ_r: proportional gain of the radial term l1
    radial_rate_gain: 0.12  # [rad·s/m] κ_ṙ: derivative gain of the radial term l1
    lateral_gain: 0.15  # [rad/m] κ_l: proportional gain of the lateral (roll) term l2
    lateral_rate_gain: 0.11  # [rad·s/m] κ_l̇: derivative gain of the lateral (roll) term l2
    # --- start and what the controller sees
    initial_velocity: [0.0, 0.0, 0.0]  # [m/s] the ball's start velocity (x, y, z)
    observation_rate: 0.0  # [Hz] rate of the ball states the controller sees (0: the true state at every servo tick)
    position_noise: 0.0  # [m] std of each component of the ball position the controller sees
    velocity_noise: 0.0  # [m/s] std of each component of the ball velocity the controller sees
    # --- basin of attraction
    basin_span: 0.3  # [m] basin of attraction: balls dropped from rest at the apex height, up to this far off the target radially and laterally
    basin_impacts: 60  # basin: impacts juggled from each start
    basin_tolerance: 0.001  # [m] basin: a start converged when its last apex is this close to the target apex
