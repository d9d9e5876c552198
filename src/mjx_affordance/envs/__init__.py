"""MJX environments: the reacher arm among obstacles and the hexapod walker."""
