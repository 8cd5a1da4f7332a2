//! GMDS in the geodesic metric (`--metric geodesic`, sec. 5.3), as the original GMDS does
//! it: the distance between two surface points is interpolated from the geodesic distances
//! of their triangles' corners, `d(y_i, y_j) ≈ Σ_a Σ_b u_i[a] u_j[b] d(c_i[a], c_j[b])` (u the
//! barycentric weights, c the corners). With the other images fixed, the stress of eq. 22 is
//! then a convex quadratic in one image's weights, minimised exactly over its triangle and
//! the triangles beside it; one image after another (Gauss-Seidel), so the stress never
//! rises. Corner distances come from heat-method rows, one solve per corner vertex, kept
//! only among the vertices the images have touched.

use std::collections::HashMap;
use std::time::Instant;

use diffsym_distance::{DistanceMatrix, HeatGeodesic, SurfacePoint};

use crate::{GmdsError, GmdsParams, Refined, StressNorm, Surface, normalised};

/// Most vertices whose mutual distances one refinement keeps (single precision: 144 MB at
/// the cap), or four per sample if that is more (every image's corners, and room to move).
/// Images do not move onto triangles beyond it.
const MAX_ACTIVE: usize = 6000;

/// Most triangles one image crosses in one sweep.
const MAX_HOPS: usize = 8;

/// Geodesic distances among the vertices GMDS's images have touched, for one refinement:
/// rows are solved in batches as images reach new triangles.
struct CornerDistances<'a> {
    heat: &'a HeatGeodesic,
    slot: HashMap<u32, usize>,
    vertices: Vec<u32>,
    /// `rows[a][b]` = d(vertices[a], vertices[b]), symmetric (d(w, a) from the later one's row).
    rows: Vec<Vec<f32>>,
    solves: usize,
    cap: usize,
}

impl<'a> CornerDistances<'a> {
    /// An empty set over the heat-method geodesics `heat`, holding at most `cap` vertices.
    fn new(heat: &'a HeatGeodesic, cap: usize) -> Self {
        Self {
            heat,
            slot: HashMap::new(),
            vertices: Vec::new(),
            rows: Vec::new(),
            solves: 0,
            cap,
        }
    }

    /// Adds the vertices of `wanted` not yet held, up to the cap.
    fn add(&mut self, wanted: &[u32]) {
        let mut new: Vec<u32> = wanted
            .iter()
            .copied()
            .filter(|v| !self.slot.contains_key(v))
            .collect();
        new.sort_unstable();
        new.dedup();
        new.truncate(self.cap.saturating_sub(self.vertices.len()));
        if new.is_empty() {
            return;
        }
        let full = self.heat.distances(&new);
        self.solves += new.len();
        for (a, row) in self.rows.iter_mut().enumerate() {
            let va = self.vertices[a] as usize;
            row.extend(full.iter().map(|r| r[va] as f32));
        }
        for &v in &new {
            self.slot.insert(v, self.vertices.len());
            self.vertices.push(v);
        }
        let count = self.vertices.len();
        let first = count - new.len();
        for (k, r) in full.iter().enumerate() {
            let mut row: Vec<f32> = self
                .vertices
                .iter()
                .map(|&w| r[w as usize] as f32)
                .collect();
            // Among the new vertices, the mean of the two directions.
            for (l, &w) in new.iter().enumerate() {
                row[first + l] = (0.5 * (r[w as usize] + full[l][new[k] as usize])) as f32;
            }
            self.rows.push(row);
        }
    }

    /// The slots of a triangle's corners, if all are held.
    fn corners(&self, triangle: [u32; 3]) -> Option<[usize; 3]> {
        Some([
            *self.slot.get(&triangle[0])?,
            *self.slot.get(&triangle[1])?,
            *self.slot.get(&triangle[2])?,
        ])
    }

    fn get(&self, a: usize, b: usize) -> f64 {
        self.rows[a][b] as f64
    }
}

/// What GMDS in the geodesic metric needs beside the mesh: the heat method its corner
/// distances come from and the samples' geodesic distances, its targets.
#[derive(Clone, Copy)]
pub struct GeodesicSamples<'a> {
    /// The mesh's heat-method geodesics.
    pub heat: &'a HeatGeodesic,
    /// d(x_i, x_j) of the samples, in the samples' order.
    pub targets: &'a DistanceMatrix,
}

/// An image with its corners' slots.
#[derive(Clone, Copy)]
struct Placed {
    point: SurfacePoint,
    corners: [usize; 3],
}

/// Refines the images `initial` of the samples `sources` in the geodesic metric: the target
/// d(x_i, x_j) is `geodesic.targets` (in `sources` order), the images' distances are
/// interpolated from corner rows of `geodesic.heat`. Sweeps and tolerance as for
/// [`crate::refine`]; `--gmds-norm linf` reweights the same way afterwards.
pub fn refine_geodesic(
    geodesic: GeodesicSamples<'_>,
    surface: &Surface,
    sources: &[u32],
    initial: &[SurfacePoint],
    params: &GmdsParams,
) -> Result<Refined, GmdsError> {
    let clock = Instant::now();
    let target = geodesic.targets;
    let n = sources.len();
    if initial.len() != n || target.len() != n {
        return Err(GmdsError::BadInput(format!(
            "{n} samples, {} initial images and a {}-sample distance matrix",
            initial.len(),
            target.len()
        )));
    }
    if let Some(p) = initial
        .iter()
        .find(|p| p.face as usize >= surface.triangles.len())
    {
        return Err(GmdsError::BadInput(format!(
            "image on triangle {} of {}",
            p.face,
            surface.triangles.len()
        )));
    }
    let distances = &mut CornerDistances::new(geodesic.heat, MAX_ACTIVE.max(4 * n));
    let starts: Vec<SurfacePoint> = initial.iter().map(|p| normalised(*p)).collect();
    let wanted: Vec<u32> = starts
        .iter()
        .flat_map(|p| surface.triangles[p.face as usize])
        .collect();
    distances.add(&wanted);
    let mut images = Vec::with_capacity(n);
    for p in &starts {
        let corners = distances
            .corners(surface.triangles[p.face as usize])
            .ok_or_else(|| {
                GmdsError::BadInput(format!(
                    "more than {} corner vertices for {n} images",
                    distances.cap
                ))
            })?;
        images.push(Placed { point: *p, corners });
    }
    let (largest, reference) = {
        let (mut largest, mut reference) = (0.0f64, 0.0);
        for i in 0..n {
            for j in 0..i {
                let t = target.get(i, j);
                largest = largest.max(t);
                reference += t * t;
            }
        }
        (largest, reference)
    };
    let fit = |images: &[Placed], distances: &CornerDistances| {
        let (mut squares, mut max) = (0.0, 0.0f64);
        for i in 0..n {
            for j in 0..i {
                let r = target.get(i, j) - between(distances, &images[i], &images[j]);
                squares += r * r;
                max = max.max(r.abs());
            }
        }
        (
            squares / reference.max(f64::MIN_POSITIVE),
            max / largest.max(f64::MIN_POSITIVE),
        )
    };
    let (stress_before, max_before) = fit(&images, distances);
    let mut stress = stress_before;
    let mut iterations = 0;
    let sweep =
        |images: &mut Vec<Placed>, distances: &mut CornerDistances, weights: Option<&[f64]>| {
            let mut wanted = Vec::new();
            for i in 0..n {
                let row = target.row(i);
                let w = weights.map(|w| &w[i * n..(i + 1) * n]);
                // Downhill across triangles while the best place keeps moving to a new one.
                for _ in 0..MAX_HOPS {
                    let moved = best_place(distances, surface, images, i, row, w, &mut wanted);
                    let same = moved.point.face == images[i].point.face;
                    images[i] = moved;
                    if same {
                        break;
                    }
                }
            }
            distances.add(&wanted);
        };
    for _ in 0..params.max_iterations {
        sweep(&mut images, distances, None);
        iterations += 1;
        let (now, _) = fit(&images, distances);
        let decrease = (stress - now) / stress.max(f64::MIN_POSITIVE);
        stress = now;
        if decrease < params.tolerance {
            break;
        }
    }
    if params.norm == StressNorm::Linf {
        // From the L2 solution, reweight towards the largest residuals; keep the map with the
        // smallest one seen.
        let mut kept = (fit(&images, distances).1, images.clone());
        for exponent in [4.0, 8.0, 16.0, 32.0] {
            let residual: Vec<f64> = (0..n * n)
                .map(|k| {
                    let (i, j) = (k / n, k % n);
                    (target.get(i, j) - between(distances, &images[i], &images[j])).abs()
                })
                .collect();
            let max = residual.iter().copied().fold(f64::MIN_POSITIVE, f64::max);
            let weights: Vec<f64> = residual
                .iter()
                .map(|r| (r / max).powf(exponent - 2.0).max(1e-6))
                .collect();
            for _ in 0..3 {
                sweep(&mut images, distances, Some(&weights));
                iterations += 1;
                let (_, max_now) = fit(&images, distances);
                if max_now < kept.0 {
                    kept = (max_now, images.clone());
                }
            }
        }
        images = kept.1;
    }
    let (stress_after, max_after) = fit(&images, distances);
    let seconds = clock.elapsed().as_secs_f64();
    tracing::debug!(
        samples = n,
        iterations,
        stress_before,
        stress_after,
        max_before,
        max_after,
        vertices = distances.vertices.len(),
        solves = distances.solves,
        seconds,
        "gmds, geodesic"
    );
    Ok(Refined {
        images: images.iter().map(|p| p.point).collect(),
        stress_before,
        stress_after,
        max_before,
        max_after,
        iterations,
        seconds,
    })
}

/// d(p, q) interpolated from the corners' distances.
fn between(distances: &CornerDistances, p: &Placed, q: &Placed) -> f64 {
    let mut d = 0.0;
    for a in 0..3 {
        if p.point.barycentric[a] == 0.0 {
            continue;
        }
        let mut inner = 0.0;
        for b in 0..3 {
            inner += q.point.barycentric[b] * distances.get(p.corners[a], q.corners[b]);
        }
        d += p.point.barycentric[a] * inner;
    }
    d
}

/// Image `i`'s best place, the others fixed: the exact minimiser of its stress terms over
/// its triangle and, when that lies on the triangle's boundary, over the triangles across the
/// edges it lies on (at a corner, also that corner's fan), those whose corners are all held;
/// the missing corners of the triangles across go to `wanted`.
fn best_place(
    distances: &CornerDistances,
    surface: &Surface,
    images: &[Placed],
    i: usize,
    target: &[f64],
    weights: Option<&[f64]>,
    wanted: &mut Vec<u32>,
) -> Placed {
    let here = images[i];
    let face = here.point.face;
    let solve = |corners: [usize; 3]| {
        // f(u) = uᵀQu − 2 qᵀu + const over the simplex, a_j[a] = Σ_b u_j[b] d(c[a], c_j[b]).
        let (mut q2, mut q1) = ([[0.0; 3]; 3], [0.0; 3]);
        for (j, other) in images.iter().enumerate() {
            if j == i {
                continue;
            }
            let w = weights.map_or(1.0, |w| w[j]);
            let mut a = [0.0; 3];
            for (k, ak) in a.iter_mut().enumerate() {
                for b in 0..3 {
                    *ak += other.point.barycentric[b] * distances.get(corners[k], other.corners[b]);
                }
            }
            for r in 0..3 {
                q1[r] += w * target[j] * a[r];
                for c in 0..3 {
                    q2[r][c] += w * a[r] * a[c];
                }
            }
        }
        let u = simplex_minimum(&q2, &q1);
        (quadratic(&q2, &q1, &u), u)
    };
    let (value, u) = solve(here.corners);
    let mut best = (
        value,
        Placed {
            point: normalised(SurfacePoint {
                face,
                barycentric: u,
            }),
            corners: here.corners,
        },
    );
    if u.iter().all(|&w| w > 0.0) {
        return best.1;
    }
    let triangle = surface.triangles[face as usize];
    let mut faces: Vec<u32> = Vec::new();
    for c in 0..3 {
        if u[c] == 0.0
            && let Some(next) = surface.across[face as usize][c]
        {
            faces.push(next);
            let corners_of = surface.triangles[next as usize];
            if distances.corners(corners_of).is_none() {
                wanted.extend(corners_of);
            }
        }
        if u[c] == 1.0 {
            faces.extend(surface.fan(triangle[c]));
        }
    }
    faces.sort_unstable();
    faces.dedup();
    for next in faces {
        if next == face {
            continue;
        }
        let Some(corners) = distances.corners(surface.triangles[next as usize]) else {
            continue;
        };
        let (value, u) = solve(corners);
        if value < best.0 {
            best = (
                value,
                Placed {
                    point: normalised(SurfacePoint {
                        face: next,
                        barycentric: u,
                    }),
                    corners,
                },
            );
        }
    }
    best.1
}

/// uᵀQu − 2 qᵀu.
fn quadratic(q2: &[[f64; 3]; 3], q1: &[f64; 3], u: &[f64; 3]) -> f64 {
    let mut v = 0.0;
    for r in 0..3 {
        v -= 2.0 * q1[r] * u[r];
        for c in 0..3 {
            v += u[r] * q2[r][c] * u[c];
        }
    }
    v
}

/// The minimiser of uᵀQu − 2 qᵀu (Q positive semi-definite) over u ≥ 0, Σu = 1: the
/// stationary point on the plane Σu = 1 if it lies inside, else the best point on the
/// three edges.
fn simplex_minimum(q2: &[[f64; 3]; 3], q1: &[f64; 3]) -> [f64; 3] {
    let mut best: Option<([f64; 3], f64)> = None;
    let mut consider = |u: [f64; 3]| {
        let v = quadratic(q2, q1, &u);
        if best.is_none_or(|(_, b)| v < b) {
            best = Some((u, v));
        }
    };
    // KKT: 2Q u + λ 1 = 2q, 1ᵀu = 1, by elimination on the 4 × 4 system.
    if let Some(u) = stationary(q2, q1)
        && u.iter().all(|&x| x >= 0.0)
    {
        return u;
    }
    for off in 0..3 {
        let (a, b) = ((off + 1) % 3, (off + 2) % 3);
        // u = t e_a + (1 − t) e_b: f(t) = α t² + β t + γ.
        let (qaa, qbb, qab) = (q2[a][a], q2[b][b], q2[a][b] + q2[b][a]);
        let alpha = qaa + qbb - qab;
        let beta = qab - 2.0 * qbb - 2.0 * q1[a] + 2.0 * q1[b];
        let t = if alpha > 0.0 {
            (-beta / (2.0 * alpha)).clamp(0.0, 1.0)
        } else if beta < 0.0 {
            1.0
        } else {
            0.0
        };
        let mut u = [0.0; 3];
        u[a] = t;
        u[b] = 1.0 - t;
        consider(u);
    }
    best.map_or([1.0 / 3.0; 3], |(u, _)| u)
}

/// The stationary point of uᵀQu − 2 qᵀu on Σu = 1, if the system is not singular.
fn stationary(q2: &[[f64; 3]; 3], q1: &[f64; 3]) -> Option<[f64; 3]> {
    let mut m = [[0.0f64; 5]; 4];
    for r in 0..3 {
        for c in 0..3 {
            m[r][c] = q2[r][c] + q2[c][r];
        }
        m[r][3] = 1.0;
        m[r][4] = 2.0 * q1[r];
    }
    m[3] = [1.0, 1.0, 1.0, 0.0, 1.0];
    let scale = m
        .iter()
        .flat_map(|r| r[..4].iter())
        .fold(0.0f64, |s, x| s.max(x.abs()));
    for col in 0..4 {
        let pivot = (col..4).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        if m[pivot][col].abs() <= 1e-12 * scale.max(f64::MIN_POSITIVE) {
            return None;
        }
        m.swap(col, pivot);
        let pivot_row = m[col];
        for (r, row) in m.iter_mut().enumerate() {
            if r != col {
                let f = row[col] / pivot_row[col];
                for (x, p) in row[col..].iter_mut().zip(&pivot_row[col..]) {
                    *x -= f * p;
                }
            }
        }
    }
    let u = [m[0][4] / m[0][0], m[1][4] / m[1][1], m[2][4] / m[2][2]];
    u.iter().all(|x| x.is_finite()).then_some(u)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simplex_minimum_is_exact_inside_and_on_edges() {
        // Q = I, q = Q u* for a u* inside: the minimiser on Σu = 1 is u* itself.
        let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let inside = [0.2, 0.3, 0.5];
        let u = simplex_minimum(&identity, &inside);
        for k in 0..3 {
            assert!((u[k] - inside[k]).abs() < 1e-12, "{u:?}");
        }
        // A target outside the simplex: the nearest point of the simplex to (1.2, 0.4, -0.6)
        // is (0.9, 0.1, 0) (projection onto the simplex).
        let u = simplex_minimum(&identity, &[1.2, 0.4, -0.6]);
        let expected = [0.9, 0.1, 0.0];
        for k in 0..3 {
            assert!((u[k] - expected[k]).abs() < 1e-12, "{u:?}");
        }
        // A brute-force check on a random positive semi-definite Q.
        let a = [[0.3, -1.2, 0.7], [2.0, 0.1, -0.4], [0.5, 0.9, 1.1]];
        let mut q2 = [[0.0; 3]; 3];
        for r in 0..3 {
            for c in 0..3 {
                q2[r][c] = (0..3).map(|k| a[k][r] * a[k][c]).sum();
            }
        }
        let q1 = [0.4, -0.8, 1.5];
        let u = simplex_minimum(&q2, &q1);
        let best = quadratic(&q2, &q1, &u);
        let steps = 400;
        for i in 0..=steps {
            for j in 0..=steps - i {
                let v = [
                    i as f64 / steps as f64,
                    j as f64 / steps as f64,
                    (steps - i - j) as f64 / steps as f64,
                ];
                assert!(quadratic(&q2, &q1, &v) >= best - 1e-9);
            }
        }
    }
}
