"""Configuration files (YAML): which parts, in which units, and how the nominal trajectory is made.

Format (paths are relative to the configuration file)::

    name: square peg-in-hole, paper figure 4     # optional
    insertor:  {mesh: ../meshes/square_peg/square_peg.stl, unit: mm}   # union: true joins touching bodies
    # (a part file whose origin lies far from the part, as in assembly coordinates, has its
    # frame moved to its bounding box's centre: build_parts)
    container: {mesh: ../meshes/square_peg/square_hole_block.stl, unit: mm}
    # or a STEP solid (pipeline[cad]; its own unit, read in mm): tessellation is the facets'
    # largest distance from the exact surfaces, metres (default 1e-4 of the part's size; it must
    # stay below contacts.clearance when that is set)
    insertor:  {mesh: ../meshes/round_peg/round_peg.step, tessellation: 2.0e-6}
    trajectory:                                  # optional; default {mode: auto}
      mode: auto            # auto: from the parts' symmetry (pipeline.trajectory.nominal_trajectory)
      axis: [0, 0, 1]       #   optional, the cavity axis in the container frame (default: symmetry)
      depth: 0.005          #   optional, metres past the opening (default: floor / far side)
      clearance_start: 0.001  # optional, metres between leading end and opening at s = 0
    # or
    trajectory:
      mode: poses           # insertor2container at s = 0 and s = 1
      start: {translation: [0, 0, 0.06], rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}
      goal:  {translation: [0, 0, 0.02]}           # rotation defaults to the identity

``contact_horizon`` (metres, optional): the distance within which feature pairs count as candidate
contacts for critical points (the clearance plus the perturbation bounds); default, for parts with
a clearance, twice their nearest lateral approach along the insertion (python-fcl), else 1e-6 of
the container's size, i.e. contact, for zero-clearance nominal parts (:func:`horizon_choice`).

``contacts`` (optional): the contact-state stage (:mod:`pipeline.contacts`)::

    contacts:
      clearance: 1.0e-6     # metres, lateral clearance added to the cavity (zero-clearance nominal
                            #   parts; default 0: the meshes' own clearance)
      translation: 1.0e-4   # metres, bound on each component of dp (a number or three numbers;
                            #   default: the contact horizon)
      rotation: 0.02        # radians, bound on each component of dw (a number or three numbers;
                            #   default: the contact horizon / the insertor's radius)
      max_size: 6           # largest combination enumerated (default 6)
      maximise_margins: false  # true: each combination's largest margin, not the first cell's
                            #   (same combinations, several times more LPs; default false)
      time_limit: 120       # seconds per critical point after which the contact-state stage
                            #   stops and says it is incomplete (default DEFAULT_TIME_LIMIT, 120;
                            #   null: no limit)
      round_bounds: false   # true: the lateral offset in a disc (radius: the smallest translation
                            #   bound) and the tilt in a cone (the smallest rotation bound) about
                            #   the insertion axis, as 32-gons, in place of the box's corners
                            #   (rotation-invariant; default false: the box)
      revolution: true      # rims against coaxial cylinders, cones and planes as contacts of smooth
                            #   elements, the contact direction sampled (default true;
                            #   pipeline.contacts.revolution); false: every facet a feature
      symmetry: true        # search one set per orbit of the problem's symmetries and map the
                            #   answers (same combinations; default true)
      geometric_tolerance: null  # metres: a state's margin must exceed it, at its witness realised
                            #   as a finite pose too (default 1e-6 of the container's size);
                            #   must not exceed the clearance

``forces`` and ``schedule`` (optional): the wrench schedule (:mod:`pipeline.schedule`)::

    forces: {mu: 0.25, f_min: 1.0, f_max: 50.0, lateral_mu: mu}   # newtons; the defaults
                                  #   (lateral_mu: mu is the full friction cone, null the paper's rows)
    schedule:
      reference: [0, 0, 0]        # torques about this point, insertor frame, metres
      merge: command              # or: full-dimensional, all (the paper's merge of necessary regions)
      nominal_force: null         # N: the push along the insertion the command should be closest to
                                  #   (at most force_bound and six contacts at f_max)
      margin: null                # N: how far inside the command regions (default max(1, 5 % f_max))
      slip_angle: 0.1745          # radians: a sliding contact may slip this far off its direction
      torque_scale: null          # metres, the length of the wrench metric and of the robot's
                                  #   admittance (default: the insertor's radius about reference)
      force_bound: 100.0          # N, bound on each commanded force component
      torque_bound: 1.0           # N m
      nominal_wrench: null        # [Fx, Fy, Fz, Mx, My, Mz]: command the closest wrench to this ...
      nominal_margin: 0.0         # ... that stays this far inside (metric |F|^2 + |M|^2 / l^2)

Lengths in the ``trajectory`` section are metres. Numbers may be written ``1e-4`` as well as
``1.0e-4`` (YAML 1.1 reads the first as text; this loader does not), and a key given twice is an
error. Every error is a
:class:`~pipeline.errors.ConfigError` naming the file and the field (``trajectory.start.translation``).
Unknown fields are errors too, so that a misspelt option is not silently ignored.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ConfigError, InputError, MeshError
from .parts import UNITS, Part, load_part
from .trajectory import (Pose, Trajectory, _face_axis, coaxial_trajectory, end_section_area, find_cavity, find_pin,
                         hole_sections, nominal_trajectory, part_axis, tilted_holes)

__all__ = ["DEFAULT_TIME_LIMIT", "PartSpec", "TrajectorySpec", "ContactsSpec", "Config", "load_config", "build_parts",
           "build_trajectory", "contact_horizon", "horizon_choice", "HORIZON_CLEARANCES", "build_perturbation",
           "build_schedule_options", "part_fingerprints"]


DEFAULT_TIME_LIMIT = 120.0
"""Seconds: the contact-state stage's limit per critical point when the configuration sets none.
Every example configuration's points take under 10 s; a part the model handles badly (a
tessellated fillet parallel to the insertion has thousands of candidate pairs) would otherwise
run for hours. Past it the point's states are marked INCOMPLETE and its verdict is at best
"partly predicted"; ``contacts: {time_limit: null}`` removes the limit."""


@dataclass(frozen=True)
class PartSpec:
    """A part entry: mesh file (absolute path), its length unit, and whether to join touching
    bodies into one solid (``union: true``, manifold3d)."""

    mesh: Path
    unit: str | None
    union: bool = False
    tessellation: float | None = None
    """STEP only: metres, the tessellation's linear deflection (default: pipeline.brep's)."""


@dataclass(frozen=True)
class TrajectorySpec:
    """The trajectory entry.

    Attributes
    ----------
    mode : {"auto", "poses"}
    axis : (3,) tuple or None
        For ``auto``: the cavity axis in the container frame (default: from the symmetry).
    depth, clearance_start : float or None
        For ``auto``, metres.
    start, goal : Pose or None
        For ``poses``.
    """

    mode: str = "auto"
    axis: tuple | None = None
    depth: float | None = None
    clearance_start: float | None = None
    start: Pose | None = None
    goal: Pose | None = None


@dataclass(frozen=True)
class Config:
    """A validated configuration; ``source`` is the file it came from."""

    source: Path
    name: str
    insertor: PartSpec
    container: PartSpec
    trajectory: TrajectorySpec
    contact_horizon: float | None = None
    contacts: "ContactsSpec" = None
    schedule: object = None

    def __post_init__(self):
        if self.contacts is None:
            object.__setattr__(self, "contacts", ContactsSpec())
        if self.schedule is None:
            from .schedule import ScheduleOptions

            object.__setattr__(self, "schedule", ScheduleOptions())


@dataclass(frozen=True)
class ContactsSpec:
    """The ``contacts`` entry: clearance (metres), perturbation bounds (metres, radians; None
    for the defaults), the largest combination size and whether margins are maximised."""

    clearance: float = 0.0
    translation: tuple | None = None
    rotation: tuple | None = None
    max_size: int = 6
    maximise_margins: bool = False
    time_limit: float | None = DEFAULT_TIME_LIMIT
    """Seconds per critical point (None: no limit)."""
    symmetry: bool = True
    geometric_tolerance: float | None = None
    revolution: bool = True
    """Rims and surfaces of revolution as smooth contacts (pipeline.contacts.revolution)."""
    round_bounds: bool = False
    """Rotation-invariant perturbation bounds about the insertion axis
    (:meth:`pipeline.contacts.Perturbation.rounded`)."""


def _fields(data, where: str, file: Path, allowed: set, required: set = frozenset()) -> dict:
    if not isinstance(data, dict):
        raise ConfigError(f"{file}: {where} must be a mapping; got {type(data).__name__}")
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(f"{file}: unknown field {where + '.' if where else ''}{unknown[0]} "
                          f"(allowed: {', '.join(sorted(allowed))})")
    missing = sorted(required - set(data))
    if missing:
        raise ConfigError(f"{file}: missing field {where + '.' if where else ''}{missing[0]}")
    return data


def _number(value, where: str, file: Path, *, positive=False, nonnegative=False):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ConfigError(f"{file}: {where} must be a finite number; got {value!r}")
    if positive and value <= 0:
        raise ConfigError(f"{file}: {where} must be positive; got {value!r}")
    if nonnegative and value < 0:
        raise ConfigError(f"{file}: {where} must be nonnegative; got {value!r}")
    return float(value)


def _part(data, where: str, file: Path) -> PartSpec:
    from .brep import STEP_FORMATS

    d = _fields(data, where, file, {"mesh", "unit", "union", "tessellation"}, {"mesh"})
    union = d.get("union", False)
    if not isinstance(union, bool):
        raise ConfigError(f"{file}: {where}.union must be true or false; got {union!r}")
    if not isinstance(d["mesh"], str) or not d["mesh"]:
        raise ConfigError(f"{file}: {where}.mesh must be a file path; got {d['mesh']!r}")
    step = Path(d["mesh"]).suffix.lower() in STEP_FORMATS
    unit = d.get("unit")
    if step:
        # OpenCASCADE reads a STEP file's own unit into millimetres: there is nothing to declare.
        if unit not in (None, "mm"):
            raise ConfigError(f"{file}: {where}.unit: a STEP file carries its own length unit (read in "
                              f"millimetres); give mm or leave it out, not {unit!r}")
        unit = "mm"
    elif "unit" not in d:
        raise ConfigError(f"{file}: missing field {where}.unit (mm or m: the mesh file's length unit)")
    elif unit not in UNITS:
        raise ConfigError(f"{file}: {where}.unit must be one of {', '.join(UNITS)}; got {unit!r}")
    tessellation = None
    if "tessellation" in d:
        if not step:
            raise ConfigError(f"{file}: {where}.tessellation applies to STEP files only (a mesh is tessellated "
                              f"already)")
        tessellation = _number(d["tessellation"], f"{where}.tessellation (metres, the facets' largest "
                                                  f"distance from the exact surface)", file, positive=True)
    mesh = (file.parent / d["mesh"]).resolve()
    if mesh.is_dir():
        raise ConfigError(f"{file}: {where}.mesh: {mesh} is a directory, not a mesh file")
    if not mesh.is_file():
        raise ConfigError(f"{file}: {where}.mesh: no such file {mesh}")
    return PartSpec(mesh, unit, union, tessellation)


def _pose(data, where: str, file: Path) -> Pose:
    d = _fields(data, where, file, {"translation", "rotation"}, {"translation"})
    try:
        t = np.array(d["translation"], dtype=float)
        R = np.eye(3) if d.get("rotation") is None else np.array(d["rotation"], dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{file}: {where} must hold numbers ({exc})") from exc
    try:
        return Pose(R, t)
    except InputError as exc:
        raise ConfigError(f"{file}: {where}: {exc}") from exc


def _trajectory(data, file: Path) -> TrajectorySpec:
    if data is None:
        return TrajectorySpec()
    d = _fields(data, "trajectory", file, {"mode", "axis", "depth", "clearance_start", "start", "goal"})
    mode = d.get("mode", "auto")
    if mode == "auto":
        for key in ("start", "goal"):
            if key in d:
                raise ConfigError(f"{file}: trajectory.{key} is for mode 'poses', not 'auto'")
        axis = d.get("axis")
        if axis is not None:
            try:
                axis = np.array(axis, dtype=float)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"{file}: trajectory.axis must be three numbers; got {d['axis']!r}") from exc
            if axis.shape != (3,) or not np.all(np.isfinite(axis)) or np.linalg.norm(axis) == 0:
                raise ConfigError(f"{file}: trajectory.axis must be three finite numbers, not all zero; got {d['axis']!r}")
            axis = tuple((axis / np.linalg.norm(axis)).tolist())
        return TrajectorySpec("auto", axis, _number(d.get("depth"), "trajectory.depth", file, positive=True),
                              _number(d.get("clearance_start"), "trajectory.clearance_start", file, nonnegative=True))
    if mode == "poses":
        for key in ("axis", "depth", "clearance_start"):
            if key in d:
                raise ConfigError(f"{file}: trajectory.{key} is for mode 'auto', not 'poses'")
        for key in ("start", "goal"):
            if key not in d:
                raise ConfigError(f"{file}: missing field trajectory.{key} (mode 'poses')")
        return TrajectorySpec("poses", start=_pose(d["start"], "trajectory.start", file),
                              goal=_pose(d["goal"], "trajectory.goal", file))
    raise ConfigError(f"{file}: trajectory.mode must be 'auto' or 'poses'; got {mode!r}")


def _triple(value, where: str, file: Path):
    if value is None:
        return None
    values = value if isinstance(value, list) else [value]
    if len(values) not in (1, 3):
        raise ConfigError(f"{file}: {where} must be a number or three numbers; got {value!r}")
    out = tuple(_number(v, where, file, nonnegative=True) for v in values)
    return out * 3 if len(out) == 1 else out


def _contacts(data, file: Path) -> ContactsSpec:
    if data is None:
        return ContactsSpec()
    d = _fields(data, "contacts", file, {"clearance", "translation", "rotation", "max_size", "maximise_margins",
                                         "time_limit", "symmetry", "geometric_tolerance", "revolution",
                                         "round_bounds"})
    size = d.get("max_size", 6)
    if isinstance(size, bool) or not isinstance(size, int) or size < 1:
        raise ConfigError(f"{file}: contacts.max_size must be a positive integer; got {size!r}")
    maximise = d.get("maximise_margins", False)
    if not isinstance(maximise, bool):
        raise ConfigError(f"{file}: contacts.maximise_margins must be true or false; got {maximise!r}")
    limit = _number(d.get("time_limit", DEFAULT_TIME_LIMIT), "contacts.time_limit (seconds, or null for no limit)",
                    file, positive=True)
    symmetry = d.get("symmetry", True)
    if not isinstance(symmetry, bool):
        raise ConfigError(f"{file}: contacts.symmetry must be true or false; got {symmetry!r}")
    revolution = d.get("revolution", True)
    if not isinstance(revolution, bool):
        raise ConfigError(f"{file}: contacts.revolution must be true or false; got {revolution!r}")
    round_bounds = d.get("round_bounds", False)
    if not isinstance(round_bounds, bool):
        raise ConfigError(f"{file}: contacts.round_bounds must be true or false; got {round_bounds!r}")
    clearance = _number(d.get("clearance", 0.0), "contacts.clearance", file, nonnegative=True)
    geometric = _number(d.get("geometric_tolerance"), "contacts.geometric_tolerance (metres)", file, nonnegative=True)
    if geometric is not None and clearance and geometric > clearance:
        raise ConfigError(f"{file}: contacts.geometric_tolerance ({geometric:g} m) exceeds contacts.clearance "
                          f"({clearance:g} m): no contact state inside the cavity could be told apart")
    return ContactsSpec(clearance, _triple(d.get("translation"), "contacts.translation", file),
                        _triple(d.get("rotation"), "contacts.rotation", file), size, maximise, limit, symmetry,
                        geometric, revolution, round_bounds)


def _schedule(forces, sched, file: Path):
    from .forceconstraints import ForceParameters
    from .schedule import ScheduleOptions

    f = _fields(forces or {}, "forces", file, {"mu", "f_min", "f_max", "lateral_mu"})
    g = _fields(sched or {}, "schedule", file, {"reference", "merge", "torque_scale", "force_bound", "torque_bound",
                                                "nominal_wrench", "nominal_margin", "nominal_force", "margin",
                                                "slip_angle"})
    try:
        params = ForceParameters(**{k: (v if v is None or (k == "lateral_mu" and v == "mu")
                                        else _number(v, f"forces.{k}", file)) for k, v in f.items()})
    except InputError as exc:
        raise ConfigError(f"{file}: forces: {exc}") from exc
    kw = {k: _number(v, f"schedule.{k}", file, positive=True) for k, v in g.items() if k in
          ("torque_scale", "force_bound", "torque_bound", "slip_angle")}
    kw.update({k: _number(v, f"schedule.{k} (newtons)", file, nonnegative=True) for k, v in g.items()
               if k in ("nominal_force", "margin")})
    if kw.get("slip_angle", 0) is None:
        del kw["slip_angle"]
    if "reference" in g:
        ref = g["reference"]
        if not (isinstance(ref, list) and len(ref) == 3):
            raise ConfigError(f"{file}: schedule.reference must be three numbers (metres); got {ref!r}")
        kw["reference"] = tuple(_number(v, "schedule.reference", file) for v in ref)
    if "merge" in g:
        kw["merge"] = g["merge"]
    if g.get("nominal_wrench") is not None:
        w = g["nominal_wrench"]
        if not (isinstance(w, list) and len(w) == 6):
            raise ConfigError(f"{file}: schedule.nominal_wrench must be six numbers [F (N), M (N m)]; got {w!r}")
        kw["nominal_wrench"] = tuple(_number(v, "schedule.nominal_wrench", file) for v in w)
    if "nominal_margin" in g:
        kw["nominal_margin"] = _number(g["nominal_margin"], "schedule.nominal_margin", file, nonnegative=True)
    kw.setdefault("torque_scale", None)  # the insertor's radius (ScheduleOptions.for_insertor)
    try:
        return ScheduleOptions(forces=params, **kw)
    except InputError as exc:
        raise ConfigError(f"{file}: schedule: {exc}") from exc


def read_yaml(path):
    """Read a YAML file with this project's loader: ``1e-4`` is a number and a key given twice is an error.

    Raises
    ------
    ConfigError
        Naming the file: missing, a directory, not UTF-8, not valid YAML, or a duplicate key.
    """
    import yaml

    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{path}: is a directory, not a YAML file")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise ConfigError(f"{path}: no such file") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}); is it the right file?") from exc
    except OSError as exc:
        raise ConfigError(f"{path}: cannot be read ({exc.strerror or exc})") from exc
    try:
        return yaml.load(text, Loader=_loader())
    except yaml.YAMLError as exc:
        what = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        mark = getattr(exc, "problem_mark", None)
        if "given twice" in what:
            raise ConfigError(f"{path}: {what}") from exc
        raise ConfigError(f"{path}: not valid YAML ({what}" + (f", line {mark.line + 1}" if mark else "") + ")") from exc


_LOADER = None


def _loader():
    """A SafeLoader that reads YAML 1.2 floats (``1e-4``) and refuses duplicate keys."""
    global _LOADER
    if _LOADER is not None:
        return _LOADER
    import re

    import yaml

    class Loader(yaml.SafeLoader):
        pass

    def mapping(loader, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            key = loader.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    "while reading a mapping", node.start_mark,
                    f"key {key!r} given twice (lines {seen[key] + 1} and {key_node.start_mark.line + 1})",
                    key_node.start_mark)
            seen[key] = key_node.start_mark.line
        return loader.construct_mapping(node, deep=deep)

    Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, mapping)
    Loader.yaml_implicit_resolvers = {k: list(v) for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
    Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789"))
    _LOADER = Loader
    return Loader


def load_config(path) -> Config:
    """Read and validate a configuration file.

    Raises
    ------
    ConfigError
        Naming the file and the field.
    """
    file = Path(path).resolve()
    data = read_yaml(path)
    d = _fields(data, "", file, {"name", "insertor", "container", "trajectory", "contact_horizon", "contacts",
                                 "forces", "schedule"}, {"insertor", "container"})
    name = d.get("name", file.stem)
    if not isinstance(name, str):
        raise ConfigError(f"{file}: name must be text; got {name!r}")
    return Config(file, name, _part(d["insertor"], "insertor", file), _part(d["container"], "container", file),
                  _trajectory(d.get("trajectory"), file),
                  _number(d.get("contact_horizon"), "contact_horizon", file, positive=True),
                  _contacts(d.get("contacts"), file), _schedule(d.get("forces"), d.get("schedule"), file))


SIZE_RANGE = (1e-4, 5.0)
"""Metres: parts smaller or larger than this across are refused as a units mistake (a
millimetre mesh declared in metres is an 8 m peg; metres declared as millimetres, 8 um)."""


def _size(part: Part) -> float:
    return float(np.ptp(part.vertices, axis=0).max())


FAR_ORIGIN = 0.5
"""An insertor file's origin farther than this many times the insertor's size from its bounding
box is moved to the box's centre (:func:`build_parts`)."""


def _far_origin(config: Config, part: Part, where: str):
    """The part frame's new origin (its bounding box's centre, metres, file coordinates) when the
    file's origin lies far outside the part, else None; a GeometryWarning says so."""
    import warnings

    from .errors import GeometryWarning

    lo, hi = part.vertices.min(axis=0), part.vertices.max(axis=0)
    size = _size(part)
    d = float(np.linalg.norm(np.maximum(np.maximum(lo, -hi), 0.0)))  # origin to the bounding box
    if not (size > 0 and d > FAR_ORIGIN * size):
        return None
    centre = (lo + hi) / 2
    why = ("so that the perturbation's rotations turn about the part; poses, wrenches and the default torque "
           "reference are in the moved frame" if where == "insertor" else
           "so that the simulation's coordinates stay small (MuJoCo keeps mesh vertices in single precision); "
           "poses are in the moved frame")
    warnings.warn(GeometryWarning(
        f"{config.source}: the {where} file's origin is {d * 1e3:.3g} mm from the {where} (size {size * 1e3:.3g} "
        f"mm; assembly coordinates?): its frame is moved to the centre of its bounding box, "
        f"{np.round(centre * 1e3, 4).tolist()} mm in the file, {why} (schedule.json: parts.{where}.origin)"),
        stacklevel=3)
    return centre


def build_parts(config: Config) -> tuple[Part, Part]:
    """Load the configuration's insertor and container (mesh errors name the file).

    The perturbation's rotations turn about the insertor frame origin, and the default torque
    reference is there: when the insertor file's origin lies far outside the insertor (parts in
    assembly coordinates), the insertor frame is moved to the centre of its bounding box
    (:func:`pipeline.parts.translated`; ``Part.origin`` says where it lies in the file), said
    by a GeometryWarning; the container's likewise (the simulation's coordinates stay small:
    MuJoCo keeps mesh vertices in single precision). Configured poses and an explicit
    ``schedule.reference`` (other than [0, 0, 0], the default: the moved origin) stay in the
    files' coordinates and are carried over (:func:`build_trajectory`,
    :func:`build_schedule_options`).

    Raises
    ------
    ConfigError
        When a part's size is implausible for its declared unit (:data:`SIZE_RANGE`).
    """
    ins = load_part(config.insertor.mesh, config.insertor.unit, name="insertor", union=config.insertor.union,
                    deflection=config.insertor.tessellation)
    con = load_part(config.container.mesh, config.container.unit, name="container", union=config.container.union,
                    deflection=config.container.tessellation)
    from .parts import translated

    origin = _far_origin(config, ins, "insertor")
    if origin is not None:
        ins = translated(ins, origin)
    origin = _far_origin(config, con, "container")
    if origin is not None:
        con = translated(con, origin)
    factor = UNITS
    clearance = config.contacts.clearance
    for part, spec, where in ((ins, config.insertor, "insertor"), (con, config.container, "container")):
        if part.deflection is not None and clearance > 0 and part.deflection >= clearance:
            given = "" if spec.tessellation is not None else " (the default, 1e-4 of its size)"
            raise ConfigError(f"{config.source}: {where}.tessellation: the {where}'s facets may leave its exact "
                              f"surfaces by {part.deflection:.3g} m{given}, not below the clearance "
                              f"({clearance:.3g} m, contacts.clearance) they are meant to resolve: set "
                              f"{where}.tessellation to a tenth of the clearance or less")
        size = _size(part)
        if not SIZE_RANGE[0] <= size <= SIZE_RANGE[1]:
            raw = size / factor.get(spec.unit, 1.0)
            likely = [u for u, f in factor.items() if SIZE_RANGE[0] * 10 <= raw * f <= SIZE_RANGE[1] / 5 and u != spec.unit]
            hint = f"; is the mesh in {' or '.join(likely)}? set {where}.unit: {likely[0]}" if likely else ""
            raise ConfigError(f"{config.source}: {where}.unit: with unit {spec.unit!r} the {where} is {size:.4g} m "
                              f"across, not a plausible part{hint}")
    return ins, con


def path_tolerance(config: Config, container: Part) -> float:
    """Metres: interpenetration below this is touching (zero-clearance parts) or round-off: the
    contact states' geometric tolerance (default 1e-6 of the container's size), and at least the
    configured clearance (which widens the cavity afterwards)."""
    geo = config.contacts.geometric_tolerance
    return max(1e-6 * _size(container) if geo is None else geo, config.contacts.clearance)


def _seat_before(insertor: Part, container: Part, traj: Trajectory, tol: float, samples: int = 64):
    """An automatic trajectory that runs into material from some pose to its goal after the
    insertor's leading end has gone into the container (by more than a hundredth of the
    insertor's length along the insertion): the insertor seats on a face ahead of it before the
    cavity's far end, as a stepped pin's collar on the top face. Returns ``(the trajectory ending
    where the meshes first meet, found by bisection on FCL's collision test; its travel in
    metres)``, or None (a clear path, one through material, or an insertor that does not go in:
    the caller's check decides). Cheap: collision tests at ``samples`` poses, and the penetration
    depth (:func:`pipeline.criticalpoints.penetration_depths`, seconds on fine meshes) only at the
    first pose where the meshes meet before the goal. Parts that touch along the way (zero
    clearance) are not examined further: a collar on such a pin is not found."""
    from .criticalpoints import collision_pair, meets, penetration_depth, place

    a, b = collision_pair(insertor, container)

    def meeting(s_):
        return meets(place(a, traj.pose(s_)), b)

    values = np.linspace(0.0, 1.0, max(2, int(samples)))
    met = np.array([meeting(float(x)) for x in values])
    if not met.any():
        return None
    k0 = int(np.argmax(met))
    if k0 == 0 or k0 == len(values) - 1 or not met[k0:].all():
        return None  # meeting at the start, only at the goal (seated there), or not one run to it
    if penetration_depth(insertor, container, traj.pose(float(values[k0]))) <= tol:
        return None  # touching along the way (zero clearance; a collar on such a pin is not found)
    lo, hi = float(values[k0 - 1]), float(values[k0])
    for _ in range(45):  # to the last pose where the meshes do not meet
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if meeting(mid) else (mid, hi)
    v = traj.twist()[:3]
    length = float(np.linalg.norm(v))
    if length == 0 or lo <= 0:
        return None
    d = v / length
    if not _faces_ahead(a, b, container, traj.pose(hi), d):
        return None  # it meets a wall, not a face ahead of it (a hole tilted from the path)
    seat = traj.pose(lo)
    lead = float((seat.apply(insertor.vertices) @ d).max())
    entry = float((container.vertices @ d).min())
    extent = float(np.ptp(insertor.vertices @ (seat.rotation.T @ d)))
    if lead - entry <= 1e-2 * extent:
        return None  # it stops at the opening: it does not go in
    return Trajectory(traj.start, seat), lo * length


SEAT_FACING = 0.5
"""A seat's container face must face the insertor: its outward normal within 60 degrees of the
insertion's reverse (``n . -d >= this``)."""


def _faces_ahead(a, b, container: Part, pose, d) -> bool:
    """Whether, with the insertor's collision object ``a`` at ``pose`` first meeting the
    container's ``b``, some container triangle it meets faces it (:data:`SEAT_FACING`): a
    shoulder's face or a floor, not the wall of a hole tilted from the path (whose normal is
    nearly across the insertion ``d``, container frame)."""
    import fcl

    from .criticalpoints import place

    result = fcl.CollisionResult()
    fcl.collide(place(a, pose), b, fcl.CollisionRequest(num_max_contacts=256, enable_contact=True), result)
    normals = np.asarray(container.trimesh().face_normals, dtype=float)
    hit = [c.b2 for c in result.contacts if 0 <= c.b2 < len(normals)]
    return bool(hit) and bool(np.any(normals[hit] @ -np.asarray(d, dtype=float) >= SEAT_FACING))


def _penetration_text(hits, traj: Trajectory, insertor: Part, container: Part, tol: float) -> str:
    """Where and how far the insertor enters the container along ``traj`` (hits of path_penetrations)."""
    from .criticalpoints import penetration_depth

    s0, d0 = hits[0]
    if s0 == 0:
        return f"the insertor is {d0 * 1e3:.4g} mm inside the container at the start pose"
    from .criticalpoints import collision_pair, meets, place

    lo, hi = max(0.0, s0 - 1.0 / 63), s0  # the samples are 64 apart in s; the entry is between
    a, b = collision_pair(insertor, container)
    if not meets(place(a, traj.pose(lo)), b):
        # Apart there: the entry is where the meshes first meet (FCL's test, much cheaper than
        # a depth), then the depth decides the rest of the way.
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if meets(place(a, traj.pose(mid)), b) else (mid, hi)
        lo = max(lo, hi - 1e-6)
    for _ in range(40):
        if hi - lo <= 1e-12:
            break
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if penetration_depth(insertor, container, traj.pose(mid)) > tol else (mid, hi)
    s_end = hits[-1][0]
    travel = traj.length
    end = "the goal pose" if s_end == 1 else f"s = {s_end:.4g}"
    text = f"the insertor enters the container's material at s = {hi:.4g} ({hi * travel * 1e3:.4g} mm of travel)"
    if travel > 0 and s_end > hi:
        text += f" and goes {(s_end - hi) * travel * 1e3:.4g} mm further, to {end}"
    else:
        text += f", until {end}"
    depth = max(d for _, d in hits)
    return text + f" (up to {depth * 1e3:.4g} mm inside it)"


def build_trajectory(config: Config, insertor: Part, container: Part, *, check: bool = True) -> Trajectory:
    """The configuration's nominal trajectory, checked to keep the parts apart.

    With ``mode: auto`` and no ``axis``, the container's most distinct principal axis is tried
    first; when the path along it runs through material, the other principal axes, both ways,
    and the insertor turned end for end, and the first clear path is used (a
    :class:`~pipeline.errors.GeometryWarning` says so).

    Parameters
    ----------
    check : bool
        Check the path (64 poses, FCL, :func:`pipeline.criticalpoints.path_penetrations`).

    Raises
    ------
    ConfigError
        A zero-length trajectory, poses far from the parts (units), or a path along which the
        insertor enters the container's material by more than :func:`path_tolerance` (where and
        how deep); with ``auto`` and no clear path on any axis, asking for ``axis`` or poses.
    """
    import warnings

    from .criticalpoints import path_penetrations
    from .errors import GeometryWarning

    spec = config.trajectory
    tol = path_tolerance(config, container)
    size = max(_size(container), _size(insertor))
    if spec.mode == "poses":
        start, goal = spec.start, spec.goal
        if insertor.origin is not None or container.origin is not None:
            # The poses are of the files' frames: x_c' + o_c = R (x_i' + o_i) + p.
            oi = np.zeros(3) if insertor.origin is None else np.asarray(insertor.origin, dtype=float)
            oc = np.zeros(3) if container.origin is None else np.asarray(container.origin, dtype=float)
            start, goal = (Pose(P.rotation, P.translation + P.rotation @ oi - oc) for P in (start, goal))
        traj = Trajectory(start, goal)
        for name, pose in (("start", start), ("goal", goal)):
            far = float(np.linalg.norm(pose.translation - container.vertices.mean(axis=0)))
            if far > 100 * size:
                raise ConfigError(f"{config.source}: trajectory.{name}.translation is {far:.4g} m from the container, "
                                  f"whose size is {size:.4g} m: poses are in metres (millimetres given?)")
        if traj.length < 1e-9 * size and np.allclose(spec.start.rotation, spec.goal.rotation, atol=1e-12):
            raise ConfigError(f"{config.source}: trajectory: start and goal are the same pose (a zero-length path)")
        if check:
            hits = path_penetrations(insertor, container, traj, tol)
            if hits:
                raise ConfigError(f"{config.source}: trajectory: {_penetration_text(hits, traj, insertor, container, tol)}; "
                                  "check the poses (metres, insertor2container) and the parts")
        return traj
    mesh = container.trimesh()
    fit = []  # the insertor's end section, measured when the first hole is tried
    bore = []  # the insertor's bore centre, found when the first pin is tried (each pin attempt uses it)

    def attempts():
        """(axis, flip, hole) to try, in order: each axis through the container's centroid, then
        through the centres of the holes of its end sections (a hole off the centroid's line, or
        one the centroid's line meets off centre, as a D-shaped hole)."""
        base = [(spec.axis, False)]
        if spec.axis is None:
            # Principal axes turned onto planar faces' normals (an off-centre hole tilts them).
            axes = [_face_axis(mesh, a) for a in np.asarray(mesh.principal_inertia_vectors, dtype=float)]
            base += [(tuple(a), f) for f in (False, True) for a in axes] + [(None, True)]
        seen = set()
        for axis, flip in base:
            yield axis, flip, None
            try:
                a = _face_axis(mesh, part_axis(container)) if axis is None else np.asarray(axis, dtype=float)
            except MeshError:
                continue
            holes = hole_sections(container, a)
            if holes and not fit:
                fit.append(end_section_area(insertor))
            # A through hole tilted from the axis first (its two ends' centres off one line
            # along it): a path along the axis into it would stop against its wall.
            for h in _by_fit(tilted_holes(holes), fit[0] if fit else None) + _by_fit(holes, fit[0] if fit else None):
                key = (tuple(np.round(h.axis, 9)), tuple(np.round(h.centre / size, 9)), flip)
                if key not in seen:
                    seen.add(key)
                    yield tuple(h.axis), flip, h
        # No cavity in the container: the insertor's (a sleeve over a pin), each axis both ways.
        for axis, flip in base:
            yield axis, flip, PIN

    failed, first_error = [], None
    for axis, flip, hole in attempts():
        try:
            if hole is PIN:
                cavity = find_pin(container, axis)
            else:
                cavity = (find_cavity(container, axis, point=None if hole is None else hole.centre)
                          if axis is not None else None)
            traj = nominal_trajectory(insertor, container, depth=spec.depth, clearance_start=spec.clearance_start,
                                      cavity=cavity, flip=flip,
                                      insertor_point=_pin_bore(bore, insertor) if hole is PIN else None)
        except (InputError, MeshError) as exc:
            if first_error is None:
                first_error = exc
            if isinstance(exc, InputError):
                raise ConfigError(f"{config.source}: trajectory: {exc}") from exc
            continue
        if traj.length < 1e-9 * size:
            raise ConfigError(f"{config.source}: trajectory: the automatic trajectory has zero length (the insertor "
                              "starts at its goal); give trajectory.depth or poses")
        if hole is not PIN:
            coaxial = coaxial_trajectory(insertor, container, traj)  # the profiles are read once per part
            if coaxial is not None:
                traj = coaxial[0]
                warnings.warn(f"{config.source}: trajectory: moved {coaxial[1] * 1e6:.4g} um (and turned) "
                              f"to put the insertor's cylinder axis on the container's (their centroids are off "
                              f"the axes by different amounts, as a D-shaped fit's)", GeometryWarning, stacklevel=2)
        seated = _seat_before(insertor, container, traj, tol) if check and spec.depth is None else None
        if seated is not None:
            traj, travel = seated
            where = ("over the pin (on the face it stands on, or a blind bore on its tip)" if hole is PIN else
                     "before the cavity's far end (a shoulder or a step on a face ahead of it)")
            warnings.warn(f"{config.source}: trajectory: the insertor seats {travel * 1e3:.4g} mm along the "
                          f"insertion, {where}: the trajectory ends there", GeometryWarning, stacklevel=2)
        if check and path_penetrations(insertor, container, traj, tol, first=True):
            failed.append(traj)
            continue
        axis_text = np.round(traj.twist()[:3] / max(traj.length, 1e-300), 6).tolist()
        if hole is PIN:
            warnings.warn(f"{config.source}: trajectory: no cavity opens in the container along its axes; inserting "
                          f"along {axis_text} over the container's pin at "
                          f"{np.round(cavity.point * 1e3, 4).tolist()} mm (the insertor's bore over it)"
                          + (" with the insertor turned end for end" if flip else ""), GeometryWarning, stacklevel=2)
        elif hole is not None:
            where = (f", the axis of a tilted through hole (the line through its two ends' centres, midway at "
                     f"{np.round(hole.centre * 1e3, 4).tolist()} mm)" if hole.tilted else
                     f" through the centre of the hole in the container's section at "
                     f"{np.round(hole.centre * 1e3, 4).tolist()} mm")
            warnings.warn(f"{config.source}: trajectory: the line through the container's centroid gives no clear "
                          f"insertion; inserting along {axis_text}{where}"
                          + (" with the insertor turned end for end" if flip else ""), GeometryWarning, stacklevel=2)
        elif failed:
            warnings.warn(f"{config.source}: trajectory: the container's most distinct principal axis gives a path "
                          f"through material ({_failure_text(failed, first_error, insertor, container, tol)}); "
                          f"inserting along "
                          f"{axis_text}" + (" with the insertor turned end for end" if flip else "") + " instead",
                          GeometryWarning, stacklevel=2)
        return traj
    if spec.axis is not None and (failed or first_error is None):
        raise ConfigError(f"{config.source}: trajectory: along trajectory.axis {list(spec.axis)} "
                          f"{_failure_text(failed, first_error, insertor, container, tol)}; check the axis and depth, "
                          "or give the trajectory as poses")
    if not failed and first_error is not None:
        raise ConfigError(f"{config.source}: trajectory: {first_error}") from first_error
    raise ConfigError(f"{config.source}: trajectory: no principal axis of the container gives a clear insertion "
                      f"({_failure_text(failed, first_error, insertor, container, tol)} along the first); give "
                      "trajectory.axis or the trajectory as poses")


PIN = "pin"  # build_trajectory's attempt over a protrusion of the container (find_pin)


def _pin_bore(cache: list, insertor: Part):
    """:func:`_bore_centre`, found once per trajectory search (``cache`` holds it)."""
    if not cache:
        cache.append(_bore_centre(insertor))
    return cache[0]


def _bore_centre(insertor: Part):
    """The centre of the insertor's largest hole in its sections near its ends along its axis
    (:func:`pipeline.trajectory.hole_sections`, insertor frame): a sleeve's bore, put on the
    pin's line (it may be off the sleeve's centroid); None without a hole or a distinct axis."""
    try:
        holes = hole_sections(insertor, part_axis(insertor))
    except MeshError:
        return None
    return holes[0].centre if holes else None


def _by_fit(holes, area):
    """Holes in the order to try them: those at least ``area`` (the insertor's end section) from
    the smallest up, the tightest fit first (a plate's pin hole before its larger bore, which the
    peg would pass through untouched), then the others, largest first; by area alone without it."""
    if area is None or area <= 0:
        return sorted(holes, key=lambda h: -h.area)
    fits = sorted((h for h in holes if h.area >= (1 - 1e-3) * area), key=lambda h: h.area)
    return fits + sorted((h for h in holes if h.area < (1 - 1e-3) * area), key=lambda h: -h.area)


def _failure_text(failed, error, insertor: Part, container: Part, tol: float) -> str:
    """What went wrong with the first automatic path tried: where it enters material (measured
    here, for the message, at its first penetrating pose and at the goal), or the error that
    refused its cavity."""
    from .criticalpoints import path_penetrations

    if failed:
        from .criticalpoints import penetration_depth

        # The first penetrating pose and the goal's depth: the full path's depths (every colliding
        # pose's points at once) cost minutes and, on a 5,000-triangle block, more memory than
        # the machine has, for a message.
        hits = path_penetrations(insertor, container, failed[0], tol, first=True)
        end = penetration_depth(insertor, container, failed[0].goal)
        if hits and hits[0][0] < 1.0 and end > tol:
            hits = hits + [(1.0, end)]
        return _penetration_text(hits, failed[0], insertor, container, tol)
    return str(error)


HORIZON_CLEARANCES = 2.0
"""Without a configured ``contact_horizon``, parts with a nominal clearance get this many times
it (:func:`horizon_choice`): errors up to the clearance itself beyond it are planned for."""

_CLEARANCES: dict = {}  # (id(insertor), id(container), id(trajectory)) -> (the three, Clearance)


def _measured_clearance(insertor: Part, container: Part, trajectory):
    """The parts' clearance if :func:`_clearance` has measured it, else None."""
    hit = _CLEARANCES.get((id(insertor), id(container), id(trajectory)))
    if hit is None or hit[0] is not insertor or hit[1] is not container or hit[2] is not trajectory:
        return None
    return hit[3]


def _clearance(insertor: Part, container: Part, trajectory):
    from .criticalpoints import nominal_clearance

    c = _measured_clearance(insertor, container, trajectory)
    if c is None:
        if len(_CLEARANCES) > 8:
            _CLEARANCES.clear()
        c = nominal_clearance(insertor, container, trajectory, contact=1e-6 * _size(container))
        _CLEARANCES[(id(insertor), id(container), id(trajectory))] = (insertor, container, trajectory, c)
    return c


def horizon_choice(config: Config, container: Part, insertor: Part | None = None, trajectory=None) -> tuple:
    """The contact horizon (metres) and how it was chosen, one phrase.

    The configured ``contact_horizon``; else, with the insertor and the trajectory, for parts
    with a clearance (their nearest lateral approach along the insertion,
    :func:`pipeline.criticalpoints.nominal_clearance`, is positive and no part touches the other
    before the goal) :data:`HORIZON_CLEARANCES` times that clearance, when it is under a
    twentieth of the container's size (the perturbation bounds default to the horizon, so the
    errors planned for are about the clearance itself); else 1e-6 of the container's size:
    contact, for zero-clearance nominal parts like the paper's.

    Raises
    ------
    ConfigError
        When the configured horizon is a tenth of the container's size or more (units); when a
        configured ``contacts.geometric_tolerance`` exceeds the parts' measured clearance (with
        the insertor and the trajectory): no state inside the cavity could be told apart.
    """
    size = _size(container)
    geo = config.contacts.geometric_tolerance
    if geo is not None and insertor is not None and trajectory is not None:
        c = _clearance(insertor, container, trajectory)
        if not c.touching and np.isfinite(c.distance) and 0 < c.distance < geo:
            raise ConfigError(f"{config.source}: contacts.geometric_tolerance ({geo:.3g} m) exceeds the parts' "
                              f"clearance ({c.distance:.3g} m, their nearest lateral approach along the insertion, "
                              f"at s = {c.s:.3g}): no contact state inside the cavity could be told apart")
    if config.contact_horizon is not None:
        if config.contact_horizon >= 0.1 * size:
            raise ConfigError(f"{config.source}: contact_horizon {config.contact_horizon:g} m is "
                              f"{config.contact_horizon / size:.3g} times the container's size "
                              f"({size:.4g} m): the horizon is metres (millimetres given?)")
        return float(config.contact_horizon), "configured"
    tiny = 1e-6 * size
    if insertor is not None and trajectory is not None:
        c = _clearance(insertor, container, trajectory)
        if not c.touching and np.isfinite(c.distance) and tiny < HORIZON_CLEARANCES * c.distance < 0.05 * size:
            return (HORIZON_CLEARANCES * c.distance,
                    f"the default for parts with a clearance: {HORIZON_CLEARANCES:g} times their nearest lateral "
                    f"approach along the insertion, {c.distance:.3g} m at s = {c.s:.3g}")
    return tiny, "the default: 1e-6 of the container's size"


def contact_horizon(config: Config, container: Part, insertor: Part | None = None, trajectory=None) -> float:
    """The contact horizon, metres (:func:`horizon_choice`; without the insertor and the trajectory
    the default is 1e-6 of the container's size)."""
    return horizon_choice(config, container, insertor, trajectory)[0]


def build_perturbation(config: Config, insertor: Part, container: Part, trajectory=None):
    """The configured perturbation bounds (:class:`pipeline.contacts.Perturbation`), defaults
    filled in: translation = the contact horizon, rotation = horizon / the insertor's radius
    (largest distance of a vertex from the insertor frame origin); with ``contacts.round_bounds``,
    rounded about the insertion direction of ``trajectory`` (needed then). The rotations turn
    about the insertor frame origin, which :func:`build_parts` keeps on the part
    (:data:`FAR_ORIGIN`)."""
    from .contacts import Perturbation

    h = contact_horizon(config, container, insertor, trajectory)
    spec = config.contacts
    translation = spec.translation if spec.translation is not None else (h,) * 3
    radius = float(np.linalg.norm(insertor.vertices, axis=1).max())
    rotation = spec.rotation if spec.rotation is not None else (h / radius,) * 3
    box = Perturbation.box(translation, rotation)
    if not spec.round_bounds:
        return box
    if trajectory is None:
        raise InputError(f"{config.source}: contacts.round_bounds needs the trajectory (its insertion axis)")
    v = np.asarray(trajectory.twist()[:3], dtype=float)
    if np.linalg.norm(v) == 0 or np.linalg.norm(trajectory.twist()[3:]) > 0:
        raise ConfigError(f"{config.source}: contacts.round_bounds needs a straight insertion without rotation "
                          "(the bounds are round about its axis)")
    return box.rounded(v)


def build_schedule_options(config: Config, insertor: Part, container: Part | None = None, trajectory=None):
    """The configuration's schedule options with their defaults that depend on the parts filled
    in (:meth:`pipeline.schedule.ScheduleOptions.for_insertor`): ``torque_scale``, the insertor's
    radius about the reference point; with the trajectory, ``insertor_radius`` about its
    insertion axis; with the container too, ``clearance``: ``contacts.clearance`` when set (the
    cavity is widened by it), else the parts' nearest lateral approach along the insertion
    (:func:`pipeline.criticalpoints.nominal_clearance`, 33 poses), none when they touch."""
    sched = config.schedule
    if insertor.origin is not None and any(sched.reference):  # an explicit reference, in the file's frame
        from dataclasses import replace as _replace

        sched = _replace(sched, reference=tuple(float(x) for x in np.asarray(sched.reference) - insertor.origin))
    if trajectory is None:
        return sched.for_insertor(insertor)
    v = np.asarray(trajectory.twist()[:3], dtype=float)
    axis = trajectory.pose(0.0).rotation.T @ v if np.linalg.norm(v) > 0 else None
    clearance = None
    if container is not None:
        if config.contacts.clearance > 0:
            clearance = float(config.contacts.clearance)
        else:
            from .criticalpoints import nominal_clearance

            c = _measured_clearance(insertor, container, trajectory)  # the horizon's default (129 poses)
            if c is None:
                c = nominal_clearance(insertor, container, trajectory, samples=33, contact=1e-6 * _size(container))
            clearance = float(c.distance) if not c.touching and np.isfinite(c.distance) and c.distance > 0 else None
    return sched.for_insertor(insertor, axis=axis, clearance=clearance)


def part_fingerprints(config: Config) -> dict:
    """What identifies the parts a schedule was computed for: each mesh file's path, unit and
    SHA-256, and the contact states' clearance (metres)."""
    import hashlib

    def one(spec: PartSpec) -> dict:
        out = {"mesh": str(spec.mesh), "unit": spec.unit, "sha256": hashlib.sha256(spec.mesh.read_bytes()).hexdigest()}
        if spec.tessellation is not None:
            out["tessellation"] = spec.tessellation
        return out

    return {"insertor": one(config.insertor), "container": one(config.container), "clearance": config.contacts.clearance}
