"""From trials to findings.

``report`` -- tables and figures rebuilt from the MCAP logs alone; ``findings`` -- the
paper's findings F1-F3 with paired statistics; ``crossengine`` -- the same campaign on
two physics engines, trial by trial; ``stats`` -- intervals and tests; ``study`` -- the
whole robustness study; ``convergence`` -- the time-step convergence of outcomes.
"""
