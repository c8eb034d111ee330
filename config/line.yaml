# Line ("gedanken") juggler, a ROS 2 params file read by every node (/**) and by
# `juggler sim line --config config/line.yaml`. Empty: every parameter has its default, which
# lives once, in the system's parameter table (juggler_core.registry; docs/conventions.md,
# "Where a default lives"). `juggler params line` prints them all with their units, ranges and
# meanings; put a value here only to change it. See docs/line_juggler.md.
/**:
  ros__parameters: {}
