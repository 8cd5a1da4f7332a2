#!/usr/bin/env python3
"""Side-by-side eigensolve: diffsym against scipy eigsh on the same meshes, in one run.

For each mesh: `diffsym eigen` exports L and A (cache off); then, `repeat` rounds, each
solving once with diffsym, once with the `--baseline` binary if given (another diffsym build,
e.g. the last commit's), and once with eigsh_reference.py on the exported operators (same k,
sigma and tolerance), so that a shared machine's load changes hit every solver alike. Prints
one row per mesh: median seconds of each, their ratio, the largest relative eigenvalue
disagreement (lambda_1.. ; lambda_0 = 0 is compared against lambda_1), diffsym's worst
residual and orthonormality error, and the load average at the end. Both timings cover
factorisation and iteration, not file reading.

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
    parser.add_argument("--baseline", default=None, help="a second diffsym binary, timed in the same rounds")
    args = parser.parse_args()

    rows = []
    with tempfile.TemporaryDirectory() as operators:
        for mesh in args.meshes:
            stem = os.path.splitext(os.path.basename(mesh))[0]
            def command(binary):
                line = [binary, "eigen", mesh, "-k", str(args.k), "--shift", str(args.sigma), "--no-cache", "--json"]
                if args.threads:
                    line += ["--threads", str(args.threads)]
                return line
            first = run_json(command(args.diffsym) + ["--export-operators", operators])
            ours, baseline, reference = [first], [], []
            for i in range(args.repeat):
                if i > 0:
                    ours.append(run_json(command(args.diffsym)))
                if args.baseline:
                    baseline.append(run_json(command(args.baseline)))
                reference.append(run_json([
                    sys.executable, os.path.join(HERE, "eigsh_reference.py"),
                    os.path.join(operators, stem + ".L.mtx"), os.path.join(operators, stem + ".A.mtx"),
                    "-k", str(args.k), "--sigma", str(args.sigma), "--tol", str(args.tol), "--repeat", "1",
                ]))
            ours_seconds = statistics.median(r["eigen_seconds"] for r in ours)
            eigsh_seconds = statistics.median(r["median_seconds"] for r in reference)
            a, b = ours[0]["eigenvalues"], reference[0]["eigenvalues"]
            scale = abs(b[1])
            disagreement = max(abs(x - y) / max(abs(y), scale) for x, y in zip(a, b))
            row = {
                "mesh": stem, "vertices": reference[0]["vertices"], "k": args.k,
                "diffsym_s": ours_seconds, "eigsh_s": eigsh_seconds,
                "speedup": eigsh_seconds / ours_seconds,
                "max_rel_eigenvalue_diff": disagreement,
                "diffsym_worst_residual": max(max(r["residuals"]) for r in ours),
                "diffsym_orthonormality_error": max(r["orthonormality_error"] for r in ours),
                "diffsym_runs_s": [r["eigen_seconds"] for r in ours],
                "eigsh_runs_s": [r["median_seconds"] for r in reference],
                "load_average": os.getloadavg(),
            }
            if args.baseline:
                row["baseline_s"] = statistics.median(r["eigen_seconds"] for r in baseline)
                row["baseline_runs_s"] = [r["eigen_seconds"] for r in baseline]
                row["baseline_speedup"] = eigsh_seconds / row["baseline_s"]
            rows.append(row)
            os.remove(os.path.join(operators, stem + ".L.mtx"))
            os.remove(os.path.join(operators, stem + ".A.mtx"))
    baseline = " baseline s  speedup" if args.baseline else ""
    print(f"{'mesh':<16} {'vertices':>8} {'k':>4} {'diffsym s':>10} {'eigsh s':>9} {'speedup':>8}{baseline} "
          f"{'max rel diff':>13} {'residual':>9} {'orthonorm':>9} {'load':>5}")
    for r in rows:
        baseline = f" {r['baseline_s']:>10.3f} {r['baseline_speedup']:>7.2f}x" if args.baseline else ""
        print(f"{r['mesh']:<16} {r['vertices']:>8} {r['k']:>4} {r['diffsym_s']:>10.3f} {r['eigsh_s']:>9.3f} "
              f"{r['speedup']:>7.2f}x{baseline} {r['max_rel_eigenvalue_diff']:>13.2e} "
              f"{r['diffsym_worst_residual']:>9.1e} {r['diffsym_orthonormality_error']:>9.1e} {r['load_average'][0]:>5.2f}")
    print(json.dumps(rows), file=sys.stderr)


if __name__ == "__main__":
    main()
