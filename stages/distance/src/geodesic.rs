//! Surface geodesic distance by the heat method (Crane, Weischedel & Wardetzky 2013), the
//! alternative metric of DESIGN.md §1, on the cotangent operators of the Laplacian stage.
//!
//! Per source s: (1) heat flow u = (A + tL)⁻¹ δ_s; (2) per triangle the unit field
//! X = −∇u/|∇u|; (3) its integrated divergence per vertex; (4) the Poisson problem L φ = −∇·X;
//! (5) φ shifted by a constant. The heat method leaves a smoothed cone at the source, whose
//! tip sits about h/5 low (measured on a 10k icosphere); pinning φ(s) = 0 then puts nearby
//! vertices below their straight-line distance. The constant is instead fitted on the
//! source's one-ring, whose geodesic distances are known exactly (the edge lengths): the
//! smallest shift that puts no one-ring vertex below its edge length; then φ(s) = 0 and the
//! one-ring's edge lengths are set exactly. Both matrices are factorised once (sparse Cholesky), so
//! a source costs four triangular solves and two passes over the triangles, and sources are
//! solved in blocks.
//!
//! L, A and the triangles of steps 2-3 are those of the mesh's intrinsic Delaunay
//! triangulation ([`diffsym_laplacian::intrinsic_delaunay`]), as Crane et al. recommend for
//! poor meshes: its weights are non-negative, so the heat of step 1 stays positive. On the
//! mesh's own operators it does not where many edges are not Delaunay (SHREC'16 kid01: 18 %
//! of its edges; from one source 1,142 vertices got u < 0, the gradient pointed the wrong way
//! and the field under-read by 21 % in the median).
//!
//! t = h² (h the mean edge length of the mesh), Crane et al.'s choice. Against exact polyhedral
//! geodesics (`benches/reference/heat_vs_exact.py`, 12 strided sources a mesh, vertices
//! farther than 0.05) the median relative error is 0.9 % on TOSCA cat0, 2.3 % on michael1,
//! 1.7 %, 1.5 % and 3.3 % on SHREC'16 kids 01, 02 and 14. At 2 h² it is 1.1-4.5 %, and the
//! 10 h² that the mesh's own operators needed over-reads by 2-8 % (1.7-7 % on those operators).

use diffsym_eigensolver::CholeskyFactor;
use diffsym_laplacian::vec3::{cross, dot, norm, sub};
use diffsym_laplacian::{Operators, SparseMatrix, intrinsic_delaunay};
use faer::sparse::Triplet;
use faer::{Mat, Par};

use crate::DistanceError;

/// Parameters of the heat method.
#[derive(Debug, Clone, PartialEq)]
pub struct HeatParams {
    /// Heat time as a multiple of h² (h: mean edge length of the unit-area mesh).
    pub time_factor: f64,
    /// Sources solved together in one block of right-hand sides.
    pub block_size: usize,
    /// Raise every distance to at least the straight-line distance, a bound every surface
    /// geodesic obeys. The heat method's ~1-2 % error otherwise puts vertices of nearly flat
    /// regions below it (measured on TOSCA cat0: 0.7 % of the vertices, by up to 7 %).
    pub clamp_to_chord: bool,
}

impl Default for HeatParams {
    fn default() -> Self {
        Self {
            time_factor: 1.0,
            block_size: 32,
            clamp_to_chord: true,
        }
    }
}

/// Factors a heat-method system with the eigensolver's Cholesky.
fn factor(matrix: &SparseMatrix, par: Par) -> Result<CholeskyFactor, DistanceError> {
    CholeskyFactor::new(matrix, par).map_err(|e| DistanceError::Factorization(e.to_string()))
}

/// Per triangle: the data the gradient and divergence steps reuse for every source.
#[derive(Debug, Clone, Copy)]
struct TriangleFrame {
    corners: [usize; 3],
    /// Edge vectors opposite each corner, e_c = p_{c+2} − p_{c+1}, rotated in-plane by 90°
    /// and divided by twice the area: ∇u = Σ_c u_c · grad[c].
    grad: [[f64; 3]; 3],
    /// Cotangent of the angle at each corner.
    cot: [f64; 3],
    /// Edge vectors p_{c+1} − p_c (unit-area coordinates).
    edges: [[f64; 3]; 3],
}

/// Heat-method geodesic distances on one unit-area mesh, both factorisations done.
#[derive(Debug)]
pub struct HeatGeodesic {
    heat: CholeskyFactor,
    poisson: CholeskyFactor,
    frames: Vec<TriangleFrame>,
    mass: Vec<f64>,
    /// One-ring of every vertex with the edge lengths: `ring_start[v]..ring_start[v+1]`
    /// indexes `ring`.
    ring_start: Vec<usize>,
    ring: Vec<(u32, f64)>,
    /// Unit-area positions, when distances are clamped to chords.
    chord_positions: Option<Vec<[f64; 3]>>,
    /// Heat time used (unit-area units).
    time: f64,
    mean_edge: f64,
    block_size: usize,
}

impl HeatGeodesic {
    /// Prepares the heat method for a mesh: positions in input units (scaled here by
    /// 1/√input_area like the operators), the same triangles, and the mesh's operators, of
    /// which only the size and input area are read: L and A are rebuilt on the intrinsic
    /// Delaunay triangulation.
    pub fn new(
        positions: &[[f64; 3]],
        triangles: &[[u32; 3]],
        operators: &Operators,
        params: &HeatParams,
        par: Par,
    ) -> Result<Self, DistanceError> {
        let n = operators.len();
        if positions.len() != n || triangles.is_empty() {
            return Err(DistanceError::BadParams(format!(
                "{} positions and {} triangles for operators of {n} vertices",
                positions.len(),
                triangles.len()
            )));
        }
        if !(params.time_factor > 0.0 && params.time_factor.is_finite()) || params.block_size == 0 {
            return Err(DistanceError::BadParams(format!("{params:?}")));
        }
        let scale = 1.0 / operators.input_area.sqrt();
        let unit_positions: Vec<[f64; 3]> =
            positions.iter().map(|q| q.map(|x| x * scale)).collect();
        let p = |v: u32| unit_positions[v as usize];
        let intrinsic = intrinsic_delaunay(&unit_positions, triangles)
            .map_err(|e| DistanceError::Factorization(e.to_string()))?;
        let delaunay = intrinsic
            .operators(n)
            .map_err(|e| DistanceError::Factorization(e.to_string()))?;
        let frames: Vec<TriangleFrame> = intrinsic
            .triangles
            .iter()
            .enumerate()
            .map(|(t, tri)| {
                let q = intrinsic.layout(t).map(|[x, y]| [x, y, 0.0]);
                let edges = [sub(q[1], q[0]), sub(q[2], q[1]), sub(q[0], q[2])];
                let normal = cross(edges[0], sub(q[2], q[0]));
                let twice_area = norm(normal);
                let unit = normal.map(|x| x / twice_area);
                let mut grad = [[0.0; 3]; 3];
                let mut cot = [0.0; 3];
                for c in 0..3 {
                    // Edge opposite corner c runs from corner c+1 to c+2.
                    let opposite = edges[(c + 1) % 3];
                    grad[c] = cross(unit, opposite).map(|x| x / twice_area);
                    let u = sub(q[(c + 1) % 3], q[c]);
                    let v = sub(q[(c + 2) % 3], q[c]);
                    cot[c] = dot(u, v) / twice_area;
                }
                TriangleFrame {
                    corners: tri.map(|v| v as usize),
                    grad,
                    cot,
                    edges,
                }
            })
            .collect();
        let edge_sum: f64 = triangles
            .iter()
            .map(|tri| {
                let q = tri.map(p);
                norm(sub(q[1], q[0])) + norm(sub(q[2], q[1])) + norm(sub(q[0], q[2]))
            })
            .sum();
        let (ring_start, ring) = one_rings(n, triangles, |a, b| norm(sub(p(a), p(b))));
        // Interior edges are counted twice, boundary edges once: close enough for a length scale.
        let mean_edge = edge_sum / (3 * triangles.len()) as f64;
        let time = params.time_factor * mean_edge * mean_edge;
        let heat = factor(
            &combine(&delaunay.stiffness, &delaunay.mass, time, 1.0)?,
            par,
        )?;
        // L is singular (constants); a tiny mass shift makes it definite without moving φ
        // beyond the constant that step (5) removes.
        let poisson = factor(
            &combine(&delaunay.stiffness, &delaunay.mass, 1.0, 1e-9)?,
            par,
        )?;
        tracing::debug!(
            vertices = n,
            mean_edge,
            time,
            flips = intrinsic.flips,
            "heat-method geodesic prepared on the intrinsic Delaunay triangulation"
        );
        Ok(Self {
            heat,
            poisson,
            frames,
            mass: delaunay.mass,
            ring_start,
            ring,
            chord_positions: params.clamp_to_chord.then_some(unit_positions),
            time,
            mean_edge,
            block_size: params.block_size,
        })
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        self.mass.len()
    }

    /// True when there are no vertices.
    pub fn is_empty(&self) -> bool {
        self.mass.is_empty()
    }

    /// Heat time t actually used (unit-area units).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Mean edge length h of the unit-area mesh.
    pub fn mean_edge(&self) -> f64 {
        self.mean_edge
    }

    /// Geodesic distances (unit-area units) from each source to every vertex: one vector of
    /// length n per source, in order.
    pub fn distances(&self, sources: &[u32]) -> Vec<Vec<f64>> {
        let mut rows = Vec::with_capacity(sources.len());
        for block in sources.chunks(self.block_size) {
            rows.extend(self.block(block));
        }
        rows
    }

    fn block(&self, sources: &[u32]) -> Vec<Vec<f64>> {
        let n = self.len();
        let b = sources.len();
        let mut u = Mat::<f64>::zeros(n, b);
        for (j, &s) in sources.iter().enumerate() {
            u[(s as usize, j)] = 1.0;
        }
        self.heat.solve_in_place(u.as_mut());
        let mut divergence = Mat::<f64>::zeros(n, b);
        for j in 0..b {
            let col = u.col_as_slice(j);
            let div = divergence.col_as_slice_mut(j);
            for f in &self.frames {
                let [a, bb, c] = f.corners;
                let values = [col[a], col[bb], col[c]];
                let mut g = [0.0; 3];
                for (value, grad) in values.iter().zip(&f.grad) {
                    for (x, y) in g.iter_mut().zip(grad) {
                        *x += value * y;
                    }
                }
                let len = norm(g);
                if len == 0.0 || !len.is_finite() {
                    continue;
                }
                let x = g.map(|v| -v / len);
                // Integrated divergence at corner c: ½ (cot θ₁ (e₁·X) + cot θ₂ (e₂·X)), the
                // edges from c and the cotangents of the angles facing them.
                for k in 0..3 {
                    let to_next = f.edges[k];
                    let to_prev = f.edges[(k + 2) % 3].map(|v| -v);
                    let value = 0.5
                        * (f.cot[(k + 2) % 3] * dot(to_next, x)
                            + f.cot[(k + 1) % 3] * dot(to_prev, x));
                    div[f.corners[k]] += value;
                }
            }
            // Remove the constant part (open meshes leak flux through the boundary) and flip
            // to L's sign convention: L φ = −∇·X.
            let total: f64 = div.iter().sum();
            for (d, m) in div.iter_mut().zip(&self.mass) {
                *d = -(*d - total * m);
            }
        }
        self.poisson.solve_in_place(divergence.as_mut());
        sources
            .iter()
            .enumerate()
            .map(|(j, &s)| {
                let col = divergence.col_as_slice(j);
                let s = s as usize;
                let ring = &self.ring[self.ring_start[s]..self.ring_start[s + 1]];
                let origin = if ring.is_empty() {
                    col[s]
                } else {
                    ring.iter()
                        .map(|&(v, len)| col[v as usize] - len)
                        .fold(f64::INFINITY, f64::min)
                };
                let mut row: Vec<f64> = col.iter().map(|phi| phi - origin).collect();
                row[s] = 0.0;
                for &(v, len) in ring {
                    row[v as usize] = len;
                }
                if let Some(positions) = &self.chord_positions {
                    let origin = positions[s];
                    for (d, q) in row.iter_mut().zip(positions) {
                        *d = d.max(norm(sub(*q, origin)));
                    }
                }
                row
            })
            .collect()
    }
}

/// Sorted, deduplicated one-rings in CSR form, each neighbour with `length(v, neighbour)`.
fn one_rings(
    n: usize,
    triangles: &[[u32; 3]],
    length: impl Fn(u32, u32) -> f64,
) -> (Vec<usize>, Vec<(u32, f64)>) {
    let mut lists: Vec<Vec<u32>> = vec![Vec::new(); n];
    for t in triangles {
        for c in 0..3 {
            lists[t[c] as usize].push(t[(c + 1) % 3]);
            lists[t[c] as usize].push(t[(c + 2) % 3]);
        }
    }
    let mut start = Vec::with_capacity(n + 1);
    let mut ring = Vec::new();
    start.push(0);
    for (v, list) in lists.iter_mut().enumerate() {
        list.sort_unstable();
        list.dedup();
        ring.extend(list.iter().map(|&w| (w, length(v as u32, w))));
        start.push(ring.len());
    }
    (start, ring)
}

/// a·L + b·A with L's sparsity pattern (every diagonal entry of L is stored).
fn combine(
    stiffness: &SparseMatrix,
    mass: &[f64],
    a: f64,
    b: f64,
) -> Result<SparseMatrix, DistanceError> {
    let s = stiffness.as_ref();
    let mut triplets = Vec::with_capacity(s.compute_nnz() + mass.len());
    for j in 0..s.ncols() {
        for (i, &v) in s.row_idx_of_col(j).zip(s.val_of_col(j)) {
            triplets.push(Triplet::new(i, j, a * v));
        }
    }
    for (i, m) in mass.iter().enumerate() {
        triplets.push(Triplet::new(i, i, b * m));
    }
    SparseMatrix::try_new_from_triplets(mass.len(), mass.len(), &triplets)
        .map_err(|e| DistanceError::Factorization(format!("{e:?}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffsym_loader::procedural::icosphere;

    /// Heat-method distances on a 10k icosphere against great circles (unit-area units).
    #[test]
    fn icosphere_matches_great_circles_and_never_undercuts_chords() {
        let (positions, triangles) = icosphere(5);
        let operators = diffsym_laplacian::assemble(&positions, &triangles).unwrap();
        let geodesic = HeatGeodesic::new(
            &positions,
            &triangles,
            &operators,
            &HeatParams::default(),
            Par::Seq,
        )
        .unwrap();
        let scale = 1.0 / operators.input_area.sqrt();
        let sources = [0u32, 17, 5000, 10241];
        let rows = geodesic.distances(&sources);
        let mut relative_sum = 0.0;
        let mut count = 0usize;
        let mut worst_undercut = 0.0f64;
        for (&s, row) in sources.iter().zip(&rows) {
            let ps = positions[s as usize];
            for (v, &d) in row.iter().enumerate() {
                let pv = positions[v];
                let cos = dot(ps, pv).clamp(-1.0, 1.0);
                let exact = cos.acos() * scale;
                let chord = norm(sub(ps, pv)) * scale;
                worst_undercut = worst_undercut.max(chord - d);
                if exact > 3.0 * geodesic.mean_edge() {
                    relative_sum += (d - exact).abs() / exact;
                    count += 1;
                }
            }
        }
        let mean_relative = relative_sum / count as f64;
        // Measured: 0.11 %; the target bound is 2 %.
        assert!(mean_relative <= 0.02, "mean relative error {mean_relative}");
        // Only rounding: the one-ring is set to its edge lengths, which equal the chords.
        assert!(
            worst_undercut <= 1e-12,
            "a geodesic distance is {worst_undercut} below the straight line"
        );
    }
}
