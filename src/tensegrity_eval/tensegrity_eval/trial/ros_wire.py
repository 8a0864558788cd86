"""What a robot backend over ROS 2 reads off the wire without a node: the topics a trial
log records and their message classes and QoS, the stamps of a state or marker message
read from its CDR bytes, and parameter values as rcl_interfaces messages.
"""
from __future__ import annotations

import struct
from typing import Any, Callable

from rcl_interfaces.msg import ParameterType, ParameterValue

from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.ros import interface, message_class, topic_qos

from tensegrity_eval.trial.backend import BackendError


#: Topics a trial log records from the robot's namespace (logged under their fully
#: qualified names, ``/<namespace>/actuator_state``). Our own commands are recorded
#: as they come back over DDS, as `ros2 bag record` would (rclpy's serialize_message
#: leaves uninitialised trailing bytes; DDS samples do not).
LOGGED_TOPICS = I.LOGGED_TOPICS
#: (topic as logged, ROS type name, message class, QoS), from the interface table.
STATE_STREAMS = tuple((t, interface(t).type, message_class(interface(t).type), topic_qos(t))
                      for t in LOGGED_TOPICS)
DIAGNOSTICS_TYPE = interface(I.DIAGNOSTICS_TOPIC).type

LogFn = Callable[[str, str, I.QosSpec, bytes, int], None]
#: Subscriber history of the logger: deep, like rosbag2's recorder, so a slow Python
#: callback thread never makes DDS drop a sample (the writer's QoS is what is logged).
RECORDER_DEPTH = 1000


def recorder_qos(qos: I.QosSpec):
    return I.QosSpec(qos.reliability, qos.durability, RECORDER_DEPTH).to_rclpy()


def header_stamp_ns(data: bytes) -> int:
    """The std_msgs/Header stamp that opens JointState and DiagnosticArray, read from the
    CDR bytes (4-byte encapsulation header, then int32 sec and uint32 nanosec)."""
    fmt = "<iI" if data[1] & 1 else ">iI"
    sec, nsec = struct.unpack_from(fmt, data, 4)
    return sec * 1_000_000_000 + nsec


def markers_stamp_ns(data: bytes) -> int | None:
    """The header stamp of the first marker of a MarkerArray (after the 4-byte sequence
    length), None for an empty array (the sim node stamps every marker with its state's
    time)."""
    little = data[1] & 1
    if len(data) < 16 or struct.unpack_from("<I" if little else ">I", data, 4)[0] == 0:
        return None
    sec, nsec = struct.unpack_from("<iI" if little else ">iI", data, 8)
    return sec * 1_000_000_000 + nsec


def param_value(v: Any) -> ParameterValue:
    if isinstance(v, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=v)
    if isinstance(v, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=v)
    if isinstance(v, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)
    if isinstance(v, str):
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v)
    raise BackendError(f"unsupported parameter value {v!r}")


#: The node name the graph reports for an endpoint whose node is not discovered yet.
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"
