"""Command-line interface: argument parsing and printing only; the work is in the library.

``pipeline paper``     recompute the paper's worked examples (sections 2, 4 and 5).
``pipeline project``   project a polyhedron given as JSON (``{"N": ..., "d": ..., "A": ...}``).
``pipeline trajectory`` the nominal trajectory of a configuration file.
``pipeline critical-points`` its critical points.
``pipeline contacts``  the possible contact combinations at each critical point.
``pipeline run``       the wrench schedule: OUTDIR/schedule.json and OUTDIR/report.html (no CONFIG: the
                       paper's square peg).
``pipeline simulate``  the schedule checked in MuJoCo (the ``pipeline[sim]`` extra):
                       OUTDIR/simulation.json and a simulation section in OUTDIR/report.html.

Errors of the project's own are printed as one line on stderr, without a traceback, with exit
status 2.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError, PipelineError

__all__ = ["main"]


def _fmt_rows(normals, offsets, eq_normals=None, eq_offsets=None) -> str:
    import numpy as np

    eq_normals = np.zeros((0, 1)) if eq_normals is None else eq_normals
    eq_offsets = np.zeros(0) if eq_offsets is None else eq_offsets

    def clean(v):  # no "-0.0000" in the output
        return np.round(np.asarray(v, dtype=float), 4) + 0.0

    normals, offsets, eq_normals, eq_offsets = map(clean, (normals, offsets, eq_normals, eq_offsets))
    lines = []
    for a, b in zip(normals, offsets):
        lines.append("  " + " ".join(f"{x:+8.4f}" for x in a) + f"  . w <= {b:+.4f}")
    for a, b in zip(eq_normals, eq_offsets):
        lines.append("  " + " ".join(f"{x:+8.4f}" for x in a) + f"  . w == {b:+.4f}")
    return "\n".join(lines) if lines else "  (no constraint: the whole space)"


def _cmd_paper(args) -> int:
    import numpy as np

    from .paper import reproduce

    data = reproduce(args.mu, args.L, args.r)
    if args.json:
        print(json.dumps(data, indent=2))
        return 0
    s2, s5 = data["section2"], data["section5"]
    print(f"Section 2: Whitney's two-point contact, mu={s2['mu']}, L={s2['L']}, r={s2['r']}: {s2['regime']}")
    print("  wrench (Fx, Fy, M); closed form:")
    cf = s2["closed_form"]
    print(_fmt_rows(cf["normals"], cf["offsets"]))
    for m, reg in s2["methods"].items():
        print(f"  method={m}:")
        print(_fmt_rows(reg["normals"], reg["offsets"], reg["eq_normals"], reg["eq_offsets"]))
    ce = s2["counterexample"]
    print(f"Section 2/4 counterexample: wrench {ce['wrench']} -> {ce['verdict']}")
    for row, f in ce["witnesses"].items():
        print(f"  forces {np.round(f, 4).tolist()} produce it and violate constraint ({int(row) + 2})")
    print("Section 5: square peg, three-point contact (mu=0.25, f_min=0, f_max=1)")
    for variant, c in s5["counters"].items():
        print(f"  {variant:7s} constraints: {c['tuples']} 4-tuples, {c['independent']} independent, "
              f"{c['boundary']} pass the side test")
    st = s5["ktuple_stats"]
    print(f"  distinct {st['distinct']}, irredundant {st['irredundant']}; the exact image (wrench [F, M]):")
    im = s5["exact_image"]
    print(_fmt_rows(im["normals"], im["offsets"], im["eq_normals"], im["eq_offsets"]))
    print("  the paper prints:")
    print(_fmt_rows(s5["paper_facets"], [0.0, 0.0]))
    return 0


def _read_json(path: Path, what: str):
    """A JSON file's data; every way of not being one is an InputError naming the file."""
    if path.is_dir():
        raise InputError(f"{path}: is a directory, not {what}")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise InputError(f"{path}: no such file") from exc
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not UTF-8 text (byte {exc.start}), not {what}") from exc
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror or exc})") from exc
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from exc


def _load_problem(path: Path):
    data = _read_json(path, "a projection problem")
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected an object with fields N, d, A")
    for key in ("N", "d", "A"):
        if key not in data:
            raise InputError(f"{path}: missing field {key!r}")
    unknown = sorted(set(data) - {"N", "d", "A", "name", "description"})
    if unknown:
        raise InputError(f"{path}: unknown field(s) {', '.join(map(repr, unknown))} (expected N, d, A)")

    def numbers(value, key):
        if isinstance(value, bool):  # JSON true/false would pass as 1/0
            raise InputError(f"{path}: field {key!r} must hold numbers; found {str(value).lower()}")
        if isinstance(value, list):
            for v in value:
                numbers(v, key)

    for key in ("N", "d", "A"):
        numbers(data[key], key)
    return data


def _cmd_project(args) -> int:
    from .output import write_json
    from .projection import project

    if args.output and Path(args.output).is_dir():
        raise InputError(f"-o {args.output}: is a folder; give the file to write, e.g. -o {Path(args.output) / 'image.json'}")
    data = _load_problem(Path(args.problem))
    try:
        res = project(data["N"], data["d"], data["A"], method=args.method)
    except PipelineError as exc:  # cddlib's "numerical inconsistency" and the like name the file too
        raise type(exc)(f"{args.problem}: {exc}") from exc
    out = {"region": res.region.to_dict(), "stats": res.stats}
    if args.output:
        write_json(args.output, out)
        print(f"wrote {args.output}: {res.region!r} by method={res.stats['method']} in {res.stats['seconds']:.3f} s")
    else:
        print(json.dumps(out, indent=2))
    return 0


@contextmanager
def _mesh_warnings_to_stderr():
    """Print every MeshRepairWarning and GeometryWarning raised inside the block as one line on stderr."""
    import warnings

    from .errors import GeometryWarning
    from .parts import MeshRepairWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", MeshRepairWarning)
        warnings.simplefilter("always", GeometryWarning)
        try:
            yield
        finally:
            for w in caught:
                kind = "geometry" if issubclass(w.category, GeometryWarning) else "mesh"
                print(f"pipeline: {kind}: {w.message}", file=sys.stderr)


def _load_setup(path):
    """The configuration, its two parts and its trajectory (mesh warnings go to stderr)."""
    from .config import build_parts, build_trajectory, load_config

    config = load_config(path)
    with _mesh_warnings_to_stderr():
        insertor, container = build_parts(config)
        traj = build_trajectory(config, insertor, container)
    return config, insertor, container, traj


def _inspect(path: str, unit: str, union: bool, tessellation: float | None = None) -> dict:
    """What ``pipeline inspect`` reports of one mesh file: as loaded, as repaired, its features."""
    import warnings

    import numpy as np

    from .brep import STEP_FORMATS
    from .parts import MeshRepairWarning, extract_features, load_part
    from .surfaces import smooth_patches
    from .trajectory import part_axis

    step = Path(path).suffix.lower() in STEP_FORMATS
    if step:
        unit = "mm"  # a STEP file's own unit, read in millimetres
    elif tessellation is not None:
        raise InputError(f"--tessellation applies to STEP files only; {path} is a mesh")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", MeshRepairWarning)
        part = load_part(path, unit, union=union, deflection=tessellation)
        features = extract_features(part)
    mesh = part.trimesh()
    moments = np.asarray(mesh.principal_inertia_components, dtype=float)
    try:
        axis = np.round(part_axis(part), 6).tolist()
    except PipelineError:
        axis = None
    convex = [bool(c) for c in features.edge_convex]
    return {"file": str(path), "unit": unit, "triangles": int(len(part.faces)), "vertices": int(len(part.vertices)),
            "repairs": [str(w.message).split(": ", 1)[-1] for w in caught], "closed": bool(mesh.is_watertight),
            "bodies": 1, "volume_mm3": float(mesh.volume) * 1e9,
            "size_mm": (np.ptp(part.vertices, axis=0) * 1e3).round(6).tolist(),
            "bounds_mm": (np.asarray(mesh.bounds) * 1e3).round(6).tolist(),
            "centre_of_mass_mm": (np.asarray(mesh.center_mass) * 1e3).round(6).tolist(),
            "principal_moments": (moments / max(moments.max(), 1e-300)).round(6).tolist(), "axis": axis,
            "features": {"faces": int(len(features.face_normals)), "edges": int(len(features.edges)),
                         "convex_edges": int(sum(convex)), "concave_edges": int(len(convex) - sum(convex)),
                         "vertices": int(len(features.feature_vertices))},
            "surfaces": [{"kind": p.kind, "triangles": int(len(p.triangles)), "area_mm2": p.area * 1e6,
                          "axis": np.round(p.axis, 6).tolist(), "point_mm": np.round(p.point * 1e3, 6).tolist(),
                          "radius_mm": None if p.radius is None else p.radius * 1e3,
                          "half_angle_deg": None if p.half_angle is None else float(np.degrees(p.half_angle)),
                          "residual_m": p.residual, "text": p.describe()} for p in smooth_patches(part)],
            "exact_surfaces": [x.to_dict() for x in part.surfaces] if step else None,
            "tessellation_m": part.deflection}


def _cmd_inspect(args) -> int:
    reports = [_inspect(m, args.unit, args.union, args.tessellation) for m in args.mesh]
    if args.json:
        print(json.dumps(reports if len(reports) > 1 else reports[0], indent=2))
        return 0
    for r in reports:
        f = r["features"]
        print(f"{r['file']} ({r['unit']}): {r['triangles']} triangles, {r['vertices']} vertices, "
              f"{'closed' if r['closed'] else 'open'}, one solid")
        for text in r["repairs"]:
            print(f"  repaired: {text}")
        size = " x ".join(f"{x:.4g}" for x in r["size_mm"])
        print(f"  size {size} mm, volume {r['volume_mm3']:.6g} mm^3, centre of mass {r['centre_of_mass_mm']} mm")
        largest = max(r["size_mm"]) * 1e-3
        if not 1e-4 <= largest <= 5.0:
            other = "m" if r["unit"] == "mm" else "mm"
            print(f"  NOTE: {largest:.3g} m across is not a plausible part: is the file in {other}? (--unit {other})")
        axis = r["axis"] if r["axis"] is not None else "none (equal moments: give trajectory.axis)"
        print(f"  principal moments (relative) {r['principal_moments']}; symmetry axis {axis}")
        print(f"  features: {f['faces']} faces, {f['edges']} sharp edges ({f['convex_edges']} convex, "
              f"{f['concave_edges']} concave), {f['vertices']} vertices")
        kinds = {}
        for p in r["surfaces"]:
            kinds[p["kind"]] = kinds.get(p["kind"], 0) + 1
        print(f"  smooth surfaces: {', '.join(f'{n} {k}' for k, n in kinds.items())} (creases above 20 degrees)")
        for p in r["surfaces"]:
            if p["kind"] != "plane":
                print(f"    {p['text']}")
        if r["exact_surfaces"] is not None:
            kinds = {}
            for x in r["exact_surfaces"]:
                kinds[x["kind"]] = kinds.get(x["kind"], 0) + 1
            print(f"  STEP B-rep: {len(r['exact_surfaces'])} faces ({', '.join(f'{n} {k}' for k, n in kinds.items())}), "
                  f"tessellated to {r['tessellation_m'] * 1e3:.3g} mm; the contact states read these faces, "
                  f"not the crease patches above")
            for x in r["exact_surfaces"]:
                if x["kind"] != "plane":
                    print(f"    exact {x['text']}")
    return 0


def _cmd_trajectory(args) -> int:
    import numpy as np

    config, insertor, container, traj = _load_setup(args.config)
    samples = [{"s": s, "pose": traj.pose(s).to_dict()} for s in np.linspace(0.0, 1.0, args.samples)]
    data = {"config": str(config.source), "name": config.name, "frame": "insertor2container",
            "twist": traj.twist().tolist(), "length": traj.length, "trajectory": traj.to_dict(), "samples": samples}
    if args.json:
        print(json.dumps(data, indent=2))
        return 0
    print(f"{config.name}: insertor2container, straight line of {traj.length * 1e3:.3f} mm")
    print(f"  twist [v; w] per unit s (container frame): {np.round(traj.twist(), 6).tolist()}")
    for sample in samples:
        t = np.round(np.array(sample["pose"]["translation"]) * 1e3, 4) + 0.0
        print(f"  s = {sample['s']:.3f}: translation {t.tolist()} mm")
    return 0


def _critical_points(config, insertor, container, traj):
    import numpy as np

    from .config import horizon_choice, path_tolerance
    from .criticalpoints import critical_points, critical_points_sampled, penetration_depths
    from .parts import extract_features

    horizon, how = horizon_choice(config, container, insertor, traj)
    if how.startswith("the default for parts with a clearance"):
        print(f"pipeline: {config.source}: contact_horizon {horizon:.3g} m ({how}); the perturbation bounds "
              f"default to it; set contact_horizon and contacts.translation for the errors to plan for",
              file=sys.stderr)
    rotates = not np.allclose(traj.start.rotation, traj.goal.rotation, atol=1e-12)
    with _mesh_warnings_to_stderr():  # feature extraction warns about folds
        fi, fc = extract_features(insertor), extract_features(container)
    find = critical_points_sampled if rotates else critical_points
    points = find(insertor, container, traj, horizon, insertor_features=fi, container_features=fc)
    if not rotates and config.contacts.revolution:
        from .contacts.revolution import smooth_critical_points

        points = smooth_critical_points(insertor, container, traj, horizon, points, fi=fi, fc=fc)
    if not points:
        _say_no_contact(config, insertor, container, traj, horizon, how)
    tol = path_tolerance(config, container)
    for p, depth in zip(points, penetration_depths(insertor, container, [p.pose for p in points])):
        if depth > tol:  # never compute contact states at a penetrating pose
            raise InputError(f"{config.source}: at the critical point s = {p.s:.6g} the insertor is {depth * 1e3:.4g} mm "
                             "inside the container; check the trajectory and the parts")
    return horizon, ("sampled" if rotates else "exact"), points, fi, fc


def _say_no_contact(config, insertor, container, traj, horizon, how: str = "configured") -> None:
    """One line on stderr when the trajectory has no critical point: how close the parts come
    (python-fcl's distance at 129 poses along it) against the contact horizon, and what to set."""
    import numpy as np

    from .criticalpoints import fcl_distance

    s = np.linspace(0.0, 1.0, 129)
    d = np.array([fcl_distance(insertor, container, traj.pose(x)) for x in s])
    k = int(np.argmin(d))
    default = "" if how == "configured" else f", {how}"
    print(f"pipeline: {config.source}: no critical point: no feature pair comes within the contact horizon "
          f"({horizon:.3g} m{default}) along the trajectory, and the parts come no closer than {d[k]:.3g} m "
          f"(at s = {s[k]:.3g}); set contact_horizon above that (the clearance plus the errors to plan for) "
          f"to get contact states", file=sys.stderr)


def _cmd_critical_points(args) -> int:
    import numpy as np

    config, insertor, container, traj = _load_setup(args.config)
    horizon, method, points, _, _ = _critical_points(config, insertor, container, traj)
    if args.json:
        print(json.dumps({"config": str(config.source), "frame": "insertor2container", "horizon": horizon,
                          "method": method,
                          "critical_points": [p.to_dict() for p in points]}, indent=2))
        return 0
    print(f"{config.name}: {len(points)} critical points ({method}), contact horizon {horizon * 1e3:.4g} mm")
    print(f"  {'s':>9}  {'translation (mm)':>28}  {'pairs':>5}  {'min gap (mm)':>12}  {'FCL (mm)':>9}  event")
    for p in points:
        t = np.round(p.pose.translation * 1e3, 4) + 0.0
        gap = min(q.gap for q in p.pairs) * 1e3 if p.pairs else float("nan")
        print(f"  {p.s:9.6f}  {str(t.tolist()):>28}  {len(p.pairs):5d}  {gap:12.5f}  {p.fcl_distance * 1e3:9.5f}  {p.event}")
    return 0


def _contact_options(args, spec, horizon: float | None = None) -> dict:
    """Keyword arguments of :func:`pipeline.contacts.contact_states_along`: the command line's
    options where given, else the configuration's ``contacts`` entry."""
    def given(value, default):
        return default if value is None else value

    return dict(clearance=spec.clearance, max_size=given(args.max_size, spec.max_size),
                maximise=args.maximise_margins or spec.maximise_margins,
                time_limit=given(args.time_limit, spec.time_limit),
                symmetry=spec.symmetry and not args.no_symmetry, geometric_tolerance=spec.geometric_tolerance,
                revolution=spec.revolution, horizon=horizon)


def _typed(cast, ok, what: str):
    """An argparse type: ``cast(text)``, refused (with the flag's name, by argparse) unless ``ok``."""

    def parse(text: str):
        try:
            value = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
        return value

    return parse


_positive_int = _typed(int, lambda v: v >= 1, "a positive integer")
_nonnegative_int = _typed(int, lambda v: v >= 0, "a nonnegative integer")
_positive_float = _typed(float, lambda v: 0 < v < float("inf"), "a positive number")


def _add_contact_arguments(parser) -> None:
    parser.add_argument("--max-size", type=_positive_int, default=None,
                        help="largest combination (default: the configuration's, 6)")
    parser.add_argument("--maximise-margins", action="store_true",
                        help="give each combination its largest margin (same combinations, slower)")
    parser.add_argument("--time-limit", type=_positive_float, default=None, metavar="SECONDS",
                        help="stop each critical point's contact states after this long and say so "
                             "(default: the configuration's contacts.time_limit, 120 s unless set)")
    parser.add_argument("--no-symmetry", action="store_true",
                        help="search every set, not one per orbit of the problem's symmetries "
                             "(same combinations, slower)")


def _cmd_contacts(args) -> int:
    import numpy as np

    from .config import build_perturbation
    from .contacts import contact_states_along
    from .schedule import incompleteness

    config, insertor, container, traj = _load_setup(args.config)
    horizon, method, points, fi, fc = _critical_points(config, insertor, container, traj)
    pert = build_perturbation(config, insertor, container, traj)
    spec = config.contacts
    states = contact_states_along(insertor, container, traj, points, pert, insertor_features=fi,
                                  container_features=fc, **_contact_options(args, spec, horizon))
    shares = [None] * len(states)
    if args.shares:
        from .config import build_schedule_options
        from .contacts.shares import state_shares

        length = build_schedule_options(config, insertor).torque_scale
        shares = [state_shares(st, length=length) for st in states]
    if args.json:
        entries = []
        for p, st, sh in zip(points, states, shares):
            entry = {"event": p.event, **st.to_dict()}
            if sh is not None:
                entry["shares"] = {**sh.to_dict(), "combinations": [sh.shares[k] for k in range(len(st.combinations))]}
            entries.append(entry)
        print(json.dumps({"config": str(config.source), "frames": {
            "pose": "insertor2container", "dq": "container frame, about the insertor frame origin: [dp (m), dw (rad)]",
            "contacts": "insertor frame (point m, normal container into insertor)"},
            "clearance": spec.clearance, "horizon": horizon, "critical_points": entries}, indent=2))
        return 0
    b = pert.upper
    print(f"{config.name}: {len(points)} critical points; clearance {spec.clearance * 1e3:.4g} mm, "
          f"|dp| <= {np.round(b[:3] * 1e3, 6).tolist()} mm, |dw| <= {np.round(b[3:], 6).tolist()} rad")
    for p, st, sh in zip(points, states, shares):
        s = st.stats
        print(f"  s = {p.s:.6f} ({p.event})")
        orbits = (f" ({s['searched']} searched, one per orbit of {s['symmetries']} symmetries)"
                  if s.get("symmetries", 1) > 1 else "")
        print(f"    {s['candidates']} candidates ({len(st.excluded)} pairs excluded, {s['guards']} obstacles), "
              f"{s['examined']} sets examined"
              f"{orbits}, {s['possible']} possible, {s['cut']} cut by max_size; {s['lps']} LPs in {s['seconds']:.2f} s")
        if st.reason:
            print(f"    {st.reason}")
        missing = incompleteness(s)  # the same definition as the schedule's and the report's
        if missing:
            print(f"    INCOMPLETE: {missing}")
        for kind, n in s.get("by_type", {}).items():
            print(f"    {n:5d} x {kind}")
        if sh is not None:
            top = sorted(sh.shares.items(), key=lambda kv: -kv[1])[:5]
            listed = ", ".join(f"{st.signature(st.combinations[k])} {list(st.combinations[k].contacts)} {v:.1%}"
                               for k, v in top if v > 0)
            print(f"    shares of the box ({sh.samples} errors): states {sum(sh.shares.values()):.1%}, "
                  f"free {sh.free:.1%}, other {sh.other:.1%}" + (f"; largest: {listed}" if listed else ""))
        rev = s.get("revolution")
        if rev:
            print(f"    {len(rev['states'])} states of smooth elements (rims against surfaces of revolution, "
                  f"{rev['sectors']} sampled directions; chord error {rev['chord_error'] * 1e6:.3g} um):")
            for g in rev["states"]:
                pairs = " + ".join(f"{k} (circle {c}, surface {sg})" for k, c, sg in g["pairs"])
                spans = ", ".join(f"{len(d)} of {rev['sectors']} ({min(d):g} to {max(d):g} deg)"
                                  for d in g["directions_deg"] if d)
                print(f"      {pairs}: {len(g['combinations'])} combinations, directions {spans}")
    return 0


def _default_config() -> Path:
    from importlib.resources import files

    return Path(str(files("pipeline") / "data" / "square_peg.yaml"))


def _output_folder(text: str) -> Path:
    """The output folder of ``-o``, created now (before any computation), and checked writable."""
    out = Path(text)
    if out.exists() and not out.is_dir():
        raise InputError(f"-o {text}: not a folder (a file of that name exists)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"-o {text}: cannot create the output folder ({exc.strerror})") from exc
    if not os.access(out, os.W_OK | os.X_OK):
        raise InputError(f"-o {text}: the output folder is not writable")
    return out


def _schedule_run(config, args):
    """Every stage of ``pipeline run`` for a loaded configuration: the schedule (dict and
    ScheduledPoints), the parts, the widened container and the report (not yet written)."""
    from tqdm import tqdm

    from .config import build_parts, build_perturbation, build_schedule_options, build_trajectory, part_fingerprints
    from .contacts import enlarge_cavity
    from .schedule import point_to_dict, schedule_along, schedule_to_dict

    from .processes import check_interrupted

    check_interrupted()  # a Ctrl-C that an import swallowed
    with _mesh_warnings_to_stderr():
        insertor, container = build_parts(config)
        traj = build_trajectory(config, insertor, container)
    horizon, method, points, fi, fc = _critical_points(config, insertor, container, traj)
    check_interrupted()
    pert = build_perturbation(config, insertor, container, traj)
    spec = config.contacts
    # Default: two processes per core (schedule_along uses at most one per point; the points'
    # costs differ, and running them all at once balances the cores better than a queue).
    workers = args.workers or 2 * (os.cpu_count() or 1)
    widened, _ = enlarge_cavity(container, fc, traj.twist()[:3], spec.clearance)
    fingerprints = part_fingerprints(config)
    for key, part in (("insertor", insertor), ("container", container)):
        if part.origin is not None:  # its frame moved onto the part (pipeline.config.build_parts)
            fingerprints[key]["origin"] = [float(x) for x in part.origin]
    options = build_schedule_options(config, insertor, container, traj)
    from .report import Report

    # Made before the workers are forked: they inherit matplotlib (imported once, here) and the
    # report's figures, and each draws its points' sections (in parallel, as the points finish).
    report = Report(schedule_to_dict([], options=options, parts=fingerprints), insertor, widened, name=config.name)
    entries = {}  # point index -> its entry of schedule.json

    def finish(k, scheduled):  # in the process that computed point k
        entry = point_to_dict(scheduled)  # made once: the report's and schedule.json's
        return entry, report.section(k, entry)

    with tqdm(total=len(points), desc="critical points", unit="point", disable=args.quiet, file=sys.stderr) as bar:
        done = [0]

        def progress(event, k=None, scheduled=None, finished=None):
            if event == "combination":
                done[0] += 1
                bar.set_postfix(combinations=done[0], refresh=False)
                return
            entries[k], section = finished
            report.add(k, entries[k], section)
            bar.update()

        scheduled = schedule_along(insertor, container, traj, points, pert, options=options,
                                   contacts=_contact_options(args, spec, horizon), insertor_features=fi,
                                   container_features=fc, workers=workers, progress=progress, finish=finish)
    data = schedule_to_dict(scheduled, config=str(config.source), options=options, parts=fingerprints,
                            point_dicts=[entries[k] for k in range(len(scheduled))])
    return data, scheduled, insertor, widened, report


def _print_schedule(config, scheduled, out) -> None:
    import numpy as np

    from .schedule import incompleteness

    print(f"{config.name}: {len(scheduled)} critical points -> {out / 'schedule.json'}, {out / 'report.html'}")
    for p in scheduled:
        w = "none" if p.command_wrench is None else np.round(p.command_wrench, 4).tolist()
        m = p.merge
        if "covers" in m:  # the command merge
            n = len(p.regions)
            seating = [r.motion is not None and r.motion.mode == "seating" for r in p.regions]
            verb = "be held" if seating and all(seating) else ("progress or be held" if any(seating) else "progress")
            state = (f"{len(m['covers'])} of {n} predicted to {verb}" if n else "no contact state above the resolution")
            hopeless = set(m.get("uncoverable", [])) - set(m["covers"])
            if hopeless:
                state += f" ({len(hopeless)} of the others held by no wrench within the bound)"
            if m.get("blocked"):
                state += (f"; {len(m['blocked'])} BLOCKED short of the goal (the insertor rests on something ahead "
                          f"of it, as the face beside the opening: in the model the command holds it there)")
                slid = sum(r.wrench is not None for r in m.get("recoveries", ()))
                level = any(r.wrench is not None and r.level for r in m.get("recoveries", ()))
                centre = any(r.wrench is not None and r.centre for r in m.get("recoveries", ()))
                steps = ("level, " if level else "") + ("search for the opening if it stalls on the face, " if centre else "")
                if slid:
                    state += f", {slid} with a recovery (slide back, {steps}then the command)"
                searched = sum(r.wrench is None and r.centre is not None for r in m.get("recoveries", ()))
                if searched:
                    state += (f", {searched} with a search for the opening (nothing to slide back: level, search, "
                              f"then the command)")
            shares = m.get("share_summary")
            if shares and m.get("uncovered"):
                state += (f"; covers the states of {shares['covered']:.0%} of the perturbations, "
                          f"{shares['uncovered']:.0%} end in states it does not cover")
        elif p.merge["region"].empty:
            state = f"EMPTY (conflict: combinations {m['conflict']})" if m["conflict"] else "EMPTY"
        else:
            state = f"{len(m['merged'])} merged, {len(m['transient'])} transient"
        print(f"  s = {p.s:.6f}: {len(p.regions)} combinations, {state}; command wrench {w} "
              f"[{p.guarantee.get('verdict')}]")
        if p.note:
            print(f"      {p.note}")
        missing = incompleteness(p.states.stats)  # the same definition as the report's
        if missing:
            print(f"      INCOMPLETE contact states: {missing}")
        if p.partial is not None and p.partial["command_wrench"] is not None:
            pw = np.round(p.partial["command_wrench"], 4).tolist()
            print(f"      partial command wrench {pw} for {len(p.partial['covers'])} of {len(m['merged'])} merged "
                  f"combinations [{p.partial['guarantee'].get('verdict')}]")


def _cmd_run(args) -> int:
    from .config import load_config
    from .output import json_text, write_files

    out = _output_folder(args.output)
    config = load_config(args.config or _default_config())
    data, scheduled, _, _, report = _schedule_run(config, args)
    write_files({out / "schedule.json": json_text(data), out / "report.html": report.html()})
    _print_schedule(config, scheduled, out)
    return 0


def _load_schedule(path: Path) -> dict:
    data = _read_json(path, "a schedule.json file")
    if not isinstance(data, dict) or data.get("schema") != "pipeline.schedule":
        raise InputError(f"{path}: not a schedule (no schema 'pipeline.schedule')")
    version = tuple(int(x) for x in str(data.get("version", "0")).split(".")[:2])
    if version < (1, 3):
        raise InputError(f"{path}: schedule schema version {data.get('version')} is too old to simulate "
                         f"(1.3 or later records the parts and the nominal twist); run pipeline run again")
    for k, p in enumerate(data.get("critical_points", [])):
        for c in p.get("combinations", []):
            if c.get("witness") is None:
                raise InputError(f"{path}: critical point {k}, combination {c.get('index')}: no witness to start "
                                 f"a trial from")
    return data


def _check_parts(path: Path, schedule: dict, config) -> None:
    """The schedule must be for the configuration's parts (mesh files, units, clearance)."""
    from .config import part_fingerprints

    have, want = schedule.get("parts"), part_fingerprints(config)
    if not have:
        raise InputError(f"{path}: the schedule does not record its parts; run pipeline run again")
    for key in ("insertor", "container"):
        a, b = have.get(key) or {}, want[key]
        if a.get("sha256") != b["sha256"] or a.get("unit") != b["unit"]:
            raise InputError(f"{path}: computed for another {key} ({a.get('mesh')}, {a.get('unit')}) than "
                             f"{config.source} gives ({b['mesh']}, {b['unit']}): the parts do not match")
    if float(have.get("clearance", 0.0)) != float(want["clearance"]):
        raise InputError(f"{path}: computed with clearance {have.get('clearance')} m, but {config.source} "
                         f"has {want['clearance']} m: the parts do not match")


def _require_step_parts(config) -> None:
    """``pipeline simulate --tessellation`` re-reads STEP solids: a mesh part has nothing finer to
    read (checked before anything is computed)."""
    from .brep import STEP_FORMATS

    for key in ("insertor", "container"):
        spec = getattr(config, key)
        if Path(spec.mesh).suffix.lower() not in STEP_FORMATS:
            raise InputError(f"--tessellation applies to STEP parts; the {key} of {config.source} is a mesh "
                             f"({spec.mesh}), which the simulation uses as it is")


def _referee_parts(config, schedule: dict, tessellation: float):
    """``pipeline simulate --tessellation``: the configuration's STEP solids (the caller has
    checked them with :func:`_require_step_parts`, before computing anything) tessellated at
    ``tessellation`` metres for the simulation only,
    as (insertor, widened container, their features). Refused for schedules with contacts
    between facets, whose features index the schedule's own mesh (the smooth elements' contacts
    carry their exact geometry and hold on any tessellation)."""
    from dataclasses import replace

    import numpy as np

    from .config import build_parts, build_trajectory
    from .contacts import enlarge_cavity
    from .parts import extract_features

    for k, point in enumerate(schedule.get("critical_points", [])):
        for combo in point.get("combinations", []):
            if any(c.get("surface") is None for c in combo["contacts"]):
                raise InputError(f"--tessellation: critical point {k}, combination {combo['index']} has a contact "
                                 f"between facets, whose features are those of the schedule's own tessellation; "
                                 f"simulate it without --tessellation")
    fine = replace(config, insertor=replace(config.insertor, tessellation=tessellation),
                   container=replace(config.container, tessellation=tessellation))
    with _mesh_warnings_to_stderr():
        insertor, container = build_parts(fine)
        fi, fc = extract_features(insertor), extract_features(container)
    points = schedule.get("critical_points") or []
    if points:  # widened along the schedule's own insertion
        direction = np.asarray(points[0]["twist"][:3], dtype=float)
    else:
        direction = build_trajectory(fine, insertor, container).twist()[:3]
    widened, fw = enlarge_cavity(container, fc, direction, config.contacts.clearance)
    return insertor, widened, fi, fw


def _cmd_simulate(args) -> int:
    from tqdm import tqdm

    from .config import build_parts, build_trajectory, load_config
    from .contacts import enlarge_cavity
    from .output import json_text, write_files
    from .parts import extract_features
    from .simulation.campaign import CampaignOptions, simulate_schedule
    from .simulation.model import build_model, require_mujoco

    require_mujoco()
    campaign = CampaignOptions(samples=args.samples, seed=args.seed, combinations=args.combinations,
                               sequences=not args.no_sequences, errors=args.errors)
    source = Path(args.input) if args.input else None
    if source is not None and source.suffix.lower() == ".json":
        schedule = _load_schedule(source)
        config = load_config(args.config or schedule.get("config") or "")
        _check_parts(source, schedule, config)
        if args.tessellation is not None:
            _require_step_parts(config)
        out = _output_folder(args.output or str(source.parent))
        with _mesh_warnings_to_stderr():
            insertor, container = build_parts(config)
            traj = build_trajectory(config, insertor, container)
        with _mesh_warnings_to_stderr():
            fi, fc = extract_features(insertor), extract_features(container)
        widened, fw = enlarge_cavity(container, fc, traj.twist()[:3], config.contacts.clearance)
        from .report import Report

        report = Report(schedule, insertor, widened, name=config.name)
        for k, cp in enumerate(schedule["critical_points"]):
            report.add(k, cp)
        write_schedule = out.resolve() != source.parent.resolve()
    else:
        out = _output_folder(args.output or "out")
        config = load_config(source or _default_config())
        if args.tessellation is not None:
            _require_step_parts(config)  # before the run, not after it
        schedule, scheduled, insertor, widened, report = _schedule_run(config, args)
        with _mesh_warnings_to_stderr():
            fi, fw = extract_features(insertor), extract_features(widened)
        write_schedule = True
    if args.tessellation is not None:  # a finer referee: the same solids, tessellated again
        insertor, widened, fi, fw = _referee_parts(config, schedule, args.tessellation)
    sim = build_model(insertor, widened, mu=schedule["options"]["mu"], reference=schedule["conventions"]["reference"],
                      torque_scale=schedule["options"]["torque_scale"], insertor_features=fi, container_features=fw)
    workers = args.workers or os.cpu_count() or 1
    with tqdm(desc="trials", unit="trial", disable=args.quiet, file=sys.stderr) as bar:
        def progress(total=None):
            if total is not None:
                bar.reset(total=total)
            else:
                bar.update()

        result = simulate_schedule(schedule, sim, campaign, workers=workers, progress=progress)
    report.simulation(result)
    files = {out / "schedule.json": json_text(schedule)} if write_schedule else {}
    files.update({out / "simulation.json": json_text(result), out / "report.html": report.html()})
    write_files(files)
    _print_simulation(config, result, out)
    return 0


def _pct(part: dict, key: str) -> str:
    rate = part.get("rate")
    return "-" if rate is None else f"{100 * rate:.0f}% of {part['meaningful']}"


def _versus_words(summary: dict, which: str) -> str:
    """:func:`pipeline.simulation.campaign.versus` as "a / b" (or "-")."""
    from .simulation.campaign import versus

    pair = versus(summary, which)
    return "-" if pair is None else f"{_pct(pair[0], 'success')} / {_pct(pair[1], 'success')}"


def _print_simulation(config, result: dict, out: Path) -> None:
    model = result["model"]
    print(f"{config.name}: simulated in MuJoCo -> {out / 'simulation.json'}, {out / 'report.html'}")
    print(f"  container {model['container_pieces']} convex slabs ({model['slab_thickness'] * 1e3:.3g} mm), "
          f"insertor {model['insertor_pieces']} piece(s); surface error {model['surface_error']:.2g} m")
    print(f"  {'s':>9}  {'command (covered)':>17}  {'command (all)':>16}  {'baseline push':>16}  {'inside agrees':>16}  "
          f"{'outside agrees':>16}  {'far agrees':>14}  {'not meaningful':>14}  {'thin':>5}  {'line shares':>11}  "
          f"{'blocked, brought in: sequence / push':>36}  {'all states, strict: command / push':>34}")
    for p in result["critical_points"]:
        s = p["summary"]
        print(f"  {p['s']:9.6f}  {_pct(s['command'], 'success'):>17}  {_pct(s['command_all'], 'success'):>16}  "
              f"{_pct(s['baseline'], 'success'):>16}  "
              f"{_pct(s['inside'], 'agree'):>16}  {_pct(s['outside'], 'agree'):>16}  {_pct(s['far'], 'agree'):>14}  "
              f"{s['not_meaningful']:>5} of {s['trials']:<6}  {s['inside'].get('thin', 0):>5}  "
              f"{s['outside'].get('unresolved', 0) + s['far'].get('unresolved', 0):>11}  "
              f"{_versus_words(s, 'blocked'):>36}  {_versus_words(s, 'strict'):>34}")
    t = result["summary"]
    per = t["seconds_per_trial"]
    print(f"  {t['trials']} trials, {per * 1e3:.1f} ms each" if per else "  no trials")
    if t.get("errors"):
        print("  random errors of the box, played out as a robot following the schedule would (in: past the "
              "point, or at the goal):")
        for p in result["critical_points"]:
            e = (p.get("errors") or {}).get("summary")
            if e is None:
                continue
            print(f"  {p['s']:9.6f}  {e['meaningful']} of {e['errors']} meaningful: in {e['in']} (the command "
                  f"{e['command']}, the sequence {e['sequence']} of {e['sequence_run']} run); for as long, the "
                  f"command alone {e['command_long']}, the push {e['push']}")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pipeline", description="Plan the forces of robotic insertions from CAD.")
    p.add_argument("--version", action="version", version=f"pipeline {_version()}")
    sub = p.add_subparsers(dest="command", required=True)
    pp = sub.add_parser("paper", help="recompute the reference paper's worked examples")
    pp.add_argument("--mu", type=float, default=0.25, help="friction coefficient of section 2 (default 0.25)")
    pp.add_argument("--L", type=float, default=1.0, help="insertion depth of section 2 (default 1)")
    pp.add_argument("--r", type=float, default=1.0, help="peg radius of section 2 (default 1)")
    pp.add_argument("--json", action="store_true", help="print JSON instead of a summary")
    pp.set_defaults(func=_cmd_paper)
    pj = sub.add_parser("project", help="project {x : N x <= d} through A (JSON file with N, d, A)")
    pj.add_argument("problem", help="JSON file with fields N (m x n1), d (m), A (n2 x n1)")
    pj.add_argument("--method", default="auto", help="auto, ktuple, dd or block (default auto)")
    pj.add_argument("-o", "--output", help="write the result here (atomically) instead of printing it")
    pj.set_defaults(func=_cmd_project)
    pi = sub.add_parser("inspect", help="what a mesh file loads as: repairs, size, axis, features")
    pi.add_argument("mesh", nargs="+", help="mesh files (STL, OBJ, PLY, OFF, GLB) or STEP files (pipeline[cad])")
    pi.add_argument("--unit", default="mm", choices=["mm", "m"],
                    help="the mesh files' length unit (default mm; STEP files carry their own)")
    pi.add_argument("--tessellation", type=_positive_float, default=None, metavar="METRES",
                    help="STEP: the facets' largest distance from the exact surfaces (default 1e-4 of the size)")
    pi.add_argument("--union", action="store_true", help="join touching bodies into one solid (manifold3d)")
    pi.add_argument("--json", action="store_true", help="print JSON instead of a summary")
    pi.set_defaults(func=_cmd_inspect)
    pt = sub.add_parser("trajectory", help="the nominal trajectory of a configuration (YAML)")
    pt.add_argument("config", help="configuration file, e.g. configs/square_peg.yaml")
    pt.add_argument("--samples", type=int, default=5, help="poses to print along the trajectory (default 5)")
    pt.add_argument("--json", action="store_true", help="print JSON instead of a summary")
    pt.set_defaults(func=_cmd_trajectory)
    pc = sub.add_parser("critical-points", help="critical points of a configuration's insertion")
    pc.add_argument("config", help="configuration file, e.g. configs/square_peg.yaml")
    pc.add_argument("--json", action="store_true", help="print JSON (s, pose, event, feature pairs) instead of a table")
    pc.set_defaults(func=_cmd_critical_points)
    ps = sub.add_parser("contacts", help="possible contact combinations at each critical point")
    ps.add_argument("config", help="configuration file, e.g. configs/square_peg.yaml")
    _add_contact_arguments(ps)
    ps.add_argument("--json", action="store_true", help="print JSON (combinations with contacts, witness, margin)")
    ps.add_argument("--shares", action="store_true",
                    help="estimate each state's share of the perturbation box (docs/schedule.md)")
    ps.set_defaults(func=_cmd_contacts)
    pr = sub.add_parser("run", help="the wrench schedule (default: the paper's square peg-in-hole)")
    pr.add_argument("config", nargs="?", help="configuration file (default: the embedded square peg)")
    pr.add_argument("-o", "--output", default="out", help="output directory (default ./out)")
    _add_contact_arguments(pr)
    pr.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    pr.add_argument("--workers", type=_positive_int, default=None,
                    help="processes sharing the critical points (default: two per core, at most one per point; "
                         "1: all in this process)")
    pr.set_defaults(func=_cmd_run)
    pm = sub.add_parser("simulate", help="check a schedule in a MuJoCo simulation (needs pipeline[sim])")
    pm.add_argument("input", nargs="?", help="configuration file (runs the pipeline first) or schedule.json "
                                              "(default: the embedded square peg)")
    pm.add_argument("-o", "--output", default=None,
                    help="output folder (default: the schedule's folder, or ./out for a configuration)")
    pm.add_argument("--config", default=None, help="with a schedule.json: the configuration of its parts "
                                                   "(default: the one the schedule records)")
    pm.add_argument("--samples", type=_nonnegative_int, default=4,
                    help="wrenches sampled inside each region, and facets crossed (default 4)")
    pm.add_argument("--seed", type=int, default=0, help="random seed of the sampling (default 0)")
    pm.add_argument("--combinations", type=_positive_int, default=None,
                    help="simulate at most this many combinations per critical point (a seeded sample)")
    pm.add_argument("--no-sequences", action="store_true",
                    help="skip the blocked states' sequence trials (their recoveries, then the command; two long "
                         "runs each)")
    pm.add_argument("--errors", type=_nonnegative_int, default=0, metavar="N",
                    help="also draw N random configuration errors per critical point (before the goal) and play "
                         "each out as a robot following the schedule would: the command, and at a stall the "
                         "recovery whose signature is nearest; against the push and the command alone for as "
                         "long (docs/simulation.md; default 0)")
    pm.add_argument("--tessellation", type=_positive_float, default=None, metavar="METRES",
                    help="STEP parts: simulate meshes tessellated at this linear deflection instead of the "
                         "configuration's (a finer referee for curved parts; docs/simulation.md)")
    _add_contact_arguments(pm)
    pm.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    pm.add_argument("--workers", type=_positive_int, default=None,
                    help="processes (default: one per core)")
    pm.set_defaults(func=_cmd_simulate)
    return p


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pipeline")
    except PackageNotFoundError:
        from . import __version__

        return __version__


def main(argv=None) -> int:
    """The command line; returns the exit status (:func:`entry` is the installed command)."""
    from .processes import check_interrupted, exit_now, install_handlers

    install_handlers()  # first: Ctrl-C during the imports below must stop the run too
    try:
        args = _parser().parse_args(argv)
        code = args.func(args)
        check_interrupted()
        return code
    except PipelineError as exc:
        print(f"pipeline: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: outputs untouched (pipeline.output)
        signum = getattr(exc, "signum", signal.SIGINT)
        print(f"pipeline: interrupted ({signal.Signals(signum).name}); no output written", file=sys.stderr)
        exit_now(128 + signum)
        return 128 + signum
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0



def entry() -> None:
    """The ``pipeline`` command: :func:`main`, with one BLAS thread (the stages' matrices are
    small; a second thread spins on the shared cores), and the process ended as soon as the
    outputs are written and the streams flushed (the interpreter's teardown of the loaded
    libraries took a third of a second; every output file is closed by then, see
    :mod:`pipeline.output`)."""
    for name in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")  # before numpy is imported: main imports it
    code = main()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (BrokenPipeError, ValueError):  # a closed pipe or stream: nothing more to say
        pass
    os._exit(code)


if __name__ == "__main__":
    entry()
