"""Bulyan (El Mhamdi et al., ICML 2018): ``n - 2f`` updates chosen by Krum one at a time,
then per coordinate the mean of the ``n - 4f`` chosen values closest to their median.
Needs ``n >= 4f + 3`` (9 clients: f <= 1)."""

from fedgrid.server.strategies.krum import Krum
from fedgrid.server.strategies.robust import bulyan


class Bulyan(Krum):
    """Krum's parameter ``f``, a stricter precondition and its own rule."""

    name = "bulyan"
    summary = "Krum-selected n - 2f updates, then a trimmed mean around their median (n >= 4f + 3)"

    def needs(self, n):
        return None if n >= 4 * self.f + 3 else f"Bulyan needs n >= 4f + 3 = {4 * self.f + 3}"

    def rule(self, X, updates, current):
        vec, share, _ = bulyan(X, self.f)
        return vec, share
