"""Elementary functions that are the same bits on every x86-64 (and any IEEE 754) CPU.

libm is not: glibc picks FMA/AVX2 variants of ``sin``, ``cos``, ``exp``, ``log``, ``atan``
at load time by the CPU (``GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA`` moves their bits),
and numpy dispatches its own SIMD versions (and FMA complex products) by CPU features.
Here every function is ``+ - * /``, ``sqrt`` (IEEE 754 correctly rounded: one result for
each input on every conforming CPU), comparisons, ``frexp``/``ldexp`` (exact) and a fixed
evaluation order, compiled by numba without ``fastmath`` (LLVM neither reassociates nor
contracts ``a * b + c`` into an FMA; ``tests/system/test_kernel_machine_code.py`` checks the
machine code). The algorithms are fdlibm's (Sun Microsystems, 1993; as in FreeBSD's msun):
Cody-Waite argument reduction with pi/2 in three parts, the minimax polynomials of
``__kernel_sin``/``__kernel_cos``/``atan``/``exp``.

Error bounds in the docstrings: the largest error measured against mpmath at 40 digits over
10^5 random points per function (angles up to 1.6e6 rad, exp's whole range, tanh and atan
near 0 and far out, log over 1e-300..1e300, atan2 and the modulus in every quadrant at three
scales), in ulp of the true value (``2^(e - 53)`` for ``frexp``'s exponent ``e``), and the
bound ``tests/unit/test_portable_math.py`` checks on 5 x 10^3 points each.
Arguments are plain float64 scalars (the plant's angles in rad, the controller's
pre-activations, dimensionless).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# --------------------------------------------------------------------------- log (float64)
LN2_HI = 6.93147180369123816490e-01  # ln 2 split (fdlibm): e * LN2_HI is exact for |e| < 2^20
LN2_LO = 1.90821492927058770002e-10
SQRT_HALF = 0.70710678118654752440


@njit(cache=True, error_model="numpy")
def log(x: float) -> float:
    """Natural log of ``x > 0`` (float64): ``x = m 2^e`` with ``m`` in [sqrt(1/2),
    sqrt(2)), ``log m = 2 atanh(s)``, ``s = (m - 1) / (m + 1)``. Error: within 3 ulp of
    the true value (max 2.79 ulp measured, near ``x = 1`` where the result is small), for
    normal ``x``."""
    m, e = math.frexp(x)
    if m < SQRT_HALF:
        m, e = m + m, e - 1
    s = (m - 1.0) / (m + 1.0)
    s2 = s * s
    p = 1.0 / 25.0  # atanh series to s^25: |s| < 0.172, the rest < 1e-20
    for n in range(23, 0, -2):
        p = p * s2 + 1.0 / n
    return e * LN2_HI + (2.0 * s * p + e * LN2_LO)


# --------------------------------------------------------------------------- exp (float64)
EXP_OVER = 7.09782712893383973096e02  # above: inf
EXP_UNDER = -7.45133219101941108420e02  # below: 0
INV_LN2 = 1.44269504088896338700e00
EP1, EP2, EP3 = 1.66666666666666019037e-01, -2.77777777770155933842e-03, 6.61375632143793436117e-05
EP4, EP5 = -1.65339022054652515390e-06, 4.13813679705723846039e-08


@njit(cache=True, error_model="numpy")
def exp(x: float) -> float:
    """``e^x`` (float64), fdlibm's ``__ieee754_exp``: ``x = k ln2 + r``, ``|r| <= ln2 / 2``,
    ``e^r`` by a rational function of a degree-5 minimax polynomial, times ``2^k``. Error:
    within 1 ulp (max 0.84 ulp measured) for normal results; inf above 709.78, 0 below
    -745.13, NaN for NaN."""
    if x != x:
        return x
    if x > EXP_OVER:
        return math.inf
    if x < EXP_UNDER:
        return 0.0
    ax = abs(x)
    k = 0
    hi = x
    lo = 0.0
    if ax > 0.5 * 0.6931471805599453:
        if ax < 1.5 * 0.6931471805599453:
            if x > 0.0:
                hi, lo, k = x - LN2_HI, LN2_LO, 1
            else:
                hi, lo, k = x + LN2_HI, -LN2_LO, -1
        else:
            k = int(INV_LN2 * x + (0.5 if x > 0.0 else -0.5))
            t = float(k)
            hi = x - t * LN2_HI
            lo = t * LN2_LO
        r = hi - lo
    elif ax < 3.725290298461914e-09:  # 2^-28
        return 1.0 + x
    else:
        r = x
    t = r * r
    c = r - t * (EP1 + t * (EP2 + t * (EP3 + t * (EP4 + t * EP5))))
    if k == 0:
        return 1.0 - ((r * c) / (c - 2.0) - r)
    y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)
    if k >= -1021:
        return math.ldexp(y, k)
    return math.ldexp(math.ldexp(y, k + 1000), -1000)


# -------------------------------------------------------------------------- tanh (float64)
TP0, TP1, TP2 = -1.61468768441708447952e03, -9.92877231001918586564e01, -9.64399179425052238628e-01
TQ0, TQ1, TQ2 = 4.84406305325125486048e03, 2.23548839060100448583e03, 1.12811678491632931402e02


@njit(cache=True, error_model="numpy")
def tanh(x: float) -> float:
    """``tanh x`` (float64), Cephes' scheme: for ``|x| < 0.625`` ``x + x^3 P(x^2) / Q(x^2)``
    (a degree 2/3 rational minimax fit), else ``1 - 2 / (e^(2|x|) + 1)`` with the sign of
    ``x`` and this module's ``exp``; +-1 beyond ``|x| > 22``. Error: within 2 ulp (max 1.24
    ulp measured)."""
    if x != x:
        return x
    ax = abs(x)
    if ax > 22.0:
        return 1.0 if x > 0.0 else -1.0
    if ax >= 0.625:
        z = 1.0 - 2.0 / (exp(ax + ax) + 1.0)
        return z if x > 0.0 else -z
    if x == 0.0:
        return x
    s = x * x
    p = (TP2 * s + TP1) * s + TP0
    q = ((s + TQ2) * s + TQ1) * s + TQ0
    return x + x * (s * (p / q))


# ------------------------------------------------------------------------- tanh (float32)
# tanh(x) = x P(x^2) / Q(x^2) on [-7.9053, 7.9053], +-1 beyond to float32 precision (the
# rational approximation of Eigen's float tanh; max error ~2 ulp of float32)
TANH_CLAMP = np.float32(7.90531110763549805)
A1, A3, A5 = np.float32(4.89352455891786e-03), np.float32(6.37261928875436e-04), np.float32(1.48572235717979e-05)
A7, A9 = np.float32(5.12229709037114e-08), np.float32(-8.60467152213735e-11)
A11, A13 = np.float32(2.00018790482477e-13), np.float32(-2.76076847742355e-16)
B0, B2 = np.float32(4.89352518554385e-03), np.float32(2.26843463243900e-03)
B4, B6 = np.float32(1.18534705686654e-04), np.float32(1.19825839466702e-06)


@njit(cache=True, error_model="numpy", inline="always")
def tanh32(x):
    """``tanh`` of a float32, float32, from ``+ - * /`` alone (the training kernel's):
    within 4 float32 ulp of the true value."""
    x = min(max(x, -TANH_CLAMP), TANH_CLAMP)
    x2 = x * x
    p = x2 * A13 + A11
    p = x2 * p + A9
    p = x2 * p + A7
    p = x2 * p + A5
    p = x2 * p + A3
    p = x2 * p + A1
    q = x2 * B6 + B4
    q = x2 * q + B2
    q = x2 * q + B0
    return (x * p) / q


# ----------------------------------------------------------------------- sin, cos (float64)
INV_PIO2 = 6.36619772367581382433e-01
PIO2_1 = 1.57079632673412561417e00  # first 33 bits of pi/2: n * PIO2_1 exact for |n| < 2^20
PIO2_1T = 6.07710050650619224932e-11  # pi/2 - PIO2_1
PIO2_2 = 6.07710050630396597660e-11  # second 33 bits
PIO2_2T = 2.02226624879595063154e-21  # pi/2 - (PIO2_1 + PIO2_2)
PIO2_3 = 2.02226624871116645580e-21  # third 33 bits
PIO2_3T = 8.47842766036889956997e-32  # pi/2 - (PIO2_1 + PIO2_2 + PIO2_3)
ROUND_MAGIC = 6755399441055744.0  # 1.5 * 2^52: (y + M) - M rounds y to the nearest integer (ties even)
PIO4 = 7.85398163397448278999e-01
S1, S2, S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
S4, S5, S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
C1, C2, C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
C4, C5, C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11


@njit(cache=True, error_model="numpy", inline="always")
def _exponent(x):
    """The binary exponent of ``x`` (``frexp``'s), a large negative number for 0."""
    if x == 0.0:
        return -2000
    return math.frexp(x)[1]


@njit(cache=True, error_model="numpy", inline="always")
def _rem_pio2(x):
    """(n, y0, y1): ``x = n pi/2 + y0 + y1``, ``|y0 + y1| <= pi/4`` (about), ``y1`` the tail
    of ``y0`` (fdlibm's medium-size reduction: 85, 118 or 151 bits of pi/2 as cancellation
    needs). Exact to those bits for ``|x| < 2^20 pi/2``; beyond, the same operations (so
    the same bits everywhere), with a reduced argument that loses accuracy."""
    fn = (x * INV_PIO2 + ROUND_MAGIC) - ROUND_MAGIC
    r = x - fn * PIO2_1
    w = fn * PIO2_1T
    y0 = r - w
    j = _exponent(x)
    if j - _exponent(y0) > 16:  # cancellation: the 2nd part of pi/2
        t = r
        w = fn * PIO2_2
        r = t - w
        w = fn * PIO2_2T - ((t - r) - w)
        y0 = r - w
        if j - _exponent(y0) > 49:  # the 3rd
            t = r
            w = fn * PIO2_3
            r = t - w
            w = fn * PIO2_3T - ((t - r) - w)
            y0 = r - w
    y1 = (r - y0) - w
    return int(fn) & 3, y0, y1


@njit(cache=True, error_model="numpy", inline="always")
def _kernel_sin(x, y):
    """sin(x + y) for ``|x| <= pi/4``, ``y`` the tail of ``x`` (fdlibm ``__kernel_sin``)."""
    z = x * x
    w = z * z
    r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6)
    v = z * x
    return x - ((z * (0.5 * y - v * r) - y) - v * S1)


@njit(cache=True, error_model="numpy", inline="always")
def _kernel_cos(x, y):
    """cos(x + y) for ``|x| <= pi/4``, ``y`` the tail of ``x`` (fdlibm ``__kernel_cos``)."""
    z = x * x
    w = z * z
    r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6))
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + (z * r - x * y))


@njit(cache=True, error_model="numpy", inline="always")
def sincos(x):
    """``(sin x, cos x)`` (float64, ``x`` in rad), one argument reduction for both. Error:
    within 1 ulp each (max 0.75 ulp measured) for ``|x| < 2^20 pi/2`` (1.6e6 rad); NaN for
    inf and NaN."""
    if x - x != 0.0:  # inf, NaN
        return x - x, x - x
    if abs(x) <= PIO4:
        return _kernel_sin(x, 0.0), _kernel_cos(x, 0.0)
    n, y0, y1 = _rem_pio2(x)
    s = _kernel_sin(y0, y1)
    c = _kernel_cos(y0, y1)
    if n == 0:
        return s, c
    if n == 1:
        return c, -s
    if n == 2:
        return -s, -c
    return -c, s


@njit(cache=True, error_model="numpy")
def sin(x: float) -> float:
    """``sin x`` (``sincos``'s first value)."""
    return sincos(x)[0]


@njit(cache=True, error_model="numpy")
def cos(x: float) -> float:
    """``cos x`` (``sincos``'s second value)."""
    return sincos(x)[1]


# --------------------------------------------------------------------- atan, atan2 (float64)
ATAN_HI = (4.63647609000806093515e-01, 7.85398163397448278999e-01, 9.82793723247329054082e-01,
           1.57079632679489655800e00)  # atan(0.5), atan(1), atan(1.5), atan(inf), high parts
ATAN_LO = (2.26987774529616870924e-17, 3.06161699786838301793e-17, 1.39033110312309984516e-17,
           6.12323399573676603587e-17)
AT0, AT1, AT2 = 3.33333333333329318027e-01, -1.99999999998764832476e-01, 1.42857142725034663711e-01
AT3, AT4, AT5 = -1.11111104054623557880e-01, 9.09088713343650656196e-02, -7.69187620504482999495e-02
AT6, AT7, AT8 = 6.66107313738753120669e-02, -5.83357013379057348645e-02, 4.97687799461593236017e-02
AT9, AT10 = -3.65315727442169155270e-02, 1.62858201153657823623e-02
PI = 3.1415926535897931160e00
PI_LO = 1.2246467991473531772e-16
PIO2 = 1.5707963267948965580e00


@njit(cache=True, error_model="numpy")
def atan(x: float) -> float:
    """``atan x`` (float64, rad), fdlibm's ``atan``: reduction to ``|t| < 7/16`` about
    atan(0.5), atan(1), atan(1.5) or atan(inf), an odd minimax polynomial of degree 23.
    Error: within 1 ulp (max 0.79 ulp measured)."""
    if x != x:
        return x
    ax = abs(x)
    if ax >= 7.378697629483821e19:  # 2^66
        return ATAN_HI[3] + ATAN_LO[3] if x > 0.0 else -ATAN_HI[3] - ATAN_LO[3]
    idx = -1
    if ax < 0.4375:
        if ax < 7.450580596923828e-09:  # 2^-27
            return x
        t = x
    elif ax < 1.1875:
        if ax < 0.6875:
            idx, t = 0, (2.0 * ax - 1.0) / (2.0 + ax)
        else:
            idx, t = 1, (ax - 1.0) / (ax + 1.0)
    elif ax < 2.4375:
        idx, t = 2, (ax - 1.5) / (1.0 + 1.5 * ax)
    else:
        idx, t = 3, -1.0 / ax
    z = t * t
    w = z * z
    s1 = z * (AT0 + w * (AT2 + w * (AT4 + w * (AT6 + w * (AT8 + w * AT10)))))
    s2 = w * (AT1 + w * (AT3 + w * (AT5 + w * (AT7 + w * AT9))))
    if idx < 0:
        return t - t * (s1 + s2)
    r = ATAN_HI[idx] - ((t * (s1 + s2) - ATAN_LO[idx]) - t)
    return r if x > 0.0 else -r


@njit(cache=True, error_model="numpy")
def atan2(y: float, x: float) -> float:
    """The angle of the point ``(x, y)`` in (-pi, pi] (rad), fdlibm's ``__ieee754_atan2``
    (signed zeros as C99's ``atan2``). Error: within 2 ulp (max 1.35 ulp measured) for finite
    arguments."""
    if x != x or y != y:
        return x + y
    if x == 1.0:
        return atan(y)
    neg_y = y < 0.0 or (y == 0.0 and math.copysign(1.0, y) < 0.0)
    neg_x = x < 0.0 or (x == 0.0 and math.copysign(1.0, x) < 0.0)
    if y == 0.0:
        if not neg_x:
            return y
        return -PI if neg_y else PI
    if x == 0.0:
        return -PIO2 if neg_y else PIO2
    if math.isinf(x):
        if math.isinf(y):
            a = 3.0 * PIO4 if neg_x else PIO4
        else:
            a = PI if neg_x else 0.0
        return -a if neg_y else a
    if math.isinf(y):
        return -PIO2 if neg_y else PIO2
    k = _exponent(y) - _exponent(x)
    if k > 60:
        z = PIO2 + 0.5 * PI_LO
        neg_x = False
    elif neg_x and k < -60:
        z = 0.0
    else:
        z = atan(abs(y / x))
    if not neg_x:
        return -z if neg_y else z
    if not neg_y:
        return PI - (z - PI_LO)
    return (z - PI_LO) - PI


# ------------------------------------------------------------------- complex modulus (float64)
@njit(cache=True, error_model="numpy", inline="always")
def cabs(re: float, im: float) -> float:
    """``|re + j im|`` = ``sqrt(re^2 + im^2)`` (no rescaling: for moduli in [1e-150, 1e150],
    the plant's impedances and voltages). Error: within 1.5 ulp (max 1.13 ulp measured)."""
    return math.sqrt(re * re + im * im)


# ------------------------------------------------------------------- element-wise over arrays
@njit(cache=True, error_model="numpy")
def sincos_array(x):
    """(sin x, cos x) element-wise for a float64 array of any shape (``sincos``)."""
    flat = x.ravel()
    s = np.empty(flat.size)
    c = np.empty(flat.size)
    for i in range(flat.size):
        s[i], c[i] = sincos(flat[i])
    return s.reshape(x.shape), c.reshape(x.shape)


@njit(cache=True, error_model="numpy")
def atan2_array(y, x):
    """``atan2(y, x)`` element-wise for float64 arrays [n]."""
    out = np.empty(y.size)
    for i in range(y.size):
        out[i] = atan2(y[i], x[i])
    return out


@njit(cache=True, error_model="numpy")
def cabs_array(re, im):
    """``|re + j im|`` element-wise for float64 arrays of one shape (``cabs``)."""
    fr, fi = re.ravel(), im.ravel()
    out = np.empty(fr.size)
    for i in range(fr.size):
        out[i] = cabs(fr[i], fi[i])
    return out.reshape(re.shape)


def angle(z: np.ndarray) -> np.ndarray:
    """``numpy.angle`` of a complex array [n] (rad), portable."""
    z = np.asarray(z, dtype=complex)
    return atan2_array(np.ascontiguousarray(z.imag), np.ascontiguousarray(z.real))


def modulus(z: np.ndarray) -> np.ndarray:
    """``numpy.abs`` of a complex array (any shape), portable."""
    z = np.asarray(z, dtype=complex)
    return cabs_array(np.ascontiguousarray(z.real), np.ascontiguousarray(z.imag))


def polar(magnitude: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """``magnitude * exp(j phase)`` (complex [n]), portable: ``(m cos, m sin)``."""
    s, c = sincos_array(np.ascontiguousarray(phase, dtype=float))
    out = np.empty(np.shape(s), dtype=complex)
    out.real = magnitude * c
    out.imag = magnitude * s
    return out
