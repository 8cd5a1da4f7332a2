//! The per-mesh files of a run besides `summary.json` (DESIGN.md §4): `maps.arrow` (every
//! refined map on every vertex), `best.corr` (the best non-identity map in the SHREC'16
//! correspondence format), coloured PLY files and PNG pictures. Every file is written
//! atomically.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{Float64Array, RecordBatch, UInt32Array};
use arrow_schema::{DataType, Field, Schema};
use diffsym_distance::DiffusionEmbedding;
use diffsym_gmds::DenseMap;
use diffsym_loader::Mesh;
use diffsym_reporter::ReportError;
use diffsym_reporter::colour::{asymmetry_colours, symmetric_part_colours};
use diffsym_reporter::ply::write_coloured_ply;
use diffsym_reporter::render::{RenderParams, render_views, write_png};

use crate::cache::{write_arrow_file, write_atomically};

/// One refined symmetry as the files see it.
pub struct RefinedSymmetry<'a> {
    /// The symmetry's id in `summary.json`.
    pub id: usize,
    /// `identity`, `reflection` or `other`.
    pub kind: &'a str,
    /// Its ranking distortion.
    pub distortion: f64,
    /// The map on every cleaned vertex.
    pub map: &'a DenseMap,
    /// Local asymmetry of every cleaned vertex (eq. 8).
    pub asymmetry: &'a [f64],
    /// Its L2 form (root mean square over the samples in place of the maximum), which the
    /// heat map paints.
    pub asymmetry_rms: &'a [f64],
}

/// Writes `maps.arrow`: one row per kept vertex per refined symmetry, columns `symmetry`,
/// `vertex`, `image_vertex`, `image_face`, `u`, `v`, `w` (barycentric weights of the image in
/// `image_face`, its corners in file order), `asymmetry` (eq. 8) and `asymmetry_rms` (its L2
/// form), in input indices.
pub fn write_maps_arrow(
    path: &Path,
    mesh: &Mesh,
    refined: &[RefinedSymmetry<'_>],
) -> std::io::Result<()> {
    let rows: usize = refined.iter().map(|r| r.map.vertices.len()).sum();
    let mut symmetry = Vec::with_capacity(rows);
    let mut vertex = Vec::with_capacity(rows);
    let mut image_vertex = Vec::with_capacity(rows);
    let mut image_face = Vec::with_capacity(rows);
    let mut weights: [Vec<f64>; 3] = std::array::from_fn(|_| Vec::with_capacity(rows));
    let mut asymmetry = Vec::with_capacity(rows);
    let mut asymmetry_rms = Vec::with_capacity(rows);
    for r in refined {
        for (v, point) in r.map.vertices.iter().enumerate() {
            symmetry.push(r.id as u32);
            vertex.push(mesh.vertex_to_input[v]);
            image_vertex.push(mesh.vertex_to_input[r.map.image_vertex[v] as usize]);
            image_face.push(mesh.triangle_to_input[point.face as usize]);
            for (column, w) in weights.iter_mut().zip(point.barycentric) {
                column.push(w);
            }
            asymmetry.push(r.asymmetry[v]);
            asymmetry_rms.push(r.asymmetry_rms[v]);
        }
    }
    let [u, v, w] = weights;
    let schema = Schema::new(vec![
        Field::new("symmetry", DataType::UInt32, false),
        Field::new("vertex", DataType::UInt32, false),
        Field::new("image_vertex", DataType::UInt32, false),
        Field::new("image_face", DataType::UInt32, false),
        Field::new("u", DataType::Float64, false),
        Field::new("v", DataType::Float64, false),
        Field::new("w", DataType::Float64, false),
        Field::new("asymmetry", DataType::Float64, false),
        Field::new("asymmetry_rms", DataType::Float64, false),
    ]);
    let batch = RecordBatch::try_new(
        Arc::new(schema),
        vec![
            Arc::new(UInt32Array::from(symmetry)),
            Arc::new(UInt32Array::from(vertex)),
            Arc::new(UInt32Array::from(image_vertex)),
            Arc::new(UInt32Array::from(image_face)),
            Arc::new(Float64Array::from(u)),
            Arc::new(Float64Array::from(v)),
            Arc::new(Float64Array::from(w)),
            Arc::new(Float64Array::from(asymmetry)),
            Arc::new(Float64Array::from(asymmetry_rms)),
        ],
    )
    .map_err(std::io::Error::other)?;
    write_arrow_file(path, &batch)
}

/// Writes `best.corr`: for every input vertex, in order, the 1-based input face of its image
/// and the image's three barycentric weights over that face's corners (SHREC'16's format).
/// A vertex that cleaning dropped (outside the largest component, unreferenced) has no image
/// and gets the line `0 0 0 0`.
pub fn write_corr(path: &Path, mesh: &Mesh, map: &DenseMap) -> std::io::Result<()> {
    let mut lines = vec![None; mesh.report.input_vertices];
    for (v, point) in map.vertices.iter().enumerate() {
        if let Some(line) = lines.get_mut(mesh.vertex_to_input[v] as usize) {
            *line = Some(point);
        }
    }
    write_atomically(path, |file| {
        let mut out = std::io::BufWriter::new(file);
        for line in &lines {
            match line {
                Some(p) => {
                    let face = mesh.triangle_to_input[p.face as usize] as u64 + 1;
                    let [u, v, w] = p.barycentric;
                    writeln!(out, "{face} {u:.9} {v:.9} {w:.9}")?;
                }
                None => writeln!(out, "0 0 0 0")?,
            }
        }
        out.flush()
    })
}

/// The pictures and coloured meshes of one refined symmetry, written into `dir`:
/// `symmetry-<id>.ply` / `.png` (symmetric parts in one colour, fig. 1) and
/// `asymmetry-<id>.ply` / `.png` (the local asymmetry heat map, fig. 3: the L2 form, grey at
/// 0 to blue at its largest value; eq. 8's maximum over the samples is dominated by the few
/// worst-placed samples and paints the whole body alike). `asymmetry_time` is the diffusion
/// time of its metric, for the caption. Returns the files written, relative to `dir`.
pub fn write_pictures(
    dir: &Path,
    mesh: &Mesh,
    embedding: &DiffusionEmbedding,
    samples: &[u32],
    symmetry: &RefinedSymmetry<'_>,
    asymmetry_time: f64,
) -> Result<Vec<PathBuf>, ReportError> {
    let id = symmetry.id;
    let parts =
        symmetric_part_colours(embedding, &mesh.triangles, samples, &symmetry.map.vertices)?;
    let peak = symmetry.asymmetry_rms.iter().copied().fold(0.0, f64::max);
    let heat = asymmetry_colours(symmetry.asymmetry_rms, peak);
    let params = RenderParams::default();
    let mut written = Vec::new();
    for (stem, colours, caption) in [
        (
            format!("symmetry-{id}"),
            &parts,
            format!(
                "symmetry {id}: {}, distortion {:.4}; matching colours are symmetric parts",
                symmetry.kind, symmetry.distortion
            ),
        ),
        (
            format!("asymmetry-{id}"),
            &heat,
            format!(
                "local asymmetry of symmetry {id} (eq. 8, L2 over the samples, t = {asymmetry_time}): \
                 grey 0 to blue {peak:.4}"
            ),
        ),
    ] {
        let ply = PathBuf::from(format!("{stem}.ply"));
        write_coloured_ply(
            &dir.join(&ply),
            &mesh.positions,
            &mesh.triangles,
            colours,
            &caption,
        )?;
        let png = PathBuf::from(format!("{stem}.png"));
        let image = render_views(
            &mesh.positions,
            &mesh.triangles,
            colours,
            &[caption],
            &params,
        )?;
        write_png(&dir.join(&png), &image)?;
        written.extend([ply, png]);
    }
    Ok(written)
}
