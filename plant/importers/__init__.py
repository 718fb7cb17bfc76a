"""Readers of the case formats the field uses, converting them to the case-folder format of
``plant/network.py`` (``plant/data/ieee39/README.md``: MATPOWER's tables and units plus
classical machine data):

- ``matpower``: MATPOWER ``.m`` cases (power-flow data only);
- ``psse_raw``: PSS/E ``.raw`` power-flow data, versions 32 and 33;
- ``psse_dyr``: PSS/E ``.dyr`` dynamic data (GENCLS, GENROU, GENSAL and their E variants,
  reduced to the classical model; other models ignored with a warning);
- ``tables``: the checked, matched result as plain tables, and ``import_case(paths)``;
- ``folder``: writing a case folder with its README, and ``convert(paths, out_dir)``.

``records`` splits PSS/E's free-format records; ``parsed`` holds what the readers give.
Every problem is a ``CaseError`` (one line); warnings are returned as one-line strings.
"""

from fedgrid.plant.importers.folder import convert, power_flow_check, write_case_folder
from fedgrid.plant.importers.matpower import read_matpower
from fedgrid.plant.importers.psse_dyr import read_dyr
from fedgrid.plant.importers.psse_raw import read_raw
from fedgrid.plant.importers.tables import CaseTables, Table, build_tables, import_case

__all__ = ["CaseTables", "Table", "build_tables", "convert", "import_case", "power_flow_check", "read_dyr",
           "read_matpower", "read_raw", "write_case_folder"]
