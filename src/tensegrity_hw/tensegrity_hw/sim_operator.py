"""``ros2 run tensegrity_hw sim_operator``: a program playing the operator of an emulated
robot, so a hardware campaign of repeats runs through hw_node and the serial protocol
with no person (docs/hardware.md).

On each of hw_node's prompts (``operator_prompt``, in this node's namespace):

* "Place the robot on FACE ..." -- it puts the emulator's twin on FACE through the
  emulator's placement channel (``stm32_emulator --twin --operator-socket PATH``,
  :mod:`.placement`; a hidden robot draws that trial there), waits until it rests, then
  answers ``ok`` on ``operator_response``; if the emulator refuses, ``cancel``;
* "Which face is on the ground?" -- it looks (asks the channel) and answers the face;
* any other prompt is logged and left to hw_node's ``operator_timeout``.

Nothing of the hidden robot passes through it: it sees faces, as an operator does.
Run it in the robot's namespace: ``--ros-args -r __ns:=/robot -p emulator_socket:=PATH``.
The campaign then runs with ``tensegrity-eval campaign ... --backend hw --operator
topic`` (the terminal does not answer too).
"""
from __future__ import annotations

import sys
import threading

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String

from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.node_params import (accept_integers_for_floats, declare_parameters, usage,
                                           wants_help, warn_unknown_overrides)
from tensegrity_msgs_py.ros import create_publisher, create_subscription
from tensegrity_msgs_py.settings import Setting
from tensegrity_msgs_py.stop import init_rclpy, shutdown_rclpy

from .placement import PlacementClient, PlacementError

PARAMETERS = (
    Setting("emulator_socket", "", "the emulator's placement channel (stm32_emulator "
            "--operator-socket PATH)", read_only=True),
    Setting("placement_timeout", 120.0, "how long a placement may take in the emulator "
            "(reset and settle of its twin)", "s", 1.0, 3600.0, read_only=True),
)
#: How often the loop looks for a stop request [s].
STOP_POLL = 0.1


class SimOperatorError(RuntimeError):
    """The node cannot start (no emulator channel named, a parameter out of range)."""


class SimOperator(Node):
    """Answers hw_node's prompts by acting on the emulator (see the module)."""

    def __init__(self) -> None:
        super().__init__("sim_operator")
        accept_integers_for_floats(self, ("placement_timeout",))
        declare_parameters(self, PARAMETERS,
                           lambda why: SimOperatorError(f"sim_operator: invalid parameter: {why}"))
        warn_unknown_overrides(self, (p.name for p in PARAMETERS))
        path = str(self.get_parameter("emulator_socket").value)
        if not path:
            raise SimOperatorError("sim_operator: set -p emulator_socket:=PATH (the emulator's "
                                   "--operator-socket)")
        self.channel = PlacementClient(path, float(self.get_parameter("placement_timeout").value))
        self.answers = 0
        self._pub = create_publisher(self, I.OPERATOR_RESPONSE_TOPIC)
        self._lock = threading.Lock()
        create_subscription(self, I.OPERATOR_PROMPT_TOPIC, self._on_prompt)

    def answer_for(self, prompt: str) -> str | None:
        """What the operator answers to ``prompt`` (None: no answer), having acted."""
        face = I.placement_prompt_face(prompt)
        try:
            if face is not None:
                self.channel.place(face)
                return "ok"
            if prompt == I.FACE_PROMPT:
                return self.channel.face()
        except PlacementError as e:
            self.get_logger().error(f"the emulator did not do it: {e}")
            return "cancel" if face is not None else None
        self.get_logger().warning(f"a prompt this operator does not know, left unanswered: "
                                  f"{prompt!r}")
        return None

    def _on_prompt(self, msg: String) -> None:
        with self._lock:  # one act at a time, in the order asked
            reply = self.answer_for(msg.data)
            if reply is not None:
                self._pub.publish(String(data=reply))
                self.answers += 1
                self.get_logger().info(f"{msg.data!r} -> {reply!r}")

    def destroy_node(self) -> None:
        self.channel.close()
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    argv = argv if argv is not None else sys.argv
    if wants_help(argv):
        print(usage("sim_operator", __doc__.split("\n\n", 1)[0], PARAMETERS))
        return 0
    stop = init_rclpy(argv)
    try:
        node = SimOperator()
    except SimOperatorError as e:
        print(e, file=sys.stderr)
        shutdown_rclpy(stop)
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not stop.requested:
            executor.spin_once(timeout_sec=STOP_POLL)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        shutdown_rclpy(stop)
    return 0


if __name__ == "__main__":
    sys.exit(main())
