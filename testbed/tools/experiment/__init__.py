"""``testbed experiment``: a set of scenarios run and tabulated, one job per module:

- ``file_format``: the experiment file (its schema on the scenario's ``Field``/``Problem``
  machinery, ``load_experiment``, ``ExperimentError``);
- ``summary``: the run rows, tables, paired comparisons, ``summary.md`` / ``summary.json``;
- ``figures``: the tables over seeds drawn into ``figures/`` (``write_figures``);
- ``runners``: ``run_experiment`` and its runners (one after another, ``--jobs N``, ``--ray``),
  ``run_cell`` (one scenario, also what a job process runs);
- ``reuse``: what need not run again: the finished runs of an interrupted experiment
  (resume) and the cells that are one run under every seed.

Every name is importable from this package, as ``from fedgrid.testbed.tools.experiment import
load_experiment``.
"""

from fedgrid.testbed.tools.experiment.file_format import (
    COMPARISON_FIELDS,
    EXPERIMENT_FIELDS,
    TABLE_FIELDS,
    Comparison,
    Experiment,
    ExperimentError,
    Table,
    deep_merge,
    is_experiment_file,
    load_experiment,
)
from fedgrid.testbed.tools.experiment.runners import run_cell, run_experiment, scenario_files
from fedgrid.testbed.tools.experiment.summary import (
    COLUMNS,
    DERIVED,
    Summary,
    comparison_markdown,
    derived_metrics,
    experiment_comparisons,
    experiment_tables,
    markdown_table,
    metric_value,
    row_of,
    table_markdown,
    write_summary,
)

__all__ = [
    "COLUMNS", "COMPARISON_FIELDS", "DERIVED", "EXPERIMENT_FIELDS", "TABLE_FIELDS", "Comparison", "Experiment",
    "ExperimentError", "Summary", "Table", "comparison_markdown", "deep_merge", "derived_metrics",
    "experiment_comparisons", "experiment_tables", "is_experiment_file", "load_experiment", "markdown_table",
    "metric_value", "row_of", "run_cell", "run_experiment", "scenario_files", "table_markdown", "write_summary",
]
