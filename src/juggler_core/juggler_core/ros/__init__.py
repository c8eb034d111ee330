"""The only shared rclpy glue of the project (imports rclpy; the rest of juggler_core does not).

- :mod:`~juggler_core.ros.qos`: every QoS profile of the graph, named once;
- :mod:`~juggler_core.ros.parameters`: ROS 2 parameters declared from a ParamSpec table,
  validated on set with the same table;
- :mod:`~juggler_core.ros.node_main`: the shared ``main()`` of every node (init, spin,
  shutdown on SIGINT/SIGTERM within 2 s);
- :mod:`~juggler_core.ros.diagnostics`: diagnostic_msgs helpers;
- :mod:`~juggler_core.ros.paced_loop`: a servo loop paced by absolute deadlines, with
  jitter and deadline-miss statistics;
- :mod:`~juggler_core.ros.polled`: subscriptions a servo loop takes from itself, at its tick;
- :mod:`~juggler_core.ros.messages`: Odometry, joint-name matching, world axes, the markers;
- :mod:`~juggler_core.ros.stamps`: conversions between the monotonic clock, ROS time and
  ``builtin_interfaces/Time``.
"""
