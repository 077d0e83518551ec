"""Sequence distances: OT (Sinkhorn through compiled kernels, POT references), TCC, bounds."""

from retrieval.distances.bounds import FLOAT_SLACK, centroid_lower_bound, certified_bound
from retrieval.distances.ot import (
    DEFAULT_REG,
    DEFAULT_TOL,
    MIN_REG,
    SinkhornBatch,
    cost_matrices,
    emd_distance,
    pot_sinkhorn_distance,
    sinkhorn_costs,
    sinkhorn_distance,
    sinkhorn_distances,
)
from retrieval.distances.tcc import (
    DEFAULT_TEMPERATURE,
    tcc_distance,
    tcc_distance_reference,
    tcc_distances,
    tcc_from_similarities,
)

__all__ = [
    "DEFAULT_REG",
    "DEFAULT_TEMPERATURE",
    "DEFAULT_TOL",
    "FLOAT_SLACK",
    "MIN_REG",
    "SinkhornBatch",
    "centroid_lower_bound",
    "certified_bound",
    "cost_matrices",
    "emd_distance",
    "pot_sinkhorn_distance",
    "sinkhorn_costs",
    "sinkhorn_distance",
    "sinkhorn_distances",
    "tcc_distance",
    "tcc_distance_reference",
    "tcc_distances",
    "tcc_from_similarities",
]
