"""Robustness evaluation of the rolling gaits of the six-strut tensegrity robot."""
from __future__ import annotations

import functools
import subprocess
from pathlib import Path


__version__ = "0.1.0"


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """Version string recorded with every trial: package version plus git commit if known
    (``-dirty`` when the result-producing packages differ from it). Computed once."""
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=5, cwd=Path(__file__).resolve().parent)
        sha = rev.stdout.strip() if rev.returncode == 0 else ""
        if sha:
            # the packages that produce results (not docs, tests or the hardware side)
            st = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                                 ":/src/tensegrity_sim", ":/src/tensegrity_eval",
                                 ":/src/tensegrity_msgs_py"],
                                capture_output=True, text=True, timeout=5,
                                cwd=Path(__file__).resolve().parent)
            if st.returncode == 0 and st.stdout.strip():
                sha += "-dirty"  # a result from uncommitted code says so
    except (OSError, subprocess.SubprocessError):
        sha = ""
    return f"{__version__}+{sha}" if sha else __version__
