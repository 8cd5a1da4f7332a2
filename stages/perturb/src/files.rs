//! The `diffsym perturb` files: the perturbed mesh as OFF, the vertex map, the carried-over
//! symmetry ground truth and a JSON report, each written to a temporary file in the target's
//! folder and renamed over it, so a reader never sees half a file.
//!
//! For an output `DIR/NAME.off`:
//!
//! * `DIR/NAME_map.txt`, the vertex map: `#` comment lines, then one line per vertex of the
//!   perturbed mesh, in order: the 0-based input-file index of the vertex it is (at exactly
//!   that position), or `-1 J` for a new vertex made by a split, `J` the nearest input vertex.
//!   A reader that takes only the first field sees `-1`, "no original vertex".
//! * `DIR/NAME_sym.txt`, with `--truth`: the symmetry carried over, one line per vertex of the
//!   perturbed mesh holding its partner's 1-based index, 0 for none — the TOSCA `.sym`
//!   convention, read by `SymmetryGroundTruth::read`. No header: that format has none.
//! * `DIR/NAME_perturb.json`: the seed, the parameters, the contacts (input indices) and the
//!   Euler characteristic before and after.

use std::collections::HashSet;
use std::io::Write;
use std::path::{Path, PathBuf};

use diffsym_loader::ground_truth::SymmetryGroundTruth;

use crate::connectivity::edge_key;
use crate::{PerturbError, PerturbParams, Perturbation, VertexOrigin, carry_symmetry, perturb};

/// Writes a file through `write` into a temporary file beside `path`, then renames it over
/// `path`.
fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut std::io::BufWriter<&std::fs::File>) -> std::io::Result<()>,
) -> Result<(), PerturbError> {
    let io = |source| PerturbError::Io {
        path: path.to_owned(),
        source,
    };
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let temporary = tempfile::NamedTempFile::new_in(folder).map_err(io)?;
    {
        let mut writer = std::io::BufWriter::new(temporary.as_file());
        write(&mut writer).map_err(io)?;
        writer.flush().map_err(io)?;
    }
    temporary.as_file().sync_all().map_err(io)?;
    temporary.persist(path).map_err(|e| io(e.error))?;
    Ok(())
}

/// Writes a triangle mesh as OFF, coordinates in Rust's shortest round-trip form so reading
/// it back gives the same bits.
pub fn write_off(
    path: &Path,
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
) -> Result<(), PerturbError> {
    write_atomically(path, |w| {
        writeln!(w, "OFF\n{} {} 0", positions.len(), triangles.len())?;
        for p in positions {
            writeln!(w, "{} {} {}", p[0], p[1], p[2])?;
        }
        for t in triangles {
            writeln!(w, "3 {} {} {}", t[0], t[1], t[2])?;
        }
        Ok(())
    })
}

/// Writes a vertex map (module docs for the format), `header` lines as `#` comments first.
pub fn write_vertex_map(
    path: &Path,
    origin: &[VertexOrigin],
    header: &[String],
) -> Result<(), PerturbError> {
    write_atomically(path, |w| {
        for line in header {
            writeln!(w, "# {line}")?;
        }
        for o in origin {
            match o {
                VertexOrigin::Kept(v) => writeln!(w, "{v}")?,
                VertexOrigin::New { nearest } => writeln!(w, "-1 {nearest}")?,
            }
        }
        Ok(())
    })
}

/// Reads a vertex map written by [`write_vertex_map`].
pub fn read_vertex_map(path: &Path) -> Result<Vec<VertexOrigin>, PerturbError> {
    let text = std::fs::read_to_string(path).map_err(|source| PerturbError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mut origin = Vec::new();
    for (number, line) in text.lines().enumerate() {
        let fail = |message: String| PerturbError::Parse {
            path: path.to_owned(),
            line: number + 1,
            message,
        };
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        let index = |s: &str| {
            s.parse::<u32>()
                .map_err(|e| fail(format!("{s:?} is not a vertex index: {e}")))
        };
        origin.push(match fields.as_slice() {
            [v] => VertexOrigin::Kept(index(v)?),
            ["-1", nearest] => VertexOrigin::New {
                nearest: index(nearest)?,
            },
            _ => {
                return Err(fail(format!(
                    "expected `INDEX` or `-1 NEAREST`, got {line:?}"
                )));
            }
        });
    }
    Ok(origin)
}

/// Writes a symmetry, one line per vertex: the partner's 1-based index, 0 for none.
pub fn write_symmetry(path: &Path, partner: &[Option<u32>]) -> Result<(), PerturbError> {
    write_atomically(path, |w| {
        for p in partner {
            writeln!(w, "{}", p.map_or(0, |p| p as u64 + 1))?;
        }
        Ok(())
    })
}

/// V − E + F of a triangle list over `vertex_count` vertices.
fn euler_characteristic(vertex_count: usize, triangles: &[[u32; 3]]) -> i64 {
    let edges: HashSet<(u32, u32)> = triangles
        .iter()
        .flat_map(|t| (0..3).map(move |c| edge_key(t[c], t[(c + 1) % 3])))
        .collect();
    vertex_count as i64 - edges.len() as i64 + triangles.len() as i64
}

/// One `diffsym perturb` run.
#[derive(Debug, Clone, Copy)]
pub struct FileRequest<'a> {
    /// The mesh to perturb (any format the loader reads; it is cleaned first).
    pub input: &'a Path,
    /// The perturbed mesh, `.off`.
    pub output: &'a Path,
    /// A symmetry ground truth of the input (TOSCA `.sym` or SHREC'16 `_sym.txt`), to carry
    /// over and to keep the contacts asymmetric.
    pub truth: Option<&'a Path>,
    /// What to do.
    pub params: &'a PerturbParams,
}

/// What a `diffsym perturb` run wrote.
#[derive(Debug, Clone)]
pub struct FileOutputs {
    /// The perturbed mesh.
    pub mesh: PathBuf,
    /// The vertex map.
    pub vertex_map: PathBuf,
    /// The carried-over ground truth, when one was given.
    pub truth: Option<PathBuf>,
    /// The JSON report.
    pub report: PathBuf,
    /// The perturbation, its origins and contacts in input-file indices.
    pub perturbation: Perturbation,
    /// Euler characteristic of the loaded input and of the result.
    pub euler_characteristic: [i64; 2],
}

/// The vertex map, ground-truth and report paths beside an output mesh `DIR/NAME.off`.
pub fn output_paths(output: &Path) -> Result<[PathBuf; 3], PerturbError> {
    let is_off = output
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("off"));
    let stem =
        output
            .file_stem()
            .filter(|_| is_off)
            .ok_or_else(|| PerturbError::OutputExtension {
                path: output.to_owned(),
            })?;
    let beside = |suffix: &str| {
        let mut name = stem.to_os_string();
        name.push(suffix);
        output.with_file_name(name)
    };
    Ok([
        beside("_map.txt"),
        beside("_sym.txt"),
        beside("_perturb.json"),
    ])
}

#[derive(serde::Serialize)]
struct Report<'a> {
    input: &'a Path,
    seed: u64,
    params: &'a PerturbParams,
    input_vertices: usize,
    input_triangles: usize,
    vertices: usize,
    triangles: usize,
    new_vertices: usize,
    euler_characteristic_before: i64,
    euler_characteristic_after: i64,
    contacts: &'a [crate::Contact],
    retriangulation: &'a Option<crate::Retriangulation>,
}

/// Loads `input`, perturbs it and writes the mesh, the vertex map, the carried ground truth
/// (with `truth`) and the report (module docs). With a truth, contacts are kept asymmetric.
pub fn perturb_file(request: &FileRequest) -> Result<FileOutputs, PerturbError> {
    let [map_path, truth_path, report_path] = output_paths(request.output)?;
    let mesh = diffsym_loader::load_mesh(request.input)?;
    let mirror = match request.truth {
        Some(path) => Some(SymmetryGroundTruth::read(path)?.on_cleaned(&mesh)),
        None => None,
    };
    let mut perturbation = perturb(
        &mesh.positions,
        &mesh.triangles,
        request.params,
        mirror.as_deref(),
    )?;
    let carried = mirror
        .as_deref()
        .map(|m| carry_symmetry(&perturbation.origin, m));
    let to_input = |v: u32| mesh.vertex_to_input[v as usize];
    for o in &mut perturbation.origin {
        *o = o.renumbered(to_input);
    }
    for contact in &mut perturbation.contacts {
        contact.ends = contact.ends.map(to_input);
        for rim in &mut contact.rims {
            for v in rim.iter_mut() {
                *v = to_input(*v);
            }
        }
    }
    let euler = [
        mesh.report.kept.euler_characteristic,
        euler_characteristic(perturbation.positions.len(), &perturbation.triangles),
    ];
    write_off(
        request.output,
        &perturbation.positions,
        &perturbation.triangles,
    )?;
    let name = request
        .output
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let header = vec![
        format!(
            "diffsym perturb vertex map of {name} (seed {})",
            request.params.seed
        ),
        "one line per vertex of the perturbed mesh, in order:".into(),
        "  I     the input vertex I (0-based), at the same position".into(),
        "  -1 J  a new vertex on an old edge; J the nearest input vertex".into(),
    ];
    write_vertex_map(&map_path, &perturbation.origin, &header)?;
    if let Some(carried) = &carried {
        write_symmetry(&truth_path, carried)?;
    }
    let report = Report {
        input: request.input,
        seed: request.params.seed,
        params: request.params,
        input_vertices: mesh.positions.len(),
        input_triangles: mesh.triangles.len(),
        vertices: perturbation.positions.len(),
        triangles: perturbation.triangles.len(),
        new_vertices: perturbation
            .origin
            .iter()
            .filter(|o| o.kept().is_none())
            .count(),
        euler_characteristic_before: euler[0],
        euler_characteristic_after: euler[1],
        contacts: &perturbation.contacts,
        retriangulation: &perturbation.retriangulation,
    };
    write_atomically(&report_path, |w| {
        serde_json::to_writer_pretty(&mut *w, &report).map_err(std::io::Error::other)?;
        writeln!(w)
    })?;
    tracing::info!(
        input = %request.input.display(),
        output = %request.output.display(),
        contacts = perturbation.contacts.len(),
        euler_before = euler[0],
        euler_after = euler[1],
        "perturbed mesh written"
    );
    Ok(FileOutputs {
        mesh: request.output.to_owned(),
        vertex_map: map_path,
        truth: carried.map(|_| truth_path),
        report: report_path,
        perturbation,
        euler_characteristic: euler,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vertex_maps_round_trip_and_bad_lines_name_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m_map.txt");
        let origin = vec![
            VertexOrigin::Kept(4),
            VertexOrigin::New { nearest: 2 },
            VertexOrigin::Kept(0),
        ];
        write_vertex_map(&path, &origin, &["a header".into()]).unwrap();
        assert_eq!(read_vertex_map(&path).unwrap(), origin);
        std::fs::write(&path, "# h\n3\n-1\n").unwrap();
        let e = read_vertex_map(&path).unwrap_err().to_string();
        assert!(
            e.ends_with(":3: \"-1\" is not a vertex index: invalid digit found in string"),
            "{e}"
        );
    }

    #[test]
    fn outputs_sit_beside_the_mesh_and_need_an_off_name() {
        let [map, truth, report] = output_paths(Path::new("out/kid01p.off")).unwrap();
        assert_eq!(map, Path::new("out/kid01p_map.txt"));
        assert_eq!(truth, Path::new("out/kid01p_sym.txt"));
        assert_eq!(report, Path::new("out/kid01p_perturb.json"));
        assert!(matches!(
            output_paths(Path::new("out/kid01p.ply")),
            Err(PerturbError::OutputExtension { .. })
        ));
    }
}
