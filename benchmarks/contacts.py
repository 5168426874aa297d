"""Contact-state benchmark: LPs and time per critical point, and the two HiGHS interfaces.

Run: ``python benchmarks/contacts.py [--configs square_peg agh_square ...] [--timeout S]``. For each
configuration and critical point it prints the candidates, guard points, sets examined, possible
combinations, LPs solved and seconds (highspy interface), then times one critical point's
enumeration with both interfaces (highspy and scipy's linprog) side by side. Each critical point
with symmetries is also run without them (``symmetry=False``), side by side; the tests compare the
two set by set. A configuration whose enumeration takes longer than ``--timeout`` seconds per
critical point is reported as such.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
import warnings
from pathlib import Path

from pipeline.contacts import contact_states
from pipeline.testing import configured_pair

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def _setup(name):
    warnings.simplefilter("ignore")
    s = configured_pair(CONFIGS / f"{name}.yaml")
    return s.cfg, s.ins, s.wide, s.fi, s.fw, s.traj, s.cps, s.pert


def _run(name, k, backend, symmetry, queue):
    cfg, ins, wide, fi, fw, traj, cps, pert = _setup(name)
    t = time.perf_counter()
    st = contact_states(ins, wide, cps[k], traj, pert, max_size=cfg.contacts.max_size, insertor_features=fi,
                        container_features=fw, backend=backend, symmetry=symmetry)
    queue.put((cps[k].s, st.stats, time.perf_counter() - t))


def _timed(name, k, backend, timeout, symmetry=True):
    q = mp.Queue()
    p = mp.Process(target=_run, args=(name, k, backend, symmetry, q))
    p.start()
    p.join(timeout)
    if p.is_alive():
        p.terminate()
        return None
    return q.get()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="*", default=["square_peg", "agh_square", "agh_hexagonal", "factory_round"])
    ap.add_argument("--timeout", type=float, default=120.0)
    args = ap.parse_args()
    print("| configuration | s | candidates | guards | symmetries | searched | examined | possible | LPs | seconds "
          "| without symmetry: LPs | seconds | same sets |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in args.configs:
        n = len(_setup(name)[6])
        total = plain_total = 0.0
        for k in range(n):
            out = _timed(name, k, "highspy", args.timeout)
            if out is None:
                print(f"| {name} | point {k} | | | | | | | | > {args.timeout:.0f} (stopped) | | | |")
                total = plain_total = float("inf")
                continue
            s, st, sec = out
            plain = _timed(name, k, "highspy", args.timeout, symmetry=False) if st["symmetries"] > 1 else out
            total += sec
            if plain is None:
                plain_total = float("inf")
                tail = f"| | > {args.timeout:.0f} (stopped) | |"
            else:
                plain_total += plain[2]
                same = plain[1]["possible"] == st["possible"] and plain[1]["examined"] >= st["searched"]
                tail = f"| {plain[1]['lps']} | {plain[2]:.2f} | {'counts equal' if same else 'DIFFERENT'} |"
            print(f"| {name} | {s:.6f} | {st['candidates']} | {st['guards']} | {st['symmetries']} | {st['searched']} | "
                  f"{st['examined']} | {st['possible']} | {st['lps']} | {sec:.2f} {tail}")
        print(f"| {name} | all | | | | | | | | {total:.2f} | | {plain_total:.2f} | |")
    print()
    print("| interface | square peg, first critical point, without symmetry: seconds | LPs |")
    print("|---|---|---|")
    for backend in ("highspy", "scipy"):
        out = _timed("square_peg", 0, backend, args.timeout * 4, symmetry=False)
        print(f"| {backend} | {out[2]:.2f} | {out[1]['lps']} |" if out else f"| {backend} | stopped | |")


if __name__ == "__main__":
    main()
