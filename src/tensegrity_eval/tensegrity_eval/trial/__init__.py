"""One trial: how a gait runs on a robot.

``gait`` -- gaits and the gait library; ``backend`` -- what the executor needs from a
robot (the protocol, the in-process twin backend, the fault classes); ``ros_backend`` --
a sim or hardware node over ROS 2 topics; ``executor`` -- the gait executor and its
settings (``ExecutorSettings``); ``run`` -- ``run_trial``, the one configure / reset /
execute sequence every study calls; ``smoke`` -- a short run of the embedded twin.
"""
