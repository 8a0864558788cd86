"""The benchmark's profile puts each sample of a trial in the part of the trial it is in
(tests/trial_profile.py): the rules a profile's shares rest on."""
from __future__ import annotations

import json

from tests.trial_profile import part_of, read_speedscope

EXECUTOR = ("look_until", "tensegrity_eval/trial/executor.py")
WAIT = ("wait", "tensegrity_eval/trial/backend.py")
TRIAL = [("trial_task", "tensegrity_eval/runtime/executors.py"),
         ("run_campaign_trial", "tensegrity_eval/campaigns/campaign.py"),
         ("run", "tensegrity_eval/trial/executor.py"), EXECUTOR]


def test_a_sample_in_the_physics_step_is_stepping():
    stack = TRIAL + [WAIT, ("run", "tensegrity_sim/engine.py"),
                     ("step", "tensegrity_sim/mujoco_physics.py", 0)]
    assert part_of(stack) == "stepping"


def test_the_state_read_inside_a_step_is_a_state_read_not_stepping():
    stack = TRIAL + [WAIT, ("step", "tensegrity_sim/physics.py"),
                     ("_read_state", "tensegrity_sim/physics.py")]
    assert part_of(stack) == "state reads"


def test_the_divergence_and_settle_checks_inside_a_step_are_their_own_parts():
    step = TRIAL + [WAIT, ("step", "tensegrity_sim/physics.py")]
    assert part_of(step + [("_check_diverged", "tensegrity_sim/engine.py"),
                           ("kinetic_energy", "tensegrity_sim/engine.py")]) == "divergence check"
    assert part_of(step + [("_update_quiet", "tensegrity_sim/engine.py"),
                           ("touching_nodes", "tensegrity_sim/physics.py")]) == "settle checks"


def test_a_step_inside_a_placement_is_the_placement():
    """Resets and placement are an outer part: their steps are not the trial's stepping."""
    stack = TRIAL[:2] + [("run_trial", "tensegrity_eval/trial/run.py"),
                         ("reset", "tensegrity_eval/trial/backend.py"),
                         ("place", "tensegrity_sim/engine.py"),
                         ("step", "tensegrity_sim/mujoco_physics.py")]
    assert part_of(stack) == "resets and placement"


def test_the_state_a_look_logs_is_logging_even_where_it_observes_the_robot():
    stack = TRIAL + [WAIT, ("_emit", "tensegrity_eval/trial/backend.py"),
                     ("messages", "tensegrity_sim/broadcast.py"),
                     ("observe", "tensegrity_sim/engine.py")]
    assert part_of(stack) == "logging"


def test_the_executors_own_reads_are_its_looks():
    stack = TRIAL + [("robot_state", "tensegrity_eval/trial/backend.py"),
                     ("observe", "tensegrity_sim/engine.py")]
    assert part_of(stack) == "executor looks"


def test_imports_before_any_trial_are_start_up():
    assert part_of([("<module>", "tensegrity_eval/runtime/pool.py"),
                    ("<module>", "numpy/__init__.py")]) == "start-up (imports)"


def test_a_speedscope_file_is_read_per_thread_with_its_idle_samples(tmp_path):
    frames = [{"name": "trial_task", "file": "x/tensegrity_eval/runtime/executors.py", "line": 1},
              {"name": "step", "file": "x/tensegrity_sim/physics.py", "line": 2},
              {"name": "wait", "file": "/usr/lib/python3.11/threading.py", "line": 3}]
    doc = {"shared": {"frames": frames}, "profiles": [
        {"name": 'Process 1 Thread 1 "MainThread"', "type": "sampled",
         "samples": [[0, 1], [0, 1], [0, 1], [2]], "weights": [0.005] * 4},
        {"name": 'Process 1 Thread 2 "Thread-1"', "type": "sampled",
         "samples": [[2]], "weights": [0.005]}]}
    path = tmp_path / "p.speedscope.json"
    path.write_text(json.dumps(doc))
    main, other = read_speedscope(path)
    assert (main.parts["stepping"], main.idle, main.total) == (3, 1, 4)
    assert main.shares() == {"stepping": 0.75, "idle": 0.25}
    assert (other.idle, other.total) == (1, 1)


def test_qualified_method_names_of_newer_py_spy_match_the_rules(tmp_path):
    frames = [{"name": "trial_task", "file": "x/tensegrity_eval/runtime/executors.py", "line": 1},
              {"name": "MujocoTwin.step", "file": "x/tensegrity_sim/mujoco_physics.py",
               "line": 2},
              {"name": "Condition.wait", "file": "/usr/lib/python3.11/threading.py", "line": 3}]
    doc = {"shared": {"frames": frames}, "profiles": [
        {"name": 'Process 1 Thread 1 "MainThread"', "type": "sampled",
         "samples": [[0, 1], [0, 2]], "weights": [0.005] * 2}]}
    path = tmp_path / "p.speedscope.json"
    path.write_text(json.dumps(doc))
    (main,) = read_speedscope(path)
    assert main.shares() == {"stepping": 0.5, "idle": 0.5}


def test_a_node_spinning_from_its_script_is_not_start_up():
    stack = [("<module>", "tensegrity_sim/sim_node.py"), ("main", "tensegrity_sim/sim_node.py"),
             ("_on_step", "tensegrity_sim/sim_node.py")]
    assert part_of(stack) == "stepping"


def test_a_module_imported_from_a_function_is_start_up():
    stack = [("<module>", "cli/__main__.py"), ("trial_task", "runtime/executors.py"),
             ("_find_and_load", "<frozen importlib._bootstrap>"), ("<module>", "scipy/stats.py")]
    assert part_of(stack) == "start-up (imports)"


def test_the_floor_is_the_harness_the_goal_leaves_with_the_engines_steps():
    from collections import Counter

    from tests.trial_profile import ProcessProfile, floor_text, split

    pybullet = ProcessProfile("p", Counter({"stepping": 6000, "state reads": 2000,
                                            "logging": 2000, "resets and placement": 1000,
                                            "start-up (imports)": 500}))
    mujoco = ProcessProfile("m", Counter({"stepping": 2800, "logging": 2000,
                                          "resets and placement": 1000}))
    assert split(pybullet) == (8000, 3000) and split(mujoco) == (2800, 3000)
    text = floor_text(pybullet, mujoco)
    # (2800 + 3000) / (8000 + 3000) = 0.53; the steps 0.35; (0.4 x 8000 - 2800) / 0.6 = 667
    assert "mujoco / pybullet = 0.53 (the steps alone: 0.35)" in text
    assert "at most 667 samples (0.22 x MuJoCo's)" in text
