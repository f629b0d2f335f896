"""tc-robot: tethered coverage for the iRobot Create."""

__version__ = "0.1.0"
