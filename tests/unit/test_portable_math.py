"""The portable elementary functions (``plant.portable_math``) against an exact reference:
mpmath at 40 significant digits (CPU-independent: arbitrary precision in Python integers),
never libm, whose bits differ by CPU. Each function within the ulp bound its docstring
states, on 5 x 10^3 points over the ranges the plant and the controller use; the special
values as C99 gives them."""

import math

import mpmath
import numpy as np
import pytest

from fedgrid.plant import portable_math as pm

mpmath.mp.dps = 40
RNG = np.random.default_rng(20260531)


def ulp_error(got: float, true) -> float:
    """|got - true| in units of the last place of the true value (2^(e - 53), frexp's e)."""
    t = float(true)
    if t == 0.0:
        return 0.0 if got == 0.0 else math.inf
    return float(abs(mpmath.mpf(got) - true) / mpmath.mpf(2.0) ** (math.frexp(t)[1] - 53))


def max_ulp(f, ref, xs) -> float:
    return max(ulp_error(f(float(x)), ref(mpmath.mpf(float(x)))) for x in xs)


ANGLES = np.concatenate([RNG.uniform(-7, 7, 3000), RNG.uniform(-3000, 3000, 1000), RNG.uniform(-1.6e6, 1.6e6, 500),
                         np.geomspace(1e-12, 1, 250), np.pi / 2 * np.arange(-125, 125)])
CASES = {
    "sin": (pm.sin, mpmath.sin, ANGLES, 1.0),
    "cos": (pm.cos, mpmath.cos, ANGLES, 1.0),
    "exp": (pm.exp, mpmath.exp, np.concatenate([RNG.uniform(-2, 2, 2500), RNG.uniform(-700, 700, 2500)]), 1.0),
    "tanh": (pm.tanh, mpmath.tanh, np.concatenate([RNG.uniform(-3, 3, 3500), RNG.uniform(-25, 25, 1000),
                                                   np.geomspace(1e-12, 0.7, 500)]), 2.0),
    "atan": (pm.atan, mpmath.atan, np.concatenate([RNG.uniform(-3, 3, 3500), RNG.standard_cauchy(1500)]), 1.0),
    "log": (pm.log, mpmath.log, np.concatenate([RNG.uniform(0.5, 2, 2500), np.geomspace(1e-300, 1e300, 2500)]), 3.0),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_each_function_is_within_its_documented_bound_of_the_exact_value(name):
    f, ref, xs, bound = CASES[name]
    assert max_ulp(f, ref, xs) <= bound


def test_atan2_and_cabs_are_within_their_bounds_in_every_quadrant():
    y = RNG.standard_normal(5000) * RNG.choice([1e-3, 1.0, 1e3], 5000)
    x = RNG.standard_normal(5000) * RNG.choice([1e-3, 1.0, 1e3], 5000)
    assert max(ulp_error(pm.atan2(a, b), mpmath.atan2(mpmath.mpf(a), mpmath.mpf(b))) for a, b in zip(y, x)) <= 2.0
    assert max(ulp_error(pm.cabs(a, b), mpmath.sqrt(mpmath.mpf(a) ** 2 + mpmath.mpf(b) ** 2))
               for a, b in zip(y, x)) <= 1.5


def test_special_values_are_c99s():
    inf, nan = math.inf, math.nan
    for y, x in [(0.0, -1.0), (-0.0, -1.0), (0.0, 1.0), (-0.0, 1.0), (1.0, 0.0), (-1.0, -0.0), (1.0, -inf),
                 (-1.0, inf), (inf, inf), (-inf, -inf), (inf, 2.0)]:
        got, want = pm.atan2(y, x), math.atan2(y, x)
        assert got == want and math.copysign(1.0, got) == math.copysign(1.0, want), (y, x)
    assert pm.exp(710.0) == inf and pm.exp(-746.0) == 0.0 and pm.exp(0.0) == 1.0 and math.isnan(pm.exp(nan))
    assert pm.tanh(30.0) == 1.0 and pm.tanh(-30.0) == -1.0 and pm.tanh(0.0) == 0.0 and math.isnan(pm.tanh(nan))
    assert all(math.isnan(v) for v in pm.sincos(inf) + pm.sincos(nan))
    assert pm.sincos(0.0) == (0.0, 1.0) and pm.atan(inf) == math.pi / 2


def test_the_functions_are_odd_or_even_where_they_should_be():
    x = RNG.uniform(-50, 50, 2000)
    s, c = pm.sincos_array(x)
    s2, c2 = pm.sincos_array(-x)
    assert np.array_equal(s2, -s) and np.array_equal(c2, c)
    assert all(pm.tanh(-v) == -pm.tanh(v) and pm.atan(-v) == -pm.atan(v) for v in x)


def test_the_array_forms_are_the_scalar_functions():
    x = RNG.uniform(-10, 10, (30, 7))
    s, c = pm.sincos_array(x)
    assert s.shape == x.shape and all(pm.sincos(v) == (a, b) for v, a, b in zip(x.ravel(), s.ravel(), c.ravel()))
    z = x[:, 0] + 1j * x[:, 1]
    assert np.array_equal(pm.angle(z), [pm.atan2(v.imag, v.real) for v in z])
    assert np.array_equal(pm.modulus(z), [pm.cabs(v.real, v.imag) for v in z])
    w = pm.polar(np.abs(x[:, 2]), x[:, 3])
    assert np.array_equal(w.real, np.abs(x[:, 2]) * pm.sincos_array(x[:, 3])[1])
