"""Digital twin of the six-strut tensegrity robot.

* :mod:`.config` -- the twin's parameters (the five uncertain ones and the rest);
* :mod:`.physics` -- the PyBullet model (functional core, no ROS);
* :mod:`.statics` -- an independent static-equilibrium solver used to test it;
* :mod:`.divergence` -- what the twin calls diverged, and the cables' stability limit
  for a step (``step_stability``, from a configuration alone);
* :mod:`.sim_node` -- the thin ROS 2 shell (``ros2 run tensegrity_sim sim_node``).
"""
from __future__ import annotations
