"""Campaigns: what to run.

``campaign`` -- the campaign config (``CAMPAIGN_SETTINGS``, ``load_config``), the registry
of campaign kinds (``ANALYSES``) and their plans (trial specs), the executor settings a
config carries, and the logged campaign trial (``run_campaign_trial``: record + MCAP);
``sampling`` -- the uncertainty model (marginals, LHS with Iman-Conover, per-actuator
factors); ``seeds`` -- the project's seeds, one home.
"""
