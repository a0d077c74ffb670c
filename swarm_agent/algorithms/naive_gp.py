"""``naive-gp``: BS-P on a GP refit from scratch at every decision, the decision-time
baseline of ``swarm-bench decision``.

A module of its own because it imports scikit-learn, about a second of start-up that
every other agent would pay for nothing.
"""

from __future__ import annotations

from typing import ClassVar

from swarm_agent.algorithms.bayes_swarm import BayesSwarmP
from swarm_agent.gp import Belief
from swarm_agent.gp.naive import RefitEveryDecisionBelief


class NaiveGpBsP(BayesSwarmP):
    """BS-P on the naive belief (``RefitEveryDecisionBelief``): the decision-time baseline.
    Same acquisition, same data; only the GP is refit from scratch at every decision."""

    name: ClassVar[str] = "naive-gp"

    def _make_belief(self) -> Belief:
        return RefitEveryDecisionBelief(self.context.rng, self.coverage.points)
