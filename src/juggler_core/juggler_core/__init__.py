"""Pure core shared by every juggler package: ballistics (flight and collision maps), kinematics,
typed configuration and parameter schemas, and the shared ROS glue (QoS profiles, parameter
declaration).
"""
