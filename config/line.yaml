# Line ("gedanken") juggler defaults, a ROS 2 params file.
# Load in-process with: juggler sim line --config config/line.yaml
# Units: SI (m, s, kg, N); kappa1 in s^2/m^2. See docs/line_juggler.md.
/**:
  ros__parameters:
    gravity: 9.81               # m/s^2, > 0
    restitution: 0.7            # [0, 1]
    apex_height: 1.0            # m, target apex, > 0
    kappa1: 0.02                # s^2/m^2, stable for 0 < kappa1 < 1/((1+restitution) gravity apex_height) = 0.05996
    # kappa0 (optional): default (1 - restitution)/(1 + restitution), the target apex is then a fixed point
    initial_height: 0.5         # m, the ball starts at rest there
    servo_rate: 1000.0          # Hz
    robot_mass: 1.0             # kg
    force_limit: 100.0          # N, must exceed robot_mass * gravity
    servo_bandwidth: 100.0      # rad/s
    servo_damping: 1.0          # damping ratio
    min_apex_height: 0.05       # m, the juggle is lost below
    workspace_height: 5.0       # m, the ball leaves the workspace above
    robot_lower_limit: -1.5     # m
    robot_upper_limit: 1.5      # m
