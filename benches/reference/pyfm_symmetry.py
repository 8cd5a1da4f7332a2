#!/usr/bin/env python3
"""The peer: pyFM's self-symmetric functional map, written as a results folder that
`diffsym eval` scores.

For each mesh: load it (pyFM's reader, area-normalised and centred, every vertex of the file
kept in file order), compute the Laplace-Beltrami spectrum once, WKS descriptors, fit a
functional map from the mesh to itself with pyFM's orientation-*reversing* term (which rules
out the identity: a left-right reflection reverses orientation), refine it with ZoomOut (or
ICP), and convert it to a vertex map. Writes, per mesh, `OUT/<mesh-id>/map.txt` (one 0-based
image vertex per input vertex) and `OUT/<mesh-id>/summary.json` (`mesh`, `vertices`,
`faces`, `seconds`: load to vertex map, imports and file writing excluded, `timings` per
step, the settings and the pyFM version). The mesh id is the path relative to --data made
file-name safe, as `diffsym run` does (`tosca/cat0.off` -> `tosca__cat0.off`); a mesh outside
--data gets its file name.

    python3 benches/reference/pyfm_symmetry.py --out pyfm-results \
        $DIFFSYM_DATA/tosca/cat0.off $DIFFSYM_DATA/shrec16/kid01.off
    diffsym eval pyfm-results --data $DIFFSYM_DATA

Defaults follow pyFM's own quickstart (K = 30, WKS with subsample_step 2, w_descr = 1,
w_lap = 0.1, w_dcomm = 1, w_orient = 1, ZoomOut 16 iterations of step 5, to 110x110),
with orient_reversing=True for a self-symmetry. The spectrum is computed once per mesh and
shared by the source and target copies (pyFM would otherwise solve it twice).
"""
import argparse
import json
import os
import re
import sys
import time


def mesh_id(relative):
    """diffsym's mesh id: path components joined by `__`, characters other than ASCII
    letters, digits, `.`, `-`, `_` replaced by `_`, a leading `.` (or nothing) prefixed `_`."""
    parts = [p for p in relative.replace(os.sep, "/").split("/") if p not in ("", ".", "..")]
    safe = "__".join(re.sub(r"[^A-Za-z0-9._-]", "_", p) for p in parts)
    return "_" + safe if safe == "" or safe.startswith(".") else safe


def default_data():
    if os.environ.get("DIFFSYM_DATA"):
        return os.environ["DIFFSYM_DATA"]
    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    return os.path.join(os.path.dirname(repo), "shared", "data")


def relative_to_data(mesh, data):
    """The mesh's path below `data` with `/` separators, or None when it lies elsewhere."""
    if not data:
        return None
    mesh_real, data_real = os.path.realpath(mesh), os.path.realpath(data)
    if os.path.commonpath([mesh_real, data_real]) != data_real:
        return None
    return os.path.relpath(mesh_real, data_real).replace(os.sep, "/")


def write_atomic(path, text):
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def solve(path, args):
    """Runs pyFM on one mesh; returns (p2p, p2p before refinement, counts, timings)."""
    import pyFM.refine
    from pyFM.functional import FunctionalMapping
    from pyFM.mesh import TriMesh

    timings = {}
    clock = time.perf_counter()

    def lap(name):
        nonlocal clock
        now = time.perf_counter()
        timings[name] = now - clock
        clock = now

    mesh = TriMesh.load(path, area_normalize=True, center=True)
    lap("load")
    k_spectrum = max(args.k_spectrum, args.k_descr, args.k + args.zoomout_nit * args.zoomout_step)
    mesh.process(k=k_spectrum, intrinsic=False, robust=args.robust)
    lap("spectrum")

    model = FunctionalMapping(mesh, mesh)  # deep copies: both share the spectrum just solved
    model.preprocess(
        n_descr=args.n_descr, descr_type=args.descr, subsample_step=args.descr_subsample,
        k_process=k_spectrum, k_descr=args.k_descr,
    )
    lap("descriptors")
    model.fit(
        K=args.k, w_descr=args.w_descr, w_lap=args.w_lap, w_dcomm=args.w_dcomm,
        w_orient=args.w_orient, orient_reversing=True, optinit="zeros",
    )
    lap("fit")
    p2p_fit = model.get_p2p(n_jobs=args.n_jobs)
    lap("p2p_fit")
    if args.refine == "zoomout":
        # Subsampled ZoomOut: one geodesic farthest-point sample, used as both the source's
        # and the target's (they are the same mesh); the final map is on every vertex.
        sample = None
        if args.zoomout_subsample and args.zoomout_subsample < mesh.n_vertices:
            fps = model.mesh1.farthest_point_sampling(args.zoomout_subsample)
            sample = (fps, fps)
        fm = pyFM.refine.mesh_zoomout_refine(model.FM_12, model.mesh1, model.mesh2, args.zoomout_nit,
                                             step=args.zoomout_step, subsample=sample, n_jobs=args.n_jobs)
    elif args.refine == "icp":
        fm = model.icp_refine(nit=args.icp_nit, n_jobs=args.n_jobs)
    else:
        fm = model.FM_12
    lap("refine")
    p2p = model.get_p2p(fm, n_jobs=args.n_jobs)
    lap("p2p")
    return p2p, p2p_fit, (mesh.n_vertices, mesh.n_faces), timings


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("meshes", nargs="+", help="mesh files (.off or .obj)")
    parser.add_argument("--out", required=True, help="results folder (one subfolder per mesh)")
    parser.add_argument("--data", default=default_data(),
                        help="data root that mesh ids are relative to (default: $DIFFSYM_DATA, else ../shared/data beside the repository)")
    parser.add_argument("--threads", type=int, default=None,
                        help="BLAS/OpenMP threads and nearest-neighbour jobs (default: the libraries' own)")
    parser.add_argument("-k", "--k", type=int, default=30, help="functional map size fitted (K x K)")
    parser.add_argument("--k-spectrum", type=int, default=0,
                        help="eigenpairs computed (default: enough for the descriptors and ZoomOut)")
    parser.add_argument("--k-descr", type=int, default=128, help="eigenpairs the descriptors use")
    parser.add_argument("--descr", choices=["WKS", "HKS"], default="WKS")
    parser.add_argument("--n-descr", type=int, default=100)
    parser.add_argument("--descr-subsample", type=int, default=2, help="keep every n-th descriptor")
    parser.add_argument("--w-descr", type=float, default=1.0)
    parser.add_argument("--w-lap", type=float, default=0.1)
    parser.add_argument("--w-dcomm", type=float, default=1.0)
    parser.add_argument("--w-orient", type=float, default=1.0)
    parser.add_argument("--refine", choices=["zoomout", "icp", "none"], default="zoomout")
    parser.add_argument("--zoomout-nit", type=int, default=16)
    parser.add_argument("--zoomout-step", type=int, default=5)
    parser.add_argument("--zoomout-subsample", type=int, default=0,
                        help="ZoomOut on this many farthest points (0: every vertex)")
    parser.add_argument("--icp-nit", type=int, default=10)
    parser.add_argument("--robust", action="store_true", help="robust_laplacian's tufted Laplacian instead of cotangent")
    args = parser.parse_args()
    if args.refine != "zoomout":
        args.zoomout_nit = 0
    args.n_jobs = args.threads

    if args.threads:  # before numpy is imported
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ[var] = str(args.threads)
    import warnings
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    import numpy as np
    import pyFM

    os.makedirs(args.out, exist_ok=True)
    failed = 0
    settings = {k: v for k, v in vars(args).items() if k not in ("meshes", "out", "data", "n_jobs")}
    for path in args.meshes:
        relative = relative_to_data(path, args.data)
        ident = mesh_id(relative if relative else os.path.basename(path))
        folder = os.path.join(args.out, ident)
        try:
            p2p, p2p_fit, (vertices, faces), timings = solve(path, args)
        except Exception as e:  # one mesh failing must not stop the others
            failed += 1
            print(f"{path}: pyFM failed: {type(e).__name__}: {e}", file=sys.stderr)
            continue
        seconds = sum(timings.values())
        os.makedirs(folder, exist_ok=True)
        write_atomic(os.path.join(folder, "map.txt"), "\n".join(map(str, np.asarray(p2p, dtype=np.int64))) + "\n")
        write_atomic(os.path.join(folder, "map_unrefined.txt"),
                     "\n".join(map(str, np.asarray(p2p_fit, dtype=np.int64))) + "\n")
        summary = {
            "mesh": os.path.abspath(path),
            "id": ident,
            "method": "pyFM self-symmetric functional map (orientation-reversing term) + " + args.refine,
            "pyfm_version": getattr(pyFM, "__version__", "unknown"),
            "vertices": int(vertices),
            "faces": int(faces),
            "seconds": seconds,
            "timings": timings,
            "fixed_points": int(np.sum(np.asarray(p2p) == np.arange(vertices))),
            "settings": settings,
        }
        write_atomic(os.path.join(folder, "summary.json"), json.dumps(summary, indent=2) + "\n")
        print(f"{ident}: {vertices} vertices, {seconds:.1f} s "
              f"({', '.join(f'{k} {v:.1f}' for k, v in timings.items())}), "
              f"{summary['fixed_points']} fixed points", flush=True)
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
