"""The Ant's walking controller and the controller's own playouts for the dataset: the hexapod's
(``hexapod/walk.py``), which act through the simulator's ``policy_actions`` and ``step`` only and
size the actions by ``config.action_size`` (the Ant's 24)."""

from mjx_affordance.robots.hexapod import walk as hexapod_walk

walk_to_targets = hexapod_walk.walk_to_targets
walk_playouts = hexapod_walk.walk_playouts  # actions [B, L, 24]
