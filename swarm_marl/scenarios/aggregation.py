"""Aggregation with local interactions (thesis Sec. 3.3; docs/theory.md §3.3, §11.3).

Description
-----------
``n_agents`` kinematic robots (ẋ_i = u_i) start scattered in a box and must gather into a
cohesive swarm at the equilibrium spacing δ of the interaction law, seeing only the robots
within the visibility radius r. The analytic baselines (``local_aggregation``, ``gazi_passino``,
``saturated_aggregation``) solve it with the thesis' laws; learners get the same observations.

Action space
------------
``Box(-1, 1, (dim,), float32)`` per agent: a velocity command scaled by ``max_speed`` and then
saturated by ``saturation`` (``norm``: ||v|| <= k; ``box``: per axis; ``smooth``: Eq. 4.1.1).
With ``dynamics="unicycle"`` (``dim=2``): ``(a_v, a_ω)``, saturated by the same model as a
2-vector, then scaled to the forward speed v (``max_speed``) and the turn rate ω
(``max_turn_rate``); the robot moves along its heading only (:mod:`swarm_marl.core.dynamics`).

Observation space
-----------------
A flat ``Box`` (float32, finite bounds) with this layout (K = ``max_neighbors``, d = ``dim``;
``env.observation_layout`` gives the slices), or the dict form with ``obs_mode="dict"``:

======================  ==========  =================  =================================================
field                   shape       bounds             meaning
======================  ==========  =================  =================================================
``velocity``            (d,)        [-k, k]            own velocity applied in the last step
``neighbor_count``      (1,)        [0, n-1]           number of robots within r
``neighbor_rel_pos``    (K, d)      [-r, r]            x_j - x_i of the K nearest visible robots
``neighbor_rel_vel``    (K, d)      [-2k, 2k]          v_j - v_i for the same slots
``neighbor_mask``       (K,)        [0, 1]             1 for a filled slot, 0 for an empty one
======================  ==========  =================  =================================================

Slots are sorted by distance (ties by robot index); nothing beyond r is visible. With
``dynamics="unicycle"`` a field ``heading`` (2,) in [-1, 1], ``(cos θ, sin θ)``, follows
``velocity``; with ``body_frame=True`` the velocity and the neighbour vectors are expressed in
the robot's own frame (x-axis along its heading) and ``heading`` is ``(1, 0)``.

Rewards
-------
Per robot, ``Σ_term reward_weights[term] · term`` with (defaults in brackets):

* ``cohesion`` [1.0]: ``-mean_j [J(ρ_ij) - J(δ)] / [J(r) - J(δ)]`` over visible neighbours
  (J = pair potential of the interaction law, minimum at δ; clipped at 2 per pair).
* ``collision`` [1.0]: minus the number of visible neighbours closer than ``collision_distance``.
* ``connectivity`` [1.0]: -1 when the robot sees nobody, minus ``(C - 1)/(n - 1)`` for a proximity
  graph with C connected components (shared by the team).
* ``effort`` [0.05]: ``-||v||² / k²``.

Safety cost and success
-----------------------
Kept out of the reward (docs/theory.md §7.7). The **cost** of a robot in a step is
``proximity``: 1 while another robot is closer than ``collision_distance`` (their bodies touch),
else 0; per robot in ``env.costs`` and ``env.cost_terms``. An episode **succeeds**
(``env.success``) when, over each of its last ``success_window`` steps (default: the last
tenth), the swarm paid no cost, its proximity graph was connected and it sat inside the radius
the theory gives n robots (``Interaction.swarm_radius_bound``; exponential: ``radius_max <=
(n-1)β/(na)``, Thm 3.2.2; inverse_square: ``radius_rms <= sqrt((n-1)b/(2na))``, Thm 3.2.3, which
holds with equality at equilibrium), up to a factor ``1 + radius_tolerance``.

Each term's value per agent is in ``env.reward_terms`` (and, with ``agent_infos=True``, in
``infos[agent]["reward_terms"]``); swarm metrics
(``radius_max``, ``radius_rms``, ``min_distance``, ``collisions``, ``components``,
``saturation_fraction``, ``alive``; ``lambda2`` with ``compute_lambda2=True``, else on request
through ``env.lambda2()``) are in ``env.metrics`` (or ``infos[agent]["metrics"]``; ``min_distance`` is -1
when fewer than two robots are alive; nothing is ever NaN or inf).

Starting state
--------------
Positions uniform in ``[-s, s]^d`` with ``s = init_spread`` (default: scaled with n to a mean
degree of about ``2 ln n + 4``), resampled until the proximity graph is connected; zero
velocities. ``reset(options={"initial_positions": array(n, d)})`` fixes the start. With the
unicycle, headings are uniform in [-π, π) (``options["initial_headings"]``: ``(n,)`` radians).

Episode end
-----------
No termination; truncation after ``max_cycles`` steps (default 500).

Arguments
---------
All :class:`~swarm_marl.scenarios.base.ScenarioParams` fields (``n_agents=10``, ``dim=2``,
``visibility_radius=3``, ``max_speed=1``, ``dt=0.05``, ``max_cycles=500``, ``max_neighbors``,
``saturation="norm"``, ``interaction="inverse_square"`` (a = b = 0.5: δ = 1, β = 0.5; v0:
exponential a=0.5, b=2, c=1: δ≈1.177, β≈0.858), ``reward_weights``, ``collision_distance=None``
(min(δ, r/3)/4 = 0.25), ``success_window`` (the last tenth), ``radius_tolerance=0.1``, ``init_spread``,
``connected_start=True``, ``separated_start=True`` (v0: False), ``max_init_tries=100``,
``compute_lambda2`` (default off: λ2 on request), ``faults``,
``backend``, ``dynamics="single_integrator"`` (or ``"unicycle"``), ``max_turn_rate=π``,
``reverse=True``, ``body_frame=False``), plus the adapter's ``render_mode``, ``obs_mode`` and
``out_of_bounds``.

Version history
---------------
* v1: defaults that agree with the laws (docs/theory.md §7.7): ``interaction="inverse_square"``
  (a = b = 0.5, δ = 1; unbounded repulsion, the family the theory keeps collision-free; the
  exponential law's robots can merge) and ``collision_distance=None`` (min(δ, r/3)/4 = 0.25, the robots'
  contact distance); the safety cost, the success criterion, ``success_window`` and
  ``radius_tolerance``. ``aggregation_v0`` keeps the v0 defaults (exponential a = 0.5, b = 2,
  c = 1; ``collision_distance=0.25``) and its trajectories exactly.
* v0: initial release.
* v0 (additive): ``dynamics="unicycle"`` (ẋ = v (cos θ, sin θ), θ̇ = ω; actions (v, ω); the
  ``heading`` field; ``max_turn_rate``, ``reverse``, ``body_frame``; theory §11.8). The default
  ``dynamics="single_integrator"`` keeps the layout and the trajectories bit for bit, so the
  version stays 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_marl.core._validate import check_real
from swarm_marl.core.metrics import cohesion_metrics
from swarm_marl.scenarios.base import Scenario, ScenarioParams, SwarmState
from swarm_marl.scenarios.registry import register

__all__ = ["AggregationParams", "AggregationParamsV0", "Aggregation", "AggregationV0",
           "radius_within_bound"]


def radius_within_bound(scenario: Scenario, state: SwarmState, tolerance: float) -> np.ndarray:
    """``(B,)``: each swarm's radius inside ``(1 + tolerance)`` times the theorem radius of its
    alive robots (``Interaction.swarm_radius_bound``)."""
    p = scenario.params
    alive = state.alive
    metric, bound = p.interaction.swarm_radius_bound(alive.sum(axis=-1))
    radius = cohesion_metrics(state.pos, None if alive.all() else alive)[metric]
    return radius <= (1.0 + tolerance) * bound


@dataclass(frozen=True)
class AggregationParams(ScenarioParams):
    """Parameters of ``aggregation`` (v1): the common :class:`ScenarioParams` with the v1
    defaults ``interaction="inverse_square"``, ``collision_distance=None`` (min(δ, r/3)/4) and
    ``separated_start=True``, plus

    Args:
        radius_tolerance: the success criterion's margin over the theorem radius (>= 0).
    """

    interaction: Any = "inverse_square"
    collision_distance: float | None = None
    separated_start: bool = True
    radius_tolerance: float = 0.1

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "radius_tolerance",
                           check_real("radius_tolerance", self.radius_tolerance, low=0.0))


@dataclass(frozen=True)
class AggregationParamsV0(AggregationParams):
    """The v0 defaults: exponential interaction (a = 0.5, b = 2, c = 1), collision at 0.25."""

    interaction: Any = None
    collision_distance: float | None = 0.25
    separated_start: bool = False


@register
class Aggregation(Scenario):
    """Aggregation with local interactions (see the module docstring)."""

    name = "aggregation"
    version = 1
    Params = AggregationParams
    REFERENCE_LAW = "local_aggregation"
    SUCCESS_DOC = ("over the last ``success_window`` steps: zero cost, a connected proximity "
                   "graph, and the swarm inside (1 + ``radius_tolerance``) times the theorem "
                   "radius (Thm 3.2.2 / 3.2.3, ``Interaction.swarm_radius_bound``)")

    def task_done(self, state: SwarmState, graph) -> np.ndarray:
        return (graph.components == 1) & radius_within_bound(self, state,
                                                             self.params.radius_tolerance)


@register
class AggregationV0(Aggregation):
    """``aggregation`` v0: the v1 task with the v0 defaults (reproduces v0 exactly)."""

    version = 0
    Params = AggregationParamsV0
