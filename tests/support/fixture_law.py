"""A user's control laws, as a scenario names them (``tests.support.fixture_law:Droop``): the
registry's fixture (tests/system/test_user_law.py, tests/unit/test_registries.py)."""

from fedgrid.plant.laws import ControlLaw, LocalInputs


class Droop(ControlLaw):
    """Frequency droop, the alpha term alone (no new constant)."""

    name = "droop"
    code = 8
    summary = "frequency droop P_u = -alpha omega, from the generator's own PMU"
    computed_by = "agent"
    on_reference = True
    fallback = True
    colour = "#937860"

    @staticmethod
    def local(x: LocalInputs) -> float:
        return -x.alpha * x.omega


class CentralDroop(ControlLaw):
    """The same, computed by the center from the PDC frame and sent as the command."""

    name = "central_droop"
    code = 9
    summary = "frequency droop P_u = -alpha omega, commanded by the center"
    computed_by = "center"
    on_reference = True
    colour = "#da8bc3"

    @staticmethod
    def central(p_a, omega_dev, delta_dev, alpha, beta):
        return -alpha * omega_dev


class TakesCpflsCode(Droop):
    """Broken: the code of cpfl."""

    name = "takes_cpfls_code"
    code = 2
