#!/usr/bin/env python3
"""Side by side: diffsym's best non-identity symmetry against pyFM's self-symmetric
functional map (pyfm_symmetry.py) on the same meshes, both scored by `diffsym eval`.

1. pyFM: pyfm_symmetry.py once per mesh (a fresh interpreter each, so a crash or a
   timeout costs one mesh) into WORK/pyfm/<mesh-id>/{summary.json,map.txt}.
2. diffsym: `diffsym run MESH --out WORK/diffsym --force --no-cache` once per mesh, like
   the peer (no eigenbasis cache, so nothing is reused from an earlier run), which writes
   WORK/diffsym/<id>/best.corr.
3. `diffsym eval WORK/<side> --data DATA --json` on both (also leaves eval.csv and
   curves.csv in each folder).
4. One table: per mesh, d_C, the fraction of vertices within 0.05·√area (Princeton curve),
   seconds per mesh for each side and their ratio (pyFM ÷ diffsym); then the median per
   group (tosca, shrec16, shrec16 without the null pose kid00, all; the group's ratio is
   that of its median seconds). JSON of the same in WORK/comparison.json. Exits 1 when a
   mesh could not be scored on either side (listed under the table).

Seconds per mesh are each tool's own accounting, imports and process start excluded: pyFM's
is load to vertex map (summary.json `seconds`); diffsym's the sum of its per-stage times for
that mesh (`timings`), alone in its run. The table's footer also gives each side's wall time
over all meshes, process starts included.

    cargo build --release
    python3 benches/reference/compare_symmetry.py --diffsym target/release/diffsym \
        --work target/compare-symmetry --threads 2   # every TOSCA and SHREC'16 mesh
    python3 benches/reference/compare_symmetry.py --work target/compare-symmetry \
        $DIFFSYM_DATA/tosca/cat0.off $DIFFSYM_DATA/shrec16/kid01.off   # a few

Arguments after `--` go to pyfm_symmetry.py (e.g. `-- --zoomout-subsample 3000`).
"""
import argparse
import glob
import json
import os
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
sys.dont_write_bytecode = True  # no __pycache__ in the source tree
from pyfm_symmetry import default_data, mesh_id, relative_to_data  # noqa: E402


def default_meshes(data):
    meshes = sorted(glob.glob(os.path.join(data, "tosca", "*.off")))
    meshes += sorted(glob.glob(os.path.join(data, "shrec16", "kid[0-9][0-9].off")))
    return meshes


def run_pyfm(meshes, args, extra):
    """pyfm_symmetry.py per mesh; returns {name: error} for meshes that did not finish and
    the wall seconds, interpreter starts included."""
    out = os.path.join(args.work, "pyfm")
    os.makedirs(out, exist_ok=True)
    errors = {}
    start = time.perf_counter()
    for i, mesh in enumerate(meshes, 1):
        name = relative_to_data(mesh, args.data) or os.path.basename(mesh)
        command = [sys.executable, os.path.join(HERE, "pyfm_symmetry.py"), mesh, "--out", out, "--data", args.data]
        if args.threads:
            command += ["--threads", str(args.threads)]
        print(f"[pyFM {i}/{len(meshes)}] {name}", file=sys.stderr, flush=True)
        try:
            result = subprocess.run(command + extra, capture_output=True, text=True, timeout=args.pyfm_timeout)
            sys.stderr.write(result.stdout)
            if result.returncode != 0:
                errors[name] = (result.stderr.strip().splitlines() or ["exit code %d" % result.returncode])[-1]
        except subprocess.TimeoutExpired:
            errors[name] = f"timed out after {args.pyfm_timeout} s"
    return errors, time.perf_counter() - start


def run_diffsym(meshes, args):
    """`diffsym run` once per mesh, as the peer runs, so that a mesh's seconds are its own
    (in one streaming run the stages of different meshes share the cores and each mesh's
    stage times count the others' work too); returns ({name: error}, wall seconds, process
    starts included)."""
    out = os.path.join(args.work, "diffsym")
    metrics = os.path.join(args.work, "diffsym-metrics")
    os.makedirs(metrics, exist_ok=True)
    errors = {}
    start = time.perf_counter()
    with open(os.path.join(args.work, "diffsym-run.log"), "w") as log:
        for i, mesh in enumerate(meshes, 1):
            name = relative_to_data(mesh, args.data) or os.path.basename(mesh)
            command = [args.diffsym]
            if args.threads:
                command += ["--threads", str(args.threads)]
            command += ["run", mesh, "--out", out, "--force", "--no-cache",
                        "--metrics", os.path.join(metrics, mesh_id(name) + ".json")]
            print(f"[diffsym {i}/{len(meshes)}] {name}", file=sys.stderr, flush=True)
            result = subprocess.run(command, capture_output=True, text=True)
            log.write(result.stdout + result.stderr)
            if result.returncode != 0:
                errors[name] = f"diffsym run exited {result.returncode} (see diffsym-run.log)"
    return errors, time.perf_counter() - start


def evaluate(side, args):
    """`diffsym eval --json` of WORK/side: ({name: scores}, {id: error})."""
    folder = os.path.join(args.work, side)
    if not os.path.isdir(folder):
        return {}, {}
    command = [args.diffsym, "eval", folder, "--data", args.data, "--json", "--samples", str(args.samples)]
    if args.threads:
        command[1:1] = ["--threads", str(args.threads)]
    print(f"[eval] {side}", file=sys.stderr, flush=True)
    result = subprocess.run(command, capture_output=True, text=True)
    try:
        report = json.loads(result.stdout)
    except json.JSONDecodeError:
        sys.exit(f"diffsym eval {folder} printed no JSON (exit {result.returncode}):\n{result.stderr[-2000:]}")
    scores = {}
    for m in report["meshes"]:
        s = m["score"]
        scores[m["name"]] = {"d_c": s["d_c"], "within_0_05": s["within_0_05"],
                             "correspondence_rate": s["correspondence_rate"], "seconds": m.get("run_seconds")}
    return scores, {f["id"]: f["error"] for f in report["failures"]}


def groups_of(name):
    folder = name.split("/")[0] if "/" in name else ""
    groups = [folder] if folder else []
    if folder == "shrec16" and not name.endswith("kid00.off"):
        groups.append("shrec16 noisy")
    return groups + ["all"]


def fmt(value, spec):
    return "-" if value is None else format(value, spec)


def main():
    argv = sys.argv[1:]
    extra = []
    if "--" in argv:
        extra = argv[argv.index("--") + 1:]
        argv = argv[:argv.index("--")]
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("meshes", nargs="*", help="mesh files (default: DATA/tosca/*.off and DATA/shrec16/kidNN.off)")
    parser.add_argument("--data", default=default_data(),
                        help="data root with the ground truth (default: $DIFFSYM_DATA, else ../shared/data beside the repository)")
    parser.add_argument("--diffsym", default=os.path.join(REPO, "target", "release", "diffsym"))
    parser.add_argument("--work", required=True, help="folder for both results folders and the comparison")
    parser.add_argument("--threads", type=int, default=None, help="threads for each side (diffsym --threads; BLAS threads for pyFM)")
    parser.add_argument("--samples", default="1000", help="diffsym eval --samples (a count or `all`)")
    parser.add_argument("--pyfm-timeout", type=float, default=900, help="seconds before a pyFM mesh is given up")
    parser.add_argument("--skip-pyfm", action="store_true", help="score WORK/pyfm as it is")
    parser.add_argument("--skip-diffsym", action="store_true", help="score WORK/diffsym as it is")
    args = parser.parse_args(argv)
    meshes = args.meshes or default_meshes(args.data)
    if not meshes:
        sys.exit(f"no meshes given and none found under {args.data}")
    os.makedirs(args.work, exist_ok=True)

    names = [relative_to_data(m, args.data) or os.path.basename(m) for m in meshes]
    walls, run_errors = {}, {"pyfm": {}, "diffsym": {}}
    if not args.skip_pyfm:
        run_errors["pyfm"], walls["pyfm"] = run_pyfm(meshes, args, extra)
    if not args.skip_diffsym:
        run_errors["diffsym"], walls["diffsym"] = run_diffsym(meshes, args)

    scores, failures = {}, {}
    for side in ("diffsym", "pyfm"):
        scores[side], by_id = evaluate(side, args)
        # eval names a failed mesh by its results folder: diffsym's is the file name (or
        # the path below a folder input), pyfm_symmetry.py's the data-relative id.
        ids = {}
        for mesh, name in zip(meshes, names):
            ids[mesh_id(os.path.basename(mesh))] = name
            ids[mesh_id(name)] = name
        failures[side] = {ids.get(i, i): e for i, e in by_id.items()}
        failures[side].update(run_errors[side])
        for name in names:
            if name not in scores[side] and name not in failures[side]:
                failures[side][name] = "no results"

    rows = []
    for name in names:
        row = {"mesh": name}
        for side in ("diffsym", "pyfm"):
            row[side] = scores[side].get(name)
        d, p = row["diffsym"], row["pyfm"]
        row["seconds_ratio"] = (p["seconds"] / d["seconds"]) if d and p and d["seconds"] and p["seconds"] else None
        rows.append(row)

    def median(side, group, key):
        values = [r[side][key] for r in rows if r[side] and r[side][key] is not None and group in groups_of(r["mesh"])]
        return (statistics.median(values), len(values)) if values else (None, 0)

    header = (f"{'mesh':<28} {'d_C diffsym':>11} {'d_C pyFM':>9} {'@0.05 diffsym':>13} {'@0.05 pyFM':>10} "
              f"{'s diffsym':>9} {'s pyFM':>8} {'pyFM/diffsym':>12}")
    lines = [header]
    for r in rows:
        d, p = r["diffsym"] or {}, r["pyfm"] or {}
        lines.append(f"{r['mesh']:<28} {fmt(d.get('d_c'), '.4f'):>11} {fmt(p.get('d_c'), '.4f'):>9} "
                     f"{fmt(d.get('within_0_05'), '.3f'):>13} {fmt(p.get('within_0_05'), '.3f'):>10} "
                     f"{fmt(d.get('seconds'), '.2f'):>9} {fmt(p.get('seconds'), '.2f'):>8} "
                     f"{fmt(r['seconds_ratio'], '.1f'):>11}{'x' if r['seconds_ratio'] else ' '}")
    group_names = []
    for name in names:
        for g in groups_of(name):
            if g not in group_names and g != "all":
                group_names.append(g)
    group_names.append("all")
    summary = {}
    for g in group_names:
        cells, counts = {}, {}
        for side in ("diffsym", "pyfm"):
            for key in ("d_c", "within_0_05", "seconds"):
                cells[side, key], counts[side] = median(side, g, key)
        ratio = (cells["pyfm", "seconds"] / cells["diffsym", "seconds"]
                 if cells["pyfm", "seconds"] and cells["diffsym", "seconds"] else None)
        summary[g] = {side: {key: cells[side, key] for key in ("d_c", "within_0_05", "seconds")} | {"meshes": counts[side]}
                      for side in ("diffsym", "pyfm")} | {"seconds_ratio": ratio}
        label = f"median {g} ({counts['diffsym']}/{counts['pyfm']})"
        lines.append(f"{label:<28} {fmt(cells['diffsym', 'd_c'], '.4f'):>11} {fmt(cells['pyfm', 'd_c'], '.4f'):>9} "
                     f"{fmt(cells['diffsym', 'within_0_05'], '.3f'):>13} {fmt(cells['pyfm', 'within_0_05'], '.3f'):>10} "
                     f"{fmt(cells['diffsym', 'seconds'], '.2f'):>9} {fmt(cells['pyfm', 'seconds'], '.2f'):>8} "
                     f"{fmt(ratio, '.1f'):>11}{'x' if ratio else ' '}")
    print("\n".join(lines))
    print(f"(counts: meshes scored for diffsym/pyFM; @0.05: fraction of vertices within 0.05·√area; "
          f"s: seconds per mesh; eval samples: {args.samples})")
    for side, label in (("diffsym", "diffsym run"), ("pyfm", "pyFM")):
        if side in walls:
            print(f"{label}: {walls[side]:.1f} s wall for {len(meshes)} meshes ({walls[side] / len(meshes):.2f} s per mesh)")
    for side in ("diffsym", "pyfm"):
        for name, error in sorted(failures[side].items()):
            print(f"not scored ({side}): {name}: {error}")

    with open(os.path.join(args.work, "comparison.json"), "w") as f:
        json.dump({"rows": rows, "medians": summary, "wall_seconds": walls, "failures": failures,
                   "samples": args.samples, "pyfm_arguments": extra}, f, indent=2)
    if any(failures.values()):
        sys.exit(1)


if __name__ == "__main__":
    main()
