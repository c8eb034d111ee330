# One core: `taskset -c 0 juggler launch spatial --params config/one_core.yaml` (on a full ROS 2
# install pass it last with --params-file). On two cores the image threads run above the servo
# loops (cameras.yaml, vision.yaml: 21 over 20): an image is processed at once on the other core
# while the loops keep theirs. On one core that order makes every frame's render and detection
# (1-2 ms at SCHED_FIFO 21) preempt both 1 kHz loops: 94-97 % of their periods delivered, p99
# jitter 0.85 ms. With this file the image threads run below the loops: 96.4-100 % of the
# periods in nine runs, p99 jitter 0.09-0.6 ms, but the exposure -> reference latency rises (p99
# 8-133 ms). It is not the default: it is not measured with two balls (the two-ball graph lost
# balls on one core in suite runs with it and without it): docs/interfaces.md, "Timing".
camera_node:
  ros__parameters:
    render_priority: 19                # the render thread: below the servo loops' 20
vision_node:
  ros__parameters:
    processing_priority: 19            # the camera thread: below the servo loops' 20
