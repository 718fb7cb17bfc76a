"""Federated aggregation strategies: one module each (shared maths in ``base``), and the
registry that the scenario schema, its validation messages, the README table and the
aggregator all read.

Adding a strategy is one module with a ``Strategy`` subclass plus one entry in ``REGISTRY``.
A scenario may also name its own class as ``federation.strategy: package.module:Class``
(importable where the aggregator runs); its declared ``parameters`` are set with
``federation.strategy_params``.
"""

from __future__ import annotations

from fedgrid.plant.user_classes import import_class
from fedgrid.server.strategies.base import ClientUpdate, Context, LocalPlan, Param, Strategy
from fedgrid.server.strategies.bulyan import Bulyan
from fedgrid.server.strategies.closeness import ClosenessWeighted
from fedgrid.server.strategies.clustered import ClusteredFL
from fedgrid.server.strategies.coherent import CoherentGroups
from fedgrid.server.strategies.coupling import CouplingWeighted
from fedgrid.server.strategies.ditto import Ditto
from fedgrid.server.strategies.fedavg import FedAvg
from fedgrid.server.strategies.fedavg_samples import SampleWeightedFedAvg
from fedgrid.server.strategies.fedper import FedPer
from fedgrid.server.strategies.iiwfedavg import IIWFedAvg
from fedgrid.server.strategies.inertia_robust import IIWClip, IIWMedian, IIWMultiKrum
from fedgrid.server.strategies.krum import Krum, MultiKrum
from fedgrid.server.strategies.median import Median
from fedgrid.server.strategies.norm_clip import NormClip
from fedgrid.server.strategies.trimmed_mean import TrimmedMean

REGISTRY: dict[str, type[Strategy]] = {
    cls.name: cls for cls in (IIWFedAvg, FedAvg, SampleWeightedFedAvg, CouplingWeighted, ClosenessWeighted, ClusteredFL,
                              CoherentGroups, FedPer, Ditto,
                              # Byzantine-robust (shared maths: robust.py), and their inertia-aware variants
                              Median, TrimmedMean, Krum, MultiKrum, Bulyan, NormClip, IIWMedian, IIWMultiKrum, IIWClip)}

__all__ = ["REGISTRY", "Bulyan", "ClientUpdate", "ClosenessWeighted", "ClusteredFL", "CoherentGroups", "Context", "CouplingWeighted",
           "Ditto", "FedAvg", "FedPer", "IIWClip", "IIWFedAvg", "IIWMedian", "IIWMultiKrum", "Krum", "LocalPlan", "Median",
           "MultiKrum", "NormClip", "Param", "SampleWeightedFedAvg", "Strategy", "StrategyError", "TrimmedMean",
           "local_plan", "make_strategy", "parameter_values", "resolve"]


class StrategyError(ValueError):
    pass


def resolve(name: str) -> type[Strategy]:
    """The class a scenario names: a registry name, or ``module:Class`` (a Strategy subclass)."""
    if name in REGISTRY:
        return REGISTRY[name]
    try:
        return import_class(name, Strategy, REGISTRY, "fedgrid.server.strategies.Strategy")
    except ValueError as exc:
        raise StrategyError(str(exc)) from None


def parameter_values(name: str, params: dict[str, float] | None = None) -> dict[str, float]:
    """The declared parameters of strategy ``name``: ``params``, defaults for those not given."""
    cls = resolve(name)
    given = dict(params or {})
    unknown = set(given) - set(cls.parameters)
    if unknown:
        raise StrategyError(f"{name} has no parameter {', '.join(sorted(unknown))} (known: {', '.join(cls.parameters) or 'none'})")
    return {k: float(given.get(k, p.default)) for k, p in cls.parameters.items()}


def make_strategy(name: str, context: Context, params: dict[str, float] | None = None) -> Strategy:
    """The strategy ``name`` for a federation, its declared parameters from ``params``
    (defaults for those not given)."""
    return resolve(name).from_context(context, **parameter_values(name, params))


def local_plan(name: str, params: dict[str, float] | None = None) -> LocalPlan:
    """How an FL client trains under strategy ``name`` with ``params`` (no context needed)."""
    return resolve(name).local_plan(**parameter_values(name, params))
