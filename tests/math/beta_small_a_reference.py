#!/usr/bin/env python3
"""Reference values of the lower-tail CVaR E[X | X <= q], q = I^-1_lambda(a, b), and its gradient in (a, b) for
small a (test_beta_accuracy.cpp, "small a"). Needs mpmath (Debian: apt-get install python3-mpmath); run:
/usr/bin/python3 beta_small_a_reference.py

Value: a/(a+b) I_q(a+1, b) / lambda with q solved to 60 digits (Newton in ln q; mpmath's betainc, 80 digits).
Gradient (ii): central differences of that value, quantile included, steps a^2 1e-15 and b 1e-15 (truncation
~1e-28). Check (i): the fixed-q derivative (1/lambda) d/dtheta [a/(a+b) I_q(a+1, b) - q I_q(a, b)] of an
independent binomial series of I, which the CVaR gradient equals at the quantile (DESIGN 4.1); the script asserts
that (i) and (ii) agree to 1e-25 where the series is cheap (q <= 0.95)."""
import mpmath as mp

mp.mp.dps = 80


def ibeta(a, b, q):
    return mp.betainc(a, b, 0, q, regularized=True)


def quantile(a, b, lam):
    B = mp.beta(a, b)
    u = min(mp.log(lam * a * B) / a, mp.mpf(-1e-30))  # ln q from the small-q asymptote, kept below 0
    for _ in range(300):
        q = mp.exp(u)
        i = ibeta(a, b, q)
        step = (mp.log(i) - mp.log(lam)) * i / (q**a * (1 - q)**(b - 1) / B)
        new = u - step
        while new >= 0:
            new = (new + u) / 2 if new + u < 0 else u / 2
        step, u = u - new, new
        if abs(step) < mp.mpf(10)**-70 * max(1, abs(u)):
            break
    q = mp.exp(u)
    assert abs(ibeta(a, b, q) / lam - 1) < mp.mpf(10)**-60
    return q


def cvar(a, b, lam):
    return a / (a + b) * ibeta(a + 1, b, quantile(a, b, lam)) / lam


def binomial_ibeta(a, b, q):  # I_q(a, b) = q^a / B(a, b) sum_n (1-b)_n / n! q^n / (a + n)
    s, c, n = mp.mpf(0), mp.mpf(1), 0
    while True:
        term = c * q**n / (a + n)
        s += term
        if n > b + 10 and abs(term) < 1e-85 * abs(s) and q**n * (1 + n)**(abs(b) + 1) < 1e-85 * abs(s):
            return q**a / mp.beta(a, b) * s
        c *= (n + 1 - b) / (n + 1)
        n += 1


def reference(a, b, lam):
    a, b, lam = mp.mpf(a), mp.mpf(b), mp.mpf(lam)
    ha, hb = a * a * mp.mpf(10)**-15, b * mp.mpf(10)**-15
    d_a = (cvar(a + ha, b, lam) - cvar(a - ha, b, lam)) / (2 * ha)
    d_b = (cvar(a, b + hb, lam) - cvar(a, b - hb, lam)) / (2 * hb)
    q = quantile(a, b, lam)
    if q <= 0.95:
        g = lambda aa, bb: (aa / (aa + bb) * binomial_ibeta(aa + 1, bb, q) - q * binomial_ibeta(aa, bb, q)) / lam
        assert abs(mp.diff(lambda t: g(t, b), a) / d_a - 1) < 1e-25
        assert abs(mp.diff(lambda t: g(a, t), b) / d_b - 1) < 1e-25
    return cvar(a, b, lam), d_a, d_b


POINTS = [(1e-4, 5, 0.999), (1e-4, 50, 0.999), (1e-4, 1000, 0.999999), (1e-4, 0.5, 0.999999), (1e-3, 0.5, 0.5),
          (1e-3, 50, 0.9), (0.01, 5, 0.1), (0.01, 50, 0.95), (0.05, 50, 0.9), (0.05, 1, 0.001), (0.2, 0.5, 0.9)]

if __name__ == "__main__":
    for a, b, lam in POINTS:
        v, d_a, d_b = reference(a, b, lam)
        print("      {%r, %r, %r, %s, %s, %s}," % (a, b, lam, mp.nstr(v, 20, min_fixed=1, max_fixed=0),
                                                   mp.nstr(d_a, 20, min_fixed=1, max_fixed=0),
                                                   mp.nstr(d_b, 20, min_fixed=1, max_fixed=0)))
