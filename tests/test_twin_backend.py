"""The in-process twin backend: a look's robot state is the physics' state now."""
from __future__ import annotations

import numpy as np
import pytest
from tensegrity_sim.config import SimConfig
from tensegrity_sim.twin import make_twin

from tensegrity_eval.trial.backend import TwinBackend

pytestmark = pytest.mark.parametrize("physics", ["pybullet", "mujoco"])


def _logging_backend(ph) -> TwinBackend:
    backend = TwinBackend(ph)
    backend.begin_log(lambda *message, **state: None)
    backend.reset()
    backend.wait(0.2)
    return backend


def test_a_logged_looks_robot_state_equals_a_fresh_observation(physics):
    with make_twin(SimConfig(physics=physics)) as ph:
        backend = _logging_backend(ph)
        assert backend.robot_state() == ph.observe().robot_state(with_nodes=backend.with_nodes)


def test_a_state_changed_after_the_look_is_observed_again(physics):
    with make_twin(SimConfig(physics=physics)) as ph:
        backend = _logging_backend(ph)
        before = backend.robot_state()
        ph.perturb(np.tile([0.3, 0.0, 0.0], 12))
        after = backend.robot_state()
        assert after == ph.observe().robot_state(with_nodes=backend.with_nodes)
        assert before.settled and not after.settled  # the kick is seen
