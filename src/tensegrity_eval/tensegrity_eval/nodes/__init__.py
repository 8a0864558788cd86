"""The ROS 2 nodes, thin over the library: ``eval_node`` (a campaign, with progress,
result and cancel), ``navigator_node``; ``progress`` -- the campaign's feedback messages."""
