//! Asymmetric connectivity: one side of the shape is re-triangulated and the other is left as
//! it was, so a map that follows connectivity sees the two sides differently while the
//! surface itself does not change.
//!
//! The side is the open half space `normal · p > offset` through the vertex centroid. An edge
//! is split when both of its faces lie wholly on that side, with probability
//! [`RetriangulationParams::split_probability`], at a random fraction of its length in
//! [0.3, 0.7]: the new vertex lies on the old edge, so on both old faces. Each old face is then
//! re-triangulated inside its own plane (red-green refinement): one split edge gives two
//! faces; two give a corner and a quad whose diagonal is chosen at random (an in-plane edge
//! flip); three give four faces, or, at random, the same four with one inner edge flipped.
//! No face leaves its old triangle, so positions, area and topology are kept exactly (χ: each
//! split adds one vertex, three edges and two faces).

use rand::Rng;

use crate::PerturbError;
use crate::connectivity::{Connectivity, edge_key};

/// Which direction splits the shape into the side that is re-triangulated and the side that
/// is not.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum SideAxis {
    /// A coordinate axis: 0 = x, 1 = y, 2 = z.
    Coordinate(usize),
    /// A principal axis of the vertex positions: 0 = largest variance, 2 = smallest.
    Principal(usize),
    /// The direction a mirror symmetry moves points along: the principal axis of the
    /// differences between each vertex and its partner (needs the mirror map).
    Mirror,
}

impl std::str::FromStr for SideAxis {
    type Err = String;

    /// Parses `x`, `y`, `z`, `pca1` (largest variance) to `pca3`, or `mirror`.
    fn from_str(text: &str) -> Result<Self, String> {
        match text.to_ascii_lowercase().as_str() {
            "x" => Ok(SideAxis::Coordinate(0)),
            "y" => Ok(SideAxis::Coordinate(1)),
            "z" => Ok(SideAxis::Coordinate(2)),
            "pca1" => Ok(SideAxis::Principal(0)),
            "pca2" => Ok(SideAxis::Principal(1)),
            "pca3" => Ok(SideAxis::Principal(2)),
            "mirror" => Ok(SideAxis::Mirror),
            other => Err(format!(
                "unknown side axis {other:?} (x, y, z, pca1, pca2, pca3, mirror)"
            )),
        }
    }
}

/// Parameters of the one-sided re-triangulation.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RetriangulationParams {
    /// The axis whose positive half (through the centroid) is re-triangulated.
    pub side: SideAxis,
    /// Probability that an edge wholly on the side is split.
    pub split_probability: f64,
}

impl Default for RetriangulationParams {
    fn default() -> Self {
        Self {
            side: SideAxis::Principal(0),
            split_probability: 0.3,
        }
    }
}

/// What the re-triangulation did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Retriangulation {
    /// Unit normal of the side's half space.
    pub normal: [f64; 3],
    /// The half space is `normal · p > offset`.
    pub offset: f64,
    /// Edges split (one new vertex each).
    pub edges_split: usize,
    /// Faces wholly on the side, before and after.
    pub side_faces: [usize; 2],
}

/// A re-triangulated mesh: the old vertices first, unchanged, then the new ones.
pub(crate) struct Retriangulated {
    pub positions: Vec<[f64; 3]>,
    pub triangles: Vec<[u32; 3]>,
    /// For each new vertex (after the old ones), the nearer end of the edge it splits.
    pub nearest_old: Vec<u32>,
    pub report: Retriangulation,
}

/// The unit eigenvector of the largest eigenvalue's `rank`-th from the top of `Σ vᵢvᵢᵀ`, its
/// largest-magnitude component made positive so the choice is deterministic.
fn principal_direction(
    vectors: impl Iterator<Item = [f64; 3]>,
    rank: usize,
) -> Result<[f64; 3], PerturbError> {
    let mut scatter = faer::Mat::<f64>::zeros(3, 3);
    for v in vectors {
        for i in 0..3 {
            for j in 0..3 {
                scatter[(i, j)] += v[i] * v[j];
            }
        }
    }
    let eigen = scatter
        .self_adjoint_eigen(faer::Side::Lower)
        .map_err(|e| PerturbError::NoSide(format!("eigen-decomposition failed: {e:?}")))?;
    // faer returns eigenvalues in increasing order.
    let column = eigen.U().col(2 - rank.min(2));
    let mut direction = [column[0], column[1], column[2]];
    let largest = direction
        .iter()
        .copied()
        .max_by(|a, b| a.abs().total_cmp(&b.abs()))
        .unwrap_or(1.0);
    if largest < 0.0 {
        direction = direction.map(|x| -x);
    }
    Ok(direction)
}

/// The mean of the positions.
fn centroid(positions: &[[f64; 3]]) -> [f64; 3] {
    let n = positions.len().max(1) as f64;
    [0, 1, 2].map(|k| positions.iter().map(|p| p[k]).sum::<f64>() / n)
}

/// The side's unit normal for `axis`; `mirror` is needed for [`SideAxis::Mirror`].
pub(crate) fn side_normal(
    positions: &[[f64; 3]],
    axis: SideAxis,
    mirror: Option<&[Option<u32>]>,
) -> Result<[f64; 3], PerturbError> {
    match axis {
        SideAxis::Coordinate(k) if k < 3 => {
            let mut n = [0.0; 3];
            n[k] = 1.0;
            Ok(n)
        }
        SideAxis::Coordinate(k) => Err(PerturbError::NoSide(format!(
            "coordinate axis {k} (expected 0, 1 or 2)"
        ))),
        SideAxis::Principal(rank) => {
            let c = centroid(positions);
            principal_direction(
                positions
                    .iter()
                    .map(|p| [p[0] - c[0], p[1] - c[1], p[2] - c[2]]),
                rank,
            )
        }
        SideAxis::Mirror => {
            let mirror = mirror.ok_or_else(|| {
                PerturbError::NoSide("the mirror axis needs a symmetry ground truth".into())
            })?;
            let differences = mirror.iter().enumerate().filter_map(|(v, partner)| {
                let (p, q) = (positions.get(v)?, positions.get((*partner)? as usize)?);
                Some([p[0] - q[0], p[1] - q[1], p[2] - q[2]])
            });
            principal_direction(differences, 0)
        }
    }
}

/// Re-triangulates the faces wholly on the positive side of `normal` (module docs).
pub(crate) fn retriangulate(
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
    normal: [f64; 3],
    split_probability: f64,
    rng: &mut impl Rng,
) -> Retriangulated {
    let c = centroid(positions);
    let offset = normal[0] * c[0] + normal[1] * c[1] + normal[2] * c[2];
    let on_side: Vec<bool> = positions
        .iter()
        .map(|p| normal[0] * p[0] + normal[1] * p[1] + normal[2] * p[2] > offset)
        .collect();
    let face_on_side: Vec<bool> = triangles
        .iter()
        .map(|t| t.iter().all(|&v| on_side[v as usize]))
        .collect();
    let connectivity = Connectivity::build(positions.len(), triangles);
    let mut edges: Vec<(u32, u32)> = connectivity
        .edge_faces
        .iter()
        .filter(|(_, faces)| faces.len() == 2 && faces.iter().all(|&f| face_on_side[f as usize]))
        .map(|(&edge, _)| edge)
        .collect();
    edges.sort_unstable();
    let mut new_positions = positions.to_vec();
    let mut nearest_old = Vec::new();
    let mut split_vertex: std::collections::HashMap<(u32, u32), u32> =
        std::collections::HashMap::new();
    for (a, b) in edges {
        if !rng.random_bool(split_probability) {
            continue;
        }
        let t: f64 = rng.random_range(0.3..0.7);
        let (p, q) = (positions[a as usize], positions[b as usize]);
        split_vertex.insert((a, b), new_positions.len() as u32);
        new_positions.push([0, 1, 2].map(|k| p[k] + t * (q[k] - p[k])));
        nearest_old.push(if t < 0.5 { a } else { b });
    }
    let mut new_triangles = Vec::with_capacity(triangles.len() + 2 * split_vertex.len());
    for t in triangles {
        let split = [0, 1, 2].map(|c| split_vertex.get(&edge_key(t[c], t[(c + 1) % 3])).copied());
        new_triangles.extend(refine_face(*t, split, rng));
    }
    let side_after = new_triangles
        .iter()
        .filter(|t| {
            t.iter()
                .all(|&v| (v as usize) >= positions.len() || on_side[v as usize])
        })
        .count();
    let report = Retriangulation {
        normal,
        offset,
        edges_split: split_vertex.len(),
        side_faces: [face_on_side.iter().filter(|&&s| s).count(), side_after],
    };
    tracing::debug!(edges_split = report.edges_split, side_faces = ?report.side_faces, "re-triangulated one side");
    Retriangulated {
        positions: new_positions,
        triangles: new_triangles,
        nearest_old,
        report,
    }
}

/// The faces replacing face `t` given the vertex splitting each edge `t[c]–t[c+1]`, in `t`'s
/// orientation (module docs: one, two or three split edges).
fn refine_face(t: [u32; 3], split: [Option<u32>; 3], rng: &mut impl Rng) -> Vec<[u32; 3]> {
    let count = split.iter().flatten().count();
    // Rotate so the split edges come first: (a, b) split for one; (a, b), (b, c) for two.
    let rotation = match count {
        1 => split.iter().position(Option::is_some).unwrap_or(0),
        2 => split
            .iter()
            .position(Option::is_none)
            .map_or(0, |c| (c + 1) % 3),
        _ => rng.random_range(0..3),
    };
    let [a, b, c] = [0, 1, 2].map(|k| t[(rotation + k) % 3]);
    let [m1, m2, m3] = [0, 1, 2].map(|k| split[(rotation + k) % 3]);
    match (m1, m2, m3) {
        (Some(m), None, None) => vec![[a, m, c], [m, b, c]],
        (Some(m1), Some(m2), None) => {
            let corner = [m1, b, m2];
            if rng.random_bool(0.5) {
                vec![corner, [a, m1, m2], [a, m2, c]]
            } else {
                vec![corner, [a, m1, c], [m1, m2, c]]
            }
        }
        (Some(m1), Some(m2), Some(m3)) => {
            if rng.random_bool(0.5) {
                vec![[a, m1, m3], [m1, b, m2], [m3, m2, c], [m1, m2, m3]]
            } else {
                // The inner edge m1–m2 flipped to b–m3 (the quad m1, b, m2, m3 is convex).
                vec![[a, m1, m3], [m1, b, m3], [b, m2, m3], [m3, m2, c]]
            }
        }
        _ => vec![t],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn area(p: &[[f64; 3]], t: &[u32; 3]) -> f64 {
        let [a, b, c] = t.map(|v| p[v as usize]);
        let (u, w) = ([b[0] - a[0], b[1] - a[1]], [c[0] - a[0], c[1] - a[1]]);
        0.5 * (u[0] * w[1] - u[1] * w[0])
    }

    #[test]
    fn principal_and_mirror_sides_find_the_long_axis_and_the_mirror_direction() {
        // Points on a box 4 × 2 × 1, mirrored pairwise across x = 0.
        let positions: Vec<[f64; 3]> = (0..8)
            .map(|k| {
                let sign = |bit: u32| if k >> bit & 1 == 1 { 1.0 } else { -1.0 };
                [sign(0), 2.0 * sign(1), 0.5 * sign(2)]
            })
            .collect();
        let mirror: Vec<Option<u32>> = (0..8u32).map(|k| Some(k ^ 1)).collect();
        let close = |n: [f64; 3], e: [f64; 3]| (0..3).all(|k| (n[k] - e[k]).abs() < 1e-12);
        let long = side_normal(&positions, SideAxis::Principal(0), None).unwrap();
        assert!(close(long, [0.0, 1.0, 0.0]), "{long:?}");
        let short = side_normal(&positions, SideAxis::Principal(2), None).unwrap();
        assert!(close(short, [0.0, 0.0, 1.0]), "{short:?}");
        let across = side_normal(&positions, SideAxis::Mirror, Some(&mirror)).unwrap();
        assert!(close(across, [1.0, 0.0, 0.0]), "{across:?}");
        assert!(matches!(
            side_normal(&positions, SideAxis::Mirror, None),
            Err(PerturbError::NoSide(_))
        ));
        assert_eq!("pca2".parse::<SideAxis>(), Ok(SideAxis::Principal(1)));
        assert!("w".parse::<SideAxis>().is_err());
    }

    #[test]
    fn every_refinement_of_a_face_tiles_it_with_positive_faces() {
        let mut positions = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.2, 1.0, 0.0]];
        let mids = [(0, 1, 0.4), (1, 2, 0.6), (2, 0, 0.5)];
        for &(i, j, s) in &mids {
            let (p, q): ([f64; 3], [f64; 3]) = (positions[i], positions[j]);
            positions.push([0, 1, 2].map(|k| p[k] + s * (q[k] - p[k])));
        }
        let whole = area(&positions, &[0, 1, 2]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for mask in 1..8u32 {
            let split = [0, 1, 2].map(|c| (mask >> c & 1 == 1).then_some(3 + c as u32));
            for _ in 0..4 {
                let faces = refine_face([0, 1, 2], split, &mut rng);
                assert_eq!(faces.len(), 1 + mask.count_ones() as usize);
                let areas: Vec<f64> = faces.iter().map(|f| area(&positions, f)).collect();
                assert!(areas.iter().all(|&x| x > 0.02), "mask {mask}: {areas:?}");
                let total: f64 = areas.iter().sum();
                assert!(
                    (total - whole).abs() < 1e-15,
                    "mask {mask}: {total} vs {whole}"
                );
            }
        }
    }
}
