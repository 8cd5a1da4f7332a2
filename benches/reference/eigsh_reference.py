#!/usr/bin/env python3
"""The reference eigensolve: scipy's eigsh (ARPACK, shift-invert) on operators exported by
`diffsym eigen FILE --export-operators DIR`.

Solves L phi = lambda A phi for the k smallest eigenvalues with the same shift sigma and
relative tolerance diffsym uses, and prints JSON: eigenvalues and the median wall time of
`repeat` solves (factorisation included, file reading excluded).

    python3 eigsh_reference.py DIR/mesh.L.mtx DIR/mesh.A.mtx -k 100 --sigma -0.01 --tol 1e-10
"""
import argparse
import json
import statistics
import time

import numpy as np
import scipy.io
import scipy.sparse.linalg


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("stiffness")
    parser.add_argument("mass")
    parser.add_argument("-k", type=int, default=100)
    parser.add_argument("--sigma", type=float, default=-0.01)
    parser.add_argument("--tol", type=float, default=1e-10)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    stiffness = scipy.io.mmread(args.stiffness).tocsc()
    mass = scipy.io.mmread(args.mass).tocsc()
    times = []
    values = None
    for _ in range(args.repeat):
        start = time.perf_counter()
        values, vectors = scipy.sparse.linalg.eigsh(stiffness, k=args.k, M=mass, sigma=args.sigma, which="LM", tol=args.tol)
        times.append(time.perf_counter() - start)
    order = np.argsort(values)
    values = values[order]
    vectors = vectors[:, order]
    residual = stiffness @ vectors - (mass @ vectors) * values
    print(json.dumps({
        "solver": "scipy.sparse.linalg.eigsh (ARPACK shift-invert, SuperLU)",
        "scipy": scipy.__version__,
        "vertices": stiffness.shape[0],
        "k": args.k,
        "sigma": args.sigma,
        "tol": args.tol,
        "seconds": times,
        "median_seconds": statistics.median(times),
        "eigenvalues": values.tolist(),
        "worst_residual_norm": float(np.linalg.norm(residual, axis=0).max()),
    }))


if __name__ == "__main__":
    main()
