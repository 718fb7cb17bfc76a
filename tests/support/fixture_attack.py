"""A user's attack, as a scenario names it (``tests.support.fixture_attack:Shrink``): the
attacks registry's fixture (tests/system/test_user_attack.py)."""

from fedgrid.agents.attacks import SETPOINT, Attack


class Shrink(Attack):
    """The compromised agent sends ``gain`` times its honest set-point."""

    name, stage = "shrink", SETPOINT
    params = {"gain": 0.5}
    summary = "gain x P_u"

    @staticmethod
    def setpoint(p_u, params, generator):
        return params["gain"] * p_u
