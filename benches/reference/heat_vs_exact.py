#!/usr/bin/env python3
"""diffsym's heat-method geodesics against exact polyhedral geodesics on the same meshes.

For each mesh, the `geodesic_rows` example of diffsym-distance writes the mesh as the loader
cleans it (unit area), strided sources and the heat-method rows from them at each heat time
t = F h². pygeodesic's exact algorithm (Mitchell-Mount-Papadimitriou, as in Surazhsky et al.)
gives the true distances from the same sources, each mesh in its own process. Prints per mesh
and factor, over the vertices farther than 0.05 from the source: the median and 95th
percentile relative error, the median signed error (bias), and the largest asymmetry
|d(a,b) - d(b,a)| / max between two sources.

    python3 benches/reference/heat_vs_exact.py --factors 1,2,10 \
        $DIFFSYM_DATA/tosca/cat0.off $DIFFSYM_DATA/shrec16/kid01.off
"""
import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np


def read_off(path):
    with open(path) as f:
        lines = f.read().split("\n")
    n, m, _ = map(int, lines[1].split())
    vertices = np.array([list(map(float, l.split())) for l in lines[2 : 2 + n]])
    faces = np.array([list(map(int, l.split()[1:4])) for l in lines[2 + n : 2 + n + m]], dtype=np.int32)
    return vertices, faces


def exact(folder):
    """Child process: exact distances from every source, saved beside the heat rows."""
    import pygeodesic.geodesic as geodesic

    vertices, faces = read_off(os.path.join(folder, "mesh.off"))
    sources = np.loadtxt(os.path.join(folder, "sources.txt"), dtype=np.int64, ndmin=1)
    algorithm = geodesic.PyGeodesicAlgorithmExact(vertices, faces)
    rows = [algorithm.geodesicDistances(np.array([s]), None)[0] for s in sources]
    np.save(os.path.join(folder, "exact.npy"), np.array(rows))


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("meshes", nargs="*")
    parser.add_argument("--factors", default="1,2,10", help="heat times t = F h², comma-separated")
    parser.add_argument("--sources", type=int, default=12)
    parser.add_argument("--exact-child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.exact_child:
        exact(args.exact_child)
        return
    factors = args.factors.split(",")
    print(f"{'mesh':28s} {'t/h²':>5s} {'median':>7s} {'p95':>7s} {'bias':>7s} {'asym':>6s}")
    for mesh in args.meshes:
        folder = tempfile.mkdtemp(prefix="heat_vs_exact_")
        subprocess.run(
            ["cargo", "run", "--quiet", "--release", "-p", "diffsym-distance", "--example",
             "geodesic_rows", "--", mesh, folder, str(args.sources), *factors],
            check=True,
        )
        child = subprocess.run([sys.executable, __file__, "--exact-child", folder])
        name = "/".join(mesh.split("/")[-2:])
        if child.returncode != 0:
            print(f"{name:28s} exact geodesics failed (exit {child.returncode})")
            continue
        truth = np.load(os.path.join(folder, "exact.npy"))
        sources = np.loadtxt(os.path.join(folder, "sources.txt"), dtype=np.int64, ndmin=1)
        far = (truth > 0.05) & np.isfinite(truth)
        for factor in factors:
            heat = np.loadtxt(os.path.join(folder, f"heat_{factor}.txt"), ndmin=2)
            signed = (heat - truth)[far] / truth[far]
            asymmetry = max(
                abs(heat[k, sources[l]] - heat[l, sources[k]]) / max(heat[k, sources[l]], heat[l, sources[k]])
                for k in range(len(sources))
                for l in range(k + 1, len(sources))
            )
            print(
                f"{name:28s} {factor:>5s} {np.median(np.abs(signed)):7.4f} "
                f"{np.percentile(np.abs(signed), 95):7.4f} {np.median(signed):+7.4f} {asymmetry:6.3f}"
            )


if __name__ == "__main__":
    main()
