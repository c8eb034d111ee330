"""Mirror-law controllers (Buehler, Rizzi, Koditschek) for the line, planar and spatial jugglers,
their closed-form return maps and stability analysis, the servo-rate control node and a
ros2_control bridge.
"""
