#!/usr/bin/env python3
"""How exact a symmetry ground truth is, and how exact a run's map is, by what a reflection of
a symmetrically triangulated mesh must be: an involution (s(s(v)) = v) that sends edges to
edges. Per TOSCA mesh: the truth's mean |x_s(s(v)) - x_v| over sqrt(area) and the fraction
beyond 0.02, the fraction of its edges sent to edges and of its vertices on which it is an
involution; the same for the map of `diffsym run` (best.corr, each surface point taken at its
nearest corner) where a results folder is given, and the map's mean Euclidean distance to the
truth over sqrt(area).

    python3 benches/reference/truth_consistency.py [--data DATA] [--run OUT] [MESH...]

MESH is a TOSCA pose name (default: the 12 with a ground truth). Not part of the build or
the tests.
"""

import argparse
import os
import sys
from pathlib import Path

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.dont_write_bytecode = True  # no __pycache__ in the source tree
from heat_vs_exact import read_off  # noqa: E402
from pyfm_symmetry import default_data  # noqa: E402

TOSCA = ["cat0", "cat1", "cat2", "cat3", "centaur1", "centaur2", "david1", "david2",
         "horse1", "horse2", "michael1", "michael2"]


def measures(vertices, triangles, image):
    """(mean |x_f(f(v)) - x_v| / sqrt(area), fraction of it > 0.02, edges to edges, involution)."""
    e1 = vertices[triangles[:, 1]] - vertices[triangles[:, 0]]
    e2 = vertices[triangles[:, 2]] - vertices[triangles[:, 0]]
    scale = np.sqrt(0.5 * np.linalg.norm(np.cross(e1, e2), axis=1).sum())
    edges = np.unique(np.sort(np.concatenate(
        [triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1), axis=0)
    known = set(map(tuple, edges))
    sent = np.sort(image[edges], axis=1)
    to_edges = np.mean([tuple(e) in known for e in sent])
    back = np.linalg.norm(vertices[image[image]] - vertices, axis=1) / scale
    involution = np.mean(image[image] == np.arange(len(image)))
    return back.mean(), np.mean(back > 0.02), to_edges, involution, scale


def run_map(run, name, triangles):
    """The run's vertex map of `name`: each best.corr surface point at its nearest corner."""
    corr = np.loadtxt(run / f"{name}.off" / "best.corr")
    faces = corr[:, 0].astype(int) - 1
    return triangles[faces][np.arange(len(faces)), corr[:, 1:4].argmax(axis=1)]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("meshes", nargs="*", default=TOSCA)
    parser.add_argument("--data", type=Path, default=Path(default_data()),
                        help="the shared data folder (default: $DIFFSYM_DATA, else ../shared/data beside the repository)")
    parser.add_argument("--run", type=Path, help="a `diffsym run` results folder")
    args = parser.parse_args()
    print(f"{'mesh':10} {'truth |s(s(v))-v|':>18} {'>0.02':>6} {'edges':>6} {'invol':>6}"
          + (f" {'map |f(f(v))-v|':>16} {'edges':>6} {'invol':>6} {'map-truth':>9}"
             if args.run else ""))
    for name in args.meshes:
        vertices, triangles = read_off(args.data / "tosca" / f"{name}.off")
        kind = "".join(c for c in name if not c.isdigit())
        truth = np.loadtxt(args.data / "tosca" / f"{kind}.sym", dtype=int) - 1
        back, beyond, to_edges, involution, scale = measures(vertices, triangles, truth)
        line = f"{name:10} {back:18.5f} {beyond:6.3f} {to_edges:6.3f} {involution:6.3f}"
        if args.run:
            image = run_map(args.run, name, triangles)
            mback, _, medges, minv, _ = measures(vertices, triangles, image)
            error = np.linalg.norm(vertices[image] - vertices[truth], axis=1).mean() / scale
            line += f" {mback:16.5f} {medges:6.3f} {minv:6.3f} {error:9.5f}"
        print(line)


if __name__ == "__main__":
    main()
