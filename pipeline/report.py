"""report.html: one self-contained page per run, read by an engineer in a minute.

From the top: a summary table (one row per critical point: where it is, what happens there, the
command in newtons and newton millimetres with the push-in direction, its verdict, how many of
the anticipated contact states it covers and, after ``pipeline simulate``, how often it worked
in simulation); a plot of the insertion depth along the trajectory with the critical points
marked, and of the command force and torque along it; then, per critical point, a 3-D view
zoomed on the contact region with the contacts coloured by type, wrench slices in N and N mm
(the merged command region shaded, the command marked, the bound box drawn), why the command is
not predicted to cover every state and what to change, and the contact states grouped by type
with their details folded away. Figures are inline SVG (matplotlib, Agg back end), so the file
needs nothing else to be read, and the same schedule gives the same bytes.

Insertion depth: the distance travelled along the insertion past the first critical point
(first contact), millimetres.
"""

from __future__ import annotations

import html
import io
import re

import matplotlib
import numpy as np

from .polyhedron import Polyhedron
from .recovery import sequenced

__all__ = ["render_report", "region_slice", "Report"]

SLICES = [(0, 2), (0, 4), (2, 4), (3, 5)]
UNITS = ["N", "N", "N", "N mm", "N mm", "N mm"]
NAMES = ["Fx", "Fy", "Fz", "Mx", "My", "Mz"]
TO_DISPLAY = np.array([1.0, 1.0, 1.0, 1e3, 1e3, 1e3])  # N, N m -> N, N mm
CONTACT_COLOURS = {"vertex-face": "tab:red", "face-vertex": "tab:purple", "edge-edge": "tab:green",
                   "circle-surface": "tab:orange", "surface-circle": "tab:brown"}

esc = html.escape


def region_slice(region: Polyhedron, center, i: int, j: int, half_width=None, *, lo=None, hi=None) -> np.ndarray | None:
    """The polygon ``{(a, b): region contains center + a e_i + b e_j}`` (vertices in order, shape
    (k, 2)), within ``|a|, |b| <= half_width`` or within ``lo <= (a, b) <= hi``; None when it has
    no interior there."""
    from scipy.spatial import ConvexHull, HalfspaceIntersection
    from scipy.optimize import linprog

    if region.empty or region.eq_normals.shape[0]:
        return None
    N, d = region.normals, region.offsets - region.normals @ np.asarray(center, dtype=float)
    G = np.column_stack([N[:, i], N[:, j]])
    if lo is None:
        hw = np.broadcast_to(np.asarray(half_width, dtype=float), (2,))
        lo, hi = -hw, hw
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    G = np.vstack([G, np.eye(2), -np.eye(2)])
    d = np.concatenate([d, hi, -lo])
    scale = np.linalg.norm(G, axis=1)
    keep = scale > 1e-15
    G, d = G[keep] / scale[keep, None], d[keep] / scale[keep]
    if not np.all(np.isfinite(d)):
        return None
    # An interior point: the Chebyshev centre of the slice (the command may lie outside it).
    res = linprog(np.r_[0.0, 0.0, -1.0], A_ub=np.column_stack([G, np.ones(len(G))]), b_ub=d,
                  bounds=[(None, None), (None, None), (0, None)], method="highs")
    if res.status != 0 or res.x[2] <= 1e-9 * max(1.0, float(np.abs(d).max())):
        return None
    try:
        hs = HalfspaceIntersection(np.column_stack([G, -d]), res.x[:2])
        pts = hs.intersections[ConvexHull(hs.intersections).vertices]
    except Exception:  # qhull on a degenerate slice
        return None
    c = pts.mean(axis=0)
    return pts[np.argsort(np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0]))]


def _clip(tri: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Triangles (t, 3, 3) cut to the box ``lo <= x <= hi`` (trimesh's plane slicing, six planes)."""
    from trimesh.intersections import slice_faces_plane

    tri = tri[np.all((tri.max(axis=1) >= lo) & (tri.min(axis=1) <= hi), axis=1)]
    if len(tri) == 0:
        return tri
    V, F = tri.reshape(-1, 3), np.arange(3 * len(tri)).reshape(-1, 3)
    for k in range(3):
        for sign, bound in ((1.0, lo), (-1.0, hi)):
            n = np.zeros(3)
            n[k] = sign
            V, F = slice_faces_plane(V, F, n, bound)[:2]
            if len(F) == 0:
                return np.zeros((0, 3, 3))
    return np.asarray(V)[np.asarray(F)]


def _svg(fig) -> str:
    buf = io.StringIO()
    # Text as SVG text, not glyph paths (smaller, faster); a fixed salt for the ids matplotlib
    # derives from each element's content, and no date: the same schedule gives the same report.
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "pipeline.report"}):
        fig.savefig(buf, format="svg", metadata={"Date": None})
    text = buf.getvalue()
    return text[text.index("<svg"):]


def _num(x, fmt: str = ".3g", missing: str = "&ndash;") -> str:
    return missing if x is None else format(float(x), fmt)


def _level_cell(level) -> str:
    """The level step of a recovery, one cell: press, stiffness, the tilt it ends within."""
    if not level:
        return "none (clearance unknown)"
    press = float(np.linalg.norm(np.asarray(level["wrench"][:3], dtype=float)))
    return f"{press:.3g}, {level['stiffness']:.3g}, {level['tilt'] * 1e3:.3g}"


def _centre_cell(centre) -> str:
    """The centring step of a recovery, one cell: lateral drive, first step, travel limit."""
    if not centre:
        return "none"
    return f"{centre['drive']:.3g}, {centre['step'] * 1e6:.3g}, {centre['limit'] * 1e6:.3g}"


def _vector(v, scale: float = 1.0, fmt: str = ".3g") -> str:
    return "[" + ", ".join(format(float(x) * scale + 0.0, fmt) for x in v) + "]"


def _push_direction(cp: dict) -> np.ndarray | None:
    """The insertion direction in the insertor frame (unit), from the point's twist and pose."""
    v = np.asarray(cp["twist"][:3], dtype=float)
    if np.linalg.norm(v) == 0:
        return None
    R = np.asarray(cp["pose"]["rotation"], dtype=float)
    u = R.T @ v
    return u / np.linalg.norm(u)


def _axis_words(u) -> str:
    k = int(np.argmax(np.abs(u)))
    if abs(abs(u[k]) - 1.0) < 1e-6:
        return f"{'+' if u[k] > 0 else '&minus;'}{'xyz'[k]} of the insertor"
    return f"{_vector(u, fmt='.3f')} in the insertor frame"


def _event_words(cp: dict, k: int, n: int) -> str:
    """The critical point's event in words: contacts appearing and ending, and what the states do."""
    m = re.match(r"enter: (.*); leave: (.*)", cp.get("event", ""))
    words = []
    if m:
        enter, leave = m.group(1), m.group(2)

        def total(text):
            return sum(int(x) for x in re.findall(r"(\d+) ", text)) if text != "none" else 0

        if total(enter):
            words.append(f"{total(enter)} feature pairs come into contact ({enter})")
        if total(leave):
            words.append(f"{total(leave)} leave contact ({leave})")
    else:
        words.append(cp.get("event", ""))
    modes = [c.get("mode") for c in cp["combinations"]]
    if k == 0:
        words.insert(0, "first contact")
    blocked = set(cp.get("blocked") or [])
    if blocked and len(blocked) == len(modes):
        words.append("every state is BLOCKED short of the goal (resting on a face ahead of the insertor)")
    elif blocked:
        words.append(f"{len(blocked)} states BLOCKED short of the goal")
    elif modes and all(m_ == "seating" for m_ in modes):
        words.append("every state is seated: the insertion ends here")
    elif k == n - 1 and modes and any(m_ == "seating" for m_ in modes):
        words.append("seated (some states still sliding)")
    return "; ".join(words) or "no change of contacts"


def _contact_count(kind: str):
    """Sort key of a combination type ("1 edge-edge + 2 vertex-face"): its contacts, then its name."""
    return sum(int(x) for x in re.findall(r"(\d+) ", kind)), kind


def _states_words(n: int) -> str:
    return f"{n} contact state" + ("" if n == 1 else "s")


_ADVICE = [
    (r"more than f_max", "a contact would press harder than f_max: command a smaller push, or raise forces.f_max "
                         "if the parts can take it"),
    (r"slide backwards|jammed|would not move along", "friction holds the insertor (jamming): push with a smaller "
                                                     "sideways force or torque, lower the friction (lubricant) or "
                                                     "add a chamfer"),
    (r"slip sideways", "a sliding contact would drift sideways: a smaller lateral component, or a larger "
                       "schedule.slip_angle if drift is acceptable"),
    (r"static contact .* would slip", "a contact meant to stay put would slip: press harder along the insertion, "
                                      "or seat the part with a smaller sideways force"),
    (r"moves away|free", "the insertor would leave its contacts: press along the insertion"),
    (r"no consistent set", "no set of pressing contacts balances the command: the state cannot persist under it"),
]


def _is_face(combo: dict) -> bool:
    """A face state of :mod:`pipeline.contacts.faces`: three samples of one circle on one surface."""
    surfaces = [c.get("surface") for c in combo.get("contacts", [])]
    keys = {(c.get("type"), tuple(s_.get("elements", ()))) for c, s_ in zip(combo.get("contacts", []), surfaces) if s_}
    return len(surfaces) >= 3 and all(surfaces) and len(keys) == 1


def _why(cp: dict) -> list[str]:
    """Why the command is not predicted to cover every state, in words, with what to change."""
    out = []
    verdict = cp["guarantee"].get("verdict", "none")
    if cp.get("command_note"):
        out.append(esc(cp["command_note"]))
    if cp.get("reason") and not cp["combinations"]:
        out.append("No contact state here: " + esc(cp["reason"]) + ".")
    deg = cp.get("degenerate") or {}
    if deg.get("count") or deg.get("unrealised"):
        res = _num((cp.get("resolution") or {}).get("resolution"), ".2g")
        bits = ([f"{deg['count']} combinations have margins below the model's resolution ({res} m)"]
                if deg.get("count") else []) + \
               ([f"{deg['unrealised']} could not be realised as poses that close their contacts"]
                if deg.get("unrealised") else [])
        out.append(" and ".join(bits) + ": they are not distinct states and are not counted.")
    blocked = cp.get("blocked") or []
    if blocked:
        face = sum(1 for c in cp["combinations"] if c["index"] in set(blocked) and _is_face(c))
        out.append(f"BLOCKED: {_states_words(len(blocked))} rest on a face ahead of the insertor short of the goal"
                   + (f" ({face} of them its end face on the face beside the opening, after a lateral error above "
                      f"the clearance)" if face else "")
                   + ": in the model the command holds them within f_max and no force command brings the part in "
                     "from there (the model counts the insertor pivoting about its support as bounded; where the "
                     "clearance lets it tip into the opening, as a sharp round peg beside its hole does in "
                     "simulation, it may go in: pipeline simulate --errors plays such errors out). To change: a "
                     "chamfer on the insertor or the opening, or errors within the clearance.")
    shares = cp.get("shares")
    if shares:
        out.append(f"Weighed by how often the robot meets them (errors drawn uniformly in the perturbation box and "
                   f"settled to the nearest configuration without overlap, {shares['samples']} samples): the "
                   f"command covers the states of {shares['covered']:.1%} of the errors; {shares['uncovered']:.1%} "
                   f"end in states it does not cover, {shares['free']:.1%} touch nothing here and "
                   f"{shares['other']:.1%} end in sets that are not distinct states (below the resolution or "
                   f"outside the box).")
    if verdict in ("predicted", "no anticipated state"):
        return out
    share_of = {c["index"]: c.get("share") for c in cp["combinations"]}
    reasons = {}
    for g in cp["guarantee"].get("combinations", []):
        if g["verdict"] != "predicted" and g.get("reason"):
            key = re.sub(r"contact \d+", "a contact", g["reason"])
            key = re.sub(r"[\d.]+(e-?\d+)? N,", "more", key)
            reasons.setdefault(key, []).append(g)
    for key, items in sorted(reasons.items(), key=lambda kv: -len(kv[1])):
        advice = next((a for pattern, a in _ADVICE if re.search(pattern, key)), None)
        part = sum(share_of.get(g.get("index"), None) or 0.0 for g in items) if shares else None
        text = (f"{_states_words(len(items))} not covered"
                + (f" ({part:.1%} of the errors)" if part is not None else "") + f": {esc(items[0]['reason'])}")
        if len(items) > 1:
            text += " (the first of them)"
        out.append(text + (f". To change: {esc(advice)}." if advice else "."))
    expl = cp.get("explanation") or []
    if expl and verdict != "predicted":
        by = {}
        for e in expl:
            by.setdefault(e["combination"], []).append(e)
        words = []
        for combo, rows in list(by.items())[:4]:
            kinds = ", ".join(sorted({f"contact {r['contact']}: {r['kind']}" if r["contact"] >= 0 else r["kind"]
                                      for r in rows}))
            words.append(f"state {combo} ({rows[0]['mode']}) needs {kinds}")
        out.append("The merged command regions conflict: " + "; ".join(esc(w) for w in words) +
                   ". No single wrench satisfies these rows together.")
    if cp["guarantee"].get("incomplete"):
        out.append(f"INCOMPLETE: {esc(cp['guarantee']['incomplete'])}; states may be missing, so the verdict "
                   "cannot be 'predicted'.")
    return out


def _covered_region(cp: dict):
    """For the slices: the intersection of the command regions that contain the command (the
    covered states it carries with every contact pressing as planned; a state whose command
    keeps some contact below ``f_min`` is covered by its predicted outcome but lies outside its
    own region), or the paper's merged region for schedules without command regions. Also how
    many states the region is made of, and how many covered states are carried otherwise."""
    covered = set(cp.get("covers", []))
    w = np.asarray(cp["command_wrench"], dtype=float)
    inside, other = [], 0
    for c in cp["combinations"]:
        r = c.get("command_region")
        if c["index"] not in covered or not r:
            continue
        N = np.asarray(r["normals"], dtype=float).reshape(-1, 6)
        d = np.asarray(r["offsets"], dtype=float)
        scale = np.maximum(np.abs(d), 1.0)
        if not (r.get("eq_normals") or []) and np.all(N @ w <= d + 1e-9 * scale):
            inside.append((N, d))
        else:
            other += 1
    if not inside:
        if any(c.get("command_region") for c in cp["combinations"]):
            return None, 0, other
        empty = cp["region"]["empty"]
        return (None if empty else Polyhedron.from_dict(cp["region"])), len(cp.get("merged", [])), 0
    return Polyhedron(np.vstack([N for N, _ in inside]), np.concatenate([d for _, d in inside])), len(inside), other


class _Figures:
    """The report's figures, made once and redrawn for every critical point: matplotlib's axes
    and ticks cost more to build than the data costs to draw."""

    def __init__(self, container):
        from matplotlib.figure import Figure
        from matplotlib.ticker import MaxNLocator

        self.container = container
        self.tri_c = container.vertices[container.faces]
        self.parts = Figure(figsize=(6.5, 6.0))
        self.ax3 = self.parts.add_axes((0.0, 0.0, 0.92, 0.94), projection="3d")
        for axis in (self.ax3.xaxis, self.ax3.yaxis, self.ax3.zaxis):
            axis.set_major_locator(MaxNLocator(4))
        self.ax3.set_xlabel("x (mm)")
        self.ax3.set_ylabel("y (mm)")
        self.ax3.set_zlabel("z (mm)")
        self.drawn3 = []
        self.slices = Figure(figsize=(3.3 * len(SLICES), 3.4))
        self.axes2 = self.slices.subplots(1, len(SLICES))
        self.slices.subplots_adjust(left=0.06, right=0.99, bottom=0.2, top=0.84, wspace=0.45)
        for ax, (i, j) in zip(self.axes2, SLICES):
            ax.xaxis.set_major_locator(MaxNLocator(4))
            ax.yaxis.set_major_locator(MaxNLocator(4))
            ax.ticklabel_format(useOffset=False, style="plain")
            ax.set_xlabel(f"{NAMES[i]} ({UNITS[i]})")
            ax.set_ylabel(f"{NAMES[j]} ({UNITS[j]})")
            ax.grid(alpha=0.3)
        self.drawn2 = []

    def parts_svg(self, point: dict, insertor) -> str:
        """The insertor at the critical point's pose in the container, zoomed on the contacts,
        each contact point and normal coloured by its type."""
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        for artist in self.drawn3:
            artist.remove()
        ax = self.ax3
        R = np.array(point["pose"]["rotation"])
        p = np.array(point["pose"]["translation"])
        tri_i = (insertor.vertices @ R.T + p)[insertor.faces]
        contacts = {}
        for combo in point["combinations"]:
            for c in combo["contacts"]:
                key = tuple(np.round(np.r_[c["point"], c["normal"]], 12))
                contacts.setdefault(key, c["type"])
        size = float(np.ptp(insertor.vertices, axis=0).max())
        if contacts:
            data = np.array(list(contacts))
            pts = data[:, :3] @ R.T + p
            centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            half = max(0.6 * float(np.ptp(pts, axis=0).max()), 0.15 * size)
        else:  # no state: the insertor's leading part
            flat = tri_i.reshape(-1, 3)
            centre, half = flat.min(axis=0) + 0.5 * np.ptp(flat, axis=0), 0.6 * size
        lo, hi = centre - half, centre + half

        drawn = [ax.add_collection3d(Poly3DCollection(_clip(self.tri_c, lo, hi) * 1e3, alpha=0.10,
                                                      facecolor="tab:gray", edgecolor="0.55", linewidth=0.25)),
                 ax.add_collection3d(Poly3DCollection(_clip(tri_i, lo, hi) * 1e3, alpha=0.22, facecolor="tab:blue",
                                                      edgecolor="tab:blue", linewidth=0.25))]
        if contacts:
            kinds = np.array(list(contacts.values()))
            nrm = data[:, 3:] @ R.T
            L = 0.35 * half * 1e3
            for kind, colour in CONTACT_COLOURS.items():
                sel = kinds == kind
                if not sel.any():
                    continue
                drawn.append(ax.scatter(*(pts[sel] * 1e3).T, color=colour, s=14, depthshade=False,
                                        label=f"{kind} ({int(sel.sum())})"))
                drawn.append(ax.quiver(*(pts[sel] * 1e3).T, *(nrm[sel] * L).T, color=colour, linewidth=0.9))
            drawn.append(ax.legend(loc="upper left", fontsize=7, title="contact points and normals",
                                   title_fontsize=7))
        ax.set_xlim(lo[0] * 1e3, hi[0] * 1e3)
        ax.set_ylim(lo[1] * 1e3, hi[1] * 1e3)
        ax.set_zlim(lo[2] * 1e3, hi[2] * 1e3)
        where = "the contacts" if contacts else "the insertor (no contact state here)"
        ax.set_title(f"insertor (blue) in the container (grey), {2 * half * 1e3:.3g} mm around {where}", fontsize=8)
        self.drawn3 = drawn
        return _svg(self.parts)

    def slices_svg(self, region: Polyhedron | None, center, options: dict, title: str) -> str:
        """Slices of ``region`` through ``center`` (SLICES), in N and N mm, with the bound box."""
        from matplotlib.patches import Rectangle

        for artist in self.drawn2:
            artist.remove()
        drawn = []
        center = np.asarray(center, dtype=float)
        bound = np.array([options["force_bound"]] * 3 + [options["torque_bound"]] * 3)
        for ax, (i, j) in zip(self.axes2, SLICES):
            s = TO_DISPLAY[[i, j]]
            c = center[[i, j]]
            poly = None if region is None else region_slice(region, center, i, j, lo=-bound[[i, j]] - c,
                                                            hi=bound[[i, j]] - c)
            box = Rectangle((-bound[i] * s[0], -bound[j] * s[1]), 2 * bound[i] * s[0], 2 * bound[j] * s[1], fill=False,
                            linestyle="--", edgecolor="0.4", linewidth=0.8, label="bound")
            drawn.append(ax.add_patch(box))
            extent = [c * s]
            if poly is not None:
                shape = (c + poly) * s
                drawn += ax.fill(shape[:, 0], shape[:, 1], color="tab:green", alpha=0.35, label="region")
                extent.append(shape)
            else:
                drawn.append(ax.text(0.5, 0.92, "region does not meet this plane", ha="center", va="center",
                                     transform=ax.transAxes, fontsize=7))
            drawn += ax.plot([c[0] * s[0]], [c[1] * s[1]], marker="*", color="tab:red", markersize=11,
                             linestyle="none", label="command")
            pts = np.vstack(extent)
            span = np.maximum(np.ptp(pts, axis=0), 0.2 * bound[[i, j]] * s)
            mid = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            lo_v = np.maximum(mid - 0.65 * span, -1.08 * bound[[i, j]] * s)
            hi_v = np.minimum(mid + 0.65 * span, 1.08 * bound[[i, j]] * s)
            ax.set_xlim(lo_v[0], hi_v[0])
            ax.set_ylim(lo_v[1], hi_v[1])
        drawn.append(self.axes2[0].legend(fontsize=6, loc="lower left"))
        self.slices.suptitle(title, fontsize=9)
        self.drawn2 = drawn
        return _svg(self.slices)


def _overview_svg(points: list) -> str:
    """Insertion depth against s with the critical points marked; the command along the trajectory."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 3.2))
    a, b, c = fig.subplots(1, 3)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.17, top=0.88, wspace=0.35)
    s = np.array([p["s"] for p in points])
    speed = np.array([np.linalg.norm(p["twist"][:3]) for p in points])  # metres per unit s
    s0 = s[0]
    grid = np.linspace(0.0, 1.0, 101)
    depth = (grid - s0) * speed.mean() * 1e3
    a.plot(grid, depth, color="tab:blue", linewidth=1.2)
    a.axhline(0.0, color="0.6", linewidth=0.6)
    a.plot(s, (s - s0) * speed * 1e3, "o", color="tab:red", label="critical points")
    for k, (x, y) in enumerate(zip(s, (s - s0) * speed * 1e3)):
        a.annotate(str(k), (x, y), textcoords="offset points", xytext=(4, -10), fontsize=7)
    a.set_xlabel("s")
    a.set_ylabel("insertion depth past first contact (mm)")
    a.set_title("trajectory", fontsize=9)
    a.legend(fontsize=7, loc="upper left")
    W = np.array([p["command_wrench"] if p["command_wrench"] is not None else [np.nan] * 6 for p in points], float)
    for k, colour in zip(range(3), ("tab:red", "tab:green", "tab:blue")):
        b.plot(s, W[:, k], "o-", color=colour, label=NAMES[k], markersize=4)
        c.plot(s, W[:, 3 + k] * 1e3, "o-", color=colour, label=NAMES[3 + k], markersize=4)
    b.set_title("command force", fontsize=9)
    c.set_title("command torque (about the reference point)", fontsize=9)
    b.set_ylabel("N")
    c.set_ylabel("N mm")
    for ax in (b, c):
        ax.set_xlabel("s")
        ax.set_xlim(-0.02, 1.02)
        ax.axhline(0.0, color="0.6", linewidth=0.6)
        ax.legend(fontsize=7)
        ax.ticklabel_format(useOffset=False, style="plain")
    a.set_xlim(-0.02, 1.02)
    return _svg(fig)


def render_report(schedule: dict, insertor, container, *, name: str = "") -> str:
    """The report as one HTML string (inline SVG figures, no external files).

    Parameters
    ----------
    schedule : dict
        :func:`pipeline.schedule.schedule_to_dict` output.
    insertor, container : Part
        For the pictures (the container with its clearance, if any).
    """
    report = Report(schedule, insertor, container, name=name)
    for k, cp in enumerate(schedule["critical_points"]):
        report.add(k, cp)
    return report.html()


_STYLE = ("body{font-family:sans-serif;margin:2em;max-width:1400px;color:#222}table{border-collapse:collapse;"
          "font-size:12px}td,th{border:1px solid #ccc;padding:3px 7px;vertical-align:top}th{background:#eee}"
          "table.summary td{font-size:13px}.verdict{font-weight:bold}.ok{color:#176117}.warn{color:#8a4b00}"
          "section{border-top:2px solid #888;margin-top:2em}details{margin:0.4em 0}summary{cursor:pointer}"
          ".note{color:#555;font-size:12px}")


class Report:
    """The report built one critical point at a time, in any order (``pipeline run`` adds each
    point as its worker finishes); :meth:`html` gives what :func:`render_report` gives.

    Parameters
    ----------
    schedule : dict
        :func:`pipeline.schedule.schedule_to_dict` output; only its header fields are read here,
        the points come through :meth:`add`.
    insertor, container : Part
    name : str
    """

    def __init__(self, schedule: dict, insertor, container, *, name: str = ""):
        self.insertor, self.figures, self.opts = insertor, _Figures(container), schedule["options"]
        self.name = name
        self.schema = (schedule["schema"], schedule["version"], schedule["conventions"])
        self.points = {}
        self.sections = {}
        self.simulated = None
        self.sim_rates = {}

    # -- simulation ------------------------------------------------------------------------------

    def simulation(self, result: dict) -> None:
        """Add the section of ``pipeline simulate`` and its success rates in the summary."""

        def rate(part):
            r = part.get("rate")
            got = part.get("success", part.get("agree"))
            return "&ndash;" if r is None else f"{100 * r:.0f}% ({got} of {part['meaningful']})"

        from .simulation.campaign import versus

        def pair(summary, which):
            got = versus(summary, which)
            return "&ndash;" if got is None else f"{rate(got[0])} / {rate(got[1])}"

        m = result["model"]
        self.sim_rates = {round(p["s"], 9): p["summary"]["command"] for p in result["critical_points"]}
        rows = [f"<section id='simulation'><h2>Simulation (MuJoCo)</h2><p class='note'>The container as "
                f"{m['container_pieces']} convex slabs {m['slab_thickness'] * 1e3:.3g} mm thick, the insertor as "
                f"{m['insertor_pieces']} convex piece(s); surface error {m['surface_error']:.2g} m. Quasi-static: "
                f"admittance about the reference point, rotational length {m['rotational_length'] * 1e3:.3g} mm; "
                f"{result['campaign']['samples']} samples per region, seed {result['campaign']['seed']}. A trial "
                "whose start pose MuJoCo did not realise is not meaningful and counts for nothing.</p>",
                "<table class='simulation'><tr><th>s</th><th>command success (covered states)</th>"
                "<th>command, baseline criterion (all)</th><th>baseline push "
                f"({result['campaign']['push']:g} N)</th><th>inside agrees</th><th>outside agrees</th><th>far outside "
                "agrees</th><th>blocked states brought in: sequence / push as long</th><th>all states, strict: command "
                "(sequence where blocked) / push</th><th>not meaningful</th>"
                "<th>ms per trial</th></tr>"]
        for p in result["critical_points"]:
            s_ = p["summary"]
            per = s_["seconds_per_trial"]
            rows.append(f"<tr><td>{p['s']:.6f}</td><td>{rate(s_['command'])}</td><td>{rate(s_['command_all'])}</td>"
                        f"<td>{rate(s_['baseline'])}</td><td>{rate(s_['inside'])}</td><td>{rate(s_['outside'])}</td>"
                        f"<td>{rate(s_['far'])}</td><td>{pair(s_, 'blocked')}</td><td>{pair(s_, 'strict')}</td>"
                        f"<td>{s_['not_meaningful']} of {s_['trials']}</td>"
                        f"<td>{_num(None if per is None else per * 1e3, '.1f')}</td></tr>")
        rows.append("</table>")
        for k, p in enumerate(result["critical_points"]):
            commands = [t for t in p["trials"] if t["kind"] == "command" and t["predicted"].get("covered")]
            if not commands:
                continue
            rows.append(f"<details><summary>Critical point {k}: the command at {len(commands)} covered "
                        f"states</summary><table><tr><th>state</th><th>predicted</th><th>observed</th>"
                        f"<th>success</th><th>speed (mm/s)</th><th>largest force (N)</th><th>contacts lost</th></tr>")
            for t in commands:
                o = t["observed"]
                success = "&ndash;" if t["success"] is None else ("yes" if t["success"] else "no")
                lost = o.get("lost") or []
                rows.append(f"<tr><td>{t['combination']}</td><td>{esc(t['predicted']['outcome'])}</td>"
                            f"<td>{esc(o['outcome'])}</td><td>{success}</td>"
                            f"<td>{_num(None if o.get('speed') is None else o['speed'] * 1e3)}</td>"
                            f"<td>{_num(o.get('largest_force'))}</td>"
                            f"<td>{esc(', '.join(map(str, lost))) if lost else 'none'}</td></tr>")
            rows.append("</table></details>")
        errors = [(p["s"], p["errors"]["summary"]) for p in result["critical_points"] if p.get("errors")]
        if errors:
            def of(k, n):
                return "&ndash;" if not n else f"{100 * k / n:.0f}% ({k} of {n})"

            rows.append("<h3>Random errors</h3><p class='note'>Errors drawn uniformly from each critical point's box, "
                        "each played out as a robot following the schedule would: the command from a start that "
                        "touches nothing; at a stall on something ahead, the recovery whose signature is nearest the "
                        "reaction, and its sequence. Compared from the same start for as long: the command alone and "
                        f"the {result['campaign']['push']:g} N push (docs/simulation.md).</p>"
                        "<table class='simulation'><tr><th>s</th><th>errors (meaningful)</th><th>in under the "
                        "schedule</th><th>the command alone</th><th>the sequence, where run</th><th>for as long: the "
                        "command alone</th><th>for as long: the push</th></tr>")
            for s_, e in errors:
                m = e["meaningful"]
                rows.append(f"<tr><td>{s_:.6f}</td><td>{e['errors']} ({m})</td><td>{of(e['in'], m)}</td>"
                            f"<td>{of(e['command'], m)}</td><td>{of(e['sequence'], e['sequence_run'])}</td>"
                            f"<td>{of(e['command_long'], m)}</td><td>{of(e['push'], m)}</td></tr>")
            rows.append("</table>")
        rows.append("</section>")
        self.simulated = rows

    # -- critical points ------------------------------------------------------------------------

    def add(self, k: int, cp: dict, section: list | None = None) -> None:
        """Critical point ``k`` (an entry of the schedule's ``critical_points``), with its
        :meth:`section` when made already (in a worker process), else made now."""
        self.points[k] = dict(cp)
        self.sections[k] = self.section(k, cp) if section is None else list(section)

    def section(self, k: int, cp: dict) -> list:
        """The HTML of critical point ``k`` (its figures drawn on the report's reused figures),
        a list of fragments; the report's points and sections are unchanged (:meth:`add`
        stores them)."""
        opts, figures = self.opts, self.figures
        cp = dict(cp)
        parts = [f"<section id='cp{k}'><h2>Critical point {k}: s = {cp['s']:.6f}</h2>"]
        wrench = cp["command_wrench"]
        verdict = cp["guarantee"].get("verdict", "none")
        n = len(cp["combinations"])
        covered = len(cp.get("covers", cp.get("merged", [])))
        if wrench is not None:
            W = np.asarray(wrench, dtype=float)
            u = _push_direction(cp)
            push = "" if u is None else f"; {W[:3] @ u:.3g} N along the insertion ({_axis_words(u)})"
            cover = f"it covers {covered} of {_states_words(n)}" if n else "no contact state to cover"
            parts.append(f"<p class='verdict'>Command: force {_vector(W[:3])} N, torque {_vector(W[3:], 1e3)} N mm"
                         f"{push}. Verdict: {esc(verdict)}; {cover}.</p>")
        else:
            parts.append(f"<p class='verdict warn'>No command wrench at this point. Verdict: {esc(verdict)}.</p>")
        why = _why(cp)
        if why:
            parts.append("<ul>" + "".join(f"<li>{w}</li>" for w in why) + "</ul>")
        recs = [r for r in cp.get("recoveries") or () if sequenced(r)]
        if recs:
            rows = "".join(f"<tr><td>{r['combination']}</td><td>{r['distance'] * 1e6:.3g}</td>"
                           + (f"<td>{_vector(r['twist'][:3])}</td><td>{_vector(r['twist'][3:])}</td>"
                              f"<td>{_vector(r['wrench'][:3])}</td><td>{_vector(r['wrench'][3:], 1e3)}</td>"
                              if r.get("wrench") is not None else
                              "<td colspan='4'>no slide: its error is within the resolution</td>")
                           + f"<td>{_vector(r['signature'][:3], fmt='.2f')} / {_vector(r['signature'][3:], 1e3, fmt='.2f')}"
                           f"</td><td>{_level_cell(r.get('level'))}</td><td>{_centre_cell(r.get('centre'))}</td></tr>"
                           for r in recs)
            levelled = any(r.get("level") for r in recs)
            parts.append(f"<details><summary>Command sequence: {len(recs)} blocked state(s) with a recovery (slide "
                         "back towards the nominal pose, pressing on the face, "
                         + ("then level it, holding the nominal orientation while pressing, " if levelled else "")
                         + ("and if it stalls on the face search for the opening, stepping away from where "
                            "it rests (the reaction's centre of pressure) along two axes, each step halved "
                            "where it reverses, "
                            if any(r.get("centre") for r in recs) else "")
                         + "then the command)</summary>"
                         "<table><tr><th>state</th><th>slide (um)</th><th>slide direction v</th><th>w (per m)</th>"
                         "<th>force (N)</th><th>torque (N mm)</th><th>reaction signature: force / torque (mm), per newton</th>"
                         "<th>level: press (N), stiffness (N m/rad), until within (mrad)</th>"
                         "<th>search: lateral drive (N), first step (um), up to (um)</th></tr>"
                         f"{rows}</table></details>")
        parts.append("<div class='figure parts'>" + figures.parts_svg(cp, self.insertor) + "</div>")
        if wrench is not None and n:
            region, used, other = _covered_region(cp)
            caption = (f"Shaded: the wrenches, in each plane through the command (the other four components at the "
                       f"command's values), that keep every contact of the {_states_words(used)} whose command "
                       "regions contain the command pressing and moving as planned"
                       + (f"; {other} more covered states are carried with some contacts touching below f_min, "
                          "which the command does not promise to keep" if other else "")
                       + ". Star: the command. Dashed: the bound box, where it is in view.")
            parts.append("<div class='figure slices'>" + figures.slices_svg(region, np.asarray(wrench), opts,
                                                                         "wrench slices through the command")
                         + f"<p class='note'>{caption}</p></div>")
        parts.append(self._states_table(cp))
        parts.append("</section>")
        return parts

    def _states_table(self, cp: dict) -> str:
        """The contact states grouped by type, each group's details folded away."""
        if not cp["combinations"]:
            return "<p>No contact state above the model's resolution at this point.</p>"
        outcome = {g["index"]: g for g in cp["guarantee"].get("combinations", [])}
        groups = {}
        for c in cp["combinations"]:
            groups.setdefault(c["type"], []).append(c)
        shared = cp.get("shares") is not None  # each state's share of the perturbation box, where estimated
        out = [f"<h3>Contact states ({len(cp['combinations'])})</h3><table class='groups'><tr><th>contacts</th>"
               "<th>states</th><th>sliding</th><th>seating</th><th>predicted under the command</th>"
               + ("<th>share of the errors (covered / all)</th>" if shared else "") + "</tr>"]
        for kind in sorted(groups, key=_contact_count):
            cs = groups[kind]
            ok = sum(outcome.get(c["index"], {}).get("verdict") == "predicted" for c in cs)
            seat = sum(c.get("mode") == "seating" for c in cs)
            share = ""
            if shared:
                every = sum(c.get("share") or 0.0 for c in cs)
                held = sum(c.get("share") or 0.0 for c in cs if outcome.get(c["index"], {}).get("verdict") == "predicted")
                share = f"<td>{held:.1%} / {every:.1%}</td>"
            out.append(f"<tr><td>{esc(kind)}</td><td>{len(cs)}</td><td>{len(cs) - seat}</td><td>{seat}</td>"
                       f"<td>{ok} of {len(cs)}</td>{share}</tr>")
        out.append("</table>")
        for kind in sorted(groups, key=_contact_count):
            cs = groups[kind]
            out.append(f"<details><summary>{esc(kind)}: {_states_words(len(cs))}</summary>"
                       "<table class='combinations'><tr><th>state</th><th>mode</th><th>margin (um)</th>"
                       "<th>witness dp (um)</th><th>witness dw (mrad)</th><th>region facets</th>"
                       "<th>under the command</th><th>in the necessary region</th></tr>")
            for c in cs:
                g = outcome.get(c["index"], {})
                pred = "predicted" if g.get("verdict") == "predicted" else (g.get("reason") or g.get("verdict") or
                                                                            "&ndash;")
                nec = {True: "yes", False: "no"}.get(g.get("necessary"), "&ndash;")
                facets = len((c.get("command_region") or c["region"])["normals"])
                w = np.asarray(c["witness"], dtype=float)
                out.append(f"<tr><td>{c['index']}</td><td>{esc(str(c.get('mode') or '&ndash;'))}</td>"
                           f"<td>{c['margin'] * 1e6:.3g}</td><td>{_vector(w[:3], 1e6)}</td>"
                           f"<td>{_vector(w[3:], 1e3)}</td><td>{facets}</td><td>{esc(pred)}</td><td>{nec}</td></tr>")
            out.append("</table></details>")
        return "".join(out)

    # -- the page --------------------------------------------------------------------------------

    def _summary(self) -> list[str]:
        keys = sorted(self.points)
        points = [self.points[k] for k in keys]
        rows = ["<h2>Summary</h2><table class='summary'><tr><th>#</th><th>s</th><th>depth (mm)</th>"
                "<th>event</th><th>command force (N)</th><th>command torque (N mm)</th><th>push in</th>"
                "<th>verdict</th><th>coverage</th><th>simulated success</th></tr>"]
        s0 = points[0]["s"] if points else 0.0
        for k, cp in zip(keys, points):
            speed = float(np.linalg.norm(cp["twist"][:3]))
            depth = (cp["s"] - s0) * speed * 1e3
            W = cp["command_wrench"]
            u = _push_direction(cp)
            if W is None:
                force = torque = push = "no command"
            else:
                W = np.asarray(W, dtype=float)
                force, torque = _vector(W[:3]), _vector(W[3:], 1e3)
                push = "&ndash;" if u is None else f"{W[:3] @ u:.3g} N along {_axis_words(u)}"
            n = len(cp["combinations"])
            cov = f"{len(cp.get('covers', cp.get('merged', [])))} / {n}" if n else "no states"
            slid = sum(sequenced(r) for r in cp.get("recoveries") or ())
            if slid:
                cov += f"; {slid} blocked with a recovery"
            sim = self.sim_rates.get(round(cp["s"], 9))
            sim_text = ("&ndash;" if sim is None or sim.get("rate") is None
                        else f"{100 * sim['rate']:.0f}% ({sim['success']} of {sim['meaningful']})")
            verdict = cp["guarantee"].get("verdict", "none")
            cls = "ok" if verdict == "predicted" else "warn"
            rows.append(f"<tr><td><a href='#cp{k}'>{k}</a></td><td>{cp['s']:.4f}</td><td>{depth:.3g}</td>"
                        f"<td>{esc(_event_words(cp, k, len(points)))}</td><td>{force}</td><td>{torque}</td>"
                        f"<td>{push}</td><td class='{cls}'>{esc(verdict)}</td><td>{cov}</td><td>{sim_text}</td></tr>")
        rows.append("</table><p class='note'>Depth: distance travelled along the insertion past the first critical "
                    "point (first contact). Coverage: contact states the command is predicted to carry through "
                    "(progress, or held at a seating state) over the states anticipated at the point, and the "
                    "blocked ones with a recovery (the command sequence). Verdicts: "
                    "predicted (every state), partly predicted (some), no anticipated state (none above the "
                    "model's resolution: a plain push).</p>")
        if points:
            rows.append("<div class='figure overview'>" + _overview_svg(points) + "</div>")
        return rows

    def html(self) -> str:
        """The page, the points in order."""
        schema, version, conv = self.schema
        o = self.opts
        head = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Wrench schedule: {esc(self.name)}</title>",
                f"<style>{_STYLE}</style></head><body>", f"<h1>Wrench schedule: {esc(self.name)}</h1>",
                f"<p class='note'>Schema {esc(schema)} {esc(version)}. Wrenches [Fx, Fy, Fz, Mx, My, Mz] in the "
                f"insertor frame, torques about {_vector(conv['reference'], 1e3)} mm (shown in N mm). Friction "
                f"mu = {o['mu']}, contact forces between f_min = {_num(o['f_min'])} N and f_max = "
                f"{_num(o['f_max'])} N; command bound {o['force_bound']:g} N and {o['torque_bound'] * 1e3:g} N mm "
                f"per component; merge: {esc(str(o['merge']))}.</p>"]
        return "\n".join(head + self._summary() + (self.simulated or [])
                         + [x for k in sorted(self.sections) for x in self.sections[k]] + ["</body></html>"])
