//! Evaluation of the coarse symmetries against the shared ground truth (DESIGN.md §5), shared
//! by the regression test and the `coarse_eval` example.

use std::path::Path;
use std::time::Instant;

use diffsym_distance::{DistanceMatrix, HeatGeodesic, HeatParams, MetricKind};
use diffsym_loader::ground_truth::SymmetryGroundTruth;
use diffsym_search::SymmetryKind;
use diffsym_search::coarse::{CoarseParams, CoarseTimings, coarse_symmetries};
use faer::Par;

/// The 12 TOSCA meshes and the 15 SHREC'16 kids, relative to the data folder.
pub fn shared_meshes() -> Vec<String> {
    let tosca = [
        "cat0", "cat1", "cat2", "cat3", "centaur1", "centaur2", "david1", "david2", "horse1",
        "horse2", "michael1", "michael2",
    ];
    let mut all: Vec<String> = tosca.iter().map(|m| format!("tosca/{m}.off")).collect();
    all.extend((0..15).map(|i| format!("shrec16/kid{i:02}.off")));
    all
}

/// A mesh loaded with its operators and eigenbasis.
pub struct Prepared {
    pub name: String,
    pub mesh: diffsym_loader::Mesh,
    pub operators: diffsym_laplacian::Operators,
    pub basis: diffsym_eigensolver::Eigenbasis,
    pub partner: Vec<Option<u32>>,
    #[allow(dead_code)]
    pub eigen_seconds: f64,
}

/// Loads, builds operators, solves `k` eigenpairs, reads the ground truth.
pub fn prepare(data: &Path, name: &str, k: usize) -> Prepared {
    let mesh = diffsym_loader::load_mesh(&data.join(name)).unwrap();
    let operators = diffsym_laplacian::assemble(&mesh.positions, &mesh.triangles).unwrap();
    let clock = Instant::now();
    let basis = diffsym_eigensolver::solve(
        &operators,
        &diffsym_eigensolver::EigenParams {
            count: k,
            ..Default::default()
        },
        Par::Seq,
    )
    .unwrap();
    let eigen_seconds = clock.elapsed().as_secs_f64();
    let truth = SymmetryGroundTruth::read(&SymmetryGroundTruth::path_for(data, name)).unwrap();
    let partner = truth.on_cleaned(&mesh);
    Prepared {
        name: name.to_string(),
        mesh,
        operators,
        basis,
        partner,
        eigen_seconds,
    }
}

/// How the coarse stage did on one mesh.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub name: String,
    pub metric: MetricKind,
    /// Candidate recall (the matcher alone).
    pub recall: f64,
    /// The best non-identity symmetry is the ground-truth reflection: most of its
    /// representatives (≥ 2/3) land within 0.1·√area of their true partner.
    pub reflection_first: bool,
    /// Its kind as the search decided it.
    pub kind: Option<SymmetryKind>,
    /// Fraction of its representatives within 0.05·√area (geodesic) of their true partner.
    pub accuracy: f64,
    /// Rank of the first symmetry that is the reflection (None: not among the results).
    pub reflection_rank: Option<usize>,
    /// Symmetries returned, identity included.
    pub symmetries: usize,
    pub nodes: u64,
    pub timings: CoarseTimings,
    /// Distance cache + sampler + matcher + search.
    pub seconds: f64,
}

/// Per representative of a symmetry: the geodesic error (unit-area) to its true partner.
fn errors(pairs: &[(u32, u32)], partner_rows: &[Option<Vec<f64>>]) -> Vec<f64> {
    pairs
        .iter()
        .zip(partner_rows)
        .filter_map(|(&(_, image), row)| row.as_ref().map(|r| r[image as usize]))
        .collect()
}

/// The ground-truth map's RMS distortion over the representatives' pairs with known partners
/// (relative to their diameter), then with 1, 2, … `most` of the representatives left out,
/// each time the one whose removal lowers it most: how far glue moves the truth itself.
pub fn truth_distortion(
    distances: &DistanceMatrix,
    partner: &[Option<u32>],
    most: usize,
) -> (f64, Vec<(Vec<usize>, f64)>) {
    let k = partner.len();
    let diameter = (0..k)
        .flat_map(|i| (0..k).map(move |j| (i, j)))
        .map(|(i, j)| distances.get(i, j))
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let rms_without = |out: &[usize]| -> f64 {
        let (mut squares, mut count) = (0.0, 0usize);
        for i in (0..k).filter(|i| !out.contains(i)) {
            for j in (i + 1..k).filter(|j| !out.contains(j)) {
                if let (Some(a), Some(b)) = (partner[i], partner[j]) {
                    let e =
                        (distances.get(i, j) - distances.get(a as usize, b as usize)) / diameter;
                    squares += e * e;
                    count += 1;
                }
            }
        }
        (squares / count.max(1) as f64).sqrt()
    };
    let mut out: Vec<usize> = Vec::new();
    let mut trimmed = Vec::new();
    for _ in 0..most.min(k.saturating_sub(2)) {
        let Some((rms, r)) = (0..k)
            .filter(|r| !out.contains(r))
            .map(|r| {
                let mut with = out.clone();
                with.push(r);
                (rms_without(&with), r)
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
        else {
            break;
        };
        out.push(r);
        trimmed.push((out.clone(), rms));
    }
    (rms_without(&[]), trimmed)
}

/// Runs the coarse chain on a prepared mesh and scores it.
pub fn evaluate(p: &Prepared, params: &CoarseParams) -> Outcome {
    let clock = Instant::now();
    let coarse = coarse_symmetries(
        &p.mesh.positions,
        &p.mesh.triangles,
        &p.operators,
        &p.basis,
        params,
        Par::Seq,
    )
    .unwrap();
    let seconds = clock.elapsed().as_secs_f64();
    let sampling = &coarse.sampling;
    let reps = sampling.representatives();
    let partner_dense: Vec<Option<u32>> = reps
        .iter()
        .map(|&r| p.partner[r as usize].map(|q| sampling.nearest[q as usize]))
        .collect();
    let recall = diffsym_matcher::recall(&coarse.candidates, &partner_dense);
    // Geodesic rows from each representative's true partner.
    let geodesic = HeatGeodesic::new(
        &p.mesh.positions,
        &p.mesh.triangles,
        &p.operators,
        &HeatParams::default(),
        Par::Seq,
    )
    .unwrap();
    let sources: Vec<u32> = reps.iter().filter_map(|&r| p.partner[r as usize]).collect();
    let mut rows = geodesic.distances(&sources).into_iter();
    let partner_rows: Vec<Option<Vec<f64>>> = reps
        .iter()
        .map(|&r| p.partner[r as usize].map(|_| rows.next().unwrap()))
        .collect();
    let is_reflection = |pairs: &[(u32, u32)]| {
        let e = errors(pairs, &partner_rows);
        !e.is_empty() && e.iter().filter(|&&x| x <= 0.1).count() * 3 >= 2 * e.len()
    };
    let symmetries = &coarse.result.symmetries;
    if std::env::var_os("COARSE_DETAIL").is_some() {
        for s in symmetries {
            let unsorted = errors(&s.pairs, &partner_rows);
            let mut e = unsorted.clone();
            e.sort_by(f64::total_cmp);
            eprintln!(
                "  #{} {:<10} dis {:.4} dense {:.4} max {:.4} rev {:.2} err-median {:.3} images {:?} errors {:.3?}",
                s.id,
                s.kind.as_str(),
                s.distortion,
                s.dense_distortion,
                s.max_distortion,
                s.reversed_fraction,
                e.get(e.len() / 2).copied().unwrap_or(f64::NAN),
                s.images,
                unsorted
            );
        }
        let (rms, trimmed) = truth_distortion(&coarse.distances, &partner_dense, 3);
        eprintln!(
            "  the true reflection's distortion (RMS / diameter) {rms:.4}; without its worst"
        );
        for (left_out, rms) in trimmed {
            eprintln!("    {left_out:?}: {rms:.4}");
        }
        eprintln!(
            "  partners {:?} eps {:.3} radius {:.3}",
            partner_dense, coarse.result.stats.epsilon, sampling.sparse_radius
        );
        for (r, p) in partner_dense.iter().enumerate() {
            let images: Vec<u32> = coarse.candidates.clusters[r]
                .iter()
                .map(|c| c.image)
                .collect();
            eprintln!(
                "  rep {r} partner {:?} found {} candidates {:?}",
                p,
                p.is_some_and(|p| coarse.candidates.contains(r, p)),
                images
            );
        }
    }
    let best = symmetries.get(1);
    let reflection_first = best.is_some_and(|s| is_reflection(&s.pairs));
    let accuracy = best.map_or(0.0, |s| {
        let e = errors(&s.pairs, &partner_rows);
        e.iter().filter(|&&x| x <= 0.05).count() as f64 / e.len().max(1) as f64
    });
    let reflection_rank = symmetries
        .iter()
        .skip(1)
        .position(|s| is_reflection(&s.pairs))
        .map(|r| r + 1);
    Outcome {
        name: p.name.clone(),
        metric: params.metric,
        recall,
        reflection_first,
        kind: best.map(|s| s.kind),
        accuracy,
        reflection_rank,
        symmetries: symmetries.len(),
        nodes: coarse.result.stats.nodes_visited,
        timings: coarse.timings,
        seconds,
    }
}

/// One table line.
pub fn line(o: &Outcome) -> String {
    format!(
        "{:<20} {:<9} recall {:.2}  first {:<5} kind {:<10} acc {:.2}  rank {:<4} syms {:<2} nodes {:<8} {:.3} s (d {:.3} s {:.3} m {:.3} b {:.3})",
        o.name,
        o.metric.to_string(),
        o.recall,
        o.reflection_first,
        o.kind.map_or("-", |k| k.as_str()),
        o.accuracy,
        o.reflection_rank.map_or("-".to_string(), |r| r.to_string()),
        o.symmetries,
        o.nodes,
        o.seconds,
        o.timings.distance,
        o.timings.sampler,
        o.timings.matcher,
        o.timings.search,
    )
}
