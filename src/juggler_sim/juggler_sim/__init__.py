"""The simulated world of the robot juggler: ball flight, impacts, servo dynamics of the line,
planar and spatial robots, stereo cameras, and the sim node.
"""
