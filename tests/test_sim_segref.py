"""Exact segment-segment distance in rational arithmetic (the test reference).

The squared distance f(s, t) = |r + t v - s u|^2 is a convex quadratic on the
rectangle [-h1, h1] x [-h2, h2]; its exact minimum is the interior stationary
point (if inside) or the minimum over the four edges, each a 1-D quadratic
minimised exactly and clamped. Every input float is taken as the exact
rational it represents (u need not be exactly unit).
"""

from __future__ import annotations

import math
from fractions import Fraction as F


def _clamp(x, lo, hi):
    return lo if x < lo else hi if x > hi else x


def exact_segment_distance(c1, u1, h1, c2, u2, h2) -> float:
    c1, u1, c2, u2 = ([F(float(v)) for v in a] for a in (c1, u1, c2, u2))
    h1, h2 = F(float(h1)), F(float(h2))
    r = [b - a for a, b in zip(c1, c2)]

    def dot(a, b):
        return sum(x * y for x, y in zip(a, b))

    A, B, C = dot(u1, u1), dot(u1, u2), dot(u2, u2)
    D, E, G = dot(u1, r), dot(u2, r), dot(r, r)

    # f(s, t) = A s^2 + C t^2 - 2 B s t - 2 D s + 2 E t + G
    def f(s, t):
        return A * s * s + C * t * t - 2 * B * s * t - 2 * D * s + 2 * E * t + G

    cands = []
    for s in (-h1, h1):  # minimise over t: d/dt = 2 C t - 2 B s + 2 E = 0
        t = (B * s - E) / C if C else F(0)
        cands.append(f(s, _clamp(t, -h2, h2)))
    for t in (-h2, h2):  # d/ds = 2 A s - 2 B t - 2 D = 0
        s = (B * t + D) / A if A else F(0)
        cands.append(f(_clamp(s, -h1, h1), t))
    det = A * C - B * B
    if det != 0:
        s = (C * D - B * E) / det
        t = (B * D - A * E) / det
        if -h1 <= s <= h1 and -h2 <= t <= h2:
            cands.append(f(s, t))
    m = min(cands)
    return math.sqrt(float(m)) if m > 0 else 0.0
