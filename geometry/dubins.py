"""Dubins paths: the shortest planar paths between two poses whose curvature never exceeds 1/R.

A pose is a point and a heading (x, y, θ), mm and radians. Dubins (1957) showed the shortest such path
is one of six *words*: three pieces, each a left arc (L), a right arc (R) of radius R, or a straight (S):
LSL, RSR, LSR, RSL, RLR, LRL. The closed forms below are Shkel & Lumelsky's (2001). Every word is a
path a fiber of minimum turning radius R can follow; :func:`dubins_words` gives all that exist, shortest
first, so a caller can take the first that also meets its own constraints (stays in the part, crosses no
road).

Units: mm, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_TWO_PI = 2.0 * math.pi
WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")


def _mod(a: float) -> float:
    return a - _TWO_PI * math.floor(a / _TWO_PI)


@dataclass(frozen=True)
class DubinsPath:
    """One Dubins word from ``start``: its letters and the length of each piece, mm."""

    start: tuple[float, float, float]
    radius: float
    word: str
    lengths: tuple[float, float, float]

    @property
    def length(self) -> float:
        """Total length, mm."""
        return float(sum(self.lengths))

    def sample(self, step: float) -> tuple[np.ndarray, np.ndarray]:
        """Points (N, 2) mm and unit tangents (N, 2) every ≤ ``step`` mm along the path, both ends included."""
        x, y, th = self.start
        pts, tans = [np.array([[x, y]])], [np.array([[math.cos(th), math.sin(th)]])]
        R = self.radius
        for letter, ell in zip(self.word, self.lengths):
            if ell <= 0.0:
                continue
            n = max(1, math.ceil(ell / step))
            s = np.linspace(0.0, ell, n + 1)[1:]
            if letter == "S":
                px, py = x + s * math.cos(th), y + s * math.sin(th)
                ang = np.full_like(s, th)
            else:
                sign = 1.0 if letter == "L" else -1.0
                ang = th + sign * s / R
                # centre of the turning circle, R to the left (L) or right (R) of the heading
                cx, cy = x - sign * R * math.sin(th), y + sign * R * math.cos(th)
                px, py = cx + sign * R * np.sin(ang), cy - sign * R * np.cos(ang)
            pts.append(np.column_stack([px, py]))
            tans.append(np.column_stack([np.cos(ang), np.sin(ang)]))
            x, y, th = float(px[-1]), float(py[-1]), float(ang[-1])
        return np.vstack(pts), np.vstack(tans)

    def end(self) -> tuple[float, float, float]:
        """The pose the path arrives in (x, y mm, θ radians in [0, 2π))."""
        pts, tans = self.sample(max(self.length, 1e-9))
        return float(pts[-1, 0]), float(pts[-1, 1]), _mod(math.atan2(tans[-1, 1], tans[-1, 0]))


def _word(word: str, d: float, a: float, b: float) -> tuple[float, float, float] | None:
    """Normalised piece lengths (t, p, q) of ``word`` (arcs in radians, the straight in units of R), or None."""
    sa, sb, ca, cb = math.sin(a), math.sin(b), math.cos(a), math.cos(b)
    cab = math.cos(a - b)
    if word == "LSL":
        p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb)
        if p2 < 0:
            return None
        tmp = math.atan2(cb - ca, d + sa - sb)
        return _mod(-a + tmp), math.sqrt(p2), _mod(b - tmp)
    if word == "RSR":
        p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa)
        if p2 < 0:
            return None
        tmp = math.atan2(ca - cb, d - sa + sb)
        return _mod(a - tmp), math.sqrt(p2), _mod(-b + tmp)
    if word == "LSR":
        p2 = -2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb)
        if p2 < 0:
            return None
        p = math.sqrt(p2)
        tmp = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        return _mod(-a + tmp), p, _mod(-_mod(b) + tmp)
    if word == "RSL":
        p2 = d * d - 2.0 + 2.0 * cab - 2.0 * d * (sa + sb)
        if p2 < 0:
            return None
        p = math.sqrt(p2)
        tmp = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        return _mod(a - tmp), p, _mod(b - tmp)
    if word == "RLR":
        tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0
        if abs(tmp) > 1.0:
            return None
        p = _mod(_TWO_PI - math.acos(tmp))
        t = _mod(a - math.atan2(ca - cb, d - sa + sb) + p / 2.0)
        return t, p, _mod(a - b - t + p)
    if word == "LRL":
        tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0
        if abs(tmp) > 1.0:
            return None
        p = _mod(_TWO_PI - math.acos(tmp))
        t = _mod(-a - math.atan2(ca - cb, d + sa - sb) + p / 2.0)
        return t, p, _mod(_mod(b) - a - t + p)
    raise ValueError(f"unknown Dubins word {word!r}")


def dubins_words(start, end, radius: float) -> list[DubinsPath]:
    """Every Dubins word from pose ``start`` to pose ``end`` (x, y mm, θ rad) at turning radius ``radius``
    (mm, > 0), shortest first."""
    if not radius > 0:
        raise ValueError(f"radius must be > 0 mm, not {radius}")
    x0, y0, t0 = (float(v) for v in start)
    x1, y1, t1 = (float(v) for v in end)
    dx, dy = x1 - x0, y1 - y0
    d = math.hypot(dx, dy) / radius
    phi = math.atan2(dy, dx) if d > 0 else 0.0
    a, b = _mod(t0 - phi), _mod(t1 - phi)
    out = []
    for word in WORDS:
        tpq = _word(word, d, a, b)
        if tpq is None:
            continue
        out.append(DubinsPath((x0, y0, t0), radius, word, tuple(float(v) * radius for v in tpq)))
    out.sort(key=lambda p: p.length)
    return out
