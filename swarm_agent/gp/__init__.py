"""Gaussian-process beliefs over the sound field, fast enough to plan with at every arrival.

``FieldBelief`` is what planners use: it takes samples as they arrive, keeps memory and
time bounded however many there are, and answers the posterior mean and standard deviation.
``exact`` is the textbook GP with the same hyperparameters, kept for tests and as the
yardstick the fast one is checked against.
"""

from swarm_agent.gp.belief import Belief, FieldBelief
from swarm_agent.gp.kernel import HyperBounds, Hyperparameters

__all__ = ["Belief", "FieldBelief", "HyperBounds", "Hyperparameters"]
