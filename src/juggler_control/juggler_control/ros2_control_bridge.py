"""Bridge to ros2_control: joint references → a forward_position_controller's commands.

    /joint_references (sensor_msgs/JointState)  →  /<controller>/commands (Float64MultiArray)

The forward_command_controller family takes ``std_msgs/Float64MultiArray`` on
``/<controller>/commands``, one position per joint in the order of the controller's ``joints``
parameter. This node takes the newest reference at every tick of its own paced loop
(``servo_rate``), reorders it by joint name into ``joints`` and publishes it once (a reference
already forwarded is not sent again). With no reference younger than ``reference_timeout`` it
sends nothing, and the controller holds its last command: the arm stays where it is.

``/joint_states`` needs no bridge: ros2_control's joint_state_broadcaster publishes it and the
mirror-law node subscribes to it. When the hardware's states arrive elsewhere (a namespaced
controller manager), ``joint_states_from`` names that topic and the bridge relays it onto
``joint_states``. Topics are relative: remap them with ``--ros-args -r``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec
from juggler_core.ros import diagnostics, qos, stamps
from juggler_core.ros.messages import name_order
from juggler_core.ros.node_main import request_stop, run_node
from juggler_core.ros.paced_loop import PacedLoop
from juggler_core.ros.parameters import NodeParameters
from juggler_core.ros.polled import PolledSubscription
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

NODE_NAME = "ros2_control_bridge"

PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("controller", "str", "forward_position_controller",
              "name of the forward_position_controller: commands go to <controller>/commands "
              "(read-only)"),
    ParamSpec("joints", "str", "robot", "the controller's joints, in its order, comma-separated "
              "(line: robot; spatial: yaw,shoulder,roll) (read-only)"),
    ParamSpec("servo_rate", "float", 1000.0, "rate of the bridge's loop (read-only)", "Hz",
              minimum=10.0, maximum=10000.0),
    ParamSpec("reference_timeout", "float", 0.05, "older references are not forwarded (the "
              "controller holds its last command)", "s", minimum=0.0, maximum=10.0,
              exclusive_minimum=True),
    ParamSpec("joint_states_from", "str", "", "relay this topic's JointState onto joint_states "
              "(empty: no relay) (read-only)"),
    ParamSpec("diagnostics_rate", "float", 1.0, "rate of /diagnostics", "Hz", minimum=0.0,
              maximum=100.0, exclusive_minimum=True),
)


def joint_list(text: str) -> list[str]:
    names = [name.strip() for name in str(text).split(",") if name.strip()]
    if not names:
        raise ParameterError("joints", "needs at least one joint name")
    if len(set(names)) != len(names):
        raise ParameterError("joints", "a joint is named twice")
    return names


class Ros2ControlBridge(Node):
    """Declares parameters, converts references to commands in a paced loop."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self._params = NodeParameters(
            self, PARAMS, lambda values: joint_list(values["joints"]),
            read_only=("controller", "joints", "servo_rate", "joint_states_from"))
        values = self._params.values
        self._joints = self._params.built
        self._timeout_ns = int(values["reference_timeout"] * 1e9)
        self._params.on_change(self._apply)
        self._stamps = stamps.StampClock(self.get_clock())
        self._references = PolledSubscription(self, JointState, "joint_references",
                                              qos.SERVO_LATEST)
        self._commands = self.create_publisher(
            Float64MultiArray, f"{values['controller']}/commands", qos.SERVO_PUBLISH)
        self._relay_in = (PolledSubscription(self, JointState, values["joint_states_from"],
                                             qos.SERVO_LATEST)
                          if values["joint_states_from"] else None)
        self._relay_out = (self.create_publisher(JointState, "joint_states", qos.SERVO_PUBLISH)
                           if self._relay_in is not None else None)
        self._diagnostics = self.create_publisher(diagnostics.DiagnosticArray, "/diagnostics",
                                                  qos.DIAGNOSTICS)
        self._message = Float64MultiArray()
        self._orders: dict[tuple[str, ...], np.ndarray | None] = {}
        self._last_stamp = -1
        self._forwarded = 0
        self._ignored = 0
        self._loop = PacedLoop(float(values["servo_rate"]), self._tick, name="bridge-loop",
                               on_failure=self._loop_failed)
        self._timer = self.create_timer(1.0 / values["diagnostics_rate"],
                                        self._publish_diagnostics)
        self.failure = ""
        self.get_logger().info(f"joint_references -> {self._commands.topic_name} "
                               f"({', '.join(self._joints)})")

    def _apply(self, values: dict[str, Any], _joints: Any) -> None:
        self._timeout_ns = int(values["reference_timeout"] * 1e9)
        self.destroy_timer(self._timer)
        self._timer = self.create_timer(1.0 / values["diagnostics_rate"],
                                        self._publish_diagnostics)

    def _tick(self, deadline_ns: int) -> None:
        now = self._stamps.ros_ns(deadline_ns)
        taken = self._references.take_latest()
        if taken is not None:
            msg = taken[0]
            stamp = stamps.from_msg(msg.header.stamp)
            names = tuple(msg.name)
            if names not in self._orders:
                self._orders[names] = name_order(names, self._joints)
            order = self._orders[names]
            fresh = now - stamp <= self._timeout_ns and stamp != self._last_stamp
            if order is None or len(msg.position) != len(names):
                self._ignored += 1
            elif fresh:
                self._message.data = np.asarray(msg.position)[order].tolist()
                self._commands.publish(self._message)
                self._last_stamp = stamp
                self._forwarded += 1
        if self._relay_in is not None:
            state = self._relay_in.take_latest()
            if state is not None:
                self._relay_out.publish(state[0])

    def _loop_failed(self, error: BaseException) -> None:
        self.failure = f"bridge loop: {error!r}"
        request_stop()

    def start(self) -> None:
        self._loop.start()

    def close(self) -> None:
        self._loop.stop()
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        name = self.get_name()
        statuses = [
            diagnostics.loop_status(name, self._loop.stats()),
            diagnostics.status(f"{name}: commands", diagnostics.OK,
                               f"to {self._commands.topic_name}",
                               {"forwarded": self._forwarded, "ignored": self._ignored,
                                "joints": ",".join(self._joints)}),
        ]
        self._diagnostics.publish(diagnostics.diagnostic_array(
            stamps.to_msg(self.get_clock().now().nanoseconds), statuses))


def main(args: list[str] | None = None) -> int:
    return run_node(Ros2ControlBridge, args)


if __name__ == "__main__":
    raise SystemExit(main())
