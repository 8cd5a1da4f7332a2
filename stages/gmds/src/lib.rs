//! GMDS stage of diffsym (paper sec. 5.3, eq. 22): a coarse symmetry refined into a dense
//! self-map whose images are surface points, not vertices.
//!
//! Unknowns: for each of the N dense samples x_i, its image y_i as a surface point (face and
//! barycentric coordinates). The stress Σ_{i<j} w_ij (d(x_i,x_j) − d(y_i,y_j))² (eq. 22 in
//! its L2 form, as the paper's experiments used) is minimised one point at a time: the
//! diffusion embedding Ψ_t is linear inside a triangle (DESIGN.md §3), so d(y_i, y_j) is
//! exact for any surface point and each point takes a damped Gauss-Newton step in its
//! face's two barycentric coordinates, kept only when its own stress falls. A step that
//! leaves the face stops on the edge it crosses and continues from the neighbouring face in
//! the next sweep; at a boundary edge it stops. Points never leave the surface.
//!
//! The L∞ form of eq. 22 is reached by iterative reweighting: after each sweep the weights
//! become (|r_ij| / r_max)^(p−2) with p doubling from 2 up to 32, so the largest residuals
//! dominate as they do in a max.

#![warn(missing_docs)]

use std::time::Instant;

use diffsym_distance::{DiffusionEmbedding, SurfacePoint};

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
    /// Most sweeps over the points.
    pub max_iterations: usize,
    /// Stop when a sweep lowers the stress by less than this fraction.
    pub tolerance: f64,
    /// Pairs each point's step sums over, when the samples are more: its nearest samples
    /// and the first samples (spread over the shape: farthest-point order), half each. The
    /// first sweeps use at most 64 until they stall, then this many.
    pub partners: usize,
}

impl Default for GmdsParams {
    fn default() -> Self {
        Self {
            norm: StressNorm::L2,
            max_iterations: 30,
            tolerance: 1e-3,
            partners: 512,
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
    /// One triangle per vertex that has it as a corner.
    incident: Vec<Option<(u32, u8)>>,
}

impl Surface {
    /// Builds the adjacency of consistently oriented `triangles` over `vertices` vertices.
    pub fn new(vertices: usize, triangles: &[[u32; 3]]) -> Self {
        let mut edges: std::collections::HashMap<(u32, u32), Vec<(u32, u8)>> =
            std::collections::HashMap::with_capacity(triangles.len() * 3 / 2);
        let mut incident = vec![None; vertices];
        for (f, t) in triangles.iter().enumerate() {
            for c in 0..3 {
                let (a, b) = (t[(c + 1) % 3], t[(c + 2) % 3]);
                edges
                    .entry((a.min(b), a.max(b)))
                    .or_default()
                    .push((f as u32, c as u8));
                incident[t[c] as usize].get_or_insert((f as u32, c as u8));
            }
        }
        let mut across = vec![[None; 3]; triangles.len()];
        for sides in edges.values() {
            if let [(f, c), (g, d)] = sides[..] {
                across[f as usize][c as usize] = Some(g);
                across[g as usize][d as usize] = Some(f);
            }
        }
        Self {
            triangles: triangles.to_vec(),
            across,
            incident,
        }
    }

    /// The triangles.
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// A vertex as a surface point (weight 1 at its corner of some triangle).
    pub fn vertex_point(&self, v: u32) -> Option<SurfacePoint> {
        self.incident
            .get(v as usize)
            .copied()
            .flatten()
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
    /// Sweeps run.
    pub iterations: usize,
    /// Seconds spent.
    pub seconds: f64,
}

/// Refines the images `initial` of the samples `sources` (vertices) under the diffusion
/// metric of `embedding` (eq. 22).
pub fn refine(
    embedding: &DiffusionEmbedding,
    surface: &Surface,
    sources: &[u32],
    initial: &[SurfacePoint],
    params: &GmdsParams,
) -> Result<Refined, GmdsError> {
    let clock = Instant::now();
    let n = sources.len();
    if initial.len() != n {
        return Err(GmdsError::BadInput(format!(
            "{} samples but {} initial images",
            n,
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
    let dim = embedding.dimension();
    let target: Vec<f64> = {
        let mut t = vec![0.0; n * n];
        for i in 0..n {
            for j in i + 1..n {
                let d = embedding.distance(sources[i], sources[j]);
                t[i * n + j] = d;
                t[j * n + i] = d;
            }
        }
        t
    };
    // Coarse to fine in the pairs: the first sweeps, which move points far, sum over few
    // partners; the last over all of `params.partners`.
    let few = partner_lists(&target, n, params.partners.min(FEW_PARTNERS));
    let partners = partner_lists(&target, n, params.partners);
    let mut images: Vec<SurfacePoint> = initial.iter().map(|p| normalised(*p)).collect();
    let mut coords: Vec<f64> = images
        .iter()
        .flat_map(|p| embedding.point(p, &surface.triangles))
        .collect();
    let (stress_before, max_before) = measure(&target, &coords, n, dim);
    let mut previous = stress_before;
    let mut iterations = 0;
    let problem = Problem {
        embedding,
        surface,
        target: &target,
        dim,
    };
    let sweep = |lists: &[Vec<u32>],
                 weights: Option<&[f64]>,
                 images: &mut [SurfacePoint],
                 coords: &mut [f64]| {
        for (i, partners) in lists.iter().enumerate() {
            step(&problem, i, partners, weights, images, coords);
        }
    };
    for lists in [&few, &partners] {
        while iterations < params.max_iterations {
            iterations += 1;
            sweep(lists, None, &mut images, &mut coords);
            let (stress, _) = measure(&target, &coords, n, dim);
            let converged = previous - stress <= params.tolerance * previous.max(f64::MIN_POSITIVE);
            previous = stress;
            if converged {
                break;
            }
        }
    }
    if params.norm == StressNorm::Linf {
        // From the L2 solution, reweight towards the largest residuals; keep the map with
        // the smallest one seen.
        let mut best = (
            measure(&target, &coords, n, dim).1,
            images.clone(),
            coords.clone(),
        );
        for exponent in [4.0, 8.0, 16.0, 32.0] {
            let weights = reweight(&target, &coords, n, dim, exponent);
            for _ in 0..3 {
                iterations += 1;
                sweep(&partners, Some(&weights), &mut images, &mut coords);
                let max = measure(&target, &coords, n, dim).1;
                if max < best.0 {
                    best = (max, images.clone(), coords.clone());
                }
            }
        }
        (_, images, coords) = best;
    }
    let (stress_after, max_after) = measure(&target, &coords, n, dim);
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

/// Partners per point in the first, coarse, sweeps.
const FEW_PARTNERS: usize = 64;

/// Per point, the partners its step sums over: every other point when there are at most
/// `most`, otherwise its `most / 2` nearest and the first `most / 2` points.
fn partner_lists(target: &[f64], n: usize, most: usize) -> Vec<Vec<u32>> {
    (0..n)
        .map(|i| {
            if n <= most + 1 {
                return (0..n as u32).filter(|&j| j as usize != i).collect();
            }
            let row = &target[i * n..(i + 1) * n];
            let mut near: Vec<u32> = (0..n as u32).filter(|&j| j as usize != i).collect();
            near.select_nth_unstable_by(most / 2, |&a, &b| {
                row[a as usize].total_cmp(&row[b as usize])
            });
            near.truncate(most / 2);
            let mut list: Vec<u32> = (0..(most - most / 2) as u32)
                .filter(|&j| j as usize != i)
                .collect();
            list.extend(near.into_iter().filter(|&j| j as usize >= most - most / 2));
            list
        })
        .collect()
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

/// Mean squared residual over pairs relative to the mean squared target distance, and the
/// largest residual relative to the largest target distance.
fn measure(target: &[f64], coords: &[f64], n: usize, dim: usize) -> (f64, f64) {
    let (mut squares, mut reference, mut max, mut largest) = (0.0, 0.0, 0.0f64, 0.0f64);
    for i in 0..n {
        let yi = &coords[i * dim..(i + 1) * dim];
        for j in i + 1..n {
            let d = distance(yi, &coords[j * dim..(j + 1) * dim]);
            let t = target[i * n + j];
            let r = t - d;
            squares += r * r;
            reference += t * t;
            max = max.max(r.abs());
            largest = largest.max(t);
        }
    }
    (
        squares / reference.max(f64::MIN_POSITIVE),
        max / largest.max(f64::MIN_POSITIVE),
    )
}

/// IRLS weights for an L^p stress: (|r| / r_max)^(p − 2), floored so no pair drops out.
fn reweight(target: &[f64], coords: &[f64], n: usize, dim: usize, p: f64) -> Vec<f64> {
    let mut residual = vec![0.0; n * n];
    let mut max = 0.0f64;
    for i in 0..n {
        for j in i + 1..n {
            let r = (target[i * n + j]
                - distance(
                    &coords[i * dim..(i + 1) * dim],
                    &coords[j * dim..(j + 1) * dim],
                ))
            .abs();
            residual[i * n + j] = r;
            residual[j * n + i] = r;
            max = max.max(r);
        }
    }
    let max = max.max(f64::MIN_POSITIVE);
    residual
        .into_iter()
        .map(|r| (r / max).powf(p - 2.0).max(1e-6))
        .collect()
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// The fixed parts of one refinement: the metric, the surface and the target distances
/// (n × n, row-major) with the embedding's dimension.
#[derive(Clone, Copy)]
struct Problem<'a> {
    embedding: &'a DiffusionEmbedding,
    surface: &'a Surface,
    target: &'a [f64],
    dim: usize,
}

/// Moves point i by damped Gauss-Newton steps: one in its face's barycentric coordinates,
/// and, while a step stops on an edge it crossed and the stress keeps falling, more from the
/// triangle beyond (at most `MAX_HOPS` triangles per sweep).
fn step(
    problem: &Problem<'_>,
    i: usize,
    partners: &[u32],
    weights: Option<&[f64]>,
    images: &mut [SurfacePoint],
    coords: &mut [f64],
) {
    const MAX_HOPS: usize = 16;
    for _ in 0..MAX_HOPS {
        if !step_in_face(problem, i, partners, weights, images, coords) {
            return;
        }
    }
}

/// One damped Gauss-Newton step of point i in its face's barycentric coordinates, kept only
/// if point i's stress falls (halving the step up to four times). True when the kept step
/// crossed into another triangle.
fn step_in_face(
    problem: &Problem<'_>,
    i: usize,
    partners: &[u32],
    weights: Option<&[f64]>,
    images: &mut [SurfacePoint],
    coords: &mut [f64],
) -> bool {
    let Problem {
        embedding,
        surface,
        target,
        dim,
    } = *problem;
    let n = images.len();
    let point = images[i];
    let corners = surface.triangles[point.face as usize];
    let psi = corners.map(|v| embedding.vertex(v));
    // Ψ(y) = Ψ0 + β1 e1 + β2 e2 with β = (b1, b2).
    let e1: Vec<f64> = (0..dim).map(|c| psi[1][c] - psi[0][c]).collect();
    let e2: Vec<f64> = (0..dim).map(|c| psi[2][c] - psi[0][c]).collect();
    let yi: Vec<f64> = coords[i * dim..(i + 1) * dim].to_vec();
    let weight = |j: usize| weights.map_or(1.0, |w| w[i * n + j]);
    let own_stress = |y: &[f64]| -> f64 {
        partners
            .iter()
            .map(|&j| {
                let j = j as usize;
                let r = target[i * n + j] - distance(y, &coords[j * dim..(j + 1) * dim]);
                weight(j) * r * r
            })
            .sum()
    };
    // Normal equations of the linearised residuals δ_j(β) − d_ij.
    let (mut a11, mut a12, mut a22, mut g1, mut g2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &j in partners {
        let j = j as usize;
        let yj = &coords[j * dim..(j + 1) * dim];
        let delta = distance(&yi, yj);
        if delta <= 1e-300 {
            continue;
        }
        let (mut p1, mut p2) = (0.0, 0.0);
        for c in 0..dim {
            let u = yi[c] - yj[c];
            p1 += u * e1[c];
            p2 += u * e2[c];
        }
        let (p1, p2) = (p1 / delta, p2 / delta);
        let w = weight(j);
        let r = delta - target[i * n + j];
        a11 += w * p1 * p1;
        a12 += w * p1 * p2;
        a22 += w * p2 * p2;
        g1 += w * r * p1;
        g2 += w * r * p2;
    }
    // Levenberg damping keeps the 2 × 2 system well posed on thin triangles.
    let damping = 1e-3 * (a11 + a22) + 1e-300;
    let (a11, a22) = (a11 + damping, a22 + damping);
    let det = a11 * a22 - a12 * a12;
    if det.is_nan() || det <= 0.0 || !det.is_finite() {
        return false;
    }
    let d1 = -(a22 * g1 - a12 * g2) / det;
    let d2 = -(a11 * g2 - a12 * g1) / det;
    let before = own_stress(&yi);
    let delta = [-(d1 + d2), d1, d2];
    // A point on an edge whose step leaves through that edge first passes to the triangle
    // beyond, unmoved, and steps from there.
    if let Some(c) = (0..3).find(|&c| point.barycentric[c] == 0.0 && delta[c] < 0.0)
        && let Some(next) = surface.across[point.face as usize][c]
    {
        images[i] = transfer(surface, point, next);
        return true;
    }
    let mut scale = 1.0;
    for _ in 0..5 {
        let delta = [-(d1 + d2) * scale, d1 * scale, d2 * scale];
        let moved = walk(surface, point, delta);
        let y = embedding.point(&moved, &surface.triangles);
        if own_stress(&y) < before {
            images[i] = moved;
            coords[i * dim..(i + 1) * dim].copy_from_slice(&y);
            return moved.face != point.face;
        }
        scale *= 0.5;
    }
    false
}

/// Moves a surface point by a barycentric displacement (summing to zero). If the move leaves
/// the face, the point stops where it crosses the edge and passes to the triangle across that
/// edge (or stays on the edge at a boundary).
fn walk(surface: &Surface, point: SurfacePoint, delta: [f64; 3]) -> SurfacePoint {
    let b = point.barycentric;
    // Largest fraction s of the move that keeps every weight non-negative.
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
    let Some(c) = exit else {
        return normalised(SurfacePoint {
            face: point.face,
            barycentric: moved,
        });
    };
    moved[c] = 0.0;
    let here = normalised(SurfacePoint {
        face: point.face,
        barycentric: moved,
    });
    let Some(next) = surface.across[point.face as usize][c] else {
        return here;
    };
    transfer(surface, here, next)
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
    fn a_walk_across_an_edge_lands_on_the_neighbour_at_the_same_place() {
        // Two triangles sharing the edge 1-2 of a unit square.
        let surface = Surface::new(4, &[[0, 1, 2], [2, 1, 3]]);
        let start = SurfacePoint {
            face: 0,
            barycentric: [0.6, 0.2, 0.2],
        };
        // Push towards vertex 3's side: weight of corner 0 goes to zero and below.
        let moved = walk(&surface, start, [-1.2, 0.6, 0.6]);
        assert_eq!(moved.face, 1);
        let b = moved.barycentric;
        // On the shared edge, half-way: corners 2 and 1 of face 1 at 0.5 each, vertex 3 at 0.
        assert!(
            (b[0] - 0.5).abs() < 1e-12 && (b[1] - 0.5).abs() < 1e-12 && b[2] == 0.0,
            "{b:?}"
        );
        // A boundary edge stops the point on it.
        let stopped = walk(&surface, start, [0.4, -0.8, 0.4]);
        assert_eq!(stopped.face, 0);
        assert!(stopped.barycentric[1] == 0.0, "{:?}", stopped.barycentric);
        assert!((stopped.barycentric.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn norms_parse() {
        assert_eq!("l2".parse::<StressNorm>().unwrap(), StressNorm::L2);
        assert_eq!("linf".parse::<StressNorm>().unwrap(), StressNorm::Linf);
        assert!("l1".parse::<StressNorm>().is_err());
    }
}
