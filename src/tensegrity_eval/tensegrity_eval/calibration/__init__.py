"""Calibration of the robot's uncertainty from its repeated trials (docs/calibration.md):
the hierarchical model and its prior (:mod:`.model`), a bank of twin trials over a
proposal (:mod:`.bank`), and the posterior and the calibrated robustness of every gait
by reweighting the bank (:mod:`.inference`)."""
