"""Loading and feature extraction against mesh size (issue 16: 300,000 triangles in a few seconds).

Run: ``python benchmarks/parts.py``. Icospheres of 5,120 to 327,680 triangles (radius 10 mm):
``part_from_arrays`` (validation and repair, self-intersection check included) and
``extract_features``, side by side, with the features found. A sphere has no planar faces, so
every triangle is a face (or a few merge within the angle tolerance): the worst case for the
feature count, and the case that collapsed to one face before this version.
"""

from __future__ import annotations

import time
import warnings

import trimesh

from pipeline.parts import extract_features, part_from_arrays


def main() -> int:
    print("| triangles | load and validate | features | faces | sharp edges | feature vertices |")
    print("|---|---|---|---|---|---|")
    for sub in (4, 5, 6, 7):
        mesh = trimesh.creation.icosphere(subdivisions=sub, radius=0.01)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter()
            part = part_from_arrays(mesh.vertices, mesh.faces)
            t1 = time.perf_counter()
            f = extract_features(part)
            t2 = time.perf_counter()
        print(f"| {len(mesh.faces):,} | {t1 - t0:.2f} s | {t2 - t1:.2f} s | {len(f.face_normals):,} | "
              f"{len(f.edges):,} | {len(f.feature_vertices):,} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
