//! GMDS on a shared mesh scored against its ground truth (DESIGN.md §5), shared by the
//! regression test and the `gmds_eval` example.

use diffsym_distance::{DiffusionEmbedding, HeatGeodesic, HeatParams, SurfacePoint};
use diffsym_gmds::{
    GmdsParams, Surface, extend_to_vertices, involution_fraction, nearest_vertex, refine,
    screen as screen_candidate,
};
use diffsym_loader::ground_truth::SymmetryGroundTruth;
use diffsym_search::coarse::{CoarseParams, coarse_symmetries};
use faer::Par;
use std::path::Path;

/// How the best non-identity symmetry of one mesh did before and after GMDS.
#[derive(Debug, Clone)]
#[allow(dead_code)]
pub struct Outcome {
    pub name: String,
    pub kind: &'static str,
    pub samples: usize,
    /// d_C (eq. 23, geodesic, over the samples with a true partner) of the coarse map.
    pub d_c_before: f64,
    /// The same after GMDS.
    pub d_c_after: f64,
    /// Fraction of those samples within 0.05·√area of their partner, before and after.
    pub within_before: f64,
    pub within_after: f64,
    pub stress_before: f64,
    pub stress_after: f64,
    pub iterations: usize,
    pub seconds: f64,
    /// d_C of the map extended to every vertex, over an even stride of vertices.
    pub d_c_vertices: f64,
    /// Fraction of those vertices within 0.05·√area.
    pub within_vertices: f64,
    /// Fraction of vertices whose image's image is within one ring.
    pub involution: f64,
    /// Seconds to extend the map to every vertex.
    pub extension_seconds: f64,
    /// d_C over the same vertices after the spectral polish.
    pub d_c_polished: f64,
    /// Fraction of them within 0.05·√area after the polish.
    pub within_polished: f64,
    /// Seconds of the polish.
    pub polish_seconds: f64,
    /// d_C over the same vertices after the snap onto the triangulation's symmetry.
    pub d_c_snapped: f64,
    /// Fraction of the vertices the snap gave a combinatorial image.
    pub snapped: f64,
}

/// Vertices scored for the extended map: an even stride of about this many.
const SCORED_VERTICES: usize = 500;

/// Loads `name` (relative to `data`), runs the coarse chain, screens its best `screen`
/// non-identity symmetries, runs GMDS on the one nearest a functional isometry and scores
/// the maps. None when only the identity was found.
#[allow(dead_code)]
pub fn evaluate(
    data: &Path,
    name: &str,
    params: &CoarseParams,
    gmds: &GmdsParams,
    screen: usize,
) -> Option<Outcome> {
    let Prepared {
        mesh,
        operators,
        basis,
        coarse,
    } = prepare(data, name, params);
    let surface = Surface::new(mesh.positions.len(), &mesh.triangles);
    let sources = coarse.sampling.points.clone();
    let embedding = DiffusionEmbedding::new(&basis, &params.diffusion).unwrap();
    let coarse_map = |s: &diffsym_search::Symmetry| -> Vec<SurfacePoint> {
        s.dense_map
            .iter()
            .map(|&q| surface.vertex_point(sources[q as usize]).unwrap())
            .collect()
    };
    // As the pipeline does: the best `screen` candidates screened, the one nearest a
    // functional isometry refined.
    let (best, _) = coarse
        .result
        .symmetries
        .iter()
        .skip(1)
        .take(screen.max(1))
        .map(|s| {
            let residual = screen_candidate(
                &embedding,
                basis.vectors.as_ref(),
                &surface,
                &sources,
                &coarse.sampling.cell_area,
                &coarse_map(s),
                gmds,
                Par::Seq,
            )
            .unwrap()
            .functional_residual;
            (s, residual)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    let initial = coarse_map(best);
    let refined = refine(&embedding, &surface, &sources, &initial, gmds, Par::Seq).unwrap();
    let clock = std::time::Instant::now();
    let extended = extend_to_vertices(
        &embedding,
        &mesh.positions,
        &surface,
        &sources,
        &refined.images,
        Par::Seq,
    )
    .unwrap();
    let extension_seconds = clock.elapsed().as_secs_f64();
    let image_vertex: Vec<u32> = extended
        .iter()
        .map(|p| nearest_vertex(p, &mesh.triangles))
        .collect();
    let polished = diffsym_gmds::spectral_polish(
        basis.vectors.as_ref(),
        &operators.mass,
        &surface,
        &sources,
        &image_vertex,
        &Default::default(),
        Par::Seq,
    )
    .unwrap();
    let snap = diffsym_gmds::snap_to_triangulation(&surface, &polished.image_vertex);
    let involution = involution_fraction(&surface, &image_vertex);
    let partner = truth(data, name, &mesh);
    let geodesic = geodesic(&mesh, &operators);
    let known: Vec<usize> = (0..sources.len())
        .filter(|&i| partner[sources[i] as usize].is_some())
        .collect();
    let rows = geodesic.distances(
        &known
            .iter()
            .filter_map(|&i| partner[sources[i] as usize])
            .collect::<Vec<_>>(),
    );
    let diameter = rows.iter().flatten().copied().fold(0.0, f64::max);
    let score = |images: &[SurfacePoint]| -> (f64, f64) {
        let errors: Vec<f64> = known
            .iter()
            .zip(&rows)
            .map(|(&i, row)| row[nearest_vertex(&images[i], &mesh.triangles) as usize])
            .collect();
        (
            errors.iter().sum::<f64>() / errors.len().max(1) as f64 / diameter,
            errors.iter().filter(|&&e| e <= 0.05).count() as f64 / errors.len().max(1) as f64,
        )
    };
    let vertices = VertexScore::new(mesh.positions.len(), &geodesic, &partner);
    let vertex_score = |image_vertex: &[u32]| vertices.score(image_vertex, diameter);
    let (d_c_vertices, within_vertices) = vertex_score(&image_vertex);
    let (d_c_polished, within_polished) = vertex_score(&polished.image_vertex);
    let (d_c_snapped, _) = vertex_score(&snap.image_vertex);
    let (d_c_before, within_before) = score(&initial);
    let (d_c_after, within_after) = score(&refined.images);
    Some(Outcome {
        name: name.to_string(),
        kind: best.kind.as_str(),
        samples: sources.len(),
        d_c_before,
        d_c_after,
        within_before,
        within_after,
        stress_before: refined.stress_before,
        stress_after: refined.stress_after,
        iterations: refined.iterations,
        seconds: refined.seconds,
        d_c_vertices,
        within_vertices,
        involution,
        extension_seconds,
        d_c_polished,
        within_polished,
        polish_seconds: polished.seconds,
        d_c_snapped,
        snapped: snap.fraction(),
    })
}

/// One table line.
#[allow(dead_code)]
pub fn line(o: &Outcome) -> String {
    format!(
        "{:<20} {} N {} d_C {:.4} -> {:.4}, within 0.05 sqrt(area) {:.2} -> {:.2}; stress {:.2e} -> {:.2e}; {} sweeps {:.2} s; all vertices d_C {:.4} within {:.2} involution {:.2} ({:.2} s); polished d_C {:.4} within {:.2} ({:.2} s); snapped {:.2}, d_C {:.4}",
        o.name,
        o.kind,
        o.samples,
        o.d_c_before,
        o.d_c_after,
        o.within_before,
        o.within_after,
        o.stress_before,
        o.stress_after,
        o.iterations,
        o.seconds,
        o.d_c_vertices,
        o.within_vertices,
        o.involution,
        o.extension_seconds,
        o.d_c_polished,
        o.within_polished,
        o.polish_seconds,
        o.snapped,
        o.d_c_snapped
    )
}

/// The ground-truth partner of every cleaned vertex of the shared mesh `name`.
pub fn truth(data: &Path, name: &str, mesh: &diffsym_loader::Mesh) -> Vec<Option<u32>> {
    SymmetryGroundTruth::read(&SymmetryGroundTruth::path_for(data, name))
        .unwrap()
        .on_cleaned(mesh)
}

/// Heat-method geodesics on a mesh (eq. 23's distances).
pub fn geodesic(
    mesh: &diffsym_loader::Mesh,
    operators: &diffsym_laplacian::Operators,
) -> HeatGeodesic {
    HeatGeodesic::new(
        &mesh.positions,
        &mesh.triangles,
        operators,
        &HeatParams::default(),
        Par::Seq,
    )
    .unwrap()
}

/// Geodesic rows from the true partners of an even stride of about [`SCORED_VERTICES`]
/// vertices (those with a partner), to score vertex maps by d_C.
pub struct VertexScore {
    scored: Vec<u32>,
    rows: Vec<Vec<f64>>,
    /// The largest distance in the rows: d_C's normaliser when no other is given.
    #[allow(dead_code)]
    pub diameter: f64,
}

impl VertexScore {
    pub fn new(vertices: usize, geodesic: &HeatGeodesic, partner: &[Option<u32>]) -> Self {
        let stride = (vertices / SCORED_VERTICES).max(1);
        let scored: Vec<u32> = (0..vertices as u32)
            .step_by(stride)
            .filter(|&v| partner[v as usize].is_some())
            .collect();
        let rows = geodesic.distances(
            &scored
                .iter()
                .filter_map(|&v| partner[v as usize])
                .collect::<Vec<_>>(),
        );
        let diameter = rows.iter().flatten().copied().fold(0.0, f64::max);
        Self {
            scored,
            rows,
            diameter,
        }
    }

    /// d_C of the vertex map `image_vertex` over `diameter`, and the fraction of the scored
    /// vertices within 0.05·√area of their partner.
    pub fn score(&self, image_vertex: &[u32], diameter: f64) -> (f64, f64) {
        let errors: Vec<f64> = self
            .scored
            .iter()
            .zip(&self.rows)
            .map(|(&v, row)| row[image_vertex[v as usize] as usize])
            .collect();
        (
            errors.iter().sum::<f64>() / errors.len().max(1) as f64 / diameter,
            errors.iter().filter(|&&e| e <= 0.05).count() as f64 / errors.len().max(1) as f64,
        )
    }
}

/// A shared mesh with its operators, default eigenbasis and coarse symmetries.
pub struct Prepared {
    pub mesh: diffsym_loader::Mesh,
    pub operators: diffsym_laplacian::Operators,
    pub basis: diffsym_eigensolver::Eigenbasis,
    pub coarse: diffsym_search::coarse::Coarse,
}

/// Loads `name` (relative to `data`), solves its default eigenbasis and runs the coarse chain.
pub fn prepare(data: &Path, name: &str, params: &CoarseParams) -> Prepared {
    let mesh = diffsym_loader::load_mesh(&data.join(name)).unwrap();
    let operators = diffsym_laplacian::assemble(&mesh.positions, &mesh.triangles).unwrap();
    let basis = diffsym_eigensolver::solve(&operators, &Default::default(), Par::Seq).unwrap();
    let coarse = coarse_symmetries(
        &mesh.positions,
        &mesh.triangles,
        &operators,
        &basis,
        params,
        Par::Seq,
    )
    .unwrap();
    Prepared {
        mesh,
        operators,
        basis,
        coarse,
    }
}
