# One core (juggler launch adds this file after vision.yaml when its CPU affinity is a single
# core, e.g. under `taskset -c 0`; on a full ROS 2 install pass it last with --params-file).
# On two cores the image threads run above the servo loops (cameras.yaml, vision.yaml: 21 over
# 20): an image is processed at once on the other core while the loops keep theirs. On one core
# that order makes every frame's render and detection (1-2 ms at SCHED_FIFO 21) preempt both
# 1 kHz loops: 94-96 % of their periods delivered, p99 jitter 0.85 ms. With the image threads
# below the loops they get 99.2-99.6 %, p99 jitter 0.3-0.45 ms, and the exposure -> reference
# latency rises (p99 12 -> 14-17 ms): docs/interfaces.md, "Timing".
camera_node:
  ros__parameters:
    render_priority: 19                # the render thread: below the servo loops' 20
vision_node:
  ros__parameters:
    processing_priority: 19            # the camera thread: below the servo loops' 20
