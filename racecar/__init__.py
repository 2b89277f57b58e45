"""racecar: wall following with a safety gate for a 1/10-scale car, without ROS."""

__version__ = "0.1.0"
