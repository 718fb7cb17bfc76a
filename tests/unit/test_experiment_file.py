"""Experiment files are checked as scenarios are: one line per problem, ``FILE: path: expected
..., found ...``, duplicate keys refused, exit 2 from ``testbed validate`` and ``testbed
experiment`` before anything runs."""

import pytest
import yaml

from fedgrid.testbed.tools.cli import main
from fedgrid.testbed.tools.experiment import ExperimentError, load_experiment


def good() -> dict:
    """A small valid experiment: two cells, one table."""
    return {"experiment": "t", "base": {"plant": {"horizon": 1.0}, "deployment": {"default": "dpfl"}},
            "variants": {"fault": {"F2": {"grid": {"fault": "F2"}}, "F3": {"grid": {"fault": "F3"}}}},
            "tables": [{"title": "hops", "rows": ["G2", "G3"], "columns": "fault", "value": "generators.{row}.hops",
                        "digits": 0}]}


def write(tmp_path, raw: dict | str):
    f = tmp_path / "e.yaml"
    f.write_text(raw if isinstance(raw, str) else yaml.safe_dump(raw, sort_keys=False))
    return f


def problem_lines(f) -> list[str]:
    with pytest.raises(ExperimentError) as err:
        load_experiment(f)
    return str(err.value).splitlines()


def test_a_good_experiment_file_loads(tmp_path):
    exp = load_experiment(write(tmp_path, good()))
    assert [sc.name for _, sc in exp.cells] == ["t_F2", "t_F3"]
    assert exp.tables[0].rows == ("G2", "G3") and exp.tables[0].digits == 0


def test_a_wrong_key_is_one_line(tmp_path):
    raw = good()
    raw["tabels"] = raw.pop("tables")
    f = write(tmp_path, raw)
    assert problem_lines(f) == [(f"{f}: tabels: expected no such key (known: experiment, description, base, variants, "
                                 "seeds, tables, comparisons), found an unknown key")]
    raw = good()
    raw["tables"][0]["colums"] = raw["tables"][0].pop("columns")
    lines = problem_lines(write(tmp_path, raw))
    assert len(lines) == 2, lines  # the unknown key, and the missing one
    assert lines[0].startswith(f"{f}: tables[0].colums: expected no such key") and lines[0].endswith("an unknown key")
    assert lines[1] == f"{f}: tables[0].columns: expected a value (required), found nothing"


def test_a_wrong_type_is_one_line(tmp_path):
    f = write(tmp_path, {**good(), "seeds": "3"})
    assert problem_lines(f) == [(f"{f}: seeds: expected a count >= 1 or a list of distinct integers >= 0, "
                                 "found '3' (text)")]
    raw = good()
    raw["tables"][0]["digits"] = "two"
    assert problem_lines(write(tmp_path, raw)) == [
        f"{f}: tables[0].digits: expected a whole number of digits >= 0, found 'two' (text)"]
    raw = good()
    raw["variants"]["fault"]["F2"] = 3
    assert problem_lines(write(tmp_path, raw)) == [
        f"{f}: variants.fault.F2: expected a scenario mapping or the path of a scenario file, found 3"]


def test_a_duplicate_key_is_one_line(tmp_path):
    text = yaml.safe_dump(good(), sort_keys=False) + "experiment: again\n"
    f = write(tmp_path, text)
    [line] = problem_lines(f)
    assert line.startswith(f"{f}: (file): expected valid YAML, found ") and "duplicate key 'experiment'" in line
    assert "line " in line  # where it is


def test_a_scenario_problem_of_the_cells_is_one_line_with_the_cells_that_have_it(tmp_path):
    raw = good()
    raw["base"]["plant"]["dt"] = -1  # every cell
    raw["variants"]["fault"]["F3"] = {"grid": {"fault": "F9"}}  # one cell
    f = write(tmp_path, {**raw, "seeds": 3})  # the same problem in every seed: still one line
    lines = problem_lines(f)
    assert len(lines) == 2, lines
    assert lines[0].startswith(f"{f}: variant fault=F2 (and 1 more): plant.dt: expected ")
    assert lines[1].startswith(f"{f}: variant fault=F3: grid.fault.name: expected one of F1 | F2")


def test_every_problem_is_listed_not_only_the_first(tmp_path):
    raw = {**good(), "seeds": 0}
    raw["variants"]["fault"]["F3"] = {"grid": {"fault": "F9"}}
    lines = problem_lines(write(tmp_path, raw))
    assert [line.split(": ")[1] for line in lines] == ["seeds", "variant fault=F3"], lines


def test_table_and_comparison_checks_name_their_key(tmp_path):
    raw = {**good(), "comparisons": [{"axis": "fault", "a": "F2", "b": "F4", "value": "average_stability_time_s"}]}
    raw["tables"][0]["columns"] = "faults"
    f = write(tmp_path, raw)
    assert problem_lines(f) == [
        f"{f}: tables[0].columns: expected an axis (fault) or a list of labels, found 'faults' (text)",
        f"{f}: comparisons[0].b: expected a label of fault (F2, F3), found 'F4' (text)",
        f"{f}: comparisons[0]: expected seeds: 2 or more (a paired comparison needs seeds), found no seeds"]


@pytest.mark.parametrize("command", ["validate", "experiment"])
def test_the_cli_exits_2_with_one_line_per_problem(tmp_path, capsys, command):
    raw = good()
    raw["tabels"] = raw.pop("tables")
    raw["seeds"] = 0
    f = write(tmp_path, raw)
    args = [command, str(f)] + (["--out", str(tmp_path / "out")] if command == "experiment" else [])
    assert main(args) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and all(line.startswith(f"{f}: ") for line in lines), lines
    assert not (tmp_path / "out").exists()
    f.write_text(yaml.safe_dump(good()) + "seeds: 2\nseeds: 3\n")
    assert main(args) == 2
    [line] = capsys.readouterr().err.strip().splitlines()
    assert "duplicate key 'seeds'" in line


def test_a_table_holds_the_axes_it_does_not_show_at_one_label(tmp_path):
    raw = good()
    raw["variants"]["control"] = {"dpfl": {}, "none": {"deployment": {"default": "none"}}}
    raw["tables"] = [{"rows": "control", "columns": ["G2"], "value": "generators.{col}.hops", "where": {"fault": "F3"}}]
    exp = load_experiment(write(tmp_path, raw))
    assert exp.tables[0].where == {"fault": "F3"}
    raw["tables"] = [{"rows": "control", "columns": ["G2"], "value": "x", "where": {"fault": "F9"}},
                     {"rows": "control", "columns": "fault", "value": "x", "where": {"fault": "F2"}},
                     {"rows": "control", "columns": ["G2"], "value": "x"}]
    f = write(tmp_path, raw)
    assert problem_lines(f) == [
        f"{f}: tables[0].where.fault: expected one of F2, F3, found 'F9' (text)",
        f"{f}: tables[1].where.fault: expected an axis that is neither the rows nor the columns (fault, control), found 'fault' (text)",
        f"{f}: tables[2]: expected rows, columns and where that between them name every axis (fault, control), found neither naming fault"]
