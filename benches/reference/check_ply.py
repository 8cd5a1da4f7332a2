#!/usr/bin/env python3
"""Opens every .ply of a `diffsym run` results folder with an independent reader (plyfile)
and checks what MeshLab and Blender rely on: a vertex element with float x, y, z and uchar
red, green, blue; a face element whose vertex_indices lists are triangles within range; and
the counts of the mesh the run kept (summary.json's report: `vertices`, `triangles`).
With `--meshlab` each file is also opened by MeshLab's own reader (pymeshlab) and with
`--blender` by Blender's (bpy, its PLY importer), and their vertex and face counts and vertex
colours must agree with plyfile's.

    pip install plyfile            # and, for the two applications: pip install pymeshlab bpy
    python3 benches/reference/check_ply.py OUT [--meshlab] [--blender]

Prints one line per file and exits non-zero if any file fails. Not part of the build or the
tests: the Rust side never needs Python.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from plyfile import PlyData

COLOURS = ("red", "green", "blue")


def kept_counts(ply: Path):
    """(vertices, triangles) of the cleaned mesh from the summary beside `ply`, if any."""
    summary = ply.parent / "summary.json"
    if not summary.is_file():
        return None
    report = json.loads(summary.read_text())["report"]
    return report["vertices"], report["triangles"]


def check(ply: Path):
    """(problems, what was read) for one file; no problems: it reads as MeshLab and Blender
    expect."""
    problems = []
    data = PlyData.read(str(ply))
    if data.text:
        problems.append("ASCII, expected binary")
    names = [e.name for e in data.elements]
    if names != ["vertex", "face"]:
        return [f"elements {names}, expected ['vertex', 'face']"], ""
    vertex, face = data["vertex"], data["face"]
    types = {p.name: p.val_dtype for p in vertex.properties}
    for axis in ("x", "y", "z"):
        if types.get(axis) not in ("f4", "<f4", "float32", "float"):
            problems.append(f"vertex {axis}: {types.get(axis)}, expected float")
    for channel in COLOURS:
        if types.get(channel) not in ("u1", "uint8", "uchar"):
            problems.append(f"vertex {channel}: {types.get(channel)}, expected uchar")
    if problems:
        return problems, ""
    positions = np.stack([vertex[a] for a in ("x", "y", "z")], axis=1)
    if not np.isfinite(positions).all():
        problems.append("non-finite vertex positions")
    faces = face["vertex_indices"]
    sizes = {len(f) for f in faces}
    if sizes != {3}:
        problems.append(f"face sizes {sorted(sizes)}, expected triangles only")
    else:
        corners = np.stack(faces)
        if corners.min() < 0 or corners.max() >= vertex.count:
            problems.append(
                f"face indices span {corners.min()}..{corners.max()} for {vertex.count} vertices"
            )
    expected = kept_counts(ply)
    if expected is not None and (vertex.count, face.count) != expected:
        problems.append(
            f"{vertex.count} vertices, {face.count} faces; summary.json's report says "
            f"{expected[0]}, {expected[1]}"
        )
    colours = np.stack([vertex[c] for c in COLOURS], axis=1)
    distinct = len(np.unique(colours, axis=0))
    if distinct < 2:
        problems.append("every vertex has the same colour")
    read = f"{vertex.count} vertices, {face.count} faces, {distinct} distinct colours"
    return problems, read, colours, face.count


def srgb_to_linear(c):
    """Blender keeps imported byte colours as linear floats."""
    c = c / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def check_meshlab(ply: Path, colours, faces):
    """Problems when MeshLab's reader disagrees with plyfile's on counts or colours."""
    import pymeshlab

    meshes = pymeshlab.MeshSet()
    meshes.load_new_mesh(str(ply))
    mesh = meshes.current_mesh()
    if (mesh.vertex_number(), mesh.face_number()) != (len(colours), faces):
        return [f"MeshLab reads {mesh.vertex_number()} vertices, {mesh.face_number()} faces"]
    if not mesh.has_vertex_color():
        return ["MeshLab reads no vertex colours"]
    read = np.rint(mesh.vertex_color_matrix()[:, :3] * 255.0)
    if np.abs(read - colours).max() > 0:
        return [f"MeshLab's colours differ by up to {np.abs(read - colours).max():.0f} levels"]
    return []


def check_blender(ply: Path, colours, faces):
    """Problems when Blender's PLY importer disagrees with plyfile's on counts or colours."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.ply_import(filepath=str(ply))
    objects = bpy.context.selected_objects
    if len(objects) != 1:
        return [f"Blender imports {len(objects)} objects"]
    mesh = objects[0].data
    if (len(mesh.vertices), len(mesh.polygons)) != (len(colours), faces):
        return [f"Blender reads {len(mesh.vertices)} vertices, {len(mesh.polygons)} faces"]
    attributes = [a for a in mesh.color_attributes if a.domain == "POINT"]
    if not attributes:
        return ["Blender reads no per-vertex colour attribute"]
    read = np.empty(len(colours) * 4)
    attributes[0].data.foreach_get("color", read)
    read = read.reshape(-1, 4)[:, :3]
    error = np.abs(read - srgb_to_linear(colours.astype(float))).max()
    if error > 1e-3:
        return [f"Blender's colours differ from the file's by up to {error:.4f} (linear)"]
    return []


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("results", type=Path, help="the --out folder of `diffsym run`")
    parser.add_argument("--meshlab", action="store_true", help="also open with pymeshlab")
    parser.add_argument("--blender", action="store_true", help="also open with bpy")
    args = parser.parse_args()
    readers = ["plyfile"]
    extra = []
    if args.blender:
        # Before pymeshlab: both bundle Embree, and bpy needs its own, newer one loaded first.
        import bpy  # noqa: F401

        extra.append(("Blender", check_blender))
    if args.meshlab:
        extra.append(("MeshLab", check_meshlab))
    readers += [name for name, _ in extra]
    files = sorted(args.results.rglob("*.ply"))
    if not files:
        print(f"no .ply files under {args.results}", file=sys.stderr)
        return 1
    failed = 0
    for ply in files:
        name = ply.relative_to(args.results)
        try:
            problems, counts, *read = check(ply)
            for reader, check_with in extra if not problems else []:
                problems += check_with(ply, *read)
        except Exception as e:  # an unreadable file is a failure, not a crash
            problems, counts = [f"cannot read: {e}"], ""
        if problems:
            failed += 1
            print(f"FAIL {name}: {'; '.join(problems)}")
        else:
            print(f"ok   {name}: {counts}, float xyz + uchar rgb")
    print(f"{len(files) - failed} of {len(files)} PLY files read correctly with {', '.join(readers)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
