"""A campaign on its own sim workers and the eval node:
``ros2 launch tensegrity_eval campaign.launch.py analysis:=sensitivity workers:=2``.

Every eval_node parameter is a launch argument of the same name (``ros2 launch ...
--show-args`` lists them); their defaults are the node's own, so the campaign is named
after the analysis (or the ``campaign`` field of ``config:=FILE``) and writes to
``out/<campaign name>`` unless ``out:=DIR`` is given. ``namespaces:="['/w0']"`` runs it on
robots already running (then no sim worker is started). The eval node starts its own
sim workers (``workers`` of them, in namespaces unique to the run, in the campaign's
stepping mode) and stops them; the launch shuts down when the eval node exits.

Needs ``launch`` / ``launch_ros`` (a full ROS 2 Jazzy install). pip users run
``tensegrity-eval campaign robustness``, which does the same without launch.
"""
from typing import List

from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, OpaqueFunction,
                            RegisterEventHandler)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from tensegrity_eval.campaigns.analyses import ANALYSES
from tensegrity_eval.nodes.eval_node import parse_launch_argument

#: The type each eval_node parameter is given as (a launch argument is text).
TYPES = {"analysis": str, "config": str, "out": str, "workers": int, "samples": int,
         "gaits": List[int], "namespaces": List[str]}


def generate_launch_description():
    declared = [DeclareLaunchArgument("analysis", default_value="robustness",
                                      description=" | ".join(ANALYSES),
                                      choices=list(ANALYSES)),
                DeclareLaunchArgument("config", default_value="",
                                      description="campaign YAML file ('' = the defaults)"),
                DeclareLaunchArgument("out", default_value="",
                                      description="output directory ('' = out/<campaign "
                                                  "name>); an interrupted campaign resumes there"),
                DeclareLaunchArgument("workers", default_value="0",
                                      description="parallel sim nodes the eval node starts "
                                                  "(0 = one per core)"),
                DeclareLaunchArgument("samples", default_value="0",
                                      description="robustness samples (0 = the config's)"),
                DeclareLaunchArgument("gaits", default_value="[0]",
                                      description="gait ids, e.g. 1,4,10 or '[1, 4, 10]' "
                                                  "([0] = the config's)"),
                DeclareLaunchArgument("namespaces", default_value="['']",
                                      description="namespaces of running sim/hw nodes to use, "
                                                  "e.g. /w0,/w1 ([''] = start workers sim "
                                                  "nodes)")]
    return LaunchDescription([*declared, OpaqueFunction(function=_eval_node)])


def _eval_node(context):
    """The eval node with every argument converted to its parameter's type here
    (``gaits:=1,10`` and ``gaits:="[1, 10]"`` alike; a bad value stops the launch with
    the argument's name and the forms it takes, not a conversion traceback)."""
    params = {name: parse_launch_argument(name, LaunchConfiguration(name).perform(context),
                                          vtype)
              for name, vtype in TYPES.items()}
    eval_node = Node(package="tensegrity_eval", executable="eval_node", name="eval_node",
                     output="screen", parameters=[params])
    return [
        eval_node,
        # the campaign is the launch: when it ends (done, failed or interrupted), so does it
        RegisterEventHandler(OnProcessExit(target_action=eval_node,
                                           on_exit=[EmitEvent(event=Shutdown(
                                               reason="eval_node exited"))])),
    ]
