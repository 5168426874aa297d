"""Round pegs with contacts of smooth elements (pipeline.contacts.revolution), side by side.

For the generated chamfered round peg and blind hole (meshes/make_round_peg.py) at 36, 72, 144 and
288 sides, its STEP solids, the STEP peg with a filleted tip (and its STL), the Factory round pair and the
generated pair without chamfers (sharp rims, 72 sides): critical points, states of smooth
elements, combinations (sampled directions), the contact states' time (serial, all critical
points), ``pipeline run``'s wall time, and the command at each point; then the facet model
(``contacts.revolution: false``) for comparison: its enumeration alone, with a time limit per point.

Run from the repository root: ``python benchmarks/revolution.py [--facets-limit 20]``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.contacts import contact_states_along  # noqa: E402
from pipeline.contacts.revolution import revolution_states  # noqa: E402
from pipeline.testing import configured_pair  # noqa: E402


def generated(folder: Path, sides: int, revolution: bool = True, limit=None) -> Path:
    path = folder / f"round_{sides}_{'smooth' if revolution else 'facets'}.yaml"
    mesh = ROOT / "meshes" / "round_peg"
    extra = "" if revolution else f"contacts: {{revolution: false, time_limit: {limit}}}\n"
    path.write_text(f"name: generated round peg, {sides} sides\n"
                    f"insertor: {{mesh: {(mesh / f'round_peg_{sides}.stl').as_posix()}, unit: mm}}\n"
                    f"container: {{mesh: {(mesh / f'round_hole_block_{sides}.stl').as_posix()}, unit: mm}}\n"
                    f"trajectory: {{mode: auto}}\ncontact_horizon: 0.0001\n{extra}")
    return path


def filleted_stl(folder: Path) -> Path:
    """The filleted STEP peg and the hole tessellated to STL (5 um): read as meshes."""
    from pipeline.parts import load_part

    mesh = ROOT / "meshes" / "round_peg"
    for name in ("round_peg_fillet", "round_hole_block"):
        load_part(mesh / f"{name}.step", None, deflection=5e-6).trimesh().export(folder / f"{name}.stl")
    path = folder / "fillet_stl.yaml"
    path.write_text("name: generated round peg with a filleted tip, STL\n"
                    f"insertor: {{mesh: {(folder / 'round_peg_fillet.stl').as_posix()}, unit: m}}\n"
                    f"container: {{mesh: {(folder / 'round_hole_block.stl').as_posix()}, unit: m}}\n"
                    "trajectory: {mode: auto}\ncontact_horizon: 0.0001\n")
    return path


def measure(path: Path, horizon: float, revolution: bool = True, limit=None):
    """Counts and times of one configuration; the facet model (``revolution`` False) by its
    enumeration alone (``verify=False``: its witnesses' exact checks and refinement take longer
    than the enumeration) and without ``pipeline run``."""
    from pipeline.config import contact_horizon

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = configured_pair(path)
        h = contact_horizon(s.cfg, s.con)
        t = time.perf_counter()
        states = contact_states_along(s.ins, s.con, s.traj, s.cps, s.pert, clearance=s.cfg.contacts.clearance,
                                      insertor_features=s.fi, container_features=s.fc, revolution=revolution,
                                      horizon=h, time_limit=limit, verify=revolution)
        contacts = time.perf_counter() - t
    smooth = sum(len(revolution_states(st.candidates, st.combinations, st.stats["revolution"]["sectors"]))
                 for st in states if "revolution" in st.stats)
    combos = sum(len(st.combinations) for st in states)
    complete = all(st.stats["complete"] for st in states)
    if not revolution:
        return len(s.cps), 0, combos, complete, contacts, float("nan"), []
    with tempfile.TemporaryDirectory() as out:
        t = time.perf_counter()
        run = subprocess.run([sys.executable, "-m", "pipeline.cli", "run", str(path), "-o", out, "-q"],
                             capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - t
    commands = [line.split("command wrench ")[1].split(" [")[0] for line in run.stdout.splitlines()
                if "command wrench" in line]
    return len(s.cps), smooth, combos, complete, contacts, wall if run.returncode == 0 else float("nan"), commands


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--facets-limit", type=float, default=20.0, help="seconds per point for the facet model")
    ap.add_argument("--sides", type=int, nargs="*", default=[36, 72, 144, 288])
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        cases = [(f"generated, {n} sides", generated(folder, n)) for n in args.sides]
        cases += [("generated, STEP", ROOT / "configs" / "round_peg.yaml"),
                  ("generated with a filleted tip, STEP", ROOT / "configs" / "round_peg_fillet.yaml"),
                  ("the same, tessellated to STL (5 um)", filleted_stl(folder)),
                  ("Factory round 8 mm", ROOT / "configs" / "factory_round.yaml"),
                  ("generated, sharp rims, 72 sides", ROOT / "configs" / "round_peg_sharp.yaml")]
        for name, path in cases:
            rows.append((name, "smooth") + measure(path, 1e-4))
        for n in args.sides[:1] + args.sides[-1:]:
            rows.append((f"generated, {n} sides", "facets")
                        + measure(generated(folder, n, False, args.facets_limit), 1e-4, False, args.facets_limit))
    print(f"| pair | model | critical points | smooth states | combinations | complete | contact states (s) "
          f"| pipeline run (s) | commands (N, N m) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, model, cps, smooth, combos, complete, contacts, wall, commands in rows:
        print(f"| {name} | {model} | {cps} | {smooth if model == 'smooth' else '-'} | {combos} | "
              f"{'yes' if complete else 'NO'} | {contacts:.1f} | {wall:.1f} | {'; '.join(commands)} |")


if __name__ == "__main__":
    main()
