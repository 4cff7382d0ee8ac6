"""The fixed-format line writer: X Y Z I J 3 decimals, E 5 decimals, F integer (mm/min), so identical
inputs give identical bytes; travels (retract, lift, G0, lower, unretract), tool changes, paths as G1 or
G2/G3. :data:`LINE_ROUNDING` and :data:`ARC_ROUNDING` (mm) are the part of ``chord_tolerance`` kept in
reserve for the output rounding.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cam.gcode.arcs import fit_arcs
from cam.gcode.polylines import simplify_polyline
from cam.process import Process


# Output rounding (3 decimals) moves a vertex by up to 0.0007 mm and an arc, through its rounded start
# and I J, by up to 0.0015 mm: the fits keep that much of chord_tolerance in reserve, so the path as
# printed stays within chord_tolerance of the plan.
LINE_ROUNDING = 0.0008  # mm
ARC_ROUNDING = 0.0015   # mm


def _f(v: float, nd: int) -> str:
    # Formatting rounds the exact binary value half to even, as round() does, so this is
    # f"{round(v, nd):.{nd}f}" without the second rounding, and with no minus sign on a zero.
    s = f"{v:.{nd}f}"
    return s if s[0] != "-" or s.strip("-0.") else s[1:]


def _xy(p: Sequence[float]) -> str:
    return f"X{_f(p[0], 3)} Y{_f(p[1], 3)}"


class _Writer:
    def __init__(self, process: Process):
        self.p = process
        self.lines: list[str] = []
        self.relative = process.process.relative_e
        self.e = 0.0          # E register value (absolute mode) / running total (relative mode)
        self.pos: np.ndarray | None = None   # last XY (placed), mm
        self.z: float | None = None
        self.feed: float | None = None
        self.e_per_mm = 0.0
        self.tool: int | None = None  # active tool (two-tool machines)

    def emit(self, line: str) -> None:
        self.lines.append(line)

    def e_word(self, delta: float) -> str:
        old, new = self.e, self.e + delta
        self.e = new
        if self.relative:
            return f"E{_f(round(new, 5) - round(old, 5), 5)}"
        return f"E{_f(new, 5)}"

    def f_word(self, speed: float) -> str:
        feed = round(speed * 60.0)
        if feed == self.feed:
            return ""
        self.feed = feed
        return f" F{feed:d}"

    def g0_z(self, z: float) -> None:
        self.emit(f"G0 Z{_f(z, 3)}{self.f_word(self.p.process.z_speed)}")
        self.z = z


_TOOL_KEYS = ("tools", "tool_change_gcode", "tool_order")


def _tool_change(w: _Writer, tool: int, z_top: float) -> None:
    """``machine.tool_change_gcode`` from ``w.tool`` to ``tool`` at the current position, then G92 E0 in
    absolute E. The previous tool stays retracted as it was (its next unretract restores it) and the
    new one starts unretracted; position and feed count as unknown, so the next travel lifts, moves and
    lowers explicitly."""
    mach = w.p.machine
    new, old = mach.tools[tool], mach.tools[w.tool]
    x, y = (w.pos if w.pos is not None else (0.0, 0.0))
    z = w.z if w.z is not None else z_top
    w.emit(f"; tool change T{w.tool} -> T{tool} ({new.role})")
    w.emit(w.p.render(mach.tool_change_gcode, tool=tool, previous_tool=w.tool, temperature=_num(new.temperature),
                      standby_temperature=_num(old.standby_temperature), x=_f(x, 3), y=_f(y, 3),
                      z=_f(z, 3)).strip("\n"))
    if not w.p.process.relative_e:
        w.emit("G92 E0")
        w.e = 0.0
    w.tool, w.pos, w.z, w.feed = tool, None, None, None


def _num(v: float) -> int | float:
    return int(v) if float(v).is_integer() else v


def _travel(w: _Writer, target: np.ndarray, z_top: float, retracted: bool) -> float:
    """Retract (already done by the strand end when ``retracted``), lift, move, lower, unretract."""
    pp = w.p.process
    first = w.pos is None
    d = 0.0 if first else float(np.linalg.norm(target - w.pos))
    if first or d > 5e-4 or w.z != z_top:
        up = max(z_top, w.z if w.z is not None else z_top) + pp.travel_lift
        if first or pp.travel_lift > 0 or up != w.z:
            w.g0_z(up)
        w.emit(f"G0 {_xy(target)}{w.f_word(pp.travel_speed)}")
        if w.z != z_top:
            w.g0_z(z_top)
    if retracted:
        w.emit(f"G1 {w.e_word(pp.retraction_length)}{w.f_word(pp.retraction_speed)}")
    w.pos = np.asarray(target, dtype=float)
    return d


def _emit_path(w: _Writer, pts: np.ndarray, arcs: bool, tol: float, speed: float,
               simple: np.ndarray | None = None) -> float:
    """G1 (or G2/G3) moves along ``pts`` from the current position; returns the emitted XY length.
    ``simple``: ``simplify_polyline(pts, tol - LINE_ROUNDING)`` if already computed (G1 only)."""
    if len(pts) < 2:
        return 0.0
    if not arcs:
        if simple is None:
            simple = simplify_polyline(pts, tol - LINE_ROUNDING)
        total = _emit_lines(w, simple, speed)
        w.pos = np.asarray(pts[-1], dtype=float)
        return total
    total = 0.0
    moves = fit_arcs(pts, tol - ARC_ROUNDING)
    start = np.asarray(w.pos if w.pos is not None else pts[0], dtype=float)
    for mv in moves:
        if mv.length <= 0.0:
            continue
        e = w.e_word(mv.length * w.e_per_mm)
        if mv.center is None:
            w.emit(f"G1 {_xy(mv.end)} {e}{w.f_word(speed)}")
        else:
            # I J relative to the start as printed (rounded), so firmware sees a consistent radius
            sx, sy = round(float(start[0]), 3), round(float(start[1]), 3)
            i, j = mv.center[0] - sx, mv.center[1] - sy
            w.emit(f"{'G3' if mv.ccw else 'G2'} {_xy(mv.end)} I{_f(i, 3)} J{_f(j, 3)} {e}{w.f_word(speed)}")
        start = np.asarray(mv.end)
        total += mv.length
    w.pos = np.asarray(pts[-1], dtype=float)
    return total


def _emit_lines(w: _Writer, simple: np.ndarray, speed: float) -> float:
    """One G1 per segment of the decimated polyline ``simple`` (mm); returns their length.

    The writer's e_word, f_word and _xy inlined: a plan has tens of thousands of these lines, and the
    calls were most of the G-code's time. The same strings and the same running E as those give.
    """
    seg = np.linalg.norm(np.diff(simple, axis=0), axis=1).tolist()
    ends = simple[1:].tolist()
    per, e, total, lines = w.e_per_mm, w.e, 0.0, w.lines
    relative = w.relative
    for (x, y), ln in zip(ends, seg):
        if ln <= 0.0:
            continue
        new = e + ln * per
        ew = f"E{_f(round(new, 5) - round(e, 5), 5)}" if relative else f"E{_f(new, 5)}"
        e = w.e = new
        lines.append(f"G1 X{_f(x, 3)} Y{_f(y, 3)} {ew}{w.f_word(speed)}")
        total += ln
    return total
