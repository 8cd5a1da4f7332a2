//! Binary little-endian PLY with per-vertex colour (`uchar red, green, blue`): the layout
//! MeshLab and Blender both read. Positions are written as `float` in the input's units,
//! faces as `list uchar int vertex_indices`, in the cleaned mesh's numbering (a header
//! comment says so).

use std::path::Path;

use crate::ReportError;
use crate::atomic::write_atomically;

/// The PLY file's bytes: header, then per vertex x y z (f32) r g b (u8), per face 3 and
/// three i32 indices. `comment` becomes one header comment line (newlines replaced).
pub fn coloured_ply_bytes(
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
    colours: &[[u8; 3]],
    comment: &str,
) -> Result<Vec<u8>, ReportError> {
    let n = positions.len();
    if colours.len() != n {
        return Err(ReportError::BadInput(format!(
            "{} colours for {n} vertices",
            colours.len()
        )));
    }
    if let Some(t) = triangles
        .iter()
        .position(|t| t.iter().any(|&c| c as usize >= n || c > i32::MAX as u32))
    {
        return Err(ReportError::BadInput(format!(
            "triangle {t} names a vertex beyond the {n} positions"
        )));
    }
    let mut out = Vec::with_capacity(300 + n * 15 + triangles.len() * 13);
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment {}\nelement vertex {n}\n\
         property float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        comment.replace(['\n', '\r'], " "),
        triangles.len()
    );
    out.extend_from_slice(header.as_bytes());
    for (p, c) in positions.iter().zip(colours) {
        for x in p {
            out.extend_from_slice(&(*x as f32).to_le_bytes());
        }
        out.extend_from_slice(c);
    }
    for t in triangles {
        out.push(3);
        for &c in t {
            out.extend_from_slice(&(c as i32).to_le_bytes());
        }
    }
    Ok(out)
}

/// Writes a coloured PLY (see [`coloured_ply_bytes`]) to `path`, atomically.
pub fn write_coloured_ply(
    path: &Path,
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
    colours: &[[u8; 3]],
    comment: &str,
) -> Result<(), ReportError> {
    let bytes = coloured_ply_bytes(positions, triangles, colours, comment)?;
    write_atomically(path, &bytes)
}
