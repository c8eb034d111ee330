# Planar juggler (ball on an incline, revolute bar): defaults of `juggler sim planar`, the ROS nodes
# and the analyses. Units SI: m, s, rad, kg·m², N·m. See docs/planar_juggler.md.
# With these values both mirror laws juggle stably: fixed point (apex_x, apex_height) with
# Jacobian eigenvalues |λ| = 0.50 (modified) / 0.44 (original) horizontally and 0.36 vertically.
# The vision node's filter falls with γ = g·sin(incline) (the incline's plane is the world's x-z
# plane, docs/interfaces.md): the node computes it from gravity and incline below.
/**:
  ros__parameters:
    gravity: 9.81               # g [m/s²]
    incline: 0.5                # plane's inclination [rad]: the ball feels γ = g·sin(0.5) = 4.70 m/s²
    bar_length: 0.8             # pivot to tip [m]
    restitution: 0.7            # α, ball-bar [-]
    min_apex_height: 0.05       # lost below [m]
    initial_position: [0.45, 0.6]   # ball's start (x, z) [m]
    initial_velocity: [0.0, 0.0]    # [m/s]
    joint_limit: 1.2            # |θ_r| limit [rad]
    servo_rate: 1000.0          # [Hz]
    servo_inertia: 0.05         # bar about its pivot [kg·m²]
    servo_torque_limit: 30.0    # [N·m]
    servo_velocity_limit: 30.0  # [rad/s]
    servo_bandwidth: 150.0      # PD natural frequency [rad/s]
    servo_damping: 1.0          # [-]
    position_noise: 0.0         # std of the ball position the controller sees (servo mode) [m]
    velocity_noise: 0.0         # ... and of its velocity [m/s]
    noise_correlation_time: 0.05  # that error's correlation time (Gauss-Markov) [s]
    apex_height: 0.5            # target apex above the pivot, up the incline [m]
    apex_x: 0.4                 # target horizontal apex (and impact) position [m]
    # kappa0 absent: (1 - restitution)/(1 + restitution), fixed point at the target
    kappa1: 0.08                # energy gain [s²/m²]; stable for 0 < kappa1 < 0.25
    kappa10: 0.1                # horizontal P gain [rad/m]
    kappa11: 0.22               # horizontal D gain [rad·s/m]
