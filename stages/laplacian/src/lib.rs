//! Laplacian stage: the discrete Laplace-Beltrami operator Δ = A⁻¹L of a triangle mesh
//! (paper eq. 17-18), as a sparse cotangent stiffness matrix L and a lumped mass A.
//!
//! Conventions (DESIGN.md §3): w_ij = (cot α_ij + cot β_ij)/2, L = diag(Σ_l w_il) − (w_ij),
//! so L is symmetric positive semi-definite with L·1 = 0; A is the mixed Voronoi area of
//! Meyer et al. (2003): the circumcentric dual cell, with the barycentric-style fallback of
//! T/2 and T/4 for obtuse triangles. The mesh is normalised to unit total area, which leaves
//! L unchanged (cotangents are scale-free) and divides A by the input area, so eigenvalues
//! are dimensionless: the unit-area sphere has 4π·l(l+1).
//!
//! [`intrinsic_delaunay`] flips the mesh to its intrinsic Delaunay triangulation (same surface,
//! same vertices, non-negative weights) for the heat method's geodesics; the eigenbasis keeps
//! the mesh's own operators.
//!
//! One sparse format serves the whole project: faer's compressed sparse column matrix, which
//! the eigensolver hands straight to faer's supernodal Cholesky.

use std::io::Write;

mod intrinsic;

pub use intrinsic::{IntrinsicTriangulation, intrinsic_delaunay};

use faer::sparse::{SparseColMat, Triplet};
use vec3::{cross, dot, norm, norm2, sub};

/// Arithmetic on `[f64; 3]` points and vectors, shared by the stages that do geometry.
pub mod vec3 {
    /// a − b.
    pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
        [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
    }

    /// a · b.
    pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }

    /// a × b.
    pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    }

    /// |a|².
    pub fn norm2(a: [f64; 3]) -> f64 {
        dot(a, a)
    }

    /// |a|.
    pub fn norm(a: [f64; 3]) -> f64 {
        norm2(a).sqrt()
    }
}

/// Sparse matrix type of the project: faer CSC with `usize` indices.
pub type SparseMatrix = SparseColMat<usize, f64>;

/// The discrete Laplace-Beltrami operator of a unit-area-normalised mesh (eq. 18): Δ = A⁻¹L.
#[derive(Debug, Clone)]
pub struct Operators {
    /// Cotangent stiffness L, symmetric positive semi-definite, both triangles stored.
    pub stiffness: SparseMatrix,
    /// Diagonal of the lumped mass A (mixed Voronoi areas), summing to 1.
    pub mass: Vec<f64>,
    /// Total surface area of the input, in input units squared; coordinates were scaled by
    /// `1/sqrt(input_area)` to reach unit area.
    pub input_area: f64,
    /// Triangles with an obtuse angle, whose mass used the T/2, T/4 fallback.
    pub obtuse_triangles: usize,
    /// Interior edges whose cotangent weight is negative (not intrinsically Delaunay).
    pub negative_weight_edges: usize,
}

/// Why operators could not be built.
#[derive(Debug, thiserror::Error)]
pub enum LaplacianError {
    /// There is nothing to build an operator on.
    #[error("mesh has no triangles")]
    Empty,
    /// A triangle names a vertex that does not exist.
    #[error("triangle {triangle} names vertex {vertex}, but the mesh has {vertices} vertices")]
    IndexOutOfRange {
        triangle: usize,
        vertex: u32,
        vertices: usize,
    },
    /// The surface has no area to normalise by.
    #[error("total surface area is {0}, cannot normalise to unit area")]
    ZeroArea(f64),
    /// A vertex got no mass (it is in no triangle) or a non-finite weight appeared.
    #[error("vertex {vertex} has mass {mass}: every vertex must be in a triangle of positive area")]
    BadMass { vertex: usize, mass: f64 },
    /// A cotangent weight is not finite: a triangle of (numerically) zero area.
    #[error("triangle {triangle} is numerically degenerate: its cotangent weights are not finite")]
    Degenerate { triangle: usize },
    /// faer could not assemble the sparse matrix.
    #[error("sparse assembly failed: {0}")]
    Assembly(String),
}

/// Builds the cotangent stiffness and mixed-Voronoi mass of a triangle mesh (eq. 17-18),
/// normalised to unit area.
pub fn assemble(
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
) -> Result<Operators, LaplacianError> {
    check_triangles(triangles, positions.len())?;
    let n = positions.len();
    let mut mass = vec![0.0; n];
    let mut triplets = Vec::with_capacity(12 * triangles.len());
    let mut total_area = 0.0;
    let mut obtuse_triangles = 0;
    for (t, tri) in triangles.iter().enumerate() {
        let corners = tri.map(|v| v as usize);
        let p = corners.map(|v| positions[v]);
        let twice_area = norm(cross(sub(p[1], p[0]), sub(p[2], p[0])));
        // Corner c is opposite the edge (c+1, c+2).
        let mut cot = [0.0; 3];
        let mut squared = [0.0; 3];
        for c in 0..3 {
            let u = sub(p[(c + 1) % 3], p[c]);
            let v = sub(p[(c + 2) % 3], p[c]);
            cot[c] = dot(u, v) / twice_area;
            squared[(c + 2) % 3] = norm2(u);
        }
        let corner = Corner {
            vertices: corners,
            cot,
            squared,
            area: twice_area / 2.0,
        };
        if !corner.add_to(&mut mass, &mut triplets) {
            return Err(LaplacianError::Degenerate { triangle: t });
        }
        total_area += corner.area;
        obtuse_triangles += usize::from(cot.iter().any(|&c| c < 0.0));
    }
    finish(n, mass, &triplets, total_area, obtuse_triangles)
}

/// The errors every operator builder checks first: no triangles, or a vertex index past the
/// `vertices` that exist.
pub(crate) fn check_triangles(
    triangles: &[[u32; 3]],
    vertices: usize,
) -> Result<(), LaplacianError> {
    if triangles.is_empty() {
        return Err(LaplacianError::Empty);
    }
    for (t, tri) in triangles.iter().enumerate() {
        if let Some(&v) = tri.iter().find(|&&v| v as usize >= vertices) {
            return Err(LaplacianError::IndexOutOfRange {
                triangle: t,
                vertex: v,
                vertices,
            });
        }
    }
    Ok(())
}

/// One triangle's share of the operators: its corners, the cotangent at each corner, the
/// squared length of the edge opposite each corner, and its area.
pub(crate) struct Corner {
    pub(crate) vertices: [usize; 3],
    pub(crate) cot: [f64; 3],
    pub(crate) squared: [f64; 3],
    pub(crate) area: f64,
}

impl Corner {
    /// Adds the triangle's cotangent weights to `triplets` and its mixed Voronoi areas to
    /// `mass`; false, adding nothing, when a cotangent is not finite.
    pub(crate) fn add_to(
        &self,
        mass: &mut [f64],
        triplets: &mut Vec<Triplet<usize, usize, f64>>,
    ) -> bool {
        let Corner {
            vertices,
            cot,
            squared,
            area,
        } = *self;
        if !cot.iter().all(|c| c.is_finite()) {
            return false;
        }
        match (0..3).find(|&c| cot[c] < 0.0) {
            None => {
                for c in 0..3 {
                    let (next, prev) = ((c + 1) % 3, (c + 2) % 3);
                    // Voronoi area of corner c: edges from c weighted by the opposite cotangents.
                    mass[vertices[c]] +=
                        (squared[prev] * cot[prev] + squared[next] * cot[next]) / 8.0;
                }
            }
            Some(obtuse) => {
                for c in 0..3 {
                    mass[vertices[c]] += if c == obtuse { area / 2.0 } else { area / 4.0 };
                }
            }
        }
        for c in 0..3 {
            let (i, j) = (vertices[(c + 1) % 3], vertices[(c + 2) % 3]);
            let w = cot[c] / 2.0;
            triplets.push(Triplet::new(i, j, -w));
            triplets.push(Triplet::new(j, i, -w));
            triplets.push(Triplet::new(i, i, w));
            triplets.push(Triplet::new(j, j, w));
        }
        true
    }
}

/// Normalises the accumulated mass to unit total area and assembles the stiffness.
pub(crate) fn finish(
    n: usize,
    mut mass: Vec<f64>,
    triplets: &[Triplet<usize, usize, f64>],
    total_area: f64,
    obtuse_triangles: usize,
) -> Result<Operators, LaplacianError> {
    if !(total_area > 0.0 && total_area.is_finite()) {
        return Err(LaplacianError::ZeroArea(total_area));
    }
    for (vertex, m) in mass.iter_mut().enumerate() {
        *m /= total_area;
        if !(*m > 0.0 && m.is_finite()) {
            return Err(LaplacianError::BadMass { vertex, mass: *m });
        }
    }
    let stiffness = SparseMatrix::try_new_from_triplets(n, n, triplets)
        .map_err(|e| LaplacianError::Assembly(format!("{e:?}")))?;
    let negative_weight_edges = count_negative_off_diagonal(&stiffness);
    tracing::debug!(
        vertices = n,
        nonzeros = stiffness.compute_nnz(),
        input_area = total_area,
        obtuse_triangles,
        negative_weight_edges,
        "assembled cotangent Laplacian"
    );
    Ok(Operators {
        stiffness,
        mass,
        input_area: total_area,
        obtuse_triangles,
        negative_weight_edges,
    })
}

/// Counts stored off-diagonal entries above the diagonal that are positive, i.e. edges with a
/// negative cotangent weight.
fn count_negative_off_diagonal(stiffness: &SparseMatrix) -> usize {
    let s = stiffness.as_ref();
    (0..s.ncols())
        .map(|j| {
            s.row_idx_of_col(j)
                .zip(s.val_of_col(j))
                .filter(|&(i, &v)| i < j && v > 0.0)
                .count()
        })
        .sum()
}

impl Operators {
    /// Number of vertices (rows of L).
    pub fn len(&self) -> usize {
        self.mass.len()
    }

    /// True when the operators have no vertices.
    pub fn is_empty(&self) -> bool {
        self.mass.is_empty()
    }

    /// Writes L as a Matrix Market `coordinate real symmetric` file (lower triangle, 1-based),
    /// readable by `scipy.io.mmread`.
    pub fn write_stiffness_matrix_market(&self, out: &mut impl Write) -> std::io::Result<()> {
        let s = self.stiffness.as_ref();
        let lower: Vec<(usize, usize, f64)> = (0..s.ncols())
            .flat_map(|j| {
                s.row_idx_of_col(j)
                    .zip(s.val_of_col(j))
                    .filter(move |&(i, _)| i >= j)
                    .map(move |(i, &v)| (i, j, v))
            })
            .collect();
        write_matrix_market(out, self.len(), &lower)
    }

    /// Writes A as a diagonal Matrix Market `coordinate real symmetric` file.
    pub fn write_mass_matrix_market(&self, out: &mut impl Write) -> std::io::Result<()> {
        let diagonal: Vec<(usize, usize, f64)> = self
            .mass
            .iter()
            .enumerate()
            .map(|(i, &m)| (i, i, m))
            .collect();
        write_matrix_market(out, self.len(), &diagonal)
    }
}

fn write_matrix_market(
    out: &mut impl Write,
    n: usize,
    entries: &[(usize, usize, f64)],
) -> std::io::Result<()> {
    writeln!(out, "%%MatrixMarket matrix coordinate real symmetric")?;
    writeln!(out, "{n} {n} {}", entries.len())?;
    for &(i, j, v) in entries {
        // `{:e}` is Rust's shortest round-trip form: the reader gets the exact f64 back.
        writeln!(out, "{} {} {v:e}", i + 1, j + 1)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffsym_loader::procedural::{grid, icosphere};
    use faer::{Mat, Side};

    fn dense(op: &Operators) -> Mat<f64> {
        op.stiffness.to_dense()
    }

    #[test]
    fn stiffness_is_symmetric_with_zero_row_sums() {
        let (p, t) = icosphere(3);
        let op = assemble(&p, &t).unwrap();
        let l = dense(&op);
        let n = op.len();
        let mut worst_asym: f64 = 0.0;
        let mut worst_row: f64 = 0.0;
        for i in 0..n {
            let mut row = 0.0;
            for j in 0..n {
                worst_asym = worst_asym.max((l[(i, j)] - l[(j, i)]).abs());
                row += l[(i, j)];
            }
            worst_row = worst_row.max(row.abs());
        }
        assert_eq!(worst_asym, 0.0, "L must be exactly symmetric");
        assert!(worst_row < 1e-12, "L·1 = 0 violated by {worst_row}");
    }

    #[test]
    fn stiffness_is_positive_semidefinite_with_one_zero_eigenvalue() {
        // A flat grid has many non-Delaunay-free obtuse configurations after a shear.
        let (mut p, t) = grid(12, 9, 1.5, 1.0);
        for q in &mut p {
            q[0] += 0.7 * q[1] * q[1];
        }
        let op = assemble(&p, &t).unwrap();
        let eig = dense(&op).self_adjoint_eigenvalues(Side::Lower).unwrap();
        let scale = eig.last().unwrap().abs();
        assert!(
            eig[0] > -1e-12 * scale,
            "smallest eigenvalue {} is negative",
            eig[0]
        );
        assert!(eig[0].abs() < 1e-12 * scale);
        assert!(
            eig[1] > 1e-6 * scale,
            "a connected mesh has a single zero eigenvalue"
        );
    }

    #[test]
    fn mass_sums_to_one_and_input_area_is_measured() {
        let (p, t) = grid(10, 10, 3.0, 2.0);
        let op = assemble(&p, &t).unwrap();
        let total: f64 = op.mass.iter().sum();
        assert!((total - 1.0).abs() < 1e-13, "total mass {total}");
        assert!((op.input_area - 6.0).abs() < 1e-12);
        assert!(op.mass.iter().all(|&m| m > 0.0));
    }

    #[test]
    fn mixed_voronoi_fallback_on_an_obtuse_triangle() {
        // One triangle, obtuse at vertex 2: masses are T/4, T/4, T/2 of the (unit) area.
        let p = [[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [2.0, 0.5, 0.0]];
        let op = assemble(&p, &[[0, 1, 2]]).unwrap();
        assert_eq!(op.obtuse_triangles, 1);
        assert!((op.mass[0] - 0.25).abs() < 1e-15);
        assert!((op.mass[2] - 0.5).abs() < 1e-15);
        // The non-obtuse case on an equilateral triangle gives one third each.
        let h = 3f64.sqrt() / 2.0;
        let op = assemble(
            &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, h, 0.0]],
            &[[0, 1, 2]],
        )
        .unwrap();
        assert!(op.mass.iter().all(|m| (m - 1.0 / 3.0).abs() < 1e-14));
    }

    #[test]
    fn cotangent_weights_of_a_right_isoceles_pair() {
        // Unit square split along its diagonal: the diagonal's opposite angles are both 90°
        // (weight 0), each side's opposite angle is 45° (weight 1/2).
        let p = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ];
        let op = assemble(&p, &[[0, 1, 2], [0, 2, 3]]).unwrap();
        let l = dense(&op);
        assert!(l[(0, 2)].abs() < 1e-15);
        assert!((l[(0, 1)] + 0.5).abs() < 1e-15);
        assert!((l[(0, 0)] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn sphere_spectrum_groups_in_multiplicities_3_5_7() {
        // Dense check on a small sphere; the eigensolver tests do the 10k-vertex 1 % figure.
        let (p, t) = icosphere(3);
        let op = assemble(&p, &t).unwrap();
        let n = op.len();
        let inv_sqrt_mass: Vec<f64> = op.mass.iter().map(|m| 1.0 / m.sqrt()).collect();
        let l = dense(&op);
        let c = Mat::from_fn(n, n, |i, j| inv_sqrt_mass[i] * l[(i, j)] * inv_sqrt_mass[j]);
        let eig = c.self_adjoint_eigenvalues(Side::Lower).unwrap();
        let mut first = 1;
        for l_degree in 1..=3usize {
            let exact = 4.0 * std::f64::consts::PI * (l_degree * (l_degree + 1)) as f64;
            for e in &eig[first..first + 2 * l_degree + 1] {
                assert!(
                    (e / exact - 1.0).abs() < 0.03,
                    "l = {l_degree}: {e} vs {exact}"
                );
            }
            first += 2 * l_degree + 1;
        }
    }

    #[test]
    fn errors_name_the_problem() {
        let p = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        assert!(matches!(assemble(&p, &[]), Err(LaplacianError::Empty)));
        assert!(matches!(
            assemble(&p, &[[0, 1, 7]]),
            Err(LaplacianError::IndexOutOfRange { vertex: 7, .. })
        ));
        assert!(matches!(
            assemble(&[[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], &[[0, 1, 2]]),
            Err(LaplacianError::Degenerate { triangle: 0 })
        ));
        let unused = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [5.0, 5.0, 5.0],
        ];
        assert!(matches!(
            assemble(&unused, &[[0, 1, 2]]),
            Err(LaplacianError::BadMass { vertex: 3, .. })
        ));
    }

    #[test]
    fn matrix_market_round_trips_values() {
        let (p, t) = grid(3, 3, 1.0, 1.0);
        let op = assemble(&p, &t).unwrap();
        let mut text = Vec::new();
        op.write_stiffness_matrix_market(&mut text).unwrap();
        let text = String::from_utf8(text).unwrap();
        let mut lines = text.lines();
        assert_eq!(
            lines.next(),
            Some("%%MatrixMarket matrix coordinate real symmetric")
        );
        let header: Vec<usize> = lines
            .next()
            .unwrap()
            .split(' ')
            .map(|x| x.parse().unwrap())
            .collect();
        assert_eq!(header[0], 16);
        let l = dense(&op);
        let mut count = 0;
        for line in lines {
            let f: Vec<&str> = line.split(' ').collect();
            let (i, j): (usize, usize) = (f[0].parse().unwrap(), f[1].parse().unwrap());
            assert!(i >= j);
            assert_eq!(f[2].parse::<f64>().unwrap(), l[(i - 1, j - 1)]);
            count += 1;
        }
        assert_eq!(count, header[2]);
    }
}
