"""The juggler command line: in-process simulations and analyses, the launcher, the launch file,
and the rosbag2-compatible MCAP recorder and player.
"""
