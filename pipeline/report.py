"""report.html: one self-contained page per run, from the schedule (pipeline.schedule).

Per critical point: a picture of the insertor (at the critical point's pose) and the container
near the contacts, with the contact points and normals of every combination, and friction cones
drawn as short line fans; plots of the wrench region in 2-D slices through the command wrench
(Fx-Fz, Fx-My, Fz-My, Mx-Mz); and a table of the combinations. Plots are inline SVG
(matplotlib, Agg back end), so the file needs nothing else to be read.
"""

from __future__ import annotations

import html
import io

import matplotlib
import numpy as np

from .polyhedron import Polyhedron

__all__ = ["render_report", "region_slice"]

SLICES = [(0, 2), (0, 4), (2, 4), (3, 5)]
LABELS = ["Fx (N)", "Fy (N)", "Fz (N)", "Mx (N m)", "My (N m)", "Mz (N m)"]


def region_slice(region: Polyhedron, center, i: int, j: int, half_width) -> np.ndarray | None:
    """The polygon ``{(a, b): region contains center + a e_i + b e_j}`` within ``|a|, |b| <=
    half_width`` (vertices in order, shape (k, 2)), or None when it has no interior there."""
    from scipy.spatial import HalfspaceIntersection

    if region.empty or region.eq_normals.shape[0]:
        return None
    N, d = region.normals, region.offsets - region.normals @ center
    G = np.column_stack([N[:, i], N[:, j]])
    hw = np.broadcast_to(np.asarray(half_width, dtype=float), (2,))
    G = np.vstack([G, np.eye(2), -np.eye(2)])
    d = np.concatenate([d, hw, hw])
    if np.any(d <= 1e-12):  # the centre is not strictly inside this slice
        return None
    try:
        hs = HalfspaceIntersection(np.column_stack([G, -d]), np.zeros(2))
    except Exception:  # qhull on a degenerate slice
        return None
    pts = hs.intersections
    c = pts.mean(axis=0)
    return pts[np.argsort(np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0]))]


def _svg(fig) -> str:
    buf = io.StringIO()
    # Text as SVG text, not glyph paths (smaller, faster); no bbox_inches="tight", which draws
    # the figure twice (the figures set their own layout). A fixed salt for the ids matplotlib
    # derives from each element's content (a random one by default), and no date: the same
    # schedule gives the same report. Equal ids in two inline SVGs come from equal content.
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "pipeline.report"}):
        fig.savefig(buf, format="svg", metadata={"Date": None})  # the same schedule, the same report
    text = buf.getvalue()
    return text[text.index("<svg"):]


class _Figures:
    """The report's two figures, made once and redrawn for every critical point: matplotlib's
    axes and ticks cost more to build than the data costs to draw (reusing them halves the
    report's drawing time on the square peg)."""

    def __init__(self, container):
        from matplotlib.figure import Figure
        from matplotlib.ticker import MaxNLocator
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        self.parts = Figure(figsize=(4.5, 4.5))
        # No layout engine: a 3-D tight box costs more than the drawing.
        self.ax3 = self.parts.add_axes((0.02, 0.02, 0.9, 0.9), projection="3d")
        self.tri_c = container.vertices[container.faces]
        self.ax3.add_collection3d(Poly3DCollection(self.tri_c * 1e3, alpha=0.12, facecolor="tab:gray", edgecolor="0.6",
                                                   linewidth=0.2))
        # Few ticks: matplotlib builds every tick as artists, the largest share of drawing time.
        for axis in (self.ax3.xaxis, self.ax3.yaxis, self.ax3.zaxis):
            axis.set_major_locator(MaxNLocator(4))
        self.ax3.set_xlabel("x (mm)")
        self.ax3.set_ylabel("y (mm)")
        self.ax3.set_zlabel("z (mm)")
        self.ax3.set_title("contacts (red: normals, orange: friction cones)", fontsize=8)
        self.drawn3 = []  # this critical point's artists
        self.slices = Figure(figsize=(3.0 * len(SLICES), 3.0))
        self.axes2 = self.slices.subplots(1, len(SLICES))
        # Fixed margins: a layout engine's tight boxes cost more than drawing the four slices.
        self.slices.subplots_adjust(left=0.06, right=0.99, bottom=0.17, top=0.86, wspace=0.42)
        for ax, (i, j) in zip(self.axes2, SLICES):
            ax.xaxis.set_major_locator(MaxNLocator(4))
            ax.yaxis.set_major_locator(MaxNLocator(4))
            ax.set_xlabel(LABELS[i])
            ax.set_ylabel(LABELS[j])
            ax.grid(alpha=0.3)
        self.drawn2 = []

    def parts_svg(self, point: dict, insertor) -> str:
        """The insertor at the critical point's pose in the container, with every combination's
        contact points, normals and friction cones."""
        from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

        for artist in self.drawn3:
            artist.remove()
        ax, tri_c = self.ax3, self.tri_c
        R = np.array(point["pose"]["rotation"])
        p = np.array(point["pose"]["translation"])
        tri_i = (insertor.vertices @ R.T + p)[insertor.faces]
        drawn = [ax.add_collection3d(Poly3DCollection(tri_i * 1e3, alpha=0.25, facecolor="tab:blue",
                                                      edgecolor="tab:blue", linewidth=0.2))]
        contacts = [c for combo in point["combinations"] for c in combo["contacts"]]
        lo = np.minimum(tri_i.reshape(-1, 3).min(axis=0), tri_c.reshape(-1, 3).min(axis=0))
        hi = np.maximum(tri_i.reshape(-1, 3).max(axis=0), tri_c.reshape(-1, 3).max(axis=0))
        if contacts:  # contact data is in the insertor frame: pose it into the container frame
            # Combinations share contacts: draw each (point, normal) once.
            data = np.unique(np.round(np.array([c["point"] + c["normal"] for c in contacts], dtype=float), 12), axis=0)
            pts_all = data[:, :3] @ R.T + p
            nrm_all = data[:, 3:] @ R.T
            size = float(np.max(hi - lo)) * 1e3
            L = 0.12 * size
            drawn.append(ax.scatter(*(pts_all * 1e3).T, color="tab:red", s=8))
            drawn.append(ax.quiver(*(pts_all * 1e3).T, *(nrm_all * L).T, color="tab:red", linewidth=0.8))
            mu = point.get("_mu", 0.25)
            fans = []
            for x, n in zip(pts_all, nrm_all):  # friction cone: a fan of 8 edges, one collection
                a = np.cross(n, [1, 0, 0]) if abs(n[0]) < 0.9 else np.cross(n, [0, 1, 0])
                a /= np.linalg.norm(a)
                b = np.cross(n, a)
                for phi in np.linspace(0, 2 * np.pi, 8, endpoint=False):
                    e = n + mu * (np.cos(phi) * a + np.sin(phi) * b)
                    fans.append(np.array([x, x + 0.6 * L * e / np.linalg.norm(e) * 1e-3]) * 1e3)
            drawn.append(ax.add_collection3d(Line3DCollection(fans, colors="tab:orange", linewidths=0.4)))
            c0 = pts_all.mean(axis=0) * 1e3
            lo, hi = (c0 - size / 2) * 1e-3, (c0 + size / 2) * 1e-3
        ax.set_xlim(lo[0] * 1e3, hi[0] * 1e3)
        ax.set_ylim(lo[1] * 1e3, hi[1] * 1e3)
        ax.set_zlim(lo[2] * 1e3, hi[2] * 1e3)
        self.drawn3 = drawn
        return _svg(self.parts)

    def slices_svg(self, region: Polyhedron, center, options: dict, title: str) -> str:
        """The region in 2-D slices through ``center`` (SLICES), the centre marked."""
        for artist in self.drawn2:
            artist.remove()
        drawn = []
        scale = [options["force_bound"]] * 3 + [options["torque_bound"]] * 3
        for ax, (i, j) in zip(self.axes2, SLICES):
            poly = region_slice(region, center, i, j, [scale[i], scale[j]])
            if poly is not None:
                drawn += ax.fill(center[i] + poly[:, 0], center[j] + poly[:, 1], color="tab:green", alpha=0.35,
                                 label="region")
            else:
                drawn.append(ax.text(0.5, 0.5, "no interior in this slice", ha="center", va="center",
                                     transform=ax.transAxes, fontsize=7))
            drawn += ax.plot([center[i]], [center[j]], marker="*", color="tab:red", markersize=10,
                             label="command wrench")
            ax.relim()
            ax.autoscale_view()
        drawn.append(self.axes2[0].legend(fontsize=6, loc="upper left"))
        self.slices.suptitle(title, fontsize=9)  # replaces the last one's text
        self.drawn2 = drawn
        return _svg(self.slices)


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


class Report:
    """The report built one critical point at a time, in any order (``pipeline run`` adds each
    point as its worker finishes, while the others still compute); :meth:`html` gives what
    :func:`render_report` gives for the whole schedule.

    Parameters
    ----------
    schedule : dict
        :func:`pipeline.schedule.schedule_to_dict` output; only its header fields (schema,
        version, conventions, options) are read here, the points come through :meth:`add`.
    insertor, container : Part
    name : str
    """

    def __init__(self, schedule: dict, insertor, container, *, name: str = ""):
        esc = html.escape
        self.insertor, self.figures, self.opts = insertor, _Figures(container), schedule["options"]
        opts = self.opts
        self.head = [
            f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Wrench schedule: {esc(name)}</title>",
            "<style>body{font-family:sans-serif;margin:2em;max-width:1400px}table{border-collapse:collapse;"
            "font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px}th{background:#eee}"
            ".verdict{font-weight:bold}section{border-top:2px solid #888;margin-top:2em}</style></head><body>",
            f"<h1>Wrench schedule: {esc(name)}</h1>",
            f"<p>Schema {esc(schedule['schema'])} {esc(schedule['version'])}. Wrenches "
            f"{esc(schedule['conventions']['wrench'])}, {esc(schedule['conventions']['frame'])} "
            f"{schedule['conventions']['reference']}. Friction mu = {opts['mu']}, f_min = {opts['f_min']} N, "
            f"f_max = {opts['f_max']} N; merge policy: {esc(opts['merge'])}.</p>"]
        self.sections = {}
        self.simulated = None

    def simulation(self, result: dict) -> None:
        """Add the section of ``pipeline simulate`` (:func:`pipeline.simulation.campaign.simulate_schedule`
        output): per critical point, the command's success, the baseline push's, the region
        agreement, and each command trial's outcome."""
        esc = html.escape

        def rate(part):
            r = part.get("rate")
            return "&ndash;" if r is None else f"{100 * r:.0f}% ({part.get('success', part.get('agree'))} of {part['meaningful']})"

        m = result["model"]
        rows = [f"<section id='simulation'><h2>Simulation (MuJoCo)</h2><p>The container as {m['container_pieces']} convex "
                f"slabs {m['slab_thickness'] * 1e3:.3g} mm thick, the insertor as {m['insertor_pieces']} convex "
                f"piece(s); surface error {m['surface_error']:.2g} m. Quasi-static: admittance about the reference "
                f"point, rotational length {m['rotational_length']:.3g} m; {result['campaign']['samples']} samples per "
                f"region, seed {result['campaign']['seed']}. A trial whose start pose MuJoCo did not realise is not "
                f"meaningful and counts for nothing.</p>",
                "<table class='simulation'><tr><th>s</th><th>command success (covered combinations)</th>"
                "<th>command, baseline criterion (all)</th><th>baseline push "
                f"({result['campaign']['push']:g} N)</th><th>inside agrees</th><th>outside agrees</th><th>far outside "
                "agrees</th><th>not meaningful</th><th>ms per trial</th></tr>"]
        for p in result["critical_points"]:
            s_ = p["summary"]
            per = s_["seconds_per_trial"]
            rows.append(f"<tr><td>{p['s']:.6f}</td><td>{rate(s_['command'])}</td><td>{rate(s_['command_all'])}</td>"
                        f"<td>{rate(s_['baseline'])}</td>"
                        f"<td>{rate(s_['inside'])}</td><td>{rate(s_['outside'])}</td><td>{rate(s_['far'])}</td>"
                        f"<td>{s_['not_meaningful']} of {s_['trials']}</td>"
                        f"<td>{'&ndash;' if per is None else f'{per * 1e3:.1f}'}</td></tr>")
        rows.append("</table>")
        for k, p in enumerate(result["critical_points"]):
            commands = [t for t in p["trials"] if t["kind"] == "command" and t["predicted"].get("covered")]
            if not commands:
                continue
            rows.append(f"<details><summary>Critical point {k}: the command at {len(commands)} covered "
                        f"combinations</summary><table><tr><th>combination</th><th>predicted</th><th>observed</th>"
                        f"<th>success</th><th>speed (um/s)</th><th>largest force (N)</th><th>lost</th></tr>")
            for t in commands:
                o = t["observed"]
                speed, force = o.get("speed"), o.get("largest_force")
                rows.append(f"<tr><td>{t['combination']}</td><td>{esc(t['predicted']['outcome'])}</td>"
                            f"<td>{esc(o['outcome'])}</td><td>{'' if t['success'] is None else ('yes' if t['success'] else 'no')}</td>"
                            f"<td>{'' if speed is None else f'{speed * 1e6:.3g}'}</td>"
                            f"<td>{'' if force is None else f'{force:.3g}'}</td>"
                            f"<td>{esc(str(o.get('lost', '')))}</td></tr>")
            rows.append("</table></details>")
        rows.append("</section>")
        self.simulated = rows

    def add(self, k: int, cp: dict) -> None:
        """Critical point ``k`` (an entry of the schedule's ``critical_points``)."""
        esc, opts, figures, insertor = html.escape, self.opts, self.figures, self.insertor
        parts = []
        cp = dict(cp, _mu=opts["mu"])
        wrench = cp["command_wrench"]
        verdict = cp["guarantee"].get("verdict", "none")
        parts.append(f"<section id='cp{k}'><h2>Critical point {k}: s = {cp['s']:.6f}</h2>")
        parts.append(f"<p>{esc(cp['event'])}. {len(cp['combinations'])} combinations: {len(cp['merged'])} merged, "
                     f"{len(cp['transient'])} transient.</p>")
        partial = cp.get("partial")
        missing = cp["guarantee"].get("incomplete")
        if missing:
            parts.append(f"<p class='verdict'>INCOMPLETE: {esc(missing)}; combinations may be missing, so no "
                         f"command wrench here is guaranteed.</p>")
        if cp["region"]["empty"]:
            parts.append(f"<p class='verdict'>The merged region is empty: combinations {cp['conflict']} conflict "
                         f"(a smallest conflicting set); {cp['consistent']} are consistent.</p>")
            if partial and partial["command_wrench"] is not None:
                parts.append(f"<p class='verdict'>Partial command wrench {np.round(partial['command_wrench'], 4).tolist()}"
                             f" for combinations {partial['covers']} (inside the wrench bound): "
                             f"{esc(partial['guarantee'].get('verdict', 'none'))}; it does not hold combinations "
                             f"{partial['uncovered']}.</p>")
        else:
            parts.append(f"<p class='verdict'>Command wrench {np.round(wrench, 4).tolist() if wrench else None}: "
                         f"{esc(verdict)} (robustness {cp['robustness']:.4g}).</p>")
        parts.append("<div class='figure parts'>" + figures.parts_svg(cp, insertor) + "</div>")
        region = Polyhedron.from_dict(cp["region"]) if not cp["region"]["empty"] else None
        center, title = wrench, "merged region, slices through the command wrench"
        if region is None and partial and partial["command_wrench"] is not None:  # the consistent subset instead
            region, center = Polyhedron.from_dict(partial["region"]), partial["command_wrench"]
            title = "partial command wrench's region, slices through it"
        if region is not None and center is not None:
            parts.append("<div class='figure slices'>" + figures.slices_svg(region, np.asarray(center), opts, title) + "</div>")
        parts.append("<table class='combinations'><tr><th>#</th><th>type</th><th>merged</th><th>dim</th>"
                     "<th>margin (m)</th><th>witness dq</th><th>facets</th><th>guarantee</th></tr>")
        verdicts = {g["index"]: g["verdict"] for g in cp["guarantee"].get("combinations", [])}
        for c in cp["combinations"]:
            merged = "yes" if c["index"] in cp["merged"] else "transient"
            parts.append(f"<tr><td>{c['index']}</td><td>{esc(c['type'])}</td><td>{merged}</td><td>{c['dim']}</td>"
                         f"<td>{c['margin']:.3g}</td><td>{np.round(c['witness'], 7).tolist()}</td>"
                         f"<td>{len(c['region']['normals'])}</td><td>{esc(verdicts.get(c['index'], ''))}</td></tr>")
        parts.append("</table></section>")
        self.sections[k] = parts

    def html(self) -> str:
        """The page, the points in order."""
        return "\n".join(self.head + (self.simulated or []) + [x for k in sorted(self.sections) for x in self.sections[k]]
                         + ["</body></html>"])

