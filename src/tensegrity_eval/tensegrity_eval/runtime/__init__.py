"""Where trials run.

``pool`` -- the one worker pool (local processes, Dask, this process) and the one twin
per process; ``runner`` -- the one campaign driver (resume, retries, lost workers,
progress, summary) and the thread-per-backend executor; ``executors`` -- the campaign
executors (registry ``EXECUTORS``) and ``run_executor``, their one entry point; ``graph`` --
sim workers and robot backends through the ROS graph (the only module here that imports
rclpy); ``lifetime``, ``liveness``, ``scheduler_probe`` -- workers that die with their
driver, node liveness, a Dask scheduler check.
"""
