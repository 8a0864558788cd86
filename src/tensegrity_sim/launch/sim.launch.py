"""Launch the digital twin: ``ros2 launch tensegrity_sim sim.launch.py [namespace:=w0]``.

Needs the ROS 2 ``launch`` / ``launch_ros`` packages (a full ROS 2 Jazzy install); pip
users start the node directly with ``sim_node --ros-args --params-file config/sim.yaml``.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    params = os.path.join(get_package_share_directory("tensegrity_sim"), "config", "sim.yaml")
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value=""),
        Node(package="tensegrity_sim", executable="sim_node", name="sim_node",
             namespace=LaunchConfiguration("namespace"), parameters=[params], output="screen"),
    ])
