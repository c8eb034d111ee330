# Planar juggler (ball on an incline, revolute bar), a ROS 2 params file read by every node (/**)
# and by `juggler sim planar --config config/planar.yaml`. Empty: every parameter has its
# default, which lives once, in the system's parameter table (juggler_core.registry;
# docs/conventions.md, "Where a default lives"). `juggler params planar` prints them all with
# their units, ranges and meanings; put a value here only to change it. See
# docs/planar_juggler.md. The vision node's filter falls with γ = g·sin(incline), computed from
# gravity and incline (never copied here).
/**:
  ros__parameters: {}
