"""The digital twin with a viewer: ``ros2 launch tensegrity_sim view.launch.py``.

Starts the sim node (in the root namespace unless ``namespace:=``) and, when ``rviz2``
is installed, RViz with ``config/tensegrity.rviz`` (fixed frame ``odom``, the robot's
markers and node positions). Without rviz2 it says where the Foxglove layout
(``config/tensegrity.foxglove.json``) is: open it in Foxglove with a ``foxglove_bridge``
or a trial log. Needs ``launch`` / ``launch_ros`` (a full ROS 2 Jazzy install).
"""
import os

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, LogInfo
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    share = get_package_share_directory("tensegrity_sim")
    params = os.path.join(share, "config", "sim.yaml")
    rviz_config = os.path.join(share, "config", "tensegrity.rviz")
    layout = os.path.join(share, "config", "tensegrity.foxglove.json")
    actions = [
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of the sim node (RViz's config reads "
                                          "the root-namespace topics)"),
        Node(package="tensegrity_sim", executable="sim_node", name="sim_node",
             namespace=LaunchConfiguration("namespace"), parameters=[params], output="screen"),
    ]
    if _installed("rviz2"):
        actions.append(Node(package="rviz2", executable="rviz2", name="rviz2",
                            arguments=["-d", rviz_config], output="screen"))
    else:
        actions.append(LogInfo(msg=f"rviz2 is not installed; in Foxglove open the layout "
                                   f"{layout} (fixed frame odom)"))
    return LaunchDescription(actions)


def _installed(package: str) -> bool:
    try:
        get_package_share_directory(package)
    except PackageNotFoundError:
        return False
    return True
