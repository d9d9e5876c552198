"""The Ant's learner: the hexapod's (``hexapod/learner.py``: Gaussian NLL over recurrent
multi-step unrolls, the proposer's spread steps), with the Ant's networks.

The hexapod's learner touches the body only through its networks (``make_model`` sizes them by
``AntConfig.state_size`` and ``action_size``: ``networks.make_networks``) and the sensors' xy
scale (0.1, the Ant's too: constants.py), so every step is reused as it is.
"""

import jax

from mjx_affordance.robots.hexapod import learner as hexapod_learner

AntModel = hexapod_learner.HexapodModel  # (nets, grid [G, 2], side, symmetric, sensor_velocity)

make_model = hexapod_learner.make_model  # the networks [S] -> [24] and the control grid
init_params = hexapod_learner.init_params
displacement = hexapod_learner.displacement
predict_rollout = hexapod_learner.predict_rollout
predictor_loss = hexapod_learner.predictor_loss
held_out_size = hexapod_learner.held_out_size
make_predictor_epoch = hexapod_learner.make_predictor_epoch
make_test_metrics = hexapod_learner.make_test_metrics
make_optimizers = hexapod_learner.make_optimizers
proposer_loss = hexapod_learner.proposer_loss
make_proposer_steps = hexapod_learner.make_proposer_steps


def example_key() -> jax.Array:
    """A fixed key for examples and compiles."""
    return jax.random.key(0)
