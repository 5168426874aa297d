"""The report's size and speed: building report.html, and rendering it in headless Chromium.

Run: ``python benchmarks/report.py [CONFIG ...]`` (default: the four example pairs with command
schedules). Per configuration: ``pipeline run`` into a temporary folder, then the size of
report.html, the time to build it again from schedule.json (:func:`pipeline.report.render_report`,
median of 3), and the time Chromium takes to load and lay it out (``--dump-dom``, median of 3),
with the time for an empty page subtracted (the browser's own start-up), side by side.
Goal (issue 18): the square peg's page under 2 MB and rendered in under 2 s.
"""

from __future__ import annotations

import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ["square_peg", "agh_square", "agh_hexagonal", "factory_rectangular"]


def _browser():
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


def _load_seconds(browser, page: Path, profile: Path) -> float:
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
             "--disable-component-update", "--disable-sync", f"--user-data-dir={profile}"]
    t0 = time.perf_counter()
    subprocess.run([browser, *flags, "--dump-dom", page.as_uri()], capture_output=True, check=True, timeout=300)
    return time.perf_counter() - t0


def main() -> int:
    from pipeline.config import build_parts, build_trajectory, load_config
    from pipeline.contacts import enlarge_cavity
    from pipeline.parts import extract_features
    from pipeline.report import render_report

    configs = [Path(c) for c in sys.argv[1:]] or [ROOT / "configs" / f"{c}.yaml" for c in DEFAULT]
    browser = _browser()
    print("| configuration | critical points | states | report.html | build (from schedule.json) | "
          "Chromium load and layout (less an empty page) | goal |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        empty = tmp / "empty.html"
        empty.write_text("<!DOCTYPE html><html><body></body></html>")
        base = statistics.median(_load_seconds(browser, empty, tmp / "p0") for _ in range(3)) if browser else None
        for cfg in configs:
            out = tmp / cfg.stem
            subprocess.run([sys.executable, "-m", "pipeline.cli", "run", str(cfg), "-o", str(out), "-q"],
                           capture_output=True, check=True)
            data = json.loads((out / "schedule.json").read_text())
            config = load_config(cfg)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ins, con = build_parts(config)
                traj = build_trajectory(config, ins, con)
                wide, _ = enlarge_cavity(con, extract_features(con), traj.twist()[:3], config.contacts.clearance)
            builds = []
            for _ in range(3):
                t0 = time.perf_counter()
                render_report(data, ins, wide, name=config.name)
                builds.append(time.perf_counter() - t0)
            page = out / "report.html"
            size = page.stat().st_size
            if browser:
                load = statistics.median(_load_seconds(browser, page, tmp / f"p-{cfg.stem}") for _ in range(3)) - base
                load_text = f"{load:.2f} s"
            else:
                load, load_text = None, "no Chromium"
            goal = ""
            if cfg.stem == "square_peg":
                ok = size < 2e6 and load is not None and load < 2.0
                goal = "2 MB, 2 s: " + ("met" if ok else "NOT MET")
            states = sum(len(cp["combinations"]) for cp in data["critical_points"])
            print(f"| {cfg.stem} | {len(data['critical_points'])} | {states} | {size / 1e6:.2f} MB | "
                  f"{statistics.median(builds):.2f} s | {load_text} | {goal} |")
    if base is not None:
        print(f"\n(an empty page takes {base:.2f} s in this browser, subtracted above)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
