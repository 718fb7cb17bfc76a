"""The FL aggregator role. In this version it joins the run (liveliness, ready) and leaves at
its end; the federated rounds arrive with the learning issue."""

from __future__ import annotations

from testbed.protocol import Role


class AggregatorRole(Role):
    name = "aggregator"
