# The spatial juggler (a three-joint arm with a flat paddle), a ROS 2 params file read by every
# node (/**) and by `juggler sim spatial --config config/spatial.yaml`. Empty: every parameter
# has its default, which lives once, in the system's parameter table (juggler_core.registry;
# docs/conventions.md, "Where a default lives"). `juggler params spatial` prints them all with
# their units, ranges and meanings; put a value here only to change it. kappa0 (default
# (1-α)/(1+α)) and initial_position (default: the target apex) are derived when not given.
# See docs/spatial_juggler.md.
/**:
  ros__parameters: {}
