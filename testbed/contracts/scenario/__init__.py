"""Scenario files: schema, validation with one line per problem, and the resolved scenario.

A scenario is a YAML mapping; every key is listed in the schema tables (``schema``) with its
unit and default (the README's scenario reference is these tables). Validation collects
every problem as ``path: expected ..., found ...`` and never stops at the first one.

One job per module, lowest first:

- ``fields``: the checking machinery (``Field``, ``Problem``, ``ScenarioError``, the generic
  value parsers, ``parse_mapping``), shared with experiment files;
- ``yaml_file``: reading a YAML file, refusing duplicate keys;
- ``schema``: the scenario's tables of fields and its own value parsers;
- ``settings``: the resolved scenario (``Scenario`` and its sections' settings);
- ``case_checks``: the network case, the reference machine, the events' timeline on the case;
- ``parsing``: ``load_scenario`` / ``parse_scenario``, section by section.

Every name is importable from this package, as ``from fedgrid.testbed.contracts.scenario
import Scenario``.
"""

from fedgrid.testbed.contracts.scenario.case_checks import (
    CASE_EXPECTED,
    check_model,
    check_timeline,
    grid_model,
    parse_case,
)
from fedgrid.testbed.contracts.scenario.fields import (
    INVALID,
    REQUIRED,
    Field,
    Parser,
    Problem,
    ScenarioError,
    any_text,
    as_is,
    boolean,
    choice,
    describe,
    integer,
    interval,
    join_path,
    list_entries,
    number,
    parse_mapping,
    text,
)
from fedgrid.testbed.contracts.scenario.parsing import latency_steps, load_scenario, parse_scenario
from fedgrid.testbed.contracts.scenario.schema import (
    ADVERSARY_FIELDS,
    BALANCE_FIELDS,
    DEFAULT_REFERENCE,
    ESS_RATING_FIELDS,
    EVENT_KINDS,
    FEDERATION_FIELDS,
    GRID_FIELDS,
    NEEDS_P,
    NEEDS_STEPS,
    NETWORK_FIELDS,
    OUTAGE_FIELDS,
    PLANT_FIELDS,
    RUNTIME_FIELDS,
    SCENARIO_FIELDS,
    TRAINING_FIELDS,
    activation,
    bus_number,
    deployment_fields,
    ess_fields,
    event_fields,
    fault_fields,
    generators,
    impedance,
    line_list,
    line_pair,
    span,
    strategy_name,
    strategy_params,
    widths,
)
from fedgrid.testbed.contracts.scenario.settings import (
    EssSettings,
    FaultRef,
    FederationSettings,
    PlantSettings,
    RuntimeSettings,
    Scenario,
    TrainingSettings,
)
from fedgrid.testbed.contracts.scenario.yaml_file import UniqueKeyLoader, read_yaml

__all__ = [
    "CASE_EXPECTED", "DEFAULT_REFERENCE", "ESS_RATING_FIELDS", "EVENT_KINDS", "EssSettings", "FEDERATION_FIELDS", "GRID_FIELDS", "INVALID", "NEEDS_P",
    "NEEDS_STEPS", "NETWORK_FIELDS", "OUTAGE_FIELDS", "PLANT_FIELDS", "REQUIRED", "RUNTIME_FIELDS", "SCENARIO_FIELDS",
    "TRAINING_FIELDS", "ADVERSARY_FIELDS", "BALANCE_FIELDS", "FaultRef", "FederationSettings", "Field", "Parser", "PlantSettings", "Problem",
    "RuntimeSettings", "Scenario", "ScenarioError", "TrainingSettings", "UniqueKeyLoader", "activation", "any_text",
    "as_is", "boolean", "bus_number", "check_model", "check_timeline", "choice", "deployment_fields", "describe", "ess_fields",
    "event_fields", "fault_fields", "generators", "grid_model", "impedance", "integer", "interval", "join_path",
    "latency_steps", "line_list", "line_pair", "list_entries", "load_scenario", "number", "parse_case",
    "parse_mapping", "parse_scenario", "read_yaml", "span", "strategy_name", "strategy_params", "text", "widths",
]
