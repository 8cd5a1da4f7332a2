//! GMDS stage of diffsym (paper sec. 5.3, eq. 22): a coarse symmetry refined into a dense
//! self-map whose images are surface points, not vertices.
//!
//! Unknowns: for each of the N dense samples x_i, its image y_i as a surface point (face and
//! barycentric coordinates). The stress Σ_{i<j} w_ij (d(x_i,x_j) − d(y_i,y_j))² (eq. 22 in
//! its L2 form, as the paper's experiments used) is minimised by majorisation (SMACOF): the
//! diffusion embedding Ψ_t is linear inside a triangle (DESIGN.md §3), so d(y_i, y_j) is
//! exact for any surface point; each sweep computes every point's Guttman target in the
//! embedding space from all n² pairs (two matrix products) and moves the point over the
//! surface to the nearest place to that target, walking across edges and stopping at
//! boundaries. Points never leave the surface, and the stress never rises.
//!
//! The L∞ form of eq. 22 is reached by iterative reweighting: after each sweep the weights
//! become (|r_ij| / r_max)^(p−2) with p doubling from 2 up to 32, so the largest residuals
//! dominate as they do in a max.

#![warn(missing_docs)]

use std::time::Instant;

pub mod anchors;
pub mod choice;
pub mod geodesic;
pub mod islands;
pub mod settle;
pub mod snap;
pub mod spectral;

pub use choice::{Chosen, MeshData, Selection, choose_dense_maps};
pub use geodesic::{GeodesicSamples, refine_geodesic};
pub use snap::{Snapped, Snapper, snap_to_triangulation, triangulation_reflection};
pub use spectral::{
    NEIGHBOUR_ROUNDS, SpectralMap, SpectralParams, functional_start, place_free_vertices,
    polish_from_neighbours, spectral_polish,
};

use diffsym_distance::{DiffusionEmbedding, SurfacePoint};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

/// Which form of eq. 22 is minimised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StressNorm {
    /// Σ (d − d')², the paper's choice in its experiments.
    #[default]
    L2,
    /// max |d − d'|, through iteratively reweighted least squares.
    Linf,
}

impl std::str::FromStr for StressNorm {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "l2" => Ok(Self::L2),
            "linf" => Ok(Self::Linf),
            other => Err(format!("unknown GMDS norm {other:?} (l2 or linf)")),
        }
    }
}

/// Parameters of the refinement; `Default` is the project's standard.
#[derive(Debug, Clone, PartialEq)]
pub struct GmdsParams {
    /// The stress form.
    pub norm: StressNorm,
    /// Most sweeps over the points (over the leading samples when there is a coarse level).
    pub max_iterations: usize,
    /// Most sweeps over all the samples after a coarse level: they only polish what the
    /// coarse level settled, at 16 times its cost per sweep (measured on cat0 and kid00 at
    /// N = 1,000: 5 sweeps gave vertex-level d_C 0.0045 and 0.0053, 20 gave 0.0045, 0.0052).
    pub fine_iterations: usize,
    /// Stop when a sweep lowers the stress by less than this fraction.
    pub tolerance: f64,
}

impl Default for GmdsParams {
    fn default() -> Self {
        Self {
            norm: StressNorm::L2,
            max_iterations: 30,
            fine_iterations: 5,
            tolerance: 1e-3,
        }
    }
}

/// Why a refinement could not start.
#[derive(Debug, thiserror::Error)]
pub enum GmdsError {
    /// Inputs of different lengths, or indices outside the mesh.
    #[error("invalid GMDS input: {0}")]
    BadInput(String),
}

/// The triangles of a mesh with, per triangle and corner, the triangle across the edge
/// opposite that corner (`None` at a boundary or a non-manifold edge).
#[derive(Debug, Clone)]
pub struct Surface {
    triangles: Vec<[u32; 3]>,
    across: Vec<[Option<u32>; 3]>,
    /// Per vertex, the triangles that have it as a corner, with the corner.
    fans: Vec<Vec<(u32, u8)>>,
    /// Vertex v's neighbours, each once, in the order its fan first meets them:
    /// `adjacent[adjacent_start[v]..adjacent_start[v + 1]]`. The downhill walks read them
    /// at every step; from the fan, each interior neighbour came twice.
    adjacent: Vec<u32>,
    adjacent_start: Vec<usize>,
}

impl Surface {
    /// Builds the adjacency of consistently oriented `triangles` over `vertices` vertices.
    pub fn new(vertices: usize, triangles: &[[u32; 3]]) -> Self {
        let mut edges: std::collections::HashMap<(u32, u32), Vec<(u32, u8)>> =
            std::collections::HashMap::with_capacity(triangles.len() * 3 / 2);
        let mut fans = vec![Vec::new(); vertices];
        for (f, t) in triangles.iter().enumerate() {
            for c in 0..3 {
                let (a, b) = (t[(c + 1) % 3], t[(c + 2) % 3]);
                edges
                    .entry((a.min(b), a.max(b)))
                    .or_default()
                    .push((f as u32, c as u8));
                if let Some(fan) = fans.get_mut(t[c] as usize) {
                    fan.push((f as u32, c as u8));
                }
            }
        }
        let mut across = vec![[None; 3]; triangles.len()];
        for sides in edges.values() {
            if let [(f, c), (g, d)] = sides[..] {
                across[f as usize][c as usize] = Some(g);
                across[g as usize][d as usize] = Some(f);
            }
        }
        let mut adjacent = Vec::with_capacity(vertices * 6);
        let mut adjacent_start = Vec::with_capacity(vertices + 1);
        adjacent_start.push(0);
        for fan in &fans {
            let first = adjacent.len();
            for &(face, c) in fan {
                let t = triangles[face as usize];
                for w in [t[(c as usize + 1) % 3], t[(c as usize + 2) % 3]] {
                    if !adjacent[first..].contains(&w) {
                        adjacent.push(w);
                    }
                }
            }
            adjacent_start.push(adjacent.len());
        }
        Self {
            triangles: triangles.to_vec(),
            across,
            fans,
            adjacent,
            adjacent_start,
        }
    }

    /// The triangles.
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// The vertices sharing an edge with `v`, each once, in the order its fan's triangles
    /// first meet them (none for a vertex outside the mesh).
    pub fn neighbours(&self, v: u32) -> impl Iterator<Item = u32> + '_ {
        let v = v as usize;
        let range = match (self.adjacent_start.get(v), self.adjacent_start.get(v + 1)) {
            (Some(&start), Some(&end)) => start..end,
            _ => 0..0,
        };
        self.adjacent[range].iter().copied()
    }

    /// The triangles that have `v` as a corner.
    pub fn fan(&self, v: u32) -> impl Iterator<Item = u32> + '_ {
        self.fans
            .get(v as usize)
            .into_iter()
            .flatten()
            .map(|&(face, _)| face)
    }

    /// A vertex as a surface point (weight 1 at its corner of some triangle).
    pub fn vertex_point(&self, v: u32) -> Option<SurfacePoint> {
        self.fans
            .get(v as usize)
            .and_then(|fan| fan.first().copied())
            .map(|(face, c)| {
                let mut barycentric = [0.0; 3];
                barycentric[c as usize] = 1.0;
                SurfacePoint { face, barycentric }
            })
    }
}

/// What a refinement did.
#[derive(Debug, Clone, PartialEq)]
pub struct Refined {
    /// The image of every sample.
    pub images: Vec<SurfacePoint>,
    /// Stress (eq. 22, the L2 form, unweighted) of the initial map, per pair, relative to
    /// the mean squared sample distance.
    pub stress_before: f64,
    /// The same after refinement.
    pub stress_after: f64,
    /// Largest |d(x_i,x_j) − d(y_i,y_j)| before, relative to the largest d(x_i,x_j).
    pub max_before: f64,
    /// The same after refinement.
    pub max_after: f64,
    /// Sweeps run, over the coarse level and all samples together.
    pub iterations: usize,
    /// Seconds spent.
    pub seconds: f64,
}

/// Refines the images `initial` of the samples `sources` (vertices) under the diffusion
/// metric of `embedding` (eq. 22), with `par` as the thread budget of the matrix products.
///
/// Each sweep is one majorisation step (SMACOF's Guttman transform): with X the embedded
/// images, the stress is bounded above by a separable quadratic whose minimiser is
/// z_i = x_i + (1/c_i) Σ_j w_ij (1 − d_ij / δ_ij)(x_j − x_i) (δ = current distances,
/// c_i = n for unit weights, 2 Σ_j w_ij otherwise); each image then moves on the surface
/// towards the point whose Ψ is nearest z_i. Both halves never raise the bound, so the
/// stress never rises. The sums over all n² pairs are two matrix products.
pub fn refine(
    embedding: &DiffusionEmbedding,
    surface: &Surface,
    sources: &[u32],
    initial: &[SurfacePoint],
    params: &GmdsParams,
    par: Par,
) -> Result<Refined, GmdsError> {
    let clock = Instant::now();
    let n = sources.len();
    check_inputs(embedding, surface, sources, initial)?;
    let dim = embedding.dimension();
    let target = {
        let placed = Mat::from_fn(n, dim, |i, c| embedding.vertex(sources[i])[c]);
        pairwise_distances(placed.as_ref(), par)
    };
    let mut images: Vec<SurfacePoint> = initial.iter().map(|p| normalised(*p)).collect();
    let mut coords: Vec<f64> = images
        .iter()
        .flat_map(|p| embedding.point(p, &surface.triangles))
        .collect();
    let before = measure(&target, &coords, dim, par);
    let (stress_before, max_before) = (before.stress, before.max);
    let mut schedule = Schedule {
        damping: INITIAL_DAMPING,
        iterations: 0,
    };
    // Coarse to fine: the leading samples (farthest-point order: an even cover) settle the
    // map's large-scale shape at a sixteenth of the cost per sweep, then the others are placed
    // against them and all are refined together.
    let level = n / COARSE_FACTOR;
    if level >= MIN_COARSE_SAMPLES {
        let coarse_target = Mat::from_fn(level, level, |i, j| target[(i, j)]);
        let coarse = Majorisation {
            embedding,
            surface,
            target: &coarse_target,
            weights: None,
            dim,
            par,
        };
        let mut coarse_images = images[..level].to_vec();
        let mut coarse_coords = coords[..level * dim].to_vec();
        schedule.descend(
            &coarse,
            params.max_iterations,
            Some(params.tolerance),
            &mut coarse_images,
            &mut coarse_coords,
        );
        images[..level].copy_from_slice(&coarse_images);
        coords[..level * dim].copy_from_slice(&coarse_coords);
        let mut anchor_coords = vec![0.0; EXTENSION_ANCHORS * dim];
        let mut distances = [0.0; EXTENSION_ANCHORS];
        for i in level..n {
            let mut near: Vec<usize> = (0..level).collect();
            near.select_nth_unstable_by(EXTENSION_ANCHORS - 1, |&a, &b| {
                target[(i, a)].total_cmp(&target[(i, b)])
            });
            for (k, &j) in near[..EXTENSION_ANCHORS].iter().enumerate() {
                anchor_coords[k * dim..(k + 1) * dim]
                    .copy_from_slice(&coarse_coords[j * dim..(j + 1) * dim]);
                distances[k] = target[(i, j)];
            }
            let anchors = Anchors {
                coords: &anchor_coords,
                distances: &distances,
                dim,
            };
            let (point, y) = locate(embedding, surface, &anchors, images[i], EXTENSION_STEPS);
            images[i] = point;
            coords[i * dim..(i + 1) * dim].copy_from_slice(&y);
        }
        schedule.damping = INITIAL_DAMPING;
    }
    let mut state = Majorisation {
        embedding,
        surface,
        target: &target,
        weights: None,
        dim,
        par,
    };
    let sweeps = if level >= MIN_COARSE_SAMPLES {
        params.fine_iterations
    } else {
        params.max_iterations
    };
    let (_, mut last) = schedule.descend(
        &state,
        sweeps,
        Some(params.tolerance),
        &mut images,
        &mut coords,
    );
    if params.norm == StressNorm::Linf {
        // From the L2 solution, reweight towards the largest residuals; keep the map with
        // the smallest one seen.
        for exponent in [4.0, 8.0, 16.0, 32.0] {
            state.weights = Some(reweight(&target, &coords, dim, exponent, par));
            (_, last) = schedule.descend(&state, 3, None, &mut images, &mut coords);
        }
    }
    let iterations = schedule.iterations;
    let (stress_after, max_after) = (last.stress, last.max);
    let seconds = clock.elapsed().as_secs_f64();
    tracing::debug!(
        samples = n,
        iterations,
        stress_before,
        stress_after,
        max_before,
        max_after,
        seconds,
        "gmds"
    );
    Ok(Refined {
        images,
        stress_before,
        stress_after,
        max_before,
        max_after,
        iterations,
        seconds,
    })
}

fn check_inputs(
    embedding: &DiffusionEmbedding,
    surface: &Surface,
    sources: &[u32],
    initial: &[SurfacePoint],
) -> Result<(), GmdsError> {
    if initial.len() != sources.len() {
        return Err(GmdsError::BadInput(format!(
            "{} samples but {} initial images",
            sources.len(),
            initial.len()
        )));
    }
    if let Some(&v) = sources.iter().find(|&&v| v as usize >= embedding.len()) {
        return Err(GmdsError::BadInput(format!(
            "sample vertex {v} outside the mesh"
        )));
    }
    if let Some(p) = initial
        .iter()
        .find(|p| p.face as usize >= surface.triangles.len())
    {
        return Err(GmdsError::BadInput(format!(
            "image face {} outside the mesh",
            p.face
        )));
    }
    Ok(())
}

/// Euclidean distances between the rows of `x`, through the Gram matrix X Xᵀ.
fn pairwise_distances(x: MatRef<'_, f64>, par: Par) -> Mat<f64> {
    let n = x.nrows();
    let mut gram = Mat::<f64>::zeros(n, n);
    matmul(gram.as_mut(), Accum::Replace, x, x.transpose(), 1.0, par);
    let norms: Vec<f64> = (0..n).map(|i| gram[(i, i)]).collect();
    Mat::from_fn(n, n, |i, j| {
        if i == j {
            0.0
        } else {
            (norms[i] + norms[j] - 2.0 * gram[(i, j)]).max(0.0).sqrt()
        }
    })
}

/// The coordinates (n × dim, row-major) as a matrix.
fn as_matrix(coords: &[f64], dim: usize) -> Mat<f64> {
    Mat::from_fn(coords.len() / dim, dim, |i, c| coords[i * dim + c])
}

/// How well a configuration fits: the L2 stress per pair relative to the mean squared target
/// distance, and the largest residual relative to the largest target distance.
#[derive(Debug, Clone, Copy)]
struct Fit {
    stress: f64,
    max: f64,
}

fn fit_of(target: &Mat<f64>, current: &Mat<f64>) -> Fit {
    let n = target.nrows();
    let (mut squares, mut reference, mut max, mut largest) = (0.0, 0.0, 0.0f64, 0.0f64);
    for j in 0..n {
        for i in 0..j {
            let t = target[(i, j)];
            let r = t - current[(i, j)];
            squares += r * r;
            reference += t * t;
            max = max.max(r.abs());
            largest = largest.max(t);
        }
    }
    Fit {
        stress: squares / reference.max(f64::MIN_POSITIVE),
        max: max / largest.max(f64::MIN_POSITIVE),
    }
}

fn measure(target: &Mat<f64>, coords: &[f64], dim: usize, par: Par) -> Fit {
    fit_of(
        target,
        &pairwise_distances(as_matrix(coords, dim).as_ref(), par),
    )
}

/// IRLS weights for an L^p stress: (|r| / r_max)^(p − 2), floored so no pair drops out.
fn reweight(target: &Mat<f64>, coords: &[f64], dim: usize, p: f64, par: Par) -> Mat<f64> {
    let current = pairwise_distances(as_matrix(coords, dim).as_ref(), par);
    let n = target.nrows();
    let residual = Mat::from_fn(n, n, |i, j| (target[(i, j)] - current[(i, j)]).abs());
    let max = (0..n)
        .flat_map(|j| (0..n).map(move |i| (i, j)))
        .map(|(i, j)| residual[(i, j)])
        .fold(f64::MIN_POSITIVE, f64::max);
    Mat::from_fn(n, n, |i, j| {
        (residual[(i, j)] / max).powf(p - 2.0).max(1e-6)
    })
}

/// The fixed parts of one refinement and the current weights (None: all 1).
struct Majorisation<'a> {
    embedding: &'a DiffusionEmbedding,
    surface: &'a Surface,
    target: &'a Mat<f64>,
    weights: Option<Mat<f64>>,
    dim: usize,
    par: Par,
}

/// A sweep's outcome: the fit of the configuration it started from and the one it moved to.
struct Moves {
    fit: Fit,
    images: Vec<SurfacePoint>,
    coords: Vec<f64>,
}

impl Majorisation<'_> {
    /// One simultaneous damped Gauss-Newton step of every point in its face's barycentric
    /// coordinates, each against all the others held fixed, scaled by `damping`.
    ///
    /// For point i with face edges e1, e2 in the embedding, the residual of pair j is
    /// r_ij = δ_ij − d_ij and its derivative p_ij = ((x_i − x_j) · e) / δ_ij; the step
    /// solves (Σ w p pᵀ + μ I) β = −Σ w r p. The projections x_j · e_i of every point on
    /// every face edge are two matrix products, so a sweep costs three n × n × dim products.
    fn sweep(&self, images: &[SurfacePoint], coords: &[f64], damping: f64) -> Moves {
        let (n, dim) = (images.len(), self.dim);
        let x = as_matrix(coords, dim);
        let current = pairwise_distances(x.as_ref(), self.par);
        let fit = fit_of(self.target, &current);
        let triangles = &self.surface.triangles;
        let edge = |which: usize| {
            Mat::from_fn(n, dim, |i, c| {
                let t = triangles[images[i].face as usize];
                self.embedding.vertex(t[which])[c] - self.embedding.vertex(t[0])[c]
            })
        };
        let (e1, e2) = (edge(1), edge(2));
        let mut along1 = Mat::<f64>::zeros(n, n);
        let mut along2 = Mat::<f64>::zeros(n, n);
        matmul(
            along1.as_mut(),
            Accum::Replace,
            x.as_ref(),
            e1.transpose(),
            1.0,
            self.par,
        );
        matmul(
            along2.as_mut(),
            Accum::Replace,
            x.as_ref(),
            e2.transpose(),
            1.0,
            self.par,
        );
        let mut moved_images = images.to_vec();
        let mut moved_coords = coords.to_vec();
        let mut displacement = vec![0.0; dim];
        for i in 0..n {
            let (mut a11, mut a12, mut a22, mut g1, mut g2) = (0.0, 0.0, 0.0, 0.0, 0.0);
            let (own1, own2) = (along1[(i, i)], along2[(i, i)]);
            let (column1, column2) = (along1.col(i), along2.col(i));
            for j in 0..n {
                let delta = current[(j, i)];
                if j == i || delta <= 1e-300 {
                    continue;
                }
                let w = self.weights.as_ref().map_or(1.0, |w| w[(j, i)]);
                let p1 = (own1 - column1[j]) / delta;
                let p2 = (own2 - column2[j]) / delta;
                let r = delta - self.target[(j, i)];
                a11 += w * p1 * p1;
                a12 += w * p1 * p2;
                a22 += w * p2 * p2;
                g1 += w * r * p1;
                g2 += w * r * p2;
            }
            // Levenberg damping keeps the 2 × 2 system well posed on thin triangles.
            let mu = 1e-3 * (a11 + a22) + 1e-300;
            let (a11, a22) = (a11 + mu, a22 + mu);
            let det = a11 * a22 - a12 * a12;
            if !det.is_finite() || det <= 0.0 {
                continue;
            }
            let d1 = -damping * (a22 * g1 - a12 * g2) / det;
            let d2 = -damping * (a11 * g2 - a12 * g1) / det;
            for (c, g) in displacement.iter_mut().enumerate() {
                *g = d1 * e1[(i, c)] + d2 * e2[(i, c)];
            }
            let moved = step_on_surface(
                self.embedding,
                self.surface,
                images[i],
                [-(d1 + d2), d1, d2],
                &displacement,
            );
            moved_coords[i * dim..(i + 1) * dim]
                .copy_from_slice(&self.embedding.point(&moved, triangles));
            moved_images[i] = moved;
        }
        Moves {
            fit,
            images: moved_images,
            coords: moved_coords,
        }
    }
}

/// The step length of the simultaneous sweeps and the sweeps run so far.
struct Schedule {
    damping: f64,
    iterations: usize,
}

impl Schedule {
    /// Runs up to `sweeps` sweeps. A sweep that raised the stress is undone and the damping
    /// halved; one that lowered it grows the damping back towards a full step. With
    /// `tolerance`, stops once a sweep lowers the stress by less than that fraction and keeps
    /// the lowest-stress map; without, keeps the map with the smallest largest residual (the
    /// L∞ phase). Returns the fits of the map it started from and of the map it kept.
    fn descend(
        &mut self,
        state: &Majorisation<'_>,
        sweeps: usize,
        tolerance: Option<f64>,
        images: &mut Vec<SurfacePoint>,
        coords: &mut Vec<f64>,
    ) -> (Fit, Fit) {
        let mut start = None;
        // Whether this sweep starts from a map restored after a failed step (it measures a
        // map already measured, so its "decrease" says nothing about convergence).
        let mut restored = false;
        // The best map measured so far, with its fit.
        let mut best: Option<(Fit, Vec<SurfacePoint>, Vec<f64>)> = None;
        let better = |a: &Fit, b: &Fit| match tolerance {
            Some(_) => a.stress < b.stress,
            None => a.max < b.max,
        };
        for _ in 0..sweeps {
            self.iterations += 1;
            let moves = state.sweep(images, coords, self.damping);
            start.get_or_insert(moves.fit);
            let previous = best.as_ref().map(|(fit, _, _)| *fit);
            if previous.is_some_and(|p| moves.fit.stress > p.stress) {
                // The map this sweep measured (the last one moved to) got worse: go back.
                if let Some((_, best_images, best_coords)) = &best {
                    images.clone_from(best_images);
                    coords.clone_from(best_coords);
                }
                self.damping *= 0.5;
                if self.damping < MIN_DAMPING {
                    break;
                }
                restored = true;
                continue;
            }
            if best
                .as_ref()
                .is_none_or(|(fit, _, _)| better(&moves.fit, fit))
            {
                best = Some((moves.fit, images.clone(), coords.clone()));
            }
            let converged = match (tolerance, previous) {
                (Some(tol), Some(p)) if !restored => p.stress - moves.fit.stress <= tol * p.stress,
                _ => false,
            };
            restored = false;
            if converged {
                break;
            }
            *images = moves.images;
            *coords = moves.coords;
            self.damping = (self.damping * 1.5).min(1.0);
        }
        // The map the loop ended on has not been measured yet.
        let mut kept = measure(state.target, coords, state.dim, state.par);
        if let Some((fit, best_images, best_coords)) = best
            && better(&fit, &kept)
        {
            *images = best_images;
            *coords = best_coords;
            kept = fit;
        }
        (start.unwrap_or(kept), kept)
    }
}

/// The coarse level of [`refine`] has one sample in this many.
const COARSE_FACTOR: usize = 4;

/// Fewest samples worth a coarse level of their own.
const MIN_COARSE_SAMPLES: usize = 200;

/// First fraction of a full Gauss-Newton step: simultaneous steps of all points overshoot
/// where neighbours correct the same residuals.
const INITIAL_DAMPING: f64 = 0.5;

/// Below this step fraction the descent has stalled.
const MIN_DAMPING: f64 = 1e-3;

/// Coordinates a surface point is placed in, affine inside each triangle: the diffusion
/// embedding Ψ (the metric of eq. 22), or positions in space.
trait Coordinates {
    /// The coordinates of vertex `v`.
    fn vertex(&self, v: u32) -> &[f64];
    /// The coordinates of a surface point: its corners' combined by its weights.
    fn point(&self, point: &SurfacePoint, triangles: &[[u32; 3]]) -> Vec<f64>;
}

impl Coordinates for DiffusionEmbedding {
    fn vertex(&self, v: u32) -> &[f64] {
        DiffusionEmbedding::vertex(self, v)
    }
    fn point(&self, point: &SurfacePoint, triangles: &[[u32; 3]]) -> Vec<f64> {
        DiffusionEmbedding::point(self, point, triangles)
    }
}

/// Vertex positions in space. Below the scale the embedding's eigenfunctions resolve (a
/// fraction of the samples' spacing), distances in space are what tells neighbouring
/// places apart; a near-isometry keeps them to second order within such a patch.
struct Positions<'a>(&'a [[f64; 3]]);

impl Coordinates for Positions<'_> {
    fn vertex(&self, v: u32) -> &[f64] {
        &self.0[v as usize]
    }
    fn point(&self, point: &SurfacePoint, triangles: &[[u32; 3]]) -> Vec<f64> {
        let corners = triangles[point.face as usize];
        (0..3)
            .map(|k| {
                (0..3)
                    .map(|c| point.barycentric[c] * self.0[corners[c] as usize][k])
                    .sum()
            })
            .collect()
    }
}

/// A point's fit to fixed anchors: the embedded anchors (row-major, `dim` long each) and the
/// distances the point should have to each.
struct Anchors<'a> {
    coords: &'a [f64],
    distances: &'a [f64],
    dim: usize,
}

impl Anchors<'_> {
    fn stress(&self, y: &[f64]) -> f64 {
        self.distances
            .iter()
            .enumerate()
            .map(|(j, &d)| {
                let r = d - distance(y, &self.coords[j * self.dim..(j + 1) * self.dim]);
                r * r
            })
            .sum()
    }
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// Places one surface point so that its distances to `anchors` fit (eq. 22 with the anchors
/// fixed): damped Gauss-Newton steps in barycentric coordinates from `start`, each kept only
/// if the stress falls (halving up to four times), walking across edges; at most `steps`
/// steps. Returns the point and its embedding.
fn locate<C: Coordinates>(
    embedding: &C,
    surface: &Surface,
    anchors: &Anchors<'_>,
    start: SurfacePoint,
    steps: usize,
) -> (SurfacePoint, Vec<f64>) {
    let dim = anchors.dim;
    let mut point = normalised(start);
    let mut y = embedding.point(&point, &surface.triangles);
    let mut stress = anchors.stress(&y);
    for _ in 0..steps {
        let corners = surface.triangles[point.face as usize];
        let psi = corners.map(|v| embedding.vertex(v));
        let (mut a11, mut a12, mut a22, mut g1, mut g2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (j, &d) in anchors.distances.iter().enumerate() {
            let yj = &anchors.coords[j * dim..(j + 1) * dim];
            let delta = distance(&y, yj);
            if delta <= 1e-300 {
                continue;
            }
            let (mut p1, mut p2) = (0.0, 0.0);
            for c in 0..dim {
                let u = y[c] - yj[c];
                p1 += u * (psi[1][c] - psi[0][c]);
                p2 += u * (psi[2][c] - psi[0][c]);
            }
            let (p1, p2) = (p1 / delta, p2 / delta);
            let r = delta - d;
            a11 += p1 * p1;
            a12 += p1 * p2;
            a22 += p2 * p2;
            g1 += r * p1;
            g2 += r * p2;
        }
        let mu = 1e-3 * (a11 + a22) + 1e-300;
        let (a11, a22) = (a11 + mu, a22 + mu);
        let det = a11 * a22 - a12 * a12;
        if !det.is_finite() || det <= 0.0 {
            break;
        }
        let d1 = -(a22 * g1 - a12 * g2) / det;
        let d2 = -(a11 * g2 - a12 * g1) / det;
        let mut scale = 1.0;
        let mut improved = false;
        for _ in 0..5 {
            let (s1, s2) = (scale * d1, scale * d2);
            let displacement: Vec<f64> = (0..dim)
                .map(|c| s1 * (psi[1][c] - psi[0][c]) + s2 * (psi[2][c] - psi[0][c]))
                .collect();
            let moved = advance(embedding, surface, point, &displacement, LOCATE_HOPS);
            let candidate = embedding.point(&moved, &surface.triangles);
            let candidate_stress = anchors.stress(&candidate);
            if candidate_stress < stress {
                (point, y, stress) = (moved, candidate, candidate_stress);
                improved = true;
                break;
            }
            scale *= 0.5;
        }
        if !improved {
            break;
        }
    }
    (point, y)
}

/// Anchors per vertex when a map is extended from its samples: the samples nearest the
/// vertex's own sample.
pub const EXTENSION_ANCHORS: usize = 6;

/// Gauss-Newton steps per vertex when a map is extended.
const EXTENSION_STEPS: usize = 8;

/// Edge crossings of one step when a single point is placed: the step is checked, so it may
/// run on through several triangles.
const LOCATE_HOPS: usize = 16;

/// The map on every vertex from the refined images of the samples: each vertex is placed
/// against the images of the [`EXTENSION_ANCHORS`] samples nearest its own (its nearest
/// sample along the mesh's edges), at the distances it has to those samples (eq. 22 with
/// the samples fixed), starting from where its already placed neighbour went. Samples keep
/// their refined images.
///
/// The distances here are between `positions` in space: within a few samples' spacing a
/// near-isometry keeps them (to second order in the patch's size), while the diffusion
/// embedding, a sum of smooth eigenfunctions, barely tells such close places apart
/// (measured on TOSCA cat0 with the identity map: vertices placed by diffusion distances
/// landed 0.012·√area from themselves at the median; by distances in space, ...).
pub fn extend_to_vertices(
    embedding: &DiffusionEmbedding,
    positions: &[[f64; 3]],
    surface: &Surface,
    sources: &[u32],
    images: &[SurfacePoint],
    par: Par,
) -> Result<Vec<SurfacePoint>, GmdsError> {
    check_inputs(embedding, surface, sources, images)?;
    if positions.len() != embedding.len() {
        return Err(GmdsError::BadInput(format!(
            "{} positions for {} vertices",
            positions.len(),
            embedding.len()
        )));
    }
    let space = Positions(positions);
    let (n, dim) = (sources.len(), embedding.dimension());
    let vertices = embedding.len();
    if n == 0 {
        return Err(GmdsError::BadInput("no samples to extend from".into()));
    }
    let placed = Mat::from_fn(n, dim, |i, c| embedding.vertex(sources[i])[c]);
    let between = pairwise_distances(placed.as_ref(), par);
    let near: Vec<Vec<u32>> = (0..n)
        .map(|i| {
            let mut order: Vec<u32> = (0..n as u32).collect();
            let keep = EXTENSION_ANCHORS.min(n);
            if keep < n {
                order.select_nth_unstable_by(keep, |&a, &b| {
                    between[(a as usize, i)].total_cmp(&between[(b as usize, i)])
                });
                order.truncate(keep);
            }
            order
        })
        .collect();
    let image_coords: Vec<f64> = images
        .iter()
        .flat_map(|p| space.point(p, &surface.triangles))
        .collect();
    let dim = 3;
    // Breadth-first from all samples at once: each vertex learns its sample and a
    // neighbour placed before it.
    let mut owner = vec![u32::MAX; vertices];
    let mut parent = vec![u32::MAX; vertices];
    let mut map: Vec<Option<SurfacePoint>> = vec![None; vertices];
    let mut queue = std::collections::VecDeque::with_capacity(vertices);
    for (i, &v) in sources.iter().enumerate() {
        if owner[v as usize] == u32::MAX {
            owner[v as usize] = i as u32;
            map[v as usize] = Some(normalised(images[i]));
            queue.push_back(v);
        }
    }
    let mut coords = vec![0.0; EXTENSION_ANCHORS * dim];
    let mut distances = [0.0; EXTENSION_ANCHORS];
    while let Some(v) = queue.pop_front() {
        if map[v as usize].is_none() {
            let sample = owner[v as usize] as usize;
            let from = map[parent[v as usize] as usize].unwrap_or(images[sample]);
            // Anchors whose images sit as far from the sample's image as they sit from the
            // sample (within a factor of two): where the map is torn, the others would pull
            // the vertex apart.
            let own = &image_coords[sample * dim..(sample + 1) * dim];
            let mut count = 0;
            for &j in &near[sample] {
                let j = j as usize;
                let image = &image_coords[j * dim..(j + 1) * dim];
                let spread = distance(own, image);
                let apart = distance(
                    &positions[sources[sample] as usize],
                    &positions[sources[j] as usize],
                );
                if j != sample && !(0.5 * apart..=2.0 * apart).contains(&spread) {
                    continue;
                }
                coords[count * dim..(count + 1) * dim].copy_from_slice(image);
                distances[count] =
                    distance(&positions[v as usize], &positions[sources[j] as usize]);
                count += 1;
            }
            map[v as usize] = Some(if count >= 3 {
                let fit = Anchors {
                    coords: &coords[..count * dim],
                    distances: &distances[..count],
                    dim,
                };
                locate(&space, surface, &fit, from, EXTENSION_STEPS).0
            } else {
                normalised(images[sample])
            });
        }
        for w in surface.neighbours(v) {
            if owner[w as usize] == u32::MAX {
                owner[w as usize] = owner[v as usize];
                parent[w as usize] = v;
                queue.push_back(w);
            }
        }
    }
    map.into_iter()
        .enumerate()
        .map(|(v, p)| {
            p.ok_or_else(|| {
                GmdsError::BadInput(format!("vertex {v} is not connected to any sample"))
            })
        })
        .collect()
}

/// A symmetry refined by GMDS on the samples and carried to every vertex (sec. 5.3): what
/// the pipeline keeps of each refined map.
#[derive(Debug, Clone)]
pub struct DenseMap {
    /// The refinement on the samples, with its stress before and after.
    pub samples: Refined,
    /// The image of every vertex as a surface point.
    pub vertices: Vec<SurfacePoint>,
    /// The image of every vertex as its nearest vertex.
    pub image_vertex: Vec<u32>,
    /// Fraction of vertices v with f(f(v)) within one ring of v ([`involution_fraction`]).
    pub involution: f64,
    /// Seconds spent extending the map to the vertices.
    pub extension_seconds: f64,
    /// Seconds of the spectral polish of the vertex map ([`spectral_polish`]).
    pub polish_seconds: f64,
    /// Fraction of the vertices whose image was snapped onto the triangulation's own
    /// symmetry ([`snap_to_triangulation`]) by the first snap, of the metric map (those
    /// snapped again after the placement of the free vertices are not counted: the choice
    /// between maps was measured on the first); 0 where the mesh is not triangulated
    /// symmetrically.
    pub snapped: f64,
    /// Seconds of the snap and of placing the vertices it left free again
    /// ([`place_free_vertices`]).
    pub snap_seconds: f64,
    /// The vertex map's functional residual, before the snap
    /// ([`diffsym_search::spectral::functional_residual`] on its
    /// [`diffsym_search::spectral::RESIDUAL_EIGENFUNCTIONS`] eigenfunctions, every vertex
    /// weighted by its mass): the screen's measure, taken again after refinement, when it is
    /// a measurement of the map itself rather than of its coarse level.
    pub functional_residual: f64,
}

/// Refines the sample images `initial` ([`refine`] in `embedding`, or [`refine_geodesic`]
/// when `geodesic` is given), extends the result to every vertex ([`extend_to_vertices`], in
/// `embedding`), polishes that vertex map on the eigenbasis `eigenvectors` (n × k,
/// orthonormal under the lumped mass `mass`: [`spectral_polish`]), snaps it onto the
/// triangulation's own symmetry where the mesh has one ([`snap_to_triangulation`]) and
/// places the vertices left free again with the snapped ones as evidence
/// ([`place_free_vertices`]), regrows the map's islands from their rims
/// ([`islands::regrow_islands`]), places the free vertices by the rigid motion of the snapped
/// ones around them ([`anchors::place_by_anchors`]) and settles them locally
/// ([`settle::settle_free_vertices`]); where nothing snaps (a mesh whose halves are
/// triangulated differently, as every scan is) it polishes the map further with each
/// vertex walking from its neighbours' images too ([`polish_from_neighbours`]).
// Every argument is a different piece of one mesh's data; a struct around them would only
// move the list.
#[allow(clippy::too_many_arguments)]
pub fn dense_map(
    embedding: &DiffusionEmbedding,
    geodesic: Option<GeodesicSamples<'_>>,
    eigenvectors: MatRef<'_, f64>,
    mass: &[f64],
    positions: &[[f64; 3]],
    surface: &Surface,
    sources: &[u32],
    initial: &[SurfacePoint],
    params: &GmdsParams,
    par: Par,
) -> Result<DenseMap, GmdsError> {
    let first = match geodesic {
        Some(g) => refine_geodesic(g, surface, sources, initial, params)?,
        None => refine(embedding, surface, sources, initial, params, par)?,
    };
    extend_and_polish(
        first,
        embedding,
        eigenvectors,
        mass,
        positions,
        surface,
        sources,
        par,
    )
}

/// The second half of [`dense_map`], from refined samples: the extension to every vertex in
/// `embedding` and the spectral polish.
// Every argument is a different piece of one mesh's data; a struct around them would only
// move the list.
#[allow(clippy::too_many_arguments)]
fn extend_and_polish(
    first: Refined,
    embedding: &DiffusionEmbedding,
    eigenvectors: MatRef<'_, f64>,
    mass: &[f64],
    positions: &[[f64; 3]],
    surface: &Surface,
    sources: &[u32],
    par: Par,
) -> Result<DenseMap, GmdsError> {
    let clock = Instant::now();
    let extend = |images: &[SurfacePoint]| -> Result<Vec<u32>, GmdsError> {
        Ok(
            extend_to_vertices(embedding, positions, surface, sources, images, par)?
                .iter()
                .map(|p| nearest_vertex(p, &surface.triangles))
                .collect(),
        )
    };
    let extended = extend(&first.images)?;
    let extension_seconds = clock.elapsed().as_secs_f64();
    let samples = first;
    // The image vertices only: the snap's placements, or the polish from the neighbours'
    // images where nothing snaps, give every vertex its surface point.
    let clock = Instant::now();
    let polished = spectral::polish_image_vertices(
        eigenvectors,
        mass,
        surface,
        sources,
        &extended,
        &SpectralParams::default(),
        par,
    )?;
    let polish_seconds = clock.elapsed().as_secs_f64();
    // The residual of the metric map, before the snap: it ranks the refined maps, and the
    // snap, which adds no metric evidence, should not change that ranking.
    let every: Vec<u32> = (0..polished.image_vertex.len() as u32).collect();
    let functional_residual = diffsym_search::spectral::functional_residual(
        eigenvectors,
        &every,
        &polished.image_vertex,
        mass,
        diffsym_search::spectral::RESIDUAL_EIGENFUNCTIONS,
    )
    .map_err(|e| GmdsError::BadInput(e.to_string()))?;
    let clock = Instant::now();
    let mut snapper = Snapper::new(surface);
    let snap = snapper.snap(&polished.image_vertex);
    let snapped = snap.fraction();
    // The snapped vertices are exact: a functional map fitted with them places the others
    // better than the polish, which had only the metric map, could.
    // The free vertices start from their polished images and, again, from a functional map
    // fitted on the snapped ones alone; the placement nearer an isometry is kept (measured on
    // the glued kids: kid04 0.0236 -> 0.0032, kid09 0.0275 -> 0.0040, kid07 0.0163 -> 0.0030,
    // kid13 0.0139 -> 0.0047, where the polished images by a contact lay in the wrong place).
    // That start also does what starting from the nearest snapped vertex's image did, which
    // it replaced (the same d_C on all 15 kids with or without it).
    let (image_vertex, vertices) = if snapped > 0.0 {
        let (image_vertex, vertices, _) = place_nearer_isometry(
            eigenvectors,
            mass,
            positions,
            &mut snapper,
            sources,
            &snap.image_vertex,
            &snap.snapped,
            None,
            par,
        )?;
        (image_vertex, vertices)
    } else {
        let again = polish_from_neighbours(
            eigenvectors,
            mass,
            surface,
            &polished.image_vertex,
            NEIGHBOUR_ROUNDS,
            par,
        )?;
        (again.image_vertex, again.vertices)
    };
    let snap_seconds = clock.elapsed().as_secs_f64();
    let involution = involution_fraction(surface, &image_vertex);
    tracing::debug!(
        vertices = vertices.len(),
        involution,
        extension_seconds,
        "gmds dense map"
    );
    Ok(DenseMap {
        samples,
        vertices,
        image_vertex,
        involution,
        extension_seconds,
        polish_seconds,
        snapped,
        snap_seconds,
        functional_residual,
    })
}

/// Eigenfunctions on which [`spectral::functional_start`] fits C. Measured on the 15
/// SHREC'16 kids and centaur2's glued copy (`diffsym run` + `diffsym eval`): 15 took kid13
/// 0.0139 -> 0.0047, kid08 0.0032 -> 0.0021 and the glued centaur2 0.107 -> 0.012, with kid12
/// 0.0046 -> 0.0077; 10 left kid12 at 0.015 and kid04 at 0.0043; 20 left centaur2 at 0.068.
pub const FUNCTIONAL_START_EIGENFUNCTIONS: usize = 15;

/// Relative margin within which two functional residuals count as equal in
/// [`nearest_isometry`]. The residual is measured on the lowest
/// [`diffsym_search::spectral::RESIDUAL_EIGENFUNCTIONS`] eigenfunctions, which do not see a
/// limb twisted about its axis or a free part placed a few rings off. Measured (`diffsym
/// run`, every refined map scored with `diffsym eval`, on the 27 shared meshes and the 12
/// glued TOSCA copies of table 1, with `--refine 4 --screen 8`): the two maps nearest an
/// isometry were 0.4 % apart on david2's glued copy (d_C 0.0099 for the nearer, 0.0043 for
/// the other, involution 0.54 against 0.78) and 3 % apart among kid12's placements (0.0077
/// against 0.0046, involution 0.78 against 0.81); every other pair was 6 % or more apart,
/// 1.3 % on michael1's glued copy, where both are the same map.
pub const RESIDUAL_TIE: f64 = 0.05;

/// Which of several vertex maps, each given as (functional residual, involution fraction), is
/// the nearest a functional isometry: the lowest residual, except that every map within
/// [`RESIDUAL_TIE`] of it is tied with it, and of the tied ones the nearest an involution
/// ([`involution_fraction`]) is kept, as a reflection's map is one. `None` for no maps.
pub fn nearest_isometry(scores: impl IntoIterator<Item = (f64, f64)>) -> Option<usize> {
    let scores: Vec<(f64, f64)> = scores.into_iter().collect();
    let lowest = scores
        .iter()
        .map(|&(residual, _)| residual)
        .min_by(f64::total_cmp)?;
    let tied = lowest + RESIDUAL_TIE * lowest.abs();
    scores
        .iter()
        .enumerate()
        .filter(|(_, (residual, _))| *residual <= tied)
        .max_by(|(a, (ra, ia)), (b, (rb, ib))| {
            ia.total_cmp(ib).then(rb.total_cmp(ra)).then(b.cmp(a))
        })
        .map(|(i, _)| i)
}

/// Most times [`place_nearer_isometry`] snaps its placed map again.
const SNAP_ROUNDS: usize = 3;

/// The free vertices of `image_vertex` (those not `fixed`) placed from several starts (below),
/// then the placed map snapped onto the triangulation's own symmetry again
/// ([`snap_to_triangulation`]): the vertices it newly snaps join the fixed ones with their
/// combinatorial images and the others are placed again from their placed images, until a
/// round snaps none (at most [`SNAP_ROUNDS`]). A newly snapped vertex is fixed only where its
/// image has its valence and boundary status ([`Snapper::alike_images`]): near a seam
/// triangulated differently the snap of a placed map otherwise fixes images a ring off (16 of
/// 107 on the seamed grid of the test
/// `the_triangulation_map_places_its_unreached_vertices_whatever_the_second_start`). Returned
/// with the last placement's functional residual. Why: once placed, the free vertices lie
/// near the true automorphism where the first snap's metric map did not, so seeds there now
/// pass the snap's checks (measured on the 27 shared meshes and the 12 glued TOSCA copies:
/// most of the growth in the first round, a little in the second; kid12 0.0046 → 0.0035,
/// horse1's glued copy 0.0099 → 0.0045). Last, the map's islands are regrown from their
/// rims against the vertex `positions` ([`islands::regrow_islands`]; a regrown vertex is free
/// from then on, snapped or not), the free vertices are placed by the rigid motion of the
/// fixed ones around them ([`anchors::place_by_anchors`]; table 1's GMDS maps of kid08 and
/// kid11, diffusion metric: d_C 0.00144 → 0.00056 and 0.00108 → 0.00038, their glued mouths
/// placed) and settled locally ([`settle::settle_free_vertices`]; measured on the 27 shared
/// meshes and the 12 glued TOSCA copies, Euclidean error over every vertex: kids' median
/// 0.00205 → 0.00175, TOSCA's 0.00447 → 0.00425, the glued copies' 0.00538 → 0.00507, none
/// worse).
// Every argument is a different piece of one map's data; a struct around them would only
// move the list.
#[allow(clippy::too_many_arguments)]
fn place_nearer_isometry(
    eigenvectors: MatRef<'_, f64>,
    mass: &[f64],
    positions: &[[f64; 3]],
    snapper: &mut Snapper<'_>,
    sources: &[u32],
    image_vertex: &[u32],
    fixed: &[bool],
    second_start: Option<&[u32]>,
    par: Par,
) -> Result<(Vec<u32>, Vec<SurfacePoint>, f64), GmdsError> {
    let surface = snapper.surface();
    // The free vertices of `image_vertex` (those not `fixed`) placed by [`place_free_vertices`]
    // from their own images, from `second_start` where given, and from a
    // [`spectral::functional_start`] (its candidates the samples `sources`); the placement
    // nearest a functional isometry ([`nearest_isometry`]: the functional residual over every
    // vertex, ties broken by the involution fraction) is kept, with its residual.
    let place_from_starts = |image_vertex: &[u32],
                             fixed: &[bool],
                             second_start: Option<&[u32]>|
     -> Result<(Vec<u32>, Vec<SurfacePoint>, f64), GmdsError> {
        let place =
            |start: Option<&[u32]>| -> Result<(Vec<u32>, Vec<SurfacePoint>, f64), GmdsError> {
                let (image_vertex, vertices) = place_free_vertices(
                    eigenvectors,
                    mass,
                    surface,
                    image_vertex,
                    fixed,
                    start,
                    &SpectralParams::default(),
                    par,
                )?;
                let every: Vec<u32> = (0..image_vertex.len() as u32).collect();
                let residual = diffsym_search::spectral::functional_residual(
                    eigenvectors,
                    &every,
                    &image_vertex,
                    mass,
                    diffsym_search::spectral::RESIDUAL_EIGENFUNCTIONS,
                )
                .map_err(|e| GmdsError::BadInput(e.to_string()))?;
                Ok((image_vertex, vertices, residual))
            };
        let functional = spectral::functional_start(
            eigenvectors,
            mass,
            surface,
            sources,
            image_vertex,
            fixed,
            FUNCTIONAL_START_EIGENFUNCTIONS,
            par,
        )?;
        let mut placements = vec![place(None)?];
        // Without a functional start (nothing to fit) its placement would be the own one again.
        for start in second_start.into_iter().chain(functional.as_deref()) {
            placements.push(place(Some(start))?);
        }
        let scores: Vec<(f64, f64)> = placements
            .iter()
            .map(|(image_vertex, _, residual)| {
                (*residual, involution_fraction(surface, image_vertex))
            })
            .collect();
        let kept = nearest_isometry(scores.iter().copied()).unwrap_or(0);
        tracing::debug!(
            ?scores,
            kept,
            "functional residuals and involution of the free vertices placed from each start (own, second, functional)"
        );
        Ok(placements.swap_remove(kept))
    };
    let mut images = image_vertex.to_vec();
    let mut fixed = fixed.to_vec();
    let mut placed = place_from_starts(&images, &fixed, second_start)?;
    for round in 0..SNAP_ROUNDS {
        let again = snapper.snap(&placed.0);
        let alike = snapper.alike_images(&again.image_vertex);
        let before = fixed.iter().filter(|&&f| f).count();
        for (v, (is_fixed, image)) in fixed.iter_mut().zip(&mut images).enumerate() {
            if !*is_fixed {
                *image = again.image_vertex[v];
                *is_fixed = again.snapped[v] && alike[v];
            }
        }
        let after = fixed.iter().filter(|&&f| f).count();
        tracing::debug!(
            round,
            before,
            after,
            "fixed vertices after snapping the placed map"
        );
        if after == before {
            break;
        }
        placed = place_from_starts(&images, &fixed, None)?;
    }
    // The islands regrown from their rims ([`islands::regrow_islands`]), snapped vertices
    // too, which then are free; then the free vertices placed by their anchors' rigid motion
    // ([`anchors::place_by_anchors`]) and settled locally
    // ([`settle::settle_free_vertices`]). A vertex that moves lands on its new image vertex.
    let (mut image_vertex, mut vertices, residual) = placed;
    let placed_images = image_vertex.clone();
    for v in islands::regrow_islands(surface, positions, &mut image_vertex).vertices {
        fixed[v as usize] = false;
    }
    anchors::place_by_anchors(surface, positions, &mut image_vertex, &fixed);
    settle::settle_free_vertices(surface, positions, &mut image_vertex, &fixed);
    for (v, (&settled, &placed)) in image_vertex.iter().zip(&placed_images).enumerate() {
        if settled != placed {
            vertices[v] = surface.vertex_point(settled).ok_or_else(|| {
                GmdsError::BadInput(format!("vertex {settled} is on no triangle"))
            })?;
        }
    }
    Ok((image_vertex, vertices, residual))
}

/// The triangulation's own reflection ([`triangulation_reflection`]) as a dense map, or
/// `None` where the triangulation has none: the vertices it reaches keep their
/// combinatorial images, every other one is placed by a functional map fitted on them
/// ([`place_free_vertices`] on the eigenbasis `eigenvectors`, orthonormal under `mass`),
/// starting from the nearest reached vertex's image, with `second_start` (another map's
/// image of every vertex) also from there, and from a functional start (as in
/// `place_nearer_isometry`, which also regrows the islands and settles the free vertices
/// against the vertex `positions`): the placement nearest a functional isometry
/// ([`nearest_isometry`]) is kept. Why several: on david1's glued copy the triangulation reaches
/// only 0.65 of the vertices and the rest, started from their nearest reached images, scored
/// d_C 0.080, against 0.0074 from the best metric map; on kid12, whose metric maps are all
/// the wrong swap, the metric start is the one further from an isometry (residual 0.65
/// against 0.28). GMDS does not move it: its images are exact where the triangulation is symmetric, and on
/// a glued mesh whose metric prefers a wrong map GMDS drags them towards that one (measured
/// on kid12: refined from these images, 0.46 of the vertices snapped again, against 0.72
/// here). Its `samples` record the stress of its sample images in `embedding`, before and
/// after alike, with no sweep.
// Every argument is a different piece of one mesh's data; a struct around them would only
// move the list.
#[allow(clippy::too_many_arguments)]
pub fn triangulation_dense_map(
    embedding: &DiffusionEmbedding,
    eigenvectors: MatRef<'_, f64>,
    mass: &[f64],
    positions: &[[f64; 3]],
    surface: &Surface,
    sources: &[u32],
    second_start: Option<&[u32]>,
    par: Par,
) -> Result<Option<DenseMap>, GmdsError> {
    let clock = Instant::now();
    let Some(found) = triangulation_reflection(surface) else {
        return Ok(None);
    };
    let (image_vertex, vertices, functional_residual) = place_nearer_isometry(
        eigenvectors,
        mass,
        positions,
        &mut Snapper::new(surface),
        sources,
        &found.image_vertex,
        &found.snapped,
        second_start,
        par,
    )?;
    let snap_seconds = clock.elapsed().as_secs_f64();
    let images: Vec<SurfacePoint> = sources
        .iter()
        .map(|&v| {
            vertices
                .get(v as usize)
                .copied()
                .ok_or_else(|| GmdsError::BadInput(format!("sample {v} outside the mesh")))
        })
        .collect::<Result<_, _>>()?;
    check_inputs(embedding, surface, sources, &images)?;
    let clock = Instant::now();
    let target = {
        let placed = Mat::from_fn(sources.len(), embedding.dimension(), |i, c| {
            embedding.vertex(sources[i])[c]
        });
        pairwise_distances(placed.as_ref(), par)
    };
    let coords: Vec<f64> = images
        .iter()
        .flat_map(|p| embedding.point(p, &surface.triangles))
        .collect();
    let fit = measure(&target, &coords, embedding.dimension(), par);
    let samples = Refined {
        images,
        stress_before: fit.stress,
        stress_after: fit.stress,
        max_before: fit.max,
        max_after: fit.max,
        iterations: 0,
        seconds: clock.elapsed().as_secs_f64(),
    };
    let involution = involution_fraction(surface, &image_vertex);
    Ok(Some(DenseMap {
        samples,
        vertices,
        image_vertex,
        involution,
        extension_seconds: 0.0,
        polish_seconds: 0.0,
        snapped: found.fraction(),
        snap_seconds,
        functional_residual,
    }))
}

/// A candidate symmetry after the cheap first half of [`refine`], for choosing which
/// candidates to refine in full.
#[derive(Debug, Clone)]
pub struct Screened {
    /// The images of the samples: the coarse level settled by GMDS, the other samples placed
    /// against it (no sweep over all of them).
    pub images: Vec<SurfacePoint>,
    /// [`diffsym_search::spectral::functional_residual`] of those images on
    /// [`diffsym_search::spectral::RESIDUAL_EIGENFUNCTIONS`] eigenfunctions,
    /// weighted by the samples' cell areas: lower is nearer an isometry.
    pub functional_residual: f64,
    /// Seconds spent.
    pub seconds: f64,
}

/// Screens a candidate: runs the coarse level of [`refine`] from `initial` (the fine sweeps
/// left out, a quarter of the cost at N = 1,000) and scores the result by its
/// [`diffsym_search::spectral::functional_residual`]. Why: the search ranks candidates by distortions of its own coarse
/// dense maps, which on posed and glued meshes put a wrong candidate first (centaur2, kid05);
/// after GMDS the true symmetry stands out as the one nearest a functional isometry (measured:
/// ranking the best 4 candidates this way took the kids' median d_C from 0.090 to 0.059).
/// `cell_area` weighs each sample by its Voronoi cell.
// Every argument is a different piece of one mesh's data; a struct around them would only
// move the list.
#[allow(clippy::too_many_arguments)]
pub fn screen(
    embedding: &DiffusionEmbedding,
    eigenvectors: MatRef<'_, f64>,
    surface: &Surface,
    sources: &[u32],
    cell_area: &[f64],
    initial: &[SurfacePoint],
    params: &GmdsParams,
    par: Par,
) -> Result<Screened, GmdsError> {
    let clock = Instant::now();
    let coarse = GmdsParams {
        fine_iterations: 0,
        ..params.clone()
    };
    let refined = refine(embedding, surface, sources, initial, &coarse, par)?;
    let images: Vec<u32> = refined
        .images
        .iter()
        .map(|p| nearest_vertex(p, &surface.triangles))
        .collect();
    let functional_residual = diffsym_search::spectral::functional_residual(
        eigenvectors,
        sources,
        &images,
        cell_area,
        diffsym_search::spectral::RESIDUAL_EIGENFUNCTIONS,
    )
    .map_err(|e| GmdsError::BadInput(e.to_string()))?;
    Ok(Screened {
        images: refined.images,
        functional_residual,
        seconds: clock.elapsed().as_secs_f64(),
    })
}

/// The corner of a surface point with the largest weight: the image as a vertex.
pub fn nearest_vertex(point: &SurfacePoint, triangles: &[[u32; 3]]) -> u32 {
    let t = triangles[point.face as usize];
    let corner = (0..3)
        .max_by(|&a, &b| point.barycentric[a].total_cmp(&point.barycentric[b]))
        .unwrap_or(0);
    t[corner]
}

/// How close a vertex map is to an involution, as a reflection's map should be: the fraction
/// of vertices v with f(f(v)) equal to v or one of its neighbours.
pub fn involution_fraction(surface: &Surface, image_vertex: &[u32]) -> f64 {
    let back = image_vertex
        .iter()
        .enumerate()
        .filter(|&(v, &w)| {
            let Some(&u) = image_vertex.get(w as usize) else {
                return false;
            };
            u as usize == v || surface.neighbours(v as u32).any(|n| n == u)
        })
        .count();
    back as f64 / image_vertex.len().max(1) as f64
}

/// A point sitting on a vertex, re-expressed in the triangle of the vertex's fan into which
/// `descent` (a direction in the embedding) points most: its Gauss-Newton step can then leave
/// the vertex in that direction instead of being stuck between two triangles. Points not on a
/// vertex come back unchanged.
fn turn_towards<C: Coordinates>(
    embedding: &C,
    surface: &Surface,
    point: SurfacePoint,
    descent: &[f64],
) -> SurfacePoint {
    let Some(corner) = (0..3).find(|&c| point.barycentric[c] >= 1.0 - 1e-12) else {
        return point;
    };
    let vertex = surface.triangles[point.face as usize][corner];
    let Some(fan) = surface.fans.get(vertex as usize) else {
        return point;
    };
    let origin = embedding.vertex(vertex);
    let mut best: Option<((bool, f64), u32, u8)> = None;
    for &(face, c) in fan {
        let t = surface.triangles[face as usize];
        let (a, b) = (t[(c as usize + 1) % 3], t[(c as usize + 2) % 3]);
        let (pa, pb) = (embedding.vertex(a), embedding.vertex(b));
        let (mut aa, mut ab, mut bb, mut da, mut db) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for k in 0..descent.len() {
            let (ea, eb) = (pa[k] - origin[k], pb[k] - origin[k]);
            aa += ea * ea;
            ab += ea * eb;
            bb += eb * eb;
            da += ea * descent[k];
            db += eb * descent[k];
        }
        let det = aa * bb - ab * ab;
        if !det.is_finite() || det <= 0.0 {
            continue;
        }
        // The descent's projection on the triangle's plane in its two edges: the triangle
        // that contains it (both coefficients non-negative) wins; failing that (a boundary
        // vertex pushed outwards), the one that keeps the most of it once clamped.
        let alpha = (bb * da - ab * db) / det;
        let beta = (aa * db - ab * da) / det;
        let inside = alpha >= 0.0 && beta >= 0.0;
        let gain = alpha.max(0.0) * da + beta.max(0.0) * db;
        let rank = (inside, gain);
        if gain > 0.0 && best.is_none_or(|(r, _, _)| rank > r) {
            best = Some((rank, face, c));
        }
    }
    match best {
        Some((_, face, c)) => {
            let mut barycentric = [0.0; 3];
            barycentric[c as usize] = 1.0;
            SurfacePoint { face, barycentric }
        }
        None => point,
    }
}

/// Clamps tiny negative weights and renormalises, so a point is exactly on its face.
fn normalised(mut p: SurfacePoint) -> SurfacePoint {
    for b in &mut p.barycentric {
        if b.is_nan() || *b < 0.0 {
            *b = 0.0;
        }
    }
    let sum: f64 = p.barycentric.iter().sum();
    if sum > 0.0 {
        p.barycentric.iter_mut().for_each(|b| *b /= sum);
    } else {
        p.barycentric = [1.0 / 3.0; 3];
    }
    p
}

/// One step of a surface point, `step` in its triangle's barycentric coordinates (summing to
/// zero) and the same displacement `direction` in the embedding, kept inside one triangle: a
/// linearised step is not trusted beyond it.
///
/// - Inside the triangle the point moves by `step`, stopping where it meets an edge; a point
///   stopped on an interior edge is handed to the triangle beyond.
/// - A point on an edge whose step leaves through that edge is handed, unmoved, to the
///   triangle beyond if `direction` points into that triangle (its next step is linearised
///   there); otherwise (a boundary, or a fold where the best place is on the edge itself) it
///   slides along the edge.
/// - A point on a vertex whose step leaves its triangle turns, unmoved, into the triangle of
///   the vertex's fan that `direction` points into, or slides along an edge of its own if
///   that is the one.
fn step_on_surface<C: Coordinates>(
    embedding: &C,
    surface: &Surface,
    point: SurfacePoint,
    step: [f64; 3],
    direction: &[f64],
) -> SurfacePoint {
    let b = point.barycentric;
    let blocked: Vec<usize> = (0..3).filter(|&c| b[c] == 0.0 && step[c] < 0.0).collect();
    if blocked.is_empty() {
        let (moved, _, exit) = walk_within(point, step);
        return match exit.and_then(|c| surface.across[point.face as usize][c]) {
            Some(next) => transfer(surface, moved, next),
            None => moved,
        };
    }
    let zeros = b.iter().filter(|&&w| w == 0.0).count();
    if zeros == 2 {
        let turned = turn_towards(embedding, surface, point, direction);
        if turned.face != point.face {
            return turned;
        }
    } else if let [c] = blocked[..]
        && let Some(next) = surface.across[point.face as usize][c]
        && points_into(embedding, surface, next, point, direction)
    {
        return transfer(surface, point, next);
    }
    slide(embedding, surface, point, direction)
}

/// A point on an edge moved along it by `direction`'s projection on the edge; a point on a
/// vertex moved along whichever of its triangle's two edges there `direction` follows more.
fn slide<C: Coordinates>(
    embedding: &C,
    surface: &Surface,
    point: SurfacePoint,
    direction: &[f64],
) -> SurfacePoint {
    let corners = surface.triangles[point.face as usize];
    let along = |from: usize, to: usize| -> (f64, f64) {
        let (p, q) = (
            embedding.vertex(corners[from]),
            embedding.vertex(corners[to]),
        );
        let (mut ee, mut de) = (0.0, 0.0);
        for (k, &d) in direction.iter().enumerate() {
            let e = q[k] - p[k];
            ee += e * e;
            de += d * e;
        }
        if ee > 0.0 { (de / ee, de) } else { (0.0, 0.0) }
    };
    let free: Vec<usize> = (0..3).filter(|&c| point.barycentric[c] > 0.0).collect();
    let mut step = [0.0; 3];
    match free[..] {
        [a, b] => {
            let (t, _) = along(a, b);
            step[b] = t;
            step[a] = -t;
        }
        [v] => {
            let best = (0..3)
                .filter(|&o| o != v)
                .map(|o| (o, along(v, o)))
                .filter(|&(_, (t, _))| t > 0.0)
                .max_by(|x, y| (x.1.0 * x.1.1).total_cmp(&(y.1.0 * y.1.1)));
            let Some((o, (t, _))) = best else {
                return point;
            };
            step[o] = t;
            step[v] = -t;
        }
        _ => return point,
    }
    walk_within(point, step).0
}

/// Whether `direction` (a displacement in the embedding) from `point`, which lies on the
/// edge `face` shares with its triangle, points into `face`: its least-squares expression in
/// `face`'s edge vectors raises the weight of the corner off that edge.
fn points_into<C: Coordinates>(
    embedding: &C,
    surface: &Surface,
    face: u32,
    point: SurfacePoint,
    direction: &[f64],
) -> bool {
    let from = surface.triangles[point.face as usize];
    let corners = surface.triangles[face as usize];
    let Some(off) = (0..3).find(|&k| !from.contains(&corners[k])) else {
        return false;
    };
    // Edge vectors from one shared corner to the other and to the corner off the edge.
    let (a, b) = ((off + 1) % 3, (off + 2) % 3);
    let (pa, pb, po) = (
        embedding.vertex(corners[a]),
        embedding.vertex(corners[b]),
        embedding.vertex(corners[off]),
    );
    let (mut ee, mut eo, mut oo, mut de, mut d_o) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (k, &d) in direction.iter().enumerate() {
        let e = pb[k] - pa[k];
        let o = po[k] - pa[k];
        ee += e * e;
        eo += e * o;
        oo += o * o;
        de += d * e;
        d_o += d * o;
    }
    let det = ee * oo - eo * eo;
    det.is_finite() && det > 0.0 && (ee * d_o - eo * de) / det > 0.0
}

/// Moves a surface point by `direction`, a displacement in the embedding, over the surface:
/// in each triangle the displacement is taken in the triangle's plane (least squares in its
/// two edge vectors); a move that leaves through an edge continues, with what is left of it,
/// in the triangle beyond; one that would leave through a boundary, or back into the triangle
/// just left, slides along the edge instead. A point on a vertex first turns into the
/// triangle of its fan that the displacement points into. The move ends after `hops` edge
/// crossings, a trust region: a linearised step is not trusted far beyond its triangle.
fn advance<C: Coordinates>(
    embedding: &C,
    surface: &Surface,
    start: SurfacePoint,
    direction: &[f64],
    hops: usize,
) -> SurfacePoint {
    let mut point = normalised(start);
    let mut remaining = 1.0;
    let mut came_from = None;
    let mut crossed = 0;
    while crossed <= hops {
        point = turn_towards(embedding, surface, point, direction);
        let corners = surface.triangles[point.face as usize];
        let psi = corners.map(|v| embedding.vertex(v));
        let (mut a11, mut a12, mut a22, mut r1, mut r2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (c, &d) in direction.iter().enumerate() {
            let e1 = psi[1][c] - psi[0][c];
            let e2 = psi[2][c] - psi[0][c];
            a11 += e1 * e1;
            a12 += e1 * e2;
            a22 += e2 * e2;
            r1 += e1 * d;
            r2 += e2 * d;
        }
        let det = a11 * a22 - a12 * a12;
        if !det.is_finite() || det <= 0.0 {
            return point;
        }
        let b1 = remaining * (a22 * r1 - a12 * r2) / det;
        let b2 = remaining * (a11 * r2 - a12 * r1) / det;
        let mut step = [-(b1 + b2), b1, b2];
        let b = point.barycentric;
        let blocked: Vec<usize> = (0..3).filter(|&c| b[c] == 0.0 && step[c] < 0.0).collect();
        if let [c] = blocked[..]
            && b.iter().filter(|&&w| w == 0.0).count() == 1
            && let Some(next) = surface.across[point.face as usize][c]
            && came_from != Some(next)
        {
            came_from = Some(point.face);
            point = transfer(surface, point, next);
            crossed += 1;
            continue;
        }
        if !blocked.is_empty() {
            // Slide: drop the blocked components and take their sum back from the corners
            // that carry weight, so the weights still sum to one.
            let free: Vec<usize> = (0..3).filter(|&c| b[c] > 0.0).collect();
            let dropped: f64 = blocked.iter().map(|&c| step[c]).sum();
            for &c in &blocked {
                step[c] = 0.0;
            }
            for &c in &free {
                step[c] += dropped / free.len() as f64;
            }
            return walk_within(point, step).0;
        }
        let (moved, used, exit) = walk_within(point, step);
        let Some(c) = exit else {
            return moved;
        };
        let Some(next) = surface.across[point.face as usize][c] else {
            return moved;
        };
        remaining *= 1.0 - used;
        came_from = Some(point.face);
        point = transfer(surface, moved, next);
        crossed += 1;
    }
    point
}

/// Moves a point by a barycentric displacement (summing to zero) as far as its triangle
/// allows: the point, the fraction of the displacement used, and the corner whose weight
/// reached zero if the move was cut there.
fn walk_within(point: SurfacePoint, delta: [f64; 3]) -> (SurfacePoint, f64, Option<usize>) {
    let b = point.barycentric;
    let mut s = 1.0f64;
    let mut exit = None;
    for c in 0..3 {
        if delta[c] < 0.0 {
            let limit = b[c] / -delta[c];
            if limit < s {
                s = limit;
                exit = Some(c);
            }
        }
    }
    let mut moved = [0.0; 3];
    for c in 0..3 {
        moved[c] = b[c] + s * delta[c];
    }
    if let Some(c) = exit {
        moved[c] = 0.0;
    }
    let moved = normalised(SurfacePoint {
        face: point.face,
        barycentric: moved,
    });
    (moved, s, exit)
}

/// The same point (on an edge of its triangle) expressed in the triangle `next` across that
/// edge: the shared corners keep their weights.
fn transfer(surface: &Surface, point: SurfacePoint, next: u32) -> SurfacePoint {
    let from = surface.triangles[point.face as usize];
    let to = surface.triangles[next as usize];
    let mut barycentric = [0.0; 3];
    for (k, v) in to.iter().enumerate() {
        if let Some(m) = from.iter().position(|w| w == v) {
            barycentric[k] = point.barycentric[m];
        }
    }
    normalised(SurfacePoint {
        face: next,
        barycentric,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn residuals_within_the_tie_are_decided_by_the_involution() {
        assert_eq!(nearest_isometry(std::iter::empty()), None);
        // The lowest residual wins against a higher involution outside the margin ...
        let apart = 0.10 * (1.0 + RESIDUAL_TIE) + 1e-9;
        assert_eq!(nearest_isometry([(apart, 0.9), (0.10, 0.5)]), Some(1));
        // ... and loses to it inside (david2's glued copy: 0.0848 / 0.78 against 0.0845 / 0.54).
        assert_eq!(nearest_isometry([(0.0848, 0.78), (0.0845, 0.54)]), Some(0));
        // kid12's placements: own 0.2790 / 0.8065, second 0.6541 / 0.7498, functional 0.2710 / 0.7833.
        assert_eq!(
            nearest_isometry([(0.2790, 0.8065), (0.6541, 0.7498), (0.2710, 0.7833)]),
            Some(0)
        );
        // A tie in both keeps the lower residual, then the earlier map.
        assert_eq!(nearest_isometry([(0.101, 0.8), (0.100, 0.8)]), Some(1));
        assert_eq!(nearest_isometry([(0.1, 0.8), (0.1, 0.8)]), Some(0));
        // A map outside the margin never wins, however near an involution it is.
        assert_eq!(nearest_isometry([(0.0, 0.1), (1e-12, 1.0)]), Some(0));
    }

    #[test]
    fn every_neighbour_comes_once_in_the_order_its_fan_meets_it() {
        // A fan of four triangles around vertex 0 (interior: each rim vertex is in two of
        // them) and the rim vertices' own fans.
        let triangles = [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]];
        let surface = Surface::new(6, &triangles);
        let expected: [&[u32]; 5] = [
            &[1, 2, 3, 4],
            &[2, 0, 4],
            &[0, 1, 3],
            &[0, 2, 4],
            &[0, 3, 1],
        ];
        for (v, list) in expected.iter().enumerate() {
            assert_eq!(
                surface.neighbours(v as u32).collect::<Vec<_>>(),
                *list,
                "vertex {v}"
            );
        }
        // An isolated vertex and one outside the mesh have none.
        assert_eq!(surface.neighbours(5).count(), 0);
        assert_eq!(surface.neighbours(6).count(), 0);
    }

    /// The unit square split along 1-2, with an embedding that is a scaled copy of the
    /// plane (two eigenvectors x and y with equal eigenvalues), and a point's position in it.
    fn square() -> (Surface, DiffusionEmbedding) {
        let surface = Surface::new(4, &[[0, 1, 2], [2, 1, 3]]);
        let plane = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]];
        let vectors = Mat::from_fn(4, 3, |v, c| if c == 0 { 1.0 } else { plane[v][c - 1] });
        let embedding = DiffusionEmbedding::from_parts(
            &[0.0, 1.0, 1.0],
            vectors.as_ref(),
            &diffsym_distance::DiffusionParams { times: vec![0.1] },
        )
        .unwrap();
        (surface, embedding)
    }

    fn position(surface: &Surface, embedding: &DiffusionEmbedding, p: &SurfacePoint) -> Vec<f64> {
        embedding.point(p, surface.triangles())
    }

    /// The displacement in the embedding of a move (dx, dy) in the square's plane.
    fn displacement(embedding: &DiffusionEmbedding, dx: f64, dy: f64) -> Vec<f64> {
        (0..embedding.dimension())
            .map(|c| {
                let unit = embedding.vertex(1)[c] - embedding.vertex(0)[c];
                let up = embedding.vertex(2)[c] - embedding.vertex(0)[c];
                dx * unit + dy * up
            })
            .collect()
    }

    fn assert_at(
        surface: &Surface,
        embedding: &DiffusionEmbedding,
        p: &SurfacePoint,
        xy: [f64; 2],
    ) {
        let here = position(surface, embedding, p);
        let origin = embedding.vertex(0);
        let expected = displacement(embedding, xy[0], xy[1]);
        let error: f64 = (0..here.len())
            .map(|c| (here[c] - origin[c] - expected[c]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(error < 1e-12, "{p:?} is {error} from {xy:?}");
        assert!(p.barycentric.iter().all(|&b| b >= 0.0));
        assert!((p.barycentric.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_step_stops_on_the_edge_it_crosses_and_goes_on_from_the_triangle_beyond() {
        let (surface, embedding) = square();
        let start = SurfacePoint {
            face: 0,
            barycentric: [0.6, 0.2, 0.2],
        };
        // From (0.2, 0.2) towards (0.8, 0.8): stops on the diagonal at (0.5, 0.5), handed to
        // triangle 1; the next step, linearised there, reaches (0.8, 0.8).
        let towards = displacement(&embedding, 0.6, 0.6);
        let first = step_on_surface(&embedding, &surface, start, [-1.2, 0.6, 0.6], &towards);
        assert_eq!(first.face, 1);
        assert_at(&surface, &embedding, &first, [0.5, 0.5]);
        let towards = displacement(&embedding, 0.3, 0.3);
        let second = step_on_surface(&embedding, &surface, first, [-0.3, -0.3, 0.6], &towards);
        assert_eq!(second.face, 1);
        assert_at(&surface, &embedding, &second, [0.8, 0.8]);
    }

    #[test]
    fn a_boundary_stops_a_step_and_the_next_slides_along_it() {
        let (surface, embedding) = square();
        let start = SurfacePoint {
            face: 0,
            barycentric: [0.6, 0.2, 0.2],
        };
        // Towards −x by 0.5, +y by 0.1: the boundary x = 0 stops it at (0, 0.24); pushed the
        // same way again it slides up the boundary by the move's y part.
        let towards = displacement(&embedding, -0.5, 0.1);
        let stopped = step_on_surface(&embedding, &surface, start, [0.4, -0.5, 0.1], &towards);
        assert_eq!(stopped.face, 0);
        assert_at(&surface, &embedding, &stopped, [0.0, 0.24]);
        let slid = step_on_surface(&embedding, &surface, stopped, [0.4, -0.5, 0.1], &towards);
        assert_eq!(slid.face, 0);
        assert_at(&surface, &embedding, &slid, [0.0, 0.34]);
    }

    #[test]
    fn a_point_on_a_vertex_turns_into_the_triangle_it_is_pushed_into() {
        let (surface, embedding) = square();
        // Vertex 1 = (1, 0), seen from triangle 0, pushed towards (0.9, 0.5) in triangle 1.
        let start = surface.vertex_point(1).unwrap();
        assert_eq!(start.face, 0);
        let towards = displacement(&embedding, -0.1, 0.5);
        let turned = step_on_surface(&embedding, &surface, start, [-0.4, -0.1, 0.5], &towards);
        assert_eq!(turned.face, 1, "{turned:?}");
        assert_at(&surface, &embedding, &turned, [1.0, 0.0]);
        let moved = step_on_surface(&embedding, &surface, turned, [0.1, -0.5, 0.4], &towards);
        assert_eq!(moved.face, 1);
        assert_at(&surface, &embedding, &moved, [0.9, 0.5]);
    }

    #[test]
    fn norms_parse() {
        assert_eq!("l2".parse::<StressNorm>().unwrap(), StressNorm::L2);
        assert_eq!("linf".parse::<StressNorm>().unwrap(), StressNorm::Linf);
        assert!("l1".parse::<StressNorm>().is_err());
    }
}
