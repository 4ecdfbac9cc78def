"""The thesis control laws as pure batched functions (docs/theory.md §3.2-§4.2, §11).

Every law is a pure function of the full state (positions ``(B, N, d)``, optional alive mask
``(B, N)``) returning velocities ``(B, N, d)``; nothing is integrated here (see
:mod:`baselines.simulate`). Each law is written once, as the composition of small kernels that
take **relative** quantities, so that the decentralized policies of :mod:`baselines.policies`
(which see only ``x_j - x_i`` of their neighbours and ``p - x_i`` of the sensed obstacle
points, nearest first) call the very same code:

===================================  ================================================  ========
law                                  velocity of robot i                               source
===================================  ================================================  ========
:func:`gazi_passino`                 ``Σ_{j≠i} g(x_i - x_j)``                          (3.2.1) [T]
:func:`local_aggregation`            ``Σ_{j∈N_i} g(x_i - x_j)``                        (3.3.1)/(3.3.37) [T]
:func:`saturated_aggregation`        ``k u_i/(1 + ||u_i||)``, ``u_i = Σ g + Σ_p u^o``    4.1.1 [T], §4.1.4 [R]
:func:`virtual_robot`                ``k (u_i + u_i^o) / (1 + ||u_i + u_i^o||)``        §4.2, §11.4-5 [R]
:func:`swarm_path_following`         ``Σ_{j∈N_i(t)} g(x_i - x_j) + u_g``               (3.4.5) [T]
===================================  ================================================  ========

Conventions (theory §11.1): ``g(y) = -y [g_a(||y||) - g_r(||y||)]`` from
:class:`swarm_marl.core.Interaction`; with the relative position ``q = x_j - x_i`` of a
neighbour this is ``g(x_i - x_j) = q · (g_a - g_r)(||q||)``.

Obstacles (theory §4.1.4, §4.2, §11.4): a *virtual robot* is the closest boundary point ``v`` of a
sensed obstacle (signed distance ``<= r_o``, the obstacle-sensing range). It acts on robot i
through repulsion only, one-way:

* ``cutoff="smooth"`` (default, [R], not thesis text): ``(x_i - v)·b_o·max(1/ρ² - 1/r_o², 0)``,
  which vanishes continuously at ``ρ = r_o`` (the hard cut-off chatters, theory §4.1.4);
* ``cutoff="hard"``: ``(x_i - v)·b_o/ρ²`` for ``ρ <= r_o``, 0 beyond (the S4 law of theory §8).

``ρ = ||x_i - v||`` is floored at :data:`RHO_FLOOR` so a robot exactly on the boundary gets a
finite (zero-direction) term instead of NaN. A robot *inside* an obstacle (which the unbounded
repulsion prevents for small enough dt) is pushed along ``x_i - v``; the observation of a
decentralized robot carries no inside/outside bit, so both forms use ``x_i - v`` alone.

``saturated_aggregation`` with ``per_obstacle=True`` is the 4.1.4 *multiple virtual robots*
reading (one virtual robot per sensed obstacle, summed); ``virtual_robot`` keeps only the
closest one (4.2). With a single sensed obstacle both coincide; with two, the sum is a smooth
field across the gap between them while the closest point jumps on the gap's mid-line. The
``obstacles`` scenario observes up to ``max_obstacle_points`` sensed points (nearest first),
so the policies run either reading on the env and equal these laws while a robot senses at
most that many obstacles. ``virtual_robot(per_pair=True)`` is
the alternative 4.2 reading of theory §4.2.4 (per-pair saturation ``Σ_j k g/(1 + ||g||)``, which
restores P1 but bounds the speed only by ``k·D_i``); the obstacle term is then saturated on its
own, ``k u^o/(1 + ||u^o||)`` [U].

A goal-seeking input (``extra_input``, e.g. :func:`goal_input`) can be added to ``u_i`` before
the saturation; this is a documented extension for the ``obstacles`` scenario's migration,
**not** thesis text.
"""

from __future__ import annotations

import numpy as np

from swarm_marl.core._validate import check_choice, check_real
from swarm_marl.core.geometry import pairwise_distances
from swarm_marl.core.graphs import proximity_adjacency
from swarm_marl.core.interactions import Interaction, interaction_forces, make_interaction
from swarm_marl.core.obstacles import ObstacleSet, closest_boundary
from swarm_marl.core.saturation import smooth_saturation, velocity_to_action

__all__ = [
    "CUTOFFS",
    "RHO_FLOOR",
    "closest_virtual_robot",
    "complete_adjacency",
    "gazi_passino",
    "goal_input",
    "local_aggregation",
    "neighbor_input",
    "obstacle_inputs",
    "obstacle_potential",
    "obstacle_repulsion",
    "saturated_aggregation",
    "saturated_law",
    "swarm_path_following",
    "unicycle_action",
    "virtual_robot",
]

CUTOFFS = ("smooth", "hard")
"""Obstacle sensing cut-offs: ``smooth`` (default, theory §11.4) and ``hard`` (theory §8 S4)."""

RHO_FLOOR = 1e-9
"""Distance floor (length units) of the obstacle repulsion ``1/ρ²`` (avoids a division by 0)."""


def _norm(v: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("...k,...k->...", v, v))


# ---------------------------------------------------------------------------------------------
# kernels on relative quantities (shared by the pure laws and the policies)
# ---------------------------------------------------------------------------------------------
def neighbor_input(interaction: Interaction, rel: np.ndarray, mask: np.ndarray,
                   pair_saturation: float | None = None) -> np.ndarray:
    """Aggregation input ``u_i = Σ_j g(x_i - x_j)`` from relative neighbour positions.

    This is the observation form of Eqs. (3.2.1)/(3.3.1): with ``q_ij = x_j - x_i``,
    ``g(x_i - x_j) = q_ij (g_a - g_r)(||q_ij||)``. The pure laws use the matrix kernel
    :func:`swarm_marl.core.interaction_forces`, which sums the same terms; tests check both.

    Args:
        interaction: the law g (Eq. 3.1.5).
        rel: relative positions ``x_j - x_i``, shape ``(..., K, d)``.
        mask: slot validity ``(..., K)`` (bool or 0/1); empty slots contribute nothing.
        pair_saturation: ``None`` for the plain sum; a gain ``k > 0`` for the per-pair saturated
            sum ``Σ_j k g/(1 + ||g||)`` (the alternative 4.2 reading, theory §4.2.4) [U].

    Returns:
        ``u`` of shape ``(..., d)``.
    """
    coef = interaction.coefficient(_norm(rel)) * mask
    pair = rel * coef[..., None]
    if pair_saturation is not None:
        pair = smooth_saturation(pair, pair_saturation)
    return pair.sum(axis=-2)


def obstacle_repulsion(rel_o: np.ndarray, active: np.ndarray, obstacle_gain: float,
                       obstacle_range: float, cutoff: str = "smooth") -> np.ndarray:
    """Repulsion ``u^o`` of virtual robots at relative positions ``v - x_i`` (theory §4.1.4, §4.2).

    ``smooth``: ``(x_i - v)·b_o·max(1/ρ² - 1/r_o², 0)``; ``hard``: ``(x_i - v)·b_o/ρ²`` for
    ``ρ <= r_o``. Both [R] (the thesis' obstacle repulsion is not in the extraction, [U]).

    Args:
        rel_o: ``v - x_i`` for each virtual robot, shape ``(..., d)`` (or ``(..., M, d)``).
        active: ``(...)`` (or ``(..., M)``) mask of sensed virtual robots.
        obstacle_gain: ``b_o > 0``.
        obstacle_range: sensing range ``r_o > 0``.
        cutoff: ``"smooth"`` or ``"hard"``.

    Returns:
        Repulsion vectors with the shape of ``rel_o`` (zero where inactive or beyond ``r_o``).
    """
    rho = np.maximum(_norm(rel_o), RHO_FLOOR)
    inv2 = 1.0 / (rho * rho)
    if cutoff == "smooth":
        mag = obstacle_gain * np.maximum(inv2 - 1.0 / obstacle_range**2, 0.0)
    elif cutoff == "hard":
        mag = np.where(rho <= obstacle_range, obstacle_gain * inv2, 0.0)
    else:
        raise ValueError(f"cutoff must be one of {list(CUTOFFS)}, got {cutoff!r}")
    mag = np.where(np.asarray(active, bool), mag, 0.0)
    return -rel_o * mag[..., None]


def obstacle_potential(rho: np.ndarray, obstacle_gain: float, obstacle_range: float,
                       cutoff: str = "smooth") -> np.ndarray:
    """Potential ``U_o(ρ)`` whose negative gradient is :func:`obstacle_repulsion` [R].

    ``smooth``: ``b_o [ln(r_o/ρ) + ρ²/(2 r_o²) - 1/2]`` for ``ρ < r_o``; ``hard``:
    ``b_o ln(r_o/ρ)``; both 0 beyond ``r_o`` (so ``U_o`` is continuous). It is the term
    ``-J_r^o`` added to the Lyapunov function of Thm 4.1.1 in theory §4.1.4/§4.2.
    """
    rho = np.maximum(np.asarray(rho, dtype=float), RHO_FLOOR)
    inside = rho < obstacle_range
    log = np.log(obstacle_range / np.where(inside, rho, obstacle_range))
    if cutoff == "smooth":
        val = log + rho * rho / (2.0 * obstacle_range**2) - 0.5
    elif cutoff == "hard":
        val = log
    else:
        raise ValueError(f"cutoff must be one of {list(CUTOFFS)}, got {cutoff!r}")
    return np.where(inside, obstacle_gain * val, 0.0)


def goal_input(goal_direction: np.ndarray, goal_gain: float,
               goal_distance: np.ndarray | None = None) -> np.ndarray:
    """Goal-seeking input ``gain · goal_direction`` (documented extension, not thesis text).

    Args:
        goal_direction: unit vectors towards the goal ``(..., d)`` (zero at the goal).
        goal_gain: gain ``>= 0`` (same units as the interaction input ``u``).
        goal_distance: optional distances ``(..., 1)`` or ``(...)``; if given the input is
            ``gain · direction · min(distance, 1)`` so it fades out inside a unit of the goal.
    """
    u = goal_gain * np.asarray(goal_direction, dtype=float)
    if goal_distance is not None:
        dist = np.asarray(goal_distance, dtype=float)
        if dist.ndim == u.ndim:
            dist = dist[..., 0]
        u = u * np.minimum(dist, 1.0)[..., None]
    return u


def saturated_law(u: np.ndarray, k: float, u_obstacle: np.ndarray | None = None,
                  u_pair_saturated: bool = False) -> np.ndarray:
    """The saturation of Eqs. (4.1.1) / theory §4.2: ``k (u + u^o) / (1 + ||u + u^o||)``.

    Args:
        u: robot-robot (plus any extra) input ``(..., d)``.
        k: saturation gain (maximum speed) ``> 0``.
        u_obstacle: obstacle input ``(..., d)`` or ``None``.
        u_pair_saturated: ``u`` is already the per-pair saturated sum (theory §4.2.4 alternative):
            then ``u`` is returned as is and the obstacle term is saturated on its own.
    """
    if u_pair_saturated:
        return u if u_obstacle is None else u + smooth_saturation(u_obstacle, k)
    total = u if u_obstacle is None else u + u_obstacle
    return smooth_saturation(total, k)


def unicycle_action(velocity: np.ndarray, heading: np.ndarray, *, max_speed: float,
                    max_turn_rate: float, saturation: str, offset: float | None = None,
                    reverse: bool = True) -> np.ndarray:
    """Unicycle actions ``(a_v, a_ω)`` that move the off-axis point with a law's velocity [L].

    The off-axis feedback linearization (theory §11.8; Siciliano et al., *Robotics: Modelling,
    Planning and Control*, Ch. 11 (input/output linearization of wheeled robots); Lawton,
    Beard, Young, IEEE T-RA 2003): the point ``p = x + ℓ h`` at distance ℓ ahead of the axle
    moves with ``ṗ = v h + ℓ ω h⊥``, which is inverted by ``v = uᵀh``, ``ω = uᵀh⊥ / ℓ``, so ``ṗ = u``: a
    thesis law written for ẋ = u drives ``p``. The normalised command ``(v/k, ω/ω_max)`` is then
    inverted through the env's actuator model along its ray
    (:func:`~swarm_marl.core.saturation.velocity_to_action` on the 2-vector): exact where
    reachable, else scaled down, which keeps the ratio v/ω (the arc's curvature). With the
    default ``ℓ = k/ω_max`` the command is the body-frame ``u / k``, so ``p`` obeys exactly the
    actuator model a single integrator has (``norm``: ``||ṗ|| <= k``).

    Args:
        velocity: desired velocities ``u`` ``(..., 2)``, in the frame of ``heading`` (the world,
            or the robot's body frame, where the heading is ``(1, 0)``).
        heading: unit headings ``h = (cos θ, sin θ)`` ``(..., 2)`` (the ``heading`` observation;
            renormalised, as float32 observations carry rounding).
        max_speed: the env's k (> 0).
        max_turn_rate: the env's ω_max (> 0).
        saturation: the env's actuator model.
        offset: ℓ > 0; ``None`` means ``max_speed / max_turn_rate``.
        reverse: the env's ``reverse``. With ``False`` ``v = max(uᵀh, 0)``, and where ``u``
            points backwards (``uᵀh < 0``) the robot turns in place towards it,
            ``ω = ±||u|| / ℓ`` (the sign of ``uᵀh⊥``, + when 0).

    Returns:
        Actions ``(..., 2)`` in ``[-1, 1]²``.
    """
    k = check_real("max_speed", max_speed, low=0.0, low_open=True)
    w_max = check_real("max_turn_rate", max_turn_rate, low=0.0, low_open=True)
    ell = k / w_max if offset is None else check_real("offset", offset, low=0.0, low_open=True)
    u = np.asarray(velocity, dtype=float)
    h = np.asarray(heading, dtype=float)
    h = h / np.maximum(_norm(h), 1e-12)[..., None]
    along = np.einsum("...k,...k->...", u, h)
    across = u[..., 1] * h[..., 0] - u[..., 0] * h[..., 1]
    if not reverse:
        back = along < 0
        across = np.where(back, np.where(across >= 0, 1.0, -1.0) * _norm(u), across)
        along = np.maximum(along, 0.0)
    # (v, ω·k/ω_max): the velocity whose normalised form is (v/k, ω/ω_max)
    command = np.stack([along, across * (k / (ell * w_max))], axis=-1)
    return velocity_to_action(command, saturation, k)


# ---------------------------------------------------------------------------------------------
# helpers of the pure (full-state) forms
# ---------------------------------------------------------------------------------------------
def complete_adjacency(n: int, alive: np.ndarray | None = None, batch: tuple[int, ...] = ()) -> np.ndarray:
    """The complete graph's boolean adjacency ``(..., n, n)`` (no self loops, alive robots only)."""
    adj = np.broadcast_to(~np.eye(n, dtype=bool), batch + (n, n)).copy()
    if alive is not None:
        adj &= alive[..., :, None] & alive[..., None, :]
    return adj


def _check_pos(pos) -> np.ndarray:
    pos = np.asarray(pos, dtype=float)
    if pos.ndim < 2:
        raise ValueError(f"pos must have shape (..., N, d), got {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise ValueError("pos must be finite (no NaN or inf)")
    return pos


def _check_alive(alive, pos: np.ndarray) -> np.ndarray | None:
    if alive is None:
        return None
    alive = np.asarray(alive, dtype=bool)
    if alive.shape != pos.shape[:-1]:
        raise ValueError(f"alive must have shape {pos.shape[:-1]}, got {alive.shape}")
    return alive


def _check_law(pos, alive, interaction, **positive: float) -> tuple:
    """The checked inputs of a pure law: ``(pos, alive, interaction, *positive values)``, each
    ``positive`` keyword checked finite and > 0 under its name, in order."""
    pos = _check_pos(pos)
    alive = _check_alive(alive, pos)
    interaction = make_interaction(interaction)
    return (pos, alive, interaction,
            *(check_real(name, value, low=0.0, low_open=True) for name, value in positive.items()))


def _mask_dead(vel: np.ndarray, alive: np.ndarray | None) -> np.ndarray:
    return vel if alive is None else vel * alive[..., None]


def _graph(pos, radius, adjacency, alive):
    dist = pairwise_distances(pos)
    if adjacency is None:
        adj = proximity_adjacency(dist, radius, alive)
    else:
        adj = np.asarray(adjacency, dtype=bool)
        if adj.shape[-2:] != dist.shape[-2:]:
            raise ValueError(f"adjacency must have shape (..., {pos.shape[-2]}, {pos.shape[-2]}), "
                             f"got {adj.shape}")
        adj = np.broadcast_to(adj, dist.shape).copy()
        n = pos.shape[-2]
        adj[..., np.arange(n), np.arange(n)] = False
        if alive is not None:
            adj &= alive[..., :, None] & alive[..., None, :]
    return dist, adj


closest_virtual_robot = closest_boundary
"""The 4.2 virtual robot: closest boundary point ``(..., N, d)`` and signed distance ``(..., N)``.

:func:`swarm_marl.core.obstacles.closest_boundary` under the thesis' name: the scenarios'
observations, the pure laws and the policies see the same point; ``+inf`` distance without
obstacles.
"""


def obstacle_inputs(pos: np.ndarray, obstacles: ObstacleSet, obstacle_range: float,
                    obstacle_gain: float, cutoff: str = "smooth",
                    per_obstacle: bool = False) -> np.ndarray:
    """Obstacle input ``u_i^o`` from the full state (theory §4.1.4 / §4.2).

    Args:
        pos: positions ``(B, N, d)``.
        obstacles: the obstacle field (shared, or with a leading batch axis B).
        obstacle_range: sensing range ``r_o``: an obstacle is sensed when its signed distance is
            ``<= r_o``.
        obstacle_gain: ``b_o``.
        cutoff: ``"smooth"`` or ``"hard"``.
        per_obstacle: sum one virtual robot per sensed obstacle (4.1.4 reading) instead of
            the single closest one (4.2).

    Returns:
        ``(B, N, d)``.
    """
    if per_obstacle:
        total = np.zeros_like(pos)
        for pts, sd in obstacles.query_kinds(pos):
            rep = obstacle_repulsion(pts - pos[..., None, :], sd <= obstacle_range,
                                     obstacle_gain, obstacle_range, cutoff)
            total = total + rep.sum(axis=-2)
        return total
    point, sd = closest_virtual_robot(obstacles, pos)
    return obstacle_repulsion(point - pos, sd <= obstacle_range, obstacle_gain, obstacle_range,
                              cutoff)


def _obstacle_term(pos: np.ndarray, obstacles: ObstacleSet | None, obstacle_range: float | None,
                   obstacle_gain: float, cutoff: str, radius: float,
                   per_obstacle: bool) -> np.ndarray | None:
    """The obstacle term of a full-state law: its arguments validated, then ``u^o`` (or ``None``).

    ``obstacle_range=None`` means ``radius``. The cut-off, ``r_o`` and ``b_o`` are checked even
    without obstacles, so a bad value fails whatever the field.
    """
    check_choice("cutoff", cutoff, CUTOFFS)
    if obstacles is not None and not isinstance(obstacles, ObstacleSet):
        raise ValueError(f"obstacles must be a swarm_marl.core.ObstacleSet or None, got "
                         f"{type(obstacles).__name__}")
    r_o = radius if obstacle_range is None else obstacle_range
    r_o = check_real("obstacle_range", r_o, low=0.0, low_open=True)
    b_o = check_real("obstacle_gain", obstacle_gain, low=0.0)
    if obstacles is None:
        return None
    return obstacle_inputs(pos, obstacles, r_o, b_o, cutoff, per_obstacle)


# ---------------------------------------------------------------------------------------------
# the laws
# ---------------------------------------------------------------------------------------------
def gazi_passino(pos: np.ndarray, interaction: Interaction, alive: np.ndarray | None = None) -> np.ndarray:
    """Fully connected aggregation, Eq. (3.2.1): ``ẋ_i = Σ_{j≠i} g(x_i - x_j)`` [T].

    Args:
        pos: positions ``(B, N, d)``.
        interaction: the law g (an :class:`~swarm_marl.core.Interaction` or its spec).
        alive: optional ``(B, N)`` mask; dead robots neither move nor interact.

    Returns:
        Velocities ``(B, N, d)``.
    """
    pos, alive, interaction = _check_law(pos, alive, interaction)
    dist = pairwise_distances(pos)
    adj = complete_adjacency(pos.shape[-2], alive, pos.shape[:-2])
    return _mask_dead(interaction_forces(interaction, pos, dist, adj), alive)


def local_aggregation(pos: np.ndarray, interaction: Interaction, radius: float,
                      adjacency: np.ndarray | None = None,
                      alive: np.ndarray | None = None) -> np.ndarray:
    """Aggregation with local interactions, Eqs. (3.3.1) (fixed) / (3.3.37) (switching) [T].

    ``ẋ_i = Σ_{j∈N_i} g(x_i - x_j)``. Switching topology (default): ``N_i(t)`` is recomputed
    from the positions, ``||x_i - x_j|| <= r``. Fixed topology: pass the initial adjacency.

    Args:
        pos: positions ``(B, N, d)``.
        interaction: the law g.
        radius: visibility radius ``r > 0`` (unused when ``adjacency`` is given).
        adjacency: optional fixed boolean adjacency ``(B, N, N)`` or ``(N, N)``.
        alive: optional ``(B, N)`` mask.

    Returns:
        Velocities ``(B, N, d)``.
    """
    pos, alive, interaction, radius = _check_law(pos, alive, interaction, radius=radius)
    dist, adj = _graph(pos, radius, adjacency, alive)
    return _mask_dead(interaction_forces(interaction, pos, dist, adj), alive)


def saturated_aggregation(pos: np.ndarray, interaction: Interaction, radius: float, k: float,
                          obstacles: ObstacleSet | None = None, obstacle_range: float | None = None,
                          obstacle_gain: float = 5.0, cutoff: str = "smooth",
                          per_obstacle: bool = True, adjacency: np.ndarray | None = None,
                          alive: np.ndarray | None = None,
                          extra_input: np.ndarray | None = None) -> np.ndarray:
    """Saturated aggregation with local interactions, Eq. (4.1.1) [T], + obstacles (theory §4.1.4) [R].

    ``u_i = Σ_{j∈N_i(t)} g(x_i - x_j) + Σ_{p∈O_i(t)} u^o(p)``, ``ẋ_i = k u_i/(1 + ||u_i||)``,
    so ``||ẋ_i|| < k``. Without obstacles this is exactly Eq. (4.1.1).

    Args:
        pos: positions ``(B, N, d)``.
        interaction: the law g.
        radius: visibility radius ``r > 0``.
        k: saturation gain ``k > 0`` (the maximum speed).
        obstacles: optional :class:`~swarm_marl.core.ObstacleSet`.
        obstacle_range: obstacle-sensing range ``r_o`` (default: ``radius``).
        obstacle_gain: repulsion gain ``b_o >= 0`` (default 5, theory §8 S4 [U]).
        cutoff: ``"smooth"`` (default, theory §11.4) or ``"hard"``.
        per_obstacle: one virtual robot per sensed obstacle (4.1.4 reading, default) or only the
            closest one.
        adjacency: optional fixed adjacency (fixed topology, as in Thm 4.1.1's check).
        alive: optional ``(B, N)`` mask.
        extra_input: optional additive input ``(B, N, d)`` before the saturation (e.g.
            :func:`goal_input`; an extension, not thesis text).

    Returns:
        Velocities ``(B, N, d)`` with ``||ẋ_i|| < k``.
    """
    pos, alive, interaction, radius, k = _check_law(pos, alive, interaction, radius=radius, k=k)
    u_o = _obstacle_term(pos, obstacles, obstacle_range, obstacle_gain, cutoff, radius,
                         per_obstacle)
    dist, adj = _graph(pos, radius, adjacency, alive)
    u = interaction_forces(interaction, pos, dist, adj)
    if extra_input is not None:
        u = u + extra_input
    return _mask_dead(saturated_law(u, k, u_o), alive)


def virtual_robot(pos: np.ndarray, interaction: Interaction, radius: float, k: float,
                  obstacles: ObstacleSet | None = None, obstacle_range: float | None = None,
                  obstacle_gain: float = 5.0, cutoff: str = "smooth", per_pair: bool = False,
                  adjacency: np.ndarray | None = None, alive: np.ndarray | None = None,
                  extra_input: np.ndarray | None = None) -> np.ndarray:
    """The refined saturated law with a single virtual robot (Sec. 4.2; theory §4.2, §11.4-§11.5) [R].

    Robot i keeps one virtual robot ``v_i`` = the closest sensed obstacle boundary point
    (signed distance ``<= r_o``); ``u_i^o`` = its repulsion (see the module docstring) and

    * default (total-input saturation, theory §11.5): ``ẋ_i = k (u_i + u_i^o)/(1 + ||u_i + u_i^o||)``;
    * ``per_pair=True`` [U]: ``ẋ_i = Σ_j k g/(1 + ||g||) + k u_i^o/(1 + ||u_i^o||)``.

    Args:
        pos: positions ``(B, N, d)``.
        interaction: the law g.
        radius: visibility radius ``r > 0``.
        k: saturation gain ``k > 0``.
        obstacles: optional :class:`~swarm_marl.core.ObstacleSet` (``None``: Eq. (4.1.1)).
        obstacle_range: ``r_o`` (default: ``radius``).
        obstacle_gain: ``b_o >= 0`` (default 5, theory §8 S4 [U]).
        cutoff: ``"smooth"`` (default) or ``"hard"``.
        per_pair: per-pair saturation instead of total-input saturation.
        adjacency: optional fixed adjacency.
        alive: optional ``(B, N)`` mask.
        extra_input: optional additive input ``(B, N, d)`` (goal term; an extension). With
            ``per_pair`` it is added to the saturated sum unsaturated.

    Returns:
        Velocities ``(B, N, d)``.
    """
    pos, alive, interaction, radius, k = _check_law(pos, alive, interaction, radius=radius, k=k)
    u_o = _obstacle_term(pos, obstacles, obstacle_range, obstacle_gain, cutoff, radius,
                         per_obstacle=False)
    dist, adj = _graph(pos, radius, adjacency, alive)
    if per_pair:
        rel = pos[..., None, :, :] - pos[..., :, None, :]  # x_j - x_i
        u = neighbor_input(interaction, rel, adj, pair_saturation=k)
    else:
        u = interaction_forces(interaction, pos, dist, adj)
    if extra_input is not None:
        u = u + extra_input
    return _mask_dead(saturated_law(u, k, u_o, u_pair_saturated=per_pair), alive)


def swarm_path_following(pos: np.ndarray, interaction: Interaction, radius: float,
                         u_g: np.ndarray, alive: np.ndarray | None = None,
                         obstacles: ObstacleSet | None = None,
                         obstacle_range: float | None = None, obstacle_gain: float = 5.0,
                         cutoff: str = "smooth") -> np.ndarray:
    """Swarm path following, Eq. (3.4.5): ``ẋ_i = Σ_{j∈N_i(t)} g(x_i - x_j) + u_g`` [T].

    ``u_g = |u_g| [cos ψ̂, sin ψ̂]`` (Eq. 3.4.6) is the common guidance velocity, computed from
    the barycenter by :func:`swarm_marl.core.guidance.guidance_step` (theory §3.4.2).

    Args:
        pos: positions ``(B, N, d)``.
        interaction: the law g.
        radius: visibility radius ``r > 0``.
        u_g: guidance velocity ``(B, d)`` (or ``(d,)``, shared by every swarm).
        alive: optional ``(B, N)`` mask.
        obstacles: optional obstacle field: adds the unsaturated single-virtual-robot repulsion
            ``u_i^o`` (the thesis' method for the obstacle run of Fig. 6.16 is unknown [U]; this
            is the theory §4.1.4 repulsion). It breaks ``dx̄/dt = u_g`` while an obstacle is sensed.
        obstacle_range: ``r_o`` (default: ``radius``).
        obstacle_gain: ``b_o >= 0``.
        cutoff: ``"smooth"`` (default) or ``"hard"``.

    Returns:
        Velocities ``(B, N, d)``.
    """
    pos = _check_pos(pos)
    u_g = np.asarray(u_g, dtype=float)
    if u_g.shape[-1] != pos.shape[-1] or u_g.ndim > pos.ndim - 1:
        raise ValueError(f"u_g must have shape (B, {pos.shape[-1]}) or ({pos.shape[-1]},), "
                         f"got {u_g.shape}")
    vel = local_aggregation(pos, interaction, radius, alive=alive) + u_g[..., None, :]
    u_o = _obstacle_term(pos, obstacles, obstacle_range, obstacle_gain, cutoff, radius,
                         per_obstacle=False)
    if u_o is not None:
        vel = vel + u_o
    return _mask_dead(vel, _check_alive(alive, pos))
