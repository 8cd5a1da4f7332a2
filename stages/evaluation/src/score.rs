//! Scoring one predicted map f against the ground truth g on one mesh (DESIGN.md §5).
//!
//! * Errors are surface geodesics of the cleaned, unit-area mesh by the heat method
//!   ([`HeatGeodesic`]), so an error is already divided by √area. For each scored vertex x
//!   one field d_X(g(x), ·) is solved from the *true* image g(x) (a vertex) and read at the
//!   predicted image f(x): at a vertex directly, at a surface point by interpolating the
//!   field linearly over the image face with its barycentric weights.
//! * Diam X is the largest distance in any field solved: the largest eccentricity among the
//!   true images of the scored vertices (of every map scored together), a lower bound of the
//!   diameter that is close to it when the scored vertices spread over the surface (exact up
//!   to the heat method's accuracy with every vertex scored).
//! * Cost: one field per scored vertex is one heat-method solve. By default a deterministic
//!   subset is scored: the eligible vertices (see [`LeftOut`]) in input order, evenly
//!   strided (every (m/n)-th), which estimates the vertex means of eq. 23 without bias.
//!   Several maps of one mesh scored together ([`score_maps`]) solve each true partner's
//!   field once for all of them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use diffsym_distance::{HeatGeodesic, HeatParams};
use diffsym_laplacian::Operators;
use diffsym_loader::Mesh;
use faer::Par;

use crate::EvaluationError;
use crate::curve::{ErrorCurve, correspondence_rate, fraction_within, princeton_curve};
use crate::maps::PredictedMap;

/// Default number of vertices scored per mesh. d_C is a sample mean, so its error falls as
/// 1/√n. Measured: TOSCA cat0 (27,894 vertices, about 11 ms a vertex here), identity against
/// the reflection 0.1934 / 0.1938 / 0.1942 at 500 / 1,000 / 2,000; SHREC'16 kid01 with a
/// random third of the vertices mapped to themselves 0.116 / 0.110 / 0.109, all 8,339:
/// 0.104 (the diameter estimate moved by 0.3 %).
pub const DEFAULT_SAMPLES: usize = 1000;

/// How a mesh is scored.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoreParams {
    /// Vertices scored: `Some(n)` a strided subset of n eligible vertices (all of them when
    /// fewer), `None` every eligible vertex.
    pub samples: Option<usize>,
    /// The heat method's parameters.
    pub heat: HeatParams,
    /// Fields solved and held at once (memory: this many rows of the vertex count).
    pub fields_per_batch: usize,
}

impl Default for ScoreParams {
    fn default() -> Self {
        Self {
            samples: Some(DEFAULT_SAMPLES),
            heat: HeatParams::default(),
            fields_per_batch: 64,
        }
    }
}

/// A mesh ready to be scored: the cleaned mesh, its operators, and the maps from input
/// vertices and faces (the indices every map file uses) to the cleaned mesh.
#[derive(Debug)]
pub struct ScoringMesh {
    /// The mesh file.
    pub source: PathBuf,
    /// The cleaned mesh (largest component).
    pub mesh: Mesh,
    /// Its cotangent operators on the unit-area mesh.
    pub operators: Operators,
    /// Vertices in the input file.
    pub input_vertices: usize,
    /// For each input face, its corners (input vertex indices, file order) when it is a
    /// triangle; `None` for polygons, which a barycentric triple cannot address.
    input_face_corners: Vec<Option<[u32; 3]>>,
    /// For each input vertex, its index in the cleaned mesh, if cleaning kept it.
    input_to_cleaned: Vec<Option<u32>>,
}

impl ScoringMesh {
    /// Loads, cleans and assembles the operators of one mesh file.
    pub fn load(path: &Path) -> Result<Self, EvaluationError> {
        let raw = diffsym_loader::read_mesh(path)?;
        let input_vertices = raw.positions.len();
        let mut triangles_of_face = vec![0u32; raw.input_faces];
        let mut input_face_corners = vec![None; raw.input_faces];
        for (triangle, &face) in raw.triangles.iter().zip(&raw.triangle_to_input) {
            if let Some(count) = triangles_of_face.get_mut(face as usize) {
                *count += 1;
                input_face_corners[face as usize] = (*count == 1).then_some(*triangle);
            }
        }
        let mesh = diffsym_loader::clean(raw)?;
        let operators =
            diffsym_laplacian::assemble(&mesh.positions, &mesh.triangles).map_err(|source| {
                EvaluationError::Laplacian {
                    path: path.to_owned(),
                    source,
                }
            })?;
        let mut input_to_cleaned = vec![None; input_vertices];
        for (cleaned, &input) in mesh.vertex_to_input.iter().enumerate() {
            if let Some(slot) = input_to_cleaned.get_mut(input as usize) {
                *slot = Some(cleaned as u32);
            }
        }
        Ok(Self {
            source: path.to_owned(),
            mesh,
            operators,
            input_vertices,
            input_face_corners,
            input_to_cleaned,
        })
    }

    /// Faces in the input file.
    pub fn input_faces(&self) -> usize {
        self.input_face_corners.len()
    }

    /// The predicted image of every input vertex on the cleaned mesh. `map_path` names the
    /// map file in errors (a `.corr` line naming a polygon face).
    fn images(&self, map: &PredictedMap, map_path: &Path) -> Result<Vec<Image>, EvaluationError> {
        let on_cleaned = |corners: [(u32, f64); 3]| -> Image {
            let mut resolved = [(0, 0.0); 3];
            for (slot, (input, weight)) in resolved.iter_mut().zip(corners) {
                if weight == 0.0 {
                    continue;
                }
                match self.input_to_cleaned.get(input as usize).copied().flatten() {
                    Some(cleaned) => *slot = (cleaned, weight),
                    None => return Image::OffMesh,
                }
            }
            Image::On(resolved)
        };
        match map {
            PredictedMap::Vertices(images) => Ok(images
                .iter()
                .map(|image| match image {
                    None => Image::Unmapped,
                    Some(v) => on_cleaned([(*v, 1.0), (0, 0.0), (0, 0.0)]),
                })
                .collect()),
            PredictedMap::SurfacePoints(points) => points
                .iter()
                .enumerate()
                .map(|(vertex, point)| {
                    let Some(point) = point else {
                        return Ok(Image::Unmapped);
                    };
                    let corners = self
                        .input_face_corners
                        .get(point.face as usize)
                        .copied()
                        .flatten()
                        .ok_or_else(|| EvaluationError::Parse {
                            path: map_path.to_owned(),
                            line: vertex + 1,
                            message: format!(
                                "face {} is not a triangle of the input, so it has no barycentric weights",
                                point.face as u64 + 1
                            ),
                        })?;
                    Ok(on_cleaned([
                        (corners[0], point.barycentric[0]),
                        (corners[1], point.barycentric[1]),
                        (corners[2], point.barycentric[2]),
                    ]))
                })
                .collect(),
        }
    }
}

/// A predicted image on the cleaned mesh.
#[derive(Debug, Clone, Copy)]
enum Image {
    /// The map gives none.
    Unmapped,
    /// It touches a vertex that cleaning dropped.
    OffMesh,
    /// Up to three cleaned vertices with weights summing to 1 (unused slots weigh 0).
    On([(u32, f64); 3]),
}

/// Input vertices left out of the score, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct LeftOut {
    /// The ground truth gives no partner (SHREC'16 zeros, or past the file's end).
    pub no_partner: usize,
    /// Cleaning dropped the vertex or its true partner.
    pub dropped_by_cleaning: usize,
    /// The predicted map gives no image.
    pub unmapped: usize,
    /// The predicted image touches a vertex that cleaning dropped.
    pub image_off_mesh: usize,
}

/// The scores of one predicted map (DESIGN.md §5), over the scored vertices.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MeshScore {
    /// Vertices of the input file.
    pub input_vertices: usize,
    /// Input vertices that could be scored (the rest are counted in `left_out`).
    pub eligible: usize,
    /// Vertices actually scored: the strided subset of the eligible ones.
    pub scored: usize,
    /// Why the others were left out.
    pub left_out: LeftOut,
    /// Diam X estimate, unit-area units (see the module docs).
    pub diameter: f64,
    /// Mean geodesic error d_X(f(x), g(x)) over √area.
    pub mean_error: f64,
    /// d_C = Σ d_X(f(x_i), g(x_i)) / (n · Diam X) (eq. 23).
    pub d_c: f64,
    /// The Princeton error curve over [0, 0.25].
    pub curve: ErrorCurve,
    /// The curve at 0.05.
    pub within_0_05: f64,
    /// The curve at 0.1.
    pub within_0_1: f64,
    /// Kim et al. 2010 correspondence rate: error < √(area / (20π)).
    pub correspondence_rate: f64,
    /// The errors at the named vertices (a run's representatives), when any were named.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub representatives: Option<PointScore>,
}

/// The errors at named vertices, beside the strided sample: a run's representatives are
/// where its symmetry search decides, so their images say whether the map it ranked first is
/// the reflection (most within 0.1·√area) and how exactly it places them.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PointScore {
    /// Per named input vertex, in the order named: its geodesic error over √area, `None`
    /// where it cannot be scored (no true partner, dropped by cleaning, no image).
    pub errors: Vec<Option<f64>>,
    /// Fraction of the scored ones within 0.05.
    pub within_0_05: f64,
    /// Fraction of the scored ones within 0.1.
    pub within_0_1: f64,
}

impl PointScore {
    /// Whether most (≥ 2/3) of the scored points lie within 0.1·√area of their true
    /// partners: for a run's representatives, the map it ranked first is the reflection
    /// where its search decided.
    pub fn mostly_within_0_1(&self) -> bool {
        self.within_0_1 * 3.0 >= 2.0
    }
}

/// A scored vertex: its true partner on the cleaned mesh and its predicted image there (up
/// to three cleaned vertices with weights).
type PartnerAndImage = (u32, [(u32, f64); 3]);

/// A field's value at a predicted image: linear over its face, by the barycentric weights.
fn read_at(field: &[f64], image: &[(u32, f64); 3]) -> f64 {
    image.iter().map(|&(v, w)| w * field[v as usize]).sum()
}

/// Why an input vertex is not scored.
#[derive(Debug, Clone, Copy)]
enum Unscored {
    NoPartner,
    DroppedByCleaning,
    ImageOffMesh,
    Unmapped,
}

/// Scores `map` against the partner map `truth` (both over input vertices; `truth` as
/// [`crate::maps::read_truth`] returns it) on `mesh`, and the input vertices `points` one by
/// one ([`MeshScore::representatives`]; none when empty). `map_path` names the map in errors.
pub fn score(
    mesh: &ScoringMesh,
    truth: &[Option<u32>],
    map: &PredictedMap,
    map_path: &Path,
    points: &[u32],
    params: &ScoreParams,
    par: Par,
) -> Result<MeshScore, EvaluationError> {
    // One map in, one score out.
    let mut scores = score_together(mesh, truth, &[(map, map_path)], points, params, par)?;
    Ok(scores.swap_remove(0))
}

/// Scores several maps of one mesh against one `truth` (each map as in [`score`], with the
/// path naming it in errors), sharing the geodesic fields: a field from a true partner serves
/// every map that scores a vertex with that partner, so the maps of one mesh cost the fields
/// of one, and they share one Diam X (the largest distance in any field), so their d_C
/// compare on one denominator.
pub fn score_maps(
    mesh: &ScoringMesh,
    truth: &[Option<u32>],
    maps: &[(&PredictedMap, &Path)],
    params: &ScoreParams,
    par: Par,
) -> Result<Vec<MeshScore>, EvaluationError> {
    score_together(mesh, truth, maps, &[], params, par)
}

/// One map's scored vertices, grouped by true partner, before the fields are solved.
struct Pending {
    /// Eligible vertices.
    eligible: usize,
    /// Why the others were left out.
    left_out: LeftOut,
    /// The predicted images of the scored vertices, by true partner.
    by_source: BTreeMap<u32, Vec<[(u32, f64); 3]>>,
    /// The named points: (true partner, predicted image) where scorable, in order.
    points: Vec<Option<PartnerAndImage>>,
}

/// [`score`] and [`score_maps`]: every map's scored vertices and `points`, one field per
/// distinct true partner over all maps, read by each map that needs it.
fn score_together(
    mesh: &ScoringMesh,
    truth: &[Option<u32>],
    maps: &[(&PredictedMap, &Path)],
    points: &[u32],
    params: &ScoreParams,
    par: Par,
) -> Result<Vec<MeshScore>, EvaluationError> {
    let pending = maps
        .iter()
        .map(|&(map, map_path)| pending(mesh, truth, map, map_path, points, params))
        .collect::<Result<Vec<_>, _>>()?;
    let geodesic = HeatGeodesic::new(
        &mesh.mesh.positions,
        &mesh.mesh.triangles,
        &mesh.operators,
        &params.heat,
        par,
    )
    .map_err(|source| EvaluationError::Geodesic {
        path: mesh.source.clone(),
        source,
    })?;
    // Diam X counts the fields of scored vertices only (a named point's field is solved too,
    // but does not widen the estimate).
    let mut sources: BTreeMap<u32, bool> = BTreeMap::new();
    for p in &pending {
        for &source in p.by_source.keys() {
            sources.insert(source, true);
        }
        for &(source, _) in p.points.iter().flatten() {
            sources.entry(source).or_insert(false);
        }
    }
    let order: Vec<u32> = sources.keys().copied().collect();
    let mut errors: Vec<Vec<f64>> = pending
        .iter()
        .map(|p| Vec::with_capacity(p.eligible))
        .collect();
    let mut point_errors: Vec<Vec<Option<f64>>> =
        pending.iter().map(|p| vec![None; p.points.len()]).collect();
    let mut diameter: f64 = 0.0;
    for batch in order.chunks(params.fields_per_batch.max(1)) {
        for (source, field) in batch.iter().zip(geodesic.distances(batch)) {
            if sources[source] {
                diameter = field.iter().copied().fold(diameter, f64::max);
            }
            for ((p, errors), point_errors) in
                pending.iter().zip(&mut errors).zip(&mut point_errors)
            {
                for image in p.by_source.get(source).into_iter().flatten() {
                    errors.push(read_at(&field, image));
                }
                for (slot, point) in point_errors.iter_mut().zip(&p.points) {
                    if let Some((partner, image)) = point
                        && partner == source
                    {
                        *slot = Some(read_at(&field, image));
                    }
                }
            }
        }
    }
    tracing::debug!(
        mesh = %mesh.source.display(),
        maps = maps.len(),
        fields = order.len(),
        diameter,
        "scored"
    );
    Ok(pending
        .into_iter()
        .zip(errors.into_iter().zip(point_errors))
        .map(|(p, (errors, point_errors))| {
            let representatives = (!points.is_empty()).then(|| {
                let scored: Vec<f64> = point_errors.iter().flatten().copied().collect();
                PointScore {
                    within_0_05: fraction_within(&scored, 0.05),
                    within_0_1: fraction_within(&scored, 0.1),
                    errors: point_errors,
                }
            });
            let mean_error = if errors.is_empty() {
                0.0
            } else {
                errors.iter().sum::<f64>() / errors.len() as f64
            };
            MeshScore {
                input_vertices: mesh.input_vertices,
                eligible: p.eligible,
                scored: errors.len(),
                left_out: p.left_out,
                diameter,
                mean_error,
                d_c: if diameter > 0.0 {
                    mean_error / diameter
                } else {
                    0.0
                },
                curve: princeton_curve(&errors),
                within_0_05: fraction_within(&errors, 0.05),
                within_0_1: fraction_within(&errors, 0.1),
                correspondence_rate: correspondence_rate(&errors),
                representatives,
            }
        })
        .collect())
}

/// One map's eligible vertices (the rest counted by reason), the strided subset of them
/// grouped by true partner, and the named `points`.
fn pending(
    mesh: &ScoringMesh,
    truth: &[Option<u32>],
    map: &PredictedMap,
    map_path: &Path,
    points: &[u32],
    params: &ScoreParams,
) -> Result<Pending, EvaluationError> {
    let images = mesh.images(map, map_path)?;
    let cleaned = |v: u32| mesh.input_to_cleaned.get(v as usize).copied().flatten();
    // The true partner on the cleaned mesh and the predicted image of an input vertex.
    let pair = |vertex: usize| -> Result<PartnerAndImage, Unscored> {
        let partner = truth
            .get(vertex)
            .copied()
            .flatten()
            .ok_or(Unscored::NoPartner)?;
        let (Some(_), Some(partner)) = (cleaned(vertex as u32), cleaned(partner)) else {
            return Err(Unscored::DroppedByCleaning);
        };
        match images.get(vertex) {
            Some(Image::On(image)) => Ok((partner, *image)),
            Some(Image::OffMesh) => Err(Unscored::ImageOffMesh),
            Some(Image::Unmapped) | None => Err(Unscored::Unmapped),
        }
    };
    let mut left_out = LeftOut::default();
    // (true partner on the cleaned mesh, predicted image) of every eligible vertex.
    let mut eligible: Vec<PartnerAndImage> = Vec::new();
    for vertex in 0..mesh.input_vertices {
        match pair(vertex) {
            Ok(p) => eligible.push(p),
            Err(Unscored::NoPartner) => left_out.no_partner += 1,
            Err(Unscored::DroppedByCleaning) => left_out.dropped_by_cleaning += 1,
            Err(Unscored::ImageOffMesh) => left_out.image_off_mesh += 1,
            Err(Unscored::Unmapped) => left_out.unmapped += 1,
        }
    }
    let chosen: Vec<PartnerAndImage> = match params.samples {
        Some(n) if n < eligible.len() => (0..n).map(|j| eligible[j * eligible.len() / n]).collect(),
        _ => eligible.clone(),
    };
    let mut by_source: BTreeMap<u32, Vec<[(u32, f64); 3]>> = BTreeMap::new();
    for (partner, image) in &chosen {
        by_source.entry(*partner).or_default().push(*image);
    }
    Ok(Pending {
        eligible: eligible.len(),
        left_out,
        by_source,
        points: points.iter().map(|&v| pair(v as usize).ok()).collect(),
    })
}
