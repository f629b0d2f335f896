"""The iRobot Open Interface, sans-I/O: packet table, command encoders, frames, stream parser."""
