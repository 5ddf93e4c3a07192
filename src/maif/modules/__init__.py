"""maif.modules: the MFC-EQ Q-network and its preference-conditioned policies."""

from __future__ import annotations

from maif.modules.policies import (
    BoltzmannExploration,
    EpsilonGreedy,
    EscapeExploration,
    GreedyAction,
    Scalarize,
    YieldExploration,
    exploration_module,
    make_mfq_policy,
    scalarize,
)
from maif.modules.qnet import (
    MFQNetwork,
    MFQStateEncoder,
    MLPStateEncoder,
    ObservationEncoder,
    PreferenceConditionedHead,
    RelativePositionEncoder,
    check_preference,
    get_precision,
    has_bf16_units,
    make_mfq_value_network,
    resolve_precision,
    set_precision,
)
from maif.modules.widen import widen_mfq_network

__all__ = [
    "BoltzmannExploration",
    "EpsilonGreedy",
    "EscapeExploration",
    "GreedyAction",
    "MFQNetwork",
    "MFQStateEncoder",
    "MLPStateEncoder",
    "ObservationEncoder",
    "PreferenceConditionedHead",
    "RelativePositionEncoder",
    "Scalarize",
    "YieldExploration",
    "check_preference",
    "exploration_module",
    "get_precision",
    "has_bf16_units",
    "make_mfq_policy",
    "make_mfq_value_network",
    "resolve_precision",
    "scalarize",
    "set_precision",
    "widen_mfq_network",
]
