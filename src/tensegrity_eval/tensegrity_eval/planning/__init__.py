"""Navigation: ``planner`` -- the transition model and robustness-weighted plans
(registry ``OBJECTIVES``); ``navigation`` -- closed-loop execution and its study."""
