"""A learned CPG run in real time against the robot: angle sources and the deploy loop."""
