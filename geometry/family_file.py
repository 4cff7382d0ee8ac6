"""Family files: versioned JSON (lossless) and SVG (exact cubic Bézier paths).

JSON (``*.families.json``) is the editable, lossless record of a
:class:`~geometry.families.FamilySet`; floats are written with Python's
shortest round-trip repr, so ``read_families(write_families(fs))`` reproduces
every value bit for bit. See ``FORMAT_NAME``/``FORMAT_VERSION`` and the README
section "Family files" for the schema.

SVG export draws every family's root and offsets as ``<path>`` elements whose
``d`` holds the exact cubic control points (``M``/``C``/``Z``, y flipped so the
picture is upright, units mm). The family JSON is embedded in ``<metadata>``,
so :func:`read_svg` can rebuild the set after knots or tangent handles of the
root paths were moved in a vector editor.

Any problem with a file raises :class:`geometry.errors.InputError` with the
path and a one-line reason. Units: mm and radians.
"""

from __future__ import annotations

import json
import math
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from geometry.bezier import Spline
from geometry.errors import InputError
from geometry.families import Family, FamilySet, KnotLink

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "familyset_to_dict",
    "familyset_content",
    "familyset_from_dict",
    "write_families",
    "read_families",
    "families_to_svg",
    "write_svg",
    "read_svg",
]

FORMAT_NAME = "fiberslice-families"
FORMAT_VERSION = 1
SVG_NS = "http://www.w3.org/2000/svg"
_META_ID = "fiberslice-families"


# ------------------------------------------------------------------------ JSON
def _floats(a) -> list:
    return [float(v) for v in np.asarray(a, dtype=float).ravel()]


def _family_to_dict(f: Family) -> dict:
    r = f.root
    return {
        "id": f.id,
        "closed": bool(r.closed),
        "spacing": float(f.spacing),
        "offsets": [int(k) for k in f.offsets],
        "tags": f.tags,
        "knots": [[float(x), float(y)] for x, y in r.knots],
        "angles": _floats(r.angles),
        "d_plus": _floats(r.d_plus),
        "d_minus": _floats(r.d_minus),
        "fixed_tangent": [int(i) for i in np.flatnonzero(r.fixed_tangent)],
        "fixed_knot": [int(i) for i in np.flatnonzero(r.fixed_knot)],
    }


def familyset_to_dict(fs: FamilySet) -> dict:
    """The JSON-ready dict of a family set (format ``fiberslice-families`` v1)."""
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "units": {"length": "mm", "angle": "rad"},
        "tags": fs.tags,
        "families": [_family_to_dict(f) for f in fs.families],
        "links": [{"a": [lk.a[0], int(lk.a[1])], "b": [lk.b[0], int(lk.b[1])], "reversed": bool(lk.reversed)}
                  for lk in fs.links],
    }


def familyset_content(fs: FamilySet, keep_tags: tuple[str, ...] = (), by_position: bool = False) -> dict:
    """:func:`familyset_to_dict` as a comparison key: without the set's tags, each family's tags cut to
    ``keep_tags`` (a missing one as None), and with ``by_position`` every family id (in links too)
    replaced by the family's index in the set, so sets that differ only in their names compare equal."""
    d = familyset_to_dict(fs)
    d.pop("tags", None)
    index = {f.id: i for i, f in enumerate(fs.families)} if by_position else {}
    for f in d["families"]:
        f["tags"] = {t: (f.get("tags") or {}).get(t) for t in keep_tags}
        f["id"] = index.get(f["id"], f["id"])
    for lk in d["links"]:
        lk["a"][0], lk["b"][0] = index.get(lk["a"][0], lk["a"][0]), index.get(lk["b"][0], lk["b"][0])
    return d


class _Bad(Exception):
    pass


def _need(obj: dict, key: str, kind, where: str):
    if key not in obj:
        raise _Bad(f"{where}: missing '{key}'")
    v = obj[key]
    if kind is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise _Bad(f"{where}: '{key}' must be a finite number")
        return float(v)
    if kind is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise _Bad(f"{where}: '{key}' must be an integer")
        return v
    if not isinstance(v, kind):
        raise _Bad(f"{where}: '{key}' must be a {kind.__name__ if isinstance(kind, type) else kind}")
    return v


def _number_array(v, shape_tail: tuple, where: str, key: str) -> np.ndarray:
    def ok(x):
        return not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x)

    if not isinstance(v, list):
        raise _Bad(f"{where}: '{key}' must be a list")
    if shape_tail:
        if not all(isinstance(p, list) and len(p) == shape_tail[0] and all(ok(x) for x in p) for p in v):
            raise _Bad(f"{where}: '{key}' must be a list of [x, y] pairs of finite numbers")
    elif not all(ok(x) for x in v):
        raise _Bad(f"{where}: '{key}' must be a list of finite numbers")
    return np.array(v, dtype=float).reshape((len(v),) + shape_tail)


def _index_list(v, n: int, where: str, key: str) -> np.ndarray:
    if not isinstance(v, list) or not all(isinstance(i, int) and not isinstance(i, bool) for i in v):
        raise _Bad(f"{where}: '{key}' must be a list of knot indices")
    bad = [i for i in v if not 0 <= i < n]
    if bad:
        raise _Bad(f"{where}: '{key}' has knot index {bad[0]} but the family has {n} knots")
    m = np.zeros(n, dtype=bool)
    m[v] = True
    return m


def _family_from_dict(d, i: int) -> Family:
    where = f"family {i}"
    if not isinstance(d, dict):
        raise _Bad(f"{where} must be an object")
    fid = _need(d, "id", str, where)
    where = f"family {fid!r}"
    closed = _need(d, "closed", bool, where)
    spacing = _need(d, "spacing", float, where)
    if not spacing > 0:
        raise _Bad(f"{where}: 'spacing' must be > 0 mm, got {spacing}")
    offsets = _need(d, "offsets", list, where)
    if not offsets or not all(isinstance(k, int) and not isinstance(k, bool) for k in offsets):
        raise _Bad(f"{where}: 'offsets' must be a non-empty list of integers")
    tags = d.get("tags", {})
    if not isinstance(tags, dict):
        raise _Bad(f"{where}: 'tags' must be an object")
    knots = _number_array(_need(d, "knots", list, where), (2,), where, "knots")
    n = len(knots)
    if n < 2:
        raise _Bad(f"{where}: needs at least 2 knots, got {n}")
    arrs = {}
    for key in ("angles", "d_plus", "d_minus"):
        arrs[key] = _number_array(_need(d, key, list, where), (), where, key)
        if len(arrs[key]) != n:
            raise _Bad(f"{where}: '{key}' has {len(arrs[key])} values for {n} knots")
    ft = _index_list(d.get("fixed_tangent", []), n, where, "fixed_tangent")
    fk = _index_list(d.get("fixed_knot", []), n, where, "fixed_knot")
    unknown = sorted(set(d) - {"id", "closed", "spacing", "offsets", "tags", "knots", "angles", "d_plus",
                               "d_minus", "fixed_tangent", "fixed_knot"})
    if unknown:
        raise _Bad(f"{where}: unknown key '{unknown[0]}'")
    root = Spline(knots, arrs["angles"], arrs["d_plus"], arrs["d_minus"], closed, ft, fk)
    return Family(root, spacing, tuple(offsets), fid, tags)


def familyset_from_dict(data, path: str | os.PathLike | None = None) -> FamilySet:
    """Validate and build a FamilySet from a parsed family-file dict; InputError on any problem."""
    try:
        if not isinstance(data, dict):
            raise _Bad("top level must be a JSON object")
        if data.get("format") != FORMAT_NAME:
            raise _Bad(f"not a family file ('format' must be '{FORMAT_NAME}')")
        version = _need(data, "version", int, "file")
        if version > FORMAT_VERSION or version < 1:
            raise _Bad(f"unsupported family file version {version} (this build reads 1..{FORMAT_VERSION})")
        units = data.get("units", {"length": "mm", "angle": "rad"})
        if units != {"length": "mm", "angle": "rad"}:
            raise _Bad("'units' must be {\"length\": \"mm\", \"angle\": \"rad\"}")
        tags = data.get("tags", {})
        if not isinstance(tags, dict):
            raise _Bad("'tags' must be an object")
        fams = [_family_from_dict(f, i) for i, f in enumerate(_need(data, "families", list, "file"))]
        ids = [f.id for f in fams]
        dup = sorted({x for x in ids if ids.count(x) > 1})
        if dup:
            raise _Bad(f"family id {dup[0]!r} is used twice")
        links = []
        for j, lk in enumerate(data.get("links", [])):
            where = f"link {j}"
            if not isinstance(lk, dict):
                raise _Bad(f"{where} must be an object")
            ends = []
            for key in ("a", "b"):
                e = _need(lk, key, list, where)
                if len(e) != 2 or not isinstance(e[0], str) or not isinstance(e[1], int) or isinstance(e[1], bool):
                    raise _Bad(f"{where}: '{key}' must be [family_id, knot_index]")
                ends.append((e[0], e[1]))
            rev = lk.get("reversed", False)
            if not isinstance(rev, bool):
                raise _Bad(f"{where}: 'reversed' must be true or false")
            links.append(KnotLink(ends[0], ends[1], rev))
        fs = FamilySet(fams, links, tags)
        fs.knot_groups()  # resolves the links: contradictory orientations raise here
        return fs
    except _Bad as err:
        raise InputError(path, str(err)) from None
    except (ValueError, KeyError) as err:
        raise InputError(path, f"invalid family data: {err}") from None


def write_families(path: str | os.PathLike, fs: FamilySet) -> Path:
    """Write ``fs`` as a family JSON file; returns the path. Values are stored exactly."""
    text = json.dumps(familyset_to_dict(fs), indent=1, allow_nan=False, sort_keys=False)
    p = Path(path)
    p.write_text(text + "\n", encoding="utf-8")
    return p


def read_families(path: str | os.PathLike) -> FamilySet:
    """Read a family JSON file; raises InputError(path, reason) for any problem."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise InputError(path, f"cannot read file: {err.strerror or err}") from None
    except UnicodeDecodeError:
        raise InputError(path, "not a UTF-8 text file") from None
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as err:
        raise InputError(path, f"not valid JSON: {err.msg} at line {err.lineno} column {err.colno}") from None
    except _Bad as err:
        raise InputError(path, str(err)) from None
    return familyset_from_dict(data, path)


def _reject_constant(name):
    raise _Bad(f"{name} is not allowed in a family file (values must be finite)")


# ------------------------------------------------------------------------- SVG
def _fmt(v: float) -> str:
    # repr is the shortest exact round-trip form; SVG number syntax accepts it.
    r = repr(float(v))
    return "0" if r == "-0.0" else r.removesuffix(".0") if r.endswith(".0") else r


def _path_d(spline: Spline) -> str:
    cp = spline.control_points().copy()
    cp[..., 1] = -cp[..., 1]  # SVG's y axis points down
    parts = [f"M {_fmt(cp[0, 0, 0])},{_fmt(cp[0, 0, 1])}"]
    for seg in cp:
        parts.append("C " + " ".join(f"{_fmt(x)},{_fmt(y)}" for x, y in seg[1:]))
    if spline.closed:
        parts.append("Z")
    return " ".join(parts)


def families_to_svg(fs: FamilySet, *, trim: bool = True, margin: float = 2.0, embed: bool = True) -> str:
    """SVG text of every family: root (``data-offset="root"``) and offsets as exact cubic paths.

    Offsets are trimmed where they would flip (``trim``) and drawn with
    stroke width = spacing at low opacity, so road coverage is visible; roots
    are thin red lines. Units mm (``width``/``height`` in mm, 1 user unit =
    1 mm), y flipped. With ``embed`` the family JSON goes into ``<metadata>``.
    """
    ET.register_namespace("", SVG_NS)
    paths = []
    allpts = []
    for f in fs.families:
        items = [("root", [f.root])]
        for k in f.offsets:
            if k == 0:
                continue
            items.append((str(k), f.offset_pieces(k) if trim else [f.offset(k)]))
        group = []
        for label, pieces in items:
            if not pieces:
                continue
            for p in pieces:
                allpts.append(p.control_points().reshape(-1, 2))
            d = " ".join(_path_d(p) for p in pieces)
            if label == "root":
                style = "fill:none;stroke:#d62728;stroke-width:0.1"
            else:
                style = f"fill:none;stroke:#1f3b73;stroke-opacity:0.35;stroke-width:{_fmt(f.spacing)}"
            group.append((label, d, style))
        paths.append((f, group))
    pts = np.concatenate(allpts) if allpts else np.zeros((1, 2))
    x0, x1 = pts[:, 0].min() - margin, pts[:, 0].max() + margin
    y0, y1 = -pts[:, 1].max() - margin, -pts[:, 1].min() + margin
    w, h = x1 - x0, y1 - y0
    svg = ET.Element(f"{{{SVG_NS}}}svg", {
        "version": "1.1",
        "width": f"{w:.6g}mm", "height": f"{h:.6g}mm",
        "viewBox": f"{x0:.6g} {y0:.6g} {w:.6g} {h:.6g}",
    })
    if embed:
        meta = ET.SubElement(svg, f"{{{SVG_NS}}}metadata", {"id": _META_ID})
        meta.text = json.dumps(familyset_to_dict(fs), allow_nan=False)
    for f, group in paths:
        g = ET.SubElement(svg, f"{{{SVG_NS}}}g", {"id": f"family-{f.id}", "data-family": f.id})
        for label, d, style in group:
            ET.SubElement(g, f"{{{SVG_NS}}}path", {
                "id": f"{f.id}.{'root' if label == 'root' else 'o' + label}",
                "data-family": f.id, "data-offset": label, "d": d, "style": style,
            })
    ET.indent(svg)
    return ET.tostring(svg, encoding="unicode", xml_declaration=True) + "\n"


def write_svg(path: str | os.PathLike, fs: FamilySet, **kw) -> Path:
    """Write :func:`families_to_svg` to ``path``; returns the path."""
    p = Path(path)
    p.write_text(families_to_svg(fs, **kw), encoding="utf-8")
    return p


_TOKEN = re.compile(r"[MmCcLlHhVvZz]|[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _parse_path(d: str) -> list[tuple[np.ndarray, bool]]:
    """Subpaths of an SVG path as ((S,4,2) cubic control points, closed). M/C/L/H/V/Z, abs or rel."""
    toks = _TOKEN.findall(d)
    rest = _TOKEN.sub("", d).replace(",", "").strip()
    if rest:
        raise _Bad(f"unsupported path data near {rest[:20]!r} (only M, C, L, H, V, Z are read)")
    subpaths: list = []
    segs: list = []
    cur = np.zeros(2)
    start = np.zeros(2)
    i = 0
    cmd = None

    def nums(k):
        nonlocal i
        vals = toks[i:i + k]
        if len(vals) < k or any(v.isalpha() for v in vals):
            raise _Bad("truncated path data")
        i += k
        return np.array([float(v) for v in vals])

    def flush(closed):
        if segs:
            subpaths.append((np.array(segs), closed))
        segs.clear()

    while i < len(toks):
        if toks[i].isalpha():
            cmd = toks[i]
            i += 1
            if cmd in "Zz":
                if segs and np.linalg.norm(cur - start) > 1e-9 * (1 + np.abs(start).max()):
                    segs.append([cur, cur + (start - cur) / 3, cur + 2 * (start - cur) / 3, start.copy()])
                flush(True)
                cur = start.copy()
                continue
        elif cmd is None:
            raise _Bad("path data must start with M")
        rel = cmd.islower()
        c = cmd.upper()
        base = cur if rel else np.zeros(2)
        if c == "M":
            flush(False)
            cur = base + nums(2)
            start = cur.copy()
            cmd = "l" if rel else "L"  # further pairs are implicit line-tos
        elif c == "C":
            v = nums(6).reshape(3, 2) + base
            segs.append([cur.copy(), v[0], v[1], v[2]])
            cur = v[2]
        elif c == "L":
            p = base + nums(2)
            segs.append([cur.copy(), cur + (p - cur) / 3, cur + 2 * (p - cur) / 3, p])
            cur = p
        elif c in "HV":
            v = nums(1)[0]
            p = cur.copy()
            if c == "H":
                p[0] = (cur[0] if rel else 0.0) + v
            else:
                p[1] = (cur[1] if rel else 0.0) + v
            segs.append([cur.copy(), cur + (p - cur) / 3, cur + 2 * (p - cur) / 3, p])
            cur = p
        else:
            raise _Bad(f"unsupported path command {cmd!r}")
    flush(False)
    return subpaths


_TF = re.compile(r"(matrix|translate|scale)\s*\(([^)]*)\)")


def _transform(text: str | None) -> np.ndarray:
    """3×3 matrix of an SVG transform attribute (matrix/translate/scale only)."""
    m = np.eye(3)
    if not text:
        return m
    if _TF.sub("", text).strip(" ,"):
        raise _Bad(f"unsupported transform {text!r} (only matrix, translate, scale)")
    for name, args in _TF.findall(text):
        a = [float(v) for v in re.split(r"[\s,]+", args.strip()) if v]
        if name == "matrix" and len(a) == 6:
            t = np.array([[a[0], a[2], a[4]], [a[1], a[3], a[5]], [0, 0, 1]])
        elif name == "translate" and len(a) in (1, 2):
            t = np.array([[1, 0, a[0]], [0, 1, a[1] if len(a) == 2 else 0.0], [0, 0, 1]])
        elif name == "scale" and len(a) in (1, 2):
            t = np.diag([a[0], a[1] if len(a) == 2 else a[0], 1.0])
        else:
            raise _Bad(f"bad transform {name}({args})")
        m = m @ t
    return m


def _walk(el, mat, out):
    mat = mat @ _transform(el.get("transform"))
    if el.tag == f"{{{SVG_NS}}}path" or el.tag == "path":
        out.append((el, mat))
    for child in el:
        _walk(child, mat, out)


def read_svg(path: str | os.PathLike, template: FamilySet | None = None, *, tol: float = 1e-6) -> FamilySet:
    """Rebuild a FamilySet from an SVG written by :func:`write_svg` after knots/handles moved.

    Only the root paths (``data-offset="root"``) are read; offsets are derived
    again. Everything else (spacing, offsets, links, tags, fixed flags) comes
    from ``template`` or, if None, from the family JSON embedded in the SVG.
    Each root must keep its segment count; a handle moved off its knot's
    tangent line is projected back onto the bisector of the two handles;
    fixed tangents keep their angle, and a fixed knot that moved is an error.
    Shared knots: the copy that changed wins (two different changes are an
    error). Raises InputError(path, reason).
    """
    try:
        try:
            tree = ET.parse(path)
        except OSError as err:
            raise _Bad(f"cannot read file: {err.strerror or err}")
        except ET.ParseError as err:
            raise _Bad(f"not valid XML: {err}")
        root_el = tree.getroot()
        if template is None:
            meta = next((e for e in root_el.iter() if e.get("id") == _META_ID), None)
            if meta is None or not (meta.text or "").strip():
                raise _Bad("no embedded family data; pass the family file as template")
            try:
                template = familyset_from_dict(json.loads(meta.text), path)
            except json.JSONDecodeError as err:
                raise _Bad(f"embedded family data is not valid JSON: {err.msg}")
        found = []
        _walk(root_el, np.eye(3), found)
        roots: dict[str, tuple] = {}
        for el, mat in found:
            if el.get("data-offset") != "root" and not (el.get("id") or "").endswith(".root"):
                continue
            fid = el.get("data-family") or (el.get("id") or "")[: -len(".root")]
            if fid in roots:
                raise _Bad(f"family {fid!r} has two root paths")
            roots[fid] = (el.get("d") or "", mat)
        fams = []
        changed = []
        for f in template.families:
            if f.id not in roots:
                raise _Bad(f"no root path for family {f.id!r}")
            d, mat = roots[f.id]
            subs = _parse_path(d)
            if len(subs) != 1:
                raise _Bad(f"family {f.id!r}: root path must be one subpath, found {len(subs)}")
            cp, closed = subs[0]
            h = np.concatenate([cp.reshape(-1, 2), np.ones((cp.size // 2, 1))], axis=1) @ mat.T
            cp = h[:, :2].reshape(cp.shape)
            cp[..., 1] = -cp[..., 1]
            if closed != f.closed:
                raise _Bad(f"family {f.id!r}: root path is {'closed' if closed else 'open'}, "
                           f"the family is {'closed' if f.closed else 'open'}")
            if cp.shape[0] != f.root.n_segments:
                raise _Bad(f"family {f.id!r}: root path has {cp.shape[0]} segments, the family "
                           f"{f.root.n_segments}; only knot/tangent moves can be read back")
            scale = tol * max(1.0, float(np.abs(cp).max()))
            try:
                new = Spline.from_control_points(cp, closed, tol=scale, project=True,
                                                 fixed_tangent=f.root.fixed_tangent, fixed_knot=f.root.fixed_knot)
            except ValueError as err:
                raise _Bad(f"family {f.id!r}: {err}")
            old = f.root
            # Keep exact template values where the drawing did not change them
            # (the SVG text is exact, so unchanged means equal to ~1 ulp).
            same_k = np.all(np.abs(new.knots - old.knots) <= scale, axis=1)
            new.knots[same_k] = old.knots[same_k]
            moved_fixed = np.flatnonzero(~same_k & old.fixed_knot)
            if moved_fixed.size:
                raise _Bad(f"family {f.id!r}: knot {int(moved_fixed[0])} is fixed but was moved")
            old_cp = old.control_points()
            same_cp = np.all(np.abs(cp - old_cp) <= scale, axis=2)  # (S,4)
            a = np.arange(old.n_segments)
            b = (a + 1) % old.n_knots
            ok_plus = np.ones(old.n_knots, bool)
            ok_minus = np.ones(old.n_knots, bool)
            ok_plus[a] = same_cp[:, 1] & same_cp[:, 0]
            ok_minus[b] = same_cp[:, 2] & same_cp[:, 3]
            same_h = ok_plus & ok_minus & same_k
            for arr in ("angles", "d_plus", "d_minus"):
                getattr(new, arr)[same_h] = getattr(old, arr)[same_h]
            ft = old.fixed_tangent & ~same_h
            if ft.any():
                # A fixed tangent keeps its direction; the handles are projected onto it.
                n = old.tangents()
                out_h = np.zeros((old.n_knots, 2))
                in_h = np.zeros((old.n_knots, 2))
                out_h[a] = cp[:, 1] - cp[:, 0]
                in_h[b] = cp[:, 3] - cp[:, 2]
                new.angles[ft] = old.angles[ft]
                new.d_plus[ft] = np.sum(out_h[ft] * n[ft], axis=1)
                new.d_minus[ft] = np.sum(in_h[ft] * n[ft], axis=1)
            if not old.closed:  # unused end handles: keep what the file had
                new.d_minus[0] = old.d_minus[0]
                new.d_plus[-1] = old.d_plus[-1]
            changed += [(f.id, int(k)) for k in np.flatnonzero(~same_h)]
            fams.append(f.with_root(new))
        out = FamilySet(fams, list(template.links), dict(template.tags))
        _check_conflicts(out, changed)
        return out.synchronize(changed)
    except _Bad as err:
        raise InputError(path, str(err)) from None


def _check_conflicts(fs: FamilySet, changed: list[tuple[str, int]]) -> None:
    """Two copies of one shared knot edited differently cannot both win."""
    ch = set(changed)
    for group in fs.knot_groups():
        edited = [(fid, k, rev) for fid, k, rev in group if (fid, k) in ch]
        if len(edited) < 2:
            continue
        pos = [fs.family(fid).root.knots[k] for fid, k, _ in edited]
        if any(np.abs(p - pos[0]).max() > 1e-9 * (1 + np.abs(pos[0]).max()) for p in pos[1:]):
            a, b = edited[0], edited[1]
            raise _Bad(f"shared knot edited differently in family {a[0]!r} (knot {a[1]}) "
                       f"and family {b[0]!r} (knot {b[1]})")
