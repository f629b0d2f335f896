"""Coverage planners: TC (online, the paper's algorithm), offline (paper section III) and greedy."""

from tc_robot.core.planner.base import Action, Planner, make_planner

__all__ = ["Action", "Planner", "make_planner"]
