"""Two sim workers and the eval node: ``ros2 launch tensegrity_eval campaign.launch.py``.

Needs ``launch`` / ``launch_ros`` (a full ROS 2 Jazzy install). pip users run
``tensegrity-eval campaign robustness``, which starts its own sim workers.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

SIM = {"real_time_factor": 0.0, "publish_rate": 10.0, "marker_rate": 2.0}


def generate_launch_description():
    share = get_package_share_directory("tensegrity_eval")
    workers = ["/tensegrity_w0", "/tensegrity_w1"]
    nodes = [Node(package="tensegrity_sim", executable="sim_node", name="sim_node", namespace=ns,
                  parameters=[SIM]) for ns in workers]
    nodes.append(Node(package="tensegrity_eval", executable="eval_node", output="screen",
                      parameters=[{"analysis": LaunchConfiguration("analysis"),
                                   "config": os.path.join(share, "config", "campaign.yaml"),
                                   "out": LaunchConfiguration("out"),
                                   "namespaces": workers}]))
    return LaunchDescription([DeclareLaunchArgument("analysis", default_value="robustness"),
                              DeclareLaunchArgument("out", default_value="out/robustness"),
                              *nodes])
