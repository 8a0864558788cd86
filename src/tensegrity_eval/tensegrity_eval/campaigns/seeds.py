"""The seeds of the project's runs: one home, so every run and its docs agree.

Each analysis draws its own samples (different seeds), so a gait searched on one set of
samples is rated on another.
"""
from __future__ import annotations

CAMPAIGN = 20261212  #: campaigns (robustness / sensitivity) and the study's campaign
SEARCH = 20261213  #: the gait search's samples
SEARCH_EVAL = 20261214  #: the independent evaluation of the searched gaits
SOBOL = 20261215  #: the study's Sobol' design
TRANSITION_MODEL = 20261216  #: the planner's transition model (plan-model)
NAVIGATION = 20261217  #: the navigation study's samples
