"""Pure, vectorized kernels over batches of swarms: arrays of shape ``(B, N, d)``.

Nothing here knows about PettingZoo, Gymnasium or agent names; every function broadcasts
over leading batch axes, so one call serves one swarm or thousands.
"""

from swarm_marl.core.context import LocalGraph
from swarm_marl.core.faults import FaultLayer, FaultModel, FaultState, FieldOfView, NoFaults
from swarm_marl.core.geometry import barycenter, deviations, pairwise_displacements, pairwise_distances
from swarm_marl.core.graphs import (
    algebraic_connectivity,
    connected_components,
    degree,
    laplacian,
    num_edges,
    proximity_adjacency,
)
from swarm_marl.core.interactions import FAMILIES, Interaction, interaction_forces, make_interaction
from swarm_marl.core.neighbors import gather_relative, select_neighbors
from swarm_marl.core.obstacles import ObstacleSet, closest_obstacle
from swarm_marl.core.saturation import (
    SATURATIONS,
    integrate,
    saturate,
    smooth_saturation,
    velocity_to_action,
)

__all__ = [
    "FAMILIES",
    "SATURATIONS",
    "FaultLayer",
    "FaultModel",
    "FaultState",
    "FieldOfView",
    "Interaction",
    "LocalGraph",
    "NoFaults",
    "ObstacleSet",
    "algebraic_connectivity",
    "barycenter",
    "closest_obstacle",
    "connected_components",
    "degree",
    "deviations",
    "gather_relative",
    "integrate",
    "interaction_forces",
    "laplacian",
    "make_interaction",
    "num_edges",
    "pairwise_displacements",
    "pairwise_distances",
    "proximity_adjacency",
    "saturate",
    "select_neighbors",
    "smooth_saturation",
    "velocity_to_action",
]
