"""Where the project's data directories are found.

The firmware profiles and calibrations live at the top of the checkout (users edit them there);
an installed copy can be pointed at with TC_ROBOT_HOME.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent


def project_home() -> Path:
    env = os.environ.get("TC_ROBOT_HOME")
    if env:
        return Path(env)
    return PACKAGE_DIR.parent


def profiles_dir() -> Path:
    return project_home() / "firmware_profiles"


def calibration_dir() -> Path:
    return project_home() / "calibration"


def default_log_dir() -> Path:
    return project_home() / "logs"
