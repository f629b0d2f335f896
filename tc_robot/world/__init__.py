"""World files: TOML (polygons or grid text) and ROS map_server maps; bundled worlds in data/."""

from tc_robot.world.load import bundled_world_names, default_world_name, load_world
from tc_robot.world.model import World

__all__ = ["World", "bundled_world_names", "default_world_name", "load_world"]
