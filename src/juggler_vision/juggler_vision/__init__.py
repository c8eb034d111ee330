"""Stereo ball detection, triangulation and a Kalman filter (filterpy) on the ball's state, and the
vision node.
"""
