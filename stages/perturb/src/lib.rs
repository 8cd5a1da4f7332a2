//! Topological noise with a vertex map, so that ground truth carries over to the perturbed mesh.
//!
//! The paper's table 1 measures how much symmetry detection degrades "with topology change";
//! SHREC'16 shows what that change looks like on real scans: a hand merged into a hip, knees
//! glued together. [`perturb`] makes such meshes from clean ones, reproducibly (one seed), and
//! says for every new vertex which old vertex it came from.
//!
//! # Layout
//!
//! * [`glue`](ContactParams): contacts between regions close in space and far on the surface,
//!   each a patch removed at both ends and a band stitched between the rims: a new handle
//!   (genus + 1, Euler characteristic − 2) that short-cuts the diffusion and geodesic metrics.
//! * [`retriangulate`](RetriangulationParams): one side of the shape split and flipped inside
//!   its own faces, so the two sides are triangulated differently and the surface is unchanged.
//! * [`perturb`] runs both on positions and triangles; [`carry_symmetry`] moves a symmetry
//!   ground truth onto the result.
//! * [`perturb_file`] is the `diffsym perturb` command: load, perturb, write the mesh (OFF),
//!   the vertex map, the carried ground truth and a JSON report, each atomically;
//!   [`read_vertex_map`] reads the map back.

#![warn(missing_docs)]

mod connectivity;
mod files;
mod glue;
mod retriangulate;

use std::path::PathBuf;

use rand::SeedableRng;

pub use files::{
    FileOutputs, FileRequest, output_paths, perturb_file, read_vertex_map, write_off,
    write_symmetry, write_vertex_map,
};
pub use glue::{Contact, ContactParams};
pub use retriangulate::{Retriangulation, RetriangulationParams, SideAxis};

/// Why a mesh could not be perturbed or its outputs written.
#[derive(Debug, thiserror::Error)]
pub enum PerturbError {
    /// Fewer contacts passed the screen than were asked for.
    #[error(
        "found {found} of the {asked} contacts asked for ({candidates} screened candidates; \
         try a larger max gap, a smaller min detour or contact size, or more screened vertices)"
    )]
    NotEnoughContacts {
        /// Contacts asked for.
        asked: usize,
        /// Contacts glued.
        found: usize,
        /// Candidate pairs the screen found (before separation and patch checks).
        candidates: usize,
    },
    /// The side to re-triangulate could not be chosen.
    #[error("cannot choose the side to re-triangulate: {0}")]
    NoSide(String),
    /// A parameter is out of its range.
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    /// The input mesh could not be loaded.
    #[error(transparent)]
    Load(#[from] diffsym_loader::LoadError),
    /// The ground-truth file could not be read.
    #[error(transparent)]
    GroundTruth(#[from] diffsym_loader::ground_truth::GroundTruthError),
    /// A file could not be written or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A vertex-map line is malformed.
    #[error("{}:{line}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        message: String,
    },
    /// The output path does not name an `.off` file.
    #[error("{}: the perturbed mesh is written as OFF: the output must end in .off", path.display())]
    OutputExtension {
        /// The path given.
        path: PathBuf,
    },
}

/// Where a vertex of the perturbed mesh came from, as an index of the source mesh's vertices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum VertexOrigin {
    /// An old vertex, at exactly its old position.
    Kept(u32),
    /// A vertex made by a split, on an old edge; `nearest` is the nearer end of that edge.
    New {
        /// The old vertex nearest to it.
        nearest: u32,
    },
}

impl VertexOrigin {
    /// The old vertex this one is, if it is one.
    pub fn kept(self) -> Option<u32> {
        match self {
            VertexOrigin::Kept(v) => Some(v),
            VertexOrigin::New { .. } => None,
        }
    }

    /// The same origin with the old vertex index renumbered by `f` (e.g. to input indices).
    pub fn renumbered(self, f: impl Fn(u32) -> u32) -> Self {
        match self {
            VertexOrigin::Kept(v) => VertexOrigin::Kept(f(v)),
            VertexOrigin::New { nearest } => VertexOrigin::New {
                nearest: f(nearest),
            },
        }
    }
}

/// What [`perturb`] does: glue contacts (none when `contacts.count` is 0), then optionally
/// re-triangulate one side, drawing every random choice from one ChaCha8 stream seeded by
/// `seed` (same seed and mesh, same bytes out).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PerturbParams {
    /// The contacts to glue.
    pub contacts: ContactParams,
    /// The one-sided re-triangulation, if any.
    pub retriangulation: Option<RetriangulationParams>,
    /// Seed of the random stream.
    pub seed: u64,
}

/// A perturbed mesh with the origin of every vertex and what was done.
#[derive(Debug, Clone)]
pub struct Perturbation {
    /// Vertex positions (kept vertices exactly as before).
    pub positions: Vec<[f64; 3]>,
    /// Triangles, oriented like the source.
    pub triangles: Vec<[u32; 3]>,
    /// For each vertex, where it came from.
    pub origin: Vec<VertexOrigin>,
    /// The contacts glued (source indices).
    pub contacts: Vec<Contact>,
    /// The re-triangulation, when one was asked for.
    pub retriangulation: Option<Retriangulation>,
}

/// Glues contacts into a mesh and re-triangulates one side (see [`PerturbParams`]).
/// `mirror` is the source mesh's symmetry (partner of each vertex): with it, contacts are
/// chosen so the noise is not mirror-symmetric, and [`SideAxis::Mirror`] is available.
pub fn perturb(
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
    params: &PerturbParams,
    mirror: Option<&[Option<u32>]>,
) -> Result<Perturbation, PerturbError> {
    validate(params)?;
    if params.contacts.count > 0 && params.contacts.asymmetric && mirror.is_none() {
        return Err(PerturbError::InvalidParameter(
            "asymmetric contacts need the mesh's symmetry ground truth".into(),
        ));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(params.seed);
    let normal = params
        .retriangulation
        .as_ref()
        .map(|r| retriangulate::side_normal(positions, r.side, mirror))
        .transpose()?;
    let (mut positions, mut triangles, mut origin, contacts) = if params.contacts.count > 0 {
        let glued = glue::glue(positions, triangles, &params.contacts, mirror, &mut rng)?;
        let origin: Vec<VertexOrigin> = glued
            .source_vertex
            .iter()
            .map(|&v| VertexOrigin::Kept(v))
            .collect();
        (glued.positions, glued.triangles, origin, glued.contacts)
    } else {
        let origin: Vec<VertexOrigin> = (0..positions.len() as u32)
            .map(VertexOrigin::Kept)
            .collect();
        (positions.to_vec(), triangles.to_vec(), origin, Vec::new())
    };
    let mut report = None;
    if let (Some(r), Some(normal)) = (&params.retriangulation, normal) {
        let refined = retriangulate::retriangulate(
            &positions,
            &triangles,
            normal,
            r.split_probability,
            &mut rng,
        );
        let new_origins: Vec<VertexOrigin> = refined
            .nearest_old
            .iter()
            .map(|&v| match origin[v as usize] {
                VertexOrigin::Kept(s) | VertexOrigin::New { nearest: s } => {
                    VertexOrigin::New { nearest: s }
                }
            })
            .collect();
        origin.extend(new_origins);
        positions = refined.positions;
        triangles = refined.triangles;
        report = Some(refined.report);
    }
    Ok(Perturbation {
        positions,
        triangles,
        origin,
        contacts,
        retriangulation: report,
    })
}

fn validate(params: &PerturbParams) -> Result<(), PerturbError> {
    let c = &params.contacts;
    let positive = |name: &str, x: f64| {
        if x.is_finite() && x > 0.0 {
            Ok(())
        } else {
            Err(PerturbError::InvalidParameter(format!(
                "{name} must be positive and finite, got {x}"
            )))
        }
    };
    if c.count > 0 {
        positive("contact size", c.size)?;
        positive("max gap", c.max_gap)?;
        positive("min detour", c.min_detour)?;
        if c.screened_vertices == 0 {
            return Err(PerturbError::InvalidParameter(
                "screened vertices must be at least 1".into(),
            ));
        }
    }
    if let Some(r) = &params.retriangulation
        && !(0.0..=1.0).contains(&r.split_probability)
    {
        return Err(PerturbError::InvalidParameter(format!(
            "split probability must lie in [0, 1], got {}",
            r.split_probability
        )));
    }
    Ok(())
}

/// Carries a symmetry ground truth over to the perturbed mesh: a kept vertex whose source
/// partner was kept gets that partner's new index; new vertices, and vertices whose partner was
/// removed with a contact patch, get none.
pub fn carry_symmetry(origin: &[VertexOrigin], partner: &[Option<u32>]) -> Vec<Option<u32>> {
    let source_count = origin
        .iter()
        .filter_map(|o| o.kept())
        .map(|v| v as usize + 1)
        .max()
        .unwrap_or(0);
    let mut new_index = vec![None; source_count];
    for (v, o) in origin.iter().enumerate() {
        if let Some(s) = o.kept() {
            new_index[s as usize] = Some(v as u32);
        }
    }
    origin
        .iter()
        .map(|o| {
            let p = (*partner.get(o.kept()? as usize)?)?;
            *new_index.get(p as usize)?
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn carried_partners_follow_kept_vertices_and_skip_removed_ones() {
        // Source 0..4 with partners 0↔3, 1↔2, 4 none; source 2 removed; one new vertex.
        let partner = [Some(3), Some(2), Some(1), Some(0), None];
        let origin = [
            VertexOrigin::Kept(3),
            VertexOrigin::Kept(0),
            VertexOrigin::Kept(1),
            VertexOrigin::New { nearest: 1 },
            VertexOrigin::Kept(4),
        ];
        assert_eq!(
            carry_symmetry(&origin, &partner),
            vec![Some(1), Some(0), None, None, None]
        );
    }
}
