#!/usr/bin/env python3
"""Side-by-side eigensolve: diffsym against scipy eigsh on the same meshes, in one run.

For each mesh: `diffsym eigen` exports L and A and solves (cache off), `repeat` times; then
eigsh_reference.py solves the exported operators with the same k, sigma and tolerance,
`repeat` times. Prints one row per mesh: median seconds of each, their ratio, and the
largest relative eigenvalue disagreement (lambda_1.. ; lambda_0 = 0 is compared against
lambda_1). Both timings cover factorisation and iteration, not file reading.

    python3 benches/reference/compare_eigensolvers.py --diffsym target/release/diffsym \
        -k 100 $DIFFSYM_DATA/tosca/david1.off
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))


def run_json(command):
    result = subprocess.run(command, check=True, capture_output=True, text=True)
    return json.loads(result.stdout)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("meshes", nargs="+")
    parser.add_argument("--diffsym", default="target/release/diffsym")
    parser.add_argument("-k", type=int, default=100)
    parser.add_argument("--sigma", type=float, default=-0.01)
    parser.add_argument("--tol", type=float, default=1e-10)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="diffsym --threads")
    args = parser.parse_args()

    rows = []
    with tempfile.TemporaryDirectory() as operators:
        for mesh in args.meshes:
            stem = os.path.splitext(os.path.basename(mesh))[0]
            command = [args.diffsym, "eigen", mesh, "-k", str(args.k), "--shift", str(args.sigma), "--no-cache", "--json"]
            if args.threads:
                command += ["--threads", str(args.threads)]
            ours = [run_json(command + (["--export-operators", operators] if i == 0 else [])) for i in range(args.repeat)]
            reference = run_json([
                sys.executable, os.path.join(HERE, "eigsh_reference.py"),
                os.path.join(operators, stem + ".L.mtx"), os.path.join(operators, stem + ".A.mtx"),
                "-k", str(args.k), "--sigma", str(args.sigma), "--tol", str(args.tol), "--repeat", str(args.repeat),
            ])
            ours_seconds = statistics.median(r["eigen_seconds"] for r in ours)
            a, b = ours[0]["eigenvalues"], reference["eigenvalues"]
            scale = abs(b[1])
            disagreement = max(abs(x - y) / max(abs(y), scale) for x, y in zip(a, b))
            rows.append({
                "mesh": stem, "vertices": reference["vertices"], "k": args.k,
                "diffsym_s": ours_seconds, "eigsh_s": reference["median_seconds"],
                "speedup": reference["median_seconds"] / ours_seconds,
                "max_rel_eigenvalue_diff": disagreement,
                "diffsym_worst_residual": max(ours[0]["residuals"]),
            })
            os.remove(os.path.join(operators, stem + ".L.mtx"))
            os.remove(os.path.join(operators, stem + ".A.mtx"))
    print(f"{'mesh':<16} {'vertices':>8} {'k':>4} {'diffsym s':>10} {'eigsh s':>9} {'speedup':>8} {'max rel diff':>13}")
    for r in rows:
        print(f"{r['mesh']:<16} {r['vertices']:>8} {r['k']:>4} {r['diffsym_s']:>10.3f} {r['eigsh_s']:>9.3f} "
              f"{r['speedup']:>7.2f}x {r['max_rel_eigenvalue_diff']:>13.2e}")
    print(json.dumps(rows), file=sys.stderr)


if __name__ == "__main__":
    main()
