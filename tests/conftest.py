"""Fixtures, and the ``system`` marker on every test under ``tests/system/`` (real processes,
whole runs, trainings): ``pytest -m "not system"`` is the fast check."""

from pathlib import Path

import pytest

from fedgrid.plant.model import GridModel

SYSTEM = Path(__file__).resolve().parent / "system"


def pytest_collection_modifyitems(items):
    for item in items:
        if SYSTEM in Path(item.fspath).parents:
            item.add_marker(pytest.mark.system)


@pytest.fixture(scope="session")
def model() -> GridModel:
    return GridModel.ieee39()
