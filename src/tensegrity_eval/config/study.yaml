# The robustness study (tensegrity-eval study / make study). Every field is optional;
# these are the defaults. Units SI. See tensegrity_eval.study and docs/study/.
gaits: all            # the 18-gait study set (ids 1-18), or a list of ids
samples: 50           # the campaign's state library (through the ROS graph)
seed: 20261212        # the campaign's seed (the gait search used 20261213, its check 20261214)
workers: 2
physics: pybullet     # the campaign's engine(s): pybullet, mujoco, both (the first runs the in-process parts)
actuation: shared     # the actuation design(s) the campaign runs under (a list: each; the first is the primary), docs/parameters.md
actuation_correlation: 0.0  # per_actuator: correlation of the six actuators' errors
executor: graph       # where the campaigns run: graph (the ROS graph), local or dask (in-process: the same trials)
f1_directions: []     # folders of F1-per-direction studies (python -m tests.f1_directions; paths from the working directory): findings.md states F1 per rolling direction beside the study set's (make study: docs/study/f1_directions, docs/study/f1_scales)
magnitude:            # robustness vs uncertainty magnitude: base gaits, std = f x design
  std_factors: [0.1, 0.2, 0.3, 0.4, 0.5]
  samples: 50          # = the campaign's: at 0.4 the sweep repeats it in-process (a cross-check)
sobol:                # SALib Sobol' indices (Saltelli design, no second order)
  gaits: auto         # auto = the 4-actuator base gait of each type, or a list of ids
  n: 256              # largest N (a power of 2); trials = N x 7 per gait
  n_start: 64         # N doubles from here until every 95 % CI is <= max_ci_width wide
  max_ci_width: 0.1
  seed: 20261215
ci_halfwidth: 0.10    # "how many samples": the count for a +-10 pp Wilson CI
