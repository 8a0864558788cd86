"""The offline core (campaign planning, trial logs, report) needs no ROS at all."""
from __future__ import annotations

import json
import subprocess
import sys

ROS_PACKAGES = ("rclpy", "std_msgs", "sensor_msgs", "diagnostic_msgs", "geometry_msgs",
                "visualization_msgs")


def test_campaign_trial_logs_and_report_import_no_ros_package():
    code = ("import json, sys\n"
            "import tensegrity_eval.mcaplog, tensegrity_eval.campaign, tensegrity_eval.report\n"
            "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, check=True)
    loaded = set(json.loads(r.stdout))
    assert "tensegrity_eval" in loaded
    assert loaded.isdisjoint(ROS_PACKAGES), sorted(loaded & set(ROS_PACKAGES))
