//! The intrinsic Delaunay triangulation of a mesh (Bobenko & Springborn 2007; Fisher et al.
//! 2007) and its cotangent operators.
//!
//! The same surface and the same vertices, triangulated by edge lengths alone: every interior
//! edge whose two opposite angles sum to more than π is flipped (Lawson's algorithm), the new
//! edge's length read off the two triangles laid out flat. The result has non-negative
//! cotangent weights, so L is an M-matrix and (A + tL)⁻¹ maps a positive source to a positive
//! field, which the heat method's gradient step needs: on a poor triangulation (SHREC'16 kid01,
//! 18 % of its edges with negative weights) the extrinsic operator's heat goes negative and the
//! normalised gradient points the wrong way.
//!
//! An edge whose two sides are not a consistently oriented pair of triangles (a boundary, a
//! non-manifold or a misoriented edge) is never flipped, nor one whose two triangles have the
//! same opposite vertex (the flip would make a self-loop; 2 such edges on SHREC'16 kid01).

use std::collections::HashMap;

use faer::sparse::Triplet;

use crate::vec3::{norm, sub};
use crate::{Corner, LaplacianError, Operators, check_triangles, finish};

/// No twin: a boundary, non-manifold or misoriented edge.
const NONE: usize = usize::MAX;

/// Flips stop at this many per edge, a guard against rounding cycling between near-cocircular
/// configurations; Lawson's algorithm needs far fewer.
const FLIPS_PER_EDGE: usize = 50;

/// A triangulation by edge lengths of a mesh's surface, on the mesh's own vertices.
#[derive(Debug, Clone)]
pub struct IntrinsicTriangulation {
    /// Triangles as vertex triples (the same count and orientation as the input's).
    pub triangles: Vec<[u32; 3]>,
    /// Per triangle, the length of the edge opposite each corner.
    pub lengths: Vec<[f64; 3]>,
    /// Edges flipped to reach it.
    pub flips: usize,
}

impl IntrinsicTriangulation {
    /// Lays triangle `t` out in the plane: corner 0 at the origin, corner 1 on the +x axis,
    /// corner 2 above it (the frame the heat method's gradients are taken in).
    pub fn layout(&self, t: usize) -> [[f64; 2]; 3] {
        let [l0, l1, l2] = self.lengths[t];
        let x = (l2 * l2 + l1 * l1 - l0 * l0) / (2.0 * l2);
        let y = 2.0 * area(l0, l1, l2) / l2;
        [[0.0, 0.0], [l2, 0.0], [x, y]]
    }

    /// Cotangent stiffness and mixed Voronoi mass of this triangulation (eq. 17-18, as
    /// [`crate::assemble`] builds them from positions), normalised to unit area.
    pub fn operators(&self, vertices: usize) -> Result<Operators, LaplacianError> {
        let mut mass = vec![0.0; vertices];
        let mut triplets: Vec<Triplet<usize, usize, f64>> =
            Vec::with_capacity(12 * self.triangles.len());
        let mut total_area = 0.0;
        let mut obtuse_triangles = 0;
        for (t, (tri, l)) in self.triangles.iter().zip(&self.lengths).enumerate() {
            let a = area(l[0], l[1], l[2]);
            let squared = l.map(|x| x * x);
            let cot: [f64; 3] = std::array::from_fn(|c| {
                let (next, prev) = ((c + 1) % 3, (c + 2) % 3);
                (squared[next] + squared[prev] - squared[c]) / (4.0 * a)
            });
            let corner = Corner {
                vertices: tri.map(|v| v as usize),
                cot,
                squared,
                area: a,
            };
            if !corner.add_to(&mut mass, &mut triplets) {
                return Err(LaplacianError::Degenerate { triangle: t });
            }
            total_area += a;
            obtuse_triangles += usize::from(cot.iter().any(|&c| c < 0.0));
        }
        finish(vertices, mass, &triplets, total_area, obtuse_triangles)
    }
}

/// Area of a triangle from its edge lengths (Kahan's stable form of Heron's formula); 0 for
/// lengths that violate the triangle inequality.
fn area(a: f64, b: f64, c: f64) -> f64 {
    let mut s = [a, b, c];
    s.sort_by(|x, y| y.total_cmp(x));
    let [a, b, c] = s;
    let product = (a + (b + c)) * (c - (a - b)) * (c + (a - b)) * (a + (b - c));
    0.25 * product.max(0.0).sqrt()
}

/// Cotangent of the angle opposite the edge of length `opposite` in a triangle whose other two
/// edges are `a` and `b`.
fn cot_opposite(opposite: f64, a: f64, b: f64) -> f64 {
    (a * a + b * b - opposite * opposite) / (4.0 * area(opposite, a, b))
}

/// Flips `positions`/`triangles` to the intrinsic Delaunay triangulation of the same surface.
pub fn intrinsic_delaunay(
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
) -> Result<IntrinsicTriangulation, LaplacianError> {
    check_triangles(triangles, positions.len())?;
    // Halfedge h = 3t + c runs from corner c of triangle t to corner c+1.
    let halfedges = 3 * triangles.len();
    let mut origin = Vec::with_capacity(halfedges);
    let mut length = Vec::with_capacity(halfedges);
    for tri in triangles {
        for (c, &v) in tri.iter().enumerate() {
            let w = tri[(c + 1) % 3] as usize;
            origin.push(v);
            length.push(norm(sub(positions[w], positions[v as usize])));
        }
    }
    let next = |h: usize| 3 * (h / 3) + (h % 3 + 1) % 3;
    let mut directed: HashMap<(u32, u32), (usize, usize)> = HashMap::with_capacity(halfedges);
    for h in 0..halfedges {
        let entry = directed
            .entry((origin[h], origin[next(h)]))
            .or_insert((h, 0));
        entry.1 += 1;
    }
    let mut twin = vec![NONE; halfedges];
    for h in 0..halfedges {
        let (a, b) = (origin[h], origin[next(h)]);
        if let (Some(&(_, 1)), Some(&(reverse, 1))) = (directed.get(&(a, b)), directed.get(&(b, a)))
        {
            twin[h] = reverse;
        }
    }
    drop(directed);

    let mut stack: Vec<usize> = (0..halfedges)
        .filter(|&h| twin[h] != NONE && h < twin[h])
        .collect();
    let mut queued = vec![false; halfedges];
    for &h in &stack {
        queued[h] = true;
    }
    let cap = FLIPS_PER_EDGE * stack.len().max(1);
    let mut flips = 0;
    while let Some(h) = stack.pop() {
        queued[h] = false;
        let t = twin[h];
        if t == NONE || t / 3 == h / 3 {
            continue;
        }
        let (h1, t1) = (next(h), next(t));
        let (h2, t2) = (next(h1), next(t1));
        let (c, d) = (origin[h2], origin[t2]);
        let ab = length[h];
        let (bc, ca) = (length[h1], length[h2]);
        let (ad, db) = (length[t1], length[t2]);
        let opposite_angles = cot_opposite(ab, bc, ca) + cot_opposite(ab, ad, db);
        if opposite_angles >= -1e-10 || c == d || flips >= cap {
            continue;
        }
        // Lay the two triangles out flat on the edge a → b, c above and d below.
        let height_c = 2.0 * area(ab, bc, ca) / ab;
        let height_d = 2.0 * area(ab, ad, db) / ab;
        let x_c = (ab * ab + ca * ca - bc * bc) / (2.0 * ab);
        let x_d = (ab * ab + ad * ad - db * db) / (2.0 * ab);
        let cd = (x_c - x_d).hypot(height_c + height_d);
        if !(cd.is_finite() && cd > 0.0) {
            continue;
        }
        // Triangle of h becomes (d → c, c → a, a → d), that of t becomes (c → d, d → b, b → c).
        let outer = [twin[h2], twin[t1], twin[t2], twin[h1]];
        let outer_lengths = [ca, ad, db, bc];
        let slots = [h1, h2, t1, t2];
        let a = origin[h];
        let b = origin[t];
        origin[h] = d;
        origin[h1] = c;
        origin[h2] = a;
        origin[t] = c;
        origin[t1] = d;
        origin[t2] = b;
        length[h] = cd;
        length[t] = cd;
        for ((&slot, &across), &len) in slots.iter().zip(&outer).zip(&outer_lengths) {
            length[slot] = len;
            twin[slot] = across;
            if across != NONE {
                twin[across] = slot;
            }
        }
        flips += 1;
        for slot in slots {
            let across = twin[slot];
            if across == NONE {
                continue;
            }
            let key = slot.min(across);
            if !queued[key] {
                queued[key] = true;
                stack.push(key);
            }
        }
    }
    if flips >= cap {
        tracing::warn!(flips, "intrinsic Delaunay flips stopped at their cap");
    }
    let triangles: Vec<[u32; 3]> = (0..triangles.len())
        .map(|t| [origin[3 * t], origin[3 * t + 1], origin[3 * t + 2]])
        .collect();
    // Halfedge 3t + c is the edge opposite corner c + 2.
    let lengths: Vec<[f64; 3]> = (0..triangles.len())
        .map(|t| [length[3 * t + 1], length[3 * t + 2], length[3 * t]])
        .collect();
    tracing::debug!(
        triangles = triangles.len(),
        flips,
        "intrinsic Delaunay triangulation"
    );
    Ok(IntrinsicTriangulation {
        triangles,
        lengths,
        flips,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assemble;
    use diffsym_loader::procedural::grid;

    /// A planar grid of 1 × 0.5 cells (alternating diagonals), each row shifted `shear` cells
    /// to the right of the one below, so that about half its diagonals face obtuse angles.
    fn sheared_grid(nx: usize, ny: usize, shear: f64) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
        let (mut positions, triangles) = grid(nx, ny, nx as f64, 0.5 * ny as f64);
        for p in &mut positions {
            p[0] += 2.0 * shear * p[1];
        }
        (positions, triangles)
    }

    /// Off-diagonal entries (i, j) of L above `tolerance`: edges whose cotangent weight is
    /// negative.
    fn negative_weights(operators: &Operators, tolerance: f64) -> Vec<(usize, usize)> {
        let s = operators.stiffness.as_ref();
        (0..s.ncols())
            .flat_map(|j| {
                s.row_idx_of_col(j)
                    .zip(s.val_of_col(j))
                    .filter(move |&(i, &v)| i != j && v > tolerance)
                    .map(move |(i, _)| (i, j))
            })
            .collect()
    }

    #[test]
    fn flips_remove_every_negative_weight_and_keep_the_area() {
        let (p, t) = sheared_grid(8, 8, 1.5);
        let extrinsic = assemble(&p, &t).unwrap();
        assert!(
            extrinsic.negative_weight_edges > 20,
            "{}",
            extrinsic.negative_weight_edges
        );
        let intrinsic = intrinsic_delaunay(&p, &t).unwrap();
        assert!(intrinsic.flips > 0);
        let operators = intrinsic.operators(p.len()).unwrap();
        let rim = |v: usize| {
            let (i, j) = (v % 9, v / 9);
            i == 0 || i == 8 || j == 0 || j == 8
        };
        // Every interior edge is Delaunay (up to the flip tolerance); only a boundary edge,
        // which has one triangle and cannot flip, may keep an obtuse angle opposite it.
        let negative = negative_weights(&operators, 1e-10);
        assert!(
            negative.iter().all(|&(i, j)| rim(i) && rim(j)),
            "{negative:?}"
        );
        let before = negative_weights(&extrinsic, 1e-10);
        let before_rim = before.iter().filter(|&&(i, j)| rim(i) && rim(j)).count();
        // Measured: 64 entries (32 edges) inside before, none after.
        assert!(
            before.len() - before_rim >= 60,
            "{} inside of {}",
            before.len() - before_rim,
            before.len()
        );
        assert!((operators.input_area - extrinsic.input_area).abs() <= 1e-9 * extrinsic.input_area);
        let total: f64 = operators.mass.iter().sum();
        assert!((total - 1.0).abs() < 1e-12);
        // L·1 = 0 and symmetry.
        let s = operators.stiffness.as_ref();
        for j in 0..s.ncols() {
            let column: f64 = s.val_of_col(j).iter().sum();
            assert!(column.abs() < 1e-9, "column {j} sums to {column}");
        }
        // A flat domain stays flat: every flipped triangle's lengths close up in the plane, and
        // a linear function is still harmonic at interior vertices (L x = 0 away from the rim).
        let x: Vec<f64> = p.iter().map(|q| q[0]).collect();
        let mut lx = vec![0.0; p.len()];
        for (j, xj) in x.iter().enumerate() {
            for (i, &v) in s.row_idx_of_col(j).zip(s.val_of_col(j)) {
                lx[i] += v * xj;
            }
        }
        let worst = (0..p.len())
            .filter(|&v| !rim(v))
            .map(|v| lx[v].abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "L x = {worst} at an interior vertex");
    }

    #[test]
    fn a_delaunay_mesh_is_left_as_it_is() {
        let (p, t) = sheared_grid(6, 6, 0.0);
        let intrinsic = intrinsic_delaunay(&p, &t).unwrap();
        assert_eq!(intrinsic.flips, 0);
        assert_eq!(intrinsic.triangles, t);
        let a = assemble(&p, &t).unwrap();
        let b = intrinsic.operators(p.len()).unwrap();
        for (x, y) in a.mass.iter().zip(&b.mass) {
            assert!((x - y).abs() < 1e-12);
        }
    }

    #[test]
    fn layout_reproduces_the_lengths() {
        let (p, t) = sheared_grid(4, 4, 1.2);
        let intrinsic = intrinsic_delaunay(&p, &t).unwrap();
        for f in 0..intrinsic.triangles.len() {
            let q = intrinsic.layout(f);
            let d = |i: usize, j: usize| (q[i][0] - q[j][0]).hypot(q[i][1] - q[j][1]);
            let l = intrinsic.lengths[f];
            assert!((d(1, 2) - l[0]).abs() < 1e-12);
            assert!((d(2, 0) - l[1]).abs() < 1e-12);
            assert!((d(0, 1) - l[2]).abs() < 1e-12);
            assert!(q[2][1] > 0.0);
        }
    }

    #[test]
    fn kid01_keeps_negative_weights_only_on_its_boundary() {
        let Some(data) = diffsym_loader::shared_data_dir() else {
            eprintln!("skipped: no shared data (set DIFFSYM_DATA)");
            return;
        };
        let mesh = diffsym_loader::load_mesh(&data.join("shrec16/kid01.off")).unwrap();
        let extrinsic = assemble(&mesh.positions, &mesh.triangles).unwrap();
        let intrinsic = intrinsic_delaunay(&mesh.positions, &mesh.triangles).unwrap();
        let operators = intrinsic.operators(mesh.positions.len()).unwrap();
        let mut sides: HashMap<(usize, usize), usize> = HashMap::new();
        for t in &mesh.triangles {
            for c in 0..3 {
                let (a, b) = (t[c] as usize, t[(c + 1) % 3] as usize);
                *sides.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        let mut rim = vec![false; mesh.positions.len()];
        for (&(a, b), &count) in &sides {
            if count == 1 {
                rim[a] = true;
                rim[b] = true;
            }
        }
        let inside = negative_weights(&operators, 1e-10)
            .into_iter()
            .filter(|&(i, j)| !(rim[i] && rim[j]))
            .count();
        eprintln!(
            "kid01: {} negative-weight edges on its own operators, {} flips, {inside} inside after",
            extrinsic.negative_weight_edges, intrinsic.flips
        );
        // Measured: 4,557 edges of 25,765 before, 6,785 flips, and 2 edges (4 entries) left
        // inside: each is the shared side of two triangles on the same three vertices, whose
        // flip would make a self-loop, which this triangulation does not allow.
        assert!(extrinsic.negative_weight_edges > 4000);
        assert!(inside <= 4, "{inside}");
        assert!((operators.input_area - extrinsic.input_area).abs() < 1e-9 * extrinsic.input_area);
    }
}
