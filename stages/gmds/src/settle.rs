//! The free vertices of a vertex map settled locally: each moves, within the second ring of
//! the image it was placed at, to the vertex that best keeps its distances to its own second
//! ring's images, sweep after sweep, the fixed (snapped) vertices as anchors.
//!
//! A functional map places a vertex only as finely as the eigenbasis resolves it: on
//! centaur2, whose triangulation has no symmetric counterpart on 36 % of it (so the snap
//! leaves those free), a quarter of the vertices lay more than an edge from their true
//! partners and a sixth more than two. A reflection is an isometry, so near every vertex it
//! keeps the lengths between neighbours; within two rings the chord stands for the geodesic.
//! Why a vertex stays within two rings of where it was placed: a patch of free vertices with
//! few anchors can otherwise slide as a whole at little cost in local stress (measured with
//! the candidates around the current image instead: an arm of david2 slid 0.15·√area, its
//! mean error to the true partners 0.0038 → 0.0063·√area).

use crate::Surface;

/// Most sweeps over the free vertices. Measured: on kid03 and horse1 each sweep moved about a
/// third as many vertices as the one before and none by the 8th-9th; on david1's glued copy
/// (52,549 vertices) 12-89 of 2,000-5,000 free vertices still moved in the 16th.
pub const SETTLE_SWEEPS: usize = 16;

/// Settles the free vertices (not `fixed`) of `image_vertex` on the mesh `surface` with
/// vertex `positions`: each free vertex v, in index order, takes the image c among its image
/// and that image's second ring that minimises Σ_u (|x_c − x_f(u)| − |x_v − x_u|)² over
/// u in the second ring of v (a local stress, eq. 22 with chords for geodesics), until a
/// sweep moves none or after [`SETTLE_SWEEPS`]. Returns how many moves were made.
pub fn settle_free_vertices(
    surface: &Surface,
    positions: &[[f64; 3]],
    image_vertex: &mut [u32],
    fixed: &[bool],
) -> usize {
    let n = image_vertex.len();
    if positions.len() != n || fixed.len() != n || image_vertex.iter().any(|&w| w as usize >= n) {
        return 0;
    }
    let rings = SecondRings::new(surface, n);
    let chord = |a: u32, b: u32| chord(positions, a, b);
    let free: Vec<u32> = (0..n as u32).filter(|&v| !fixed[v as usize]).collect();
    let placed = image_vertex.to_vec();
    let mut lengths: Vec<f64> = Vec::new();
    let mut moves = 0;
    for sweep in 0..SETTLE_SWEEPS {
        let mut moved = 0;
        for &v in &free {
            let ring = rings.of(v);
            if ring.is_empty() {
                continue;
            }
            lengths.clear();
            lengths.extend(ring.iter().map(|&u| chord(v, u)));
            let stress = |c: u32| -> f64 {
                ring.iter()
                    .zip(&lengths)
                    .map(|(&u, &length)| (chord(c, image_vertex[u as usize]) - length).powi(2))
                    .sum()
            };
            let current = image_vertex[v as usize];
            let placed = placed[v as usize];
            let mut best = (stress(current), current);
            for &c in std::iter::once(&placed).chain(rings.of(placed)) {
                let s = stress(c);
                if s < best.0 {
                    best = (s, c);
                }
            }
            if best.1 != current {
                image_vertex[v as usize] = best.1;
                moved += 1;
            }
        }
        tracing::trace!(sweep, moved, "settled free vertices");
        moves += moved;
        if moved == 0 {
            break;
        }
    }
    tracing::debug!(free = free.len(), moves, "free vertices settled");
    moves
}

/// The straight distance between vertices `a` and `b` at `positions`: within two rings it
/// stands for the geodesic one.
pub(crate) fn chord(positions: &[[f64; 3]], a: u32, b: u32) -> f64 {
    let (p, q) = (positions[a as usize], positions[b as usize]);
    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
}

/// Every vertex's second ring (the vertices within two edges, itself left out), flat.
pub(crate) struct SecondRings {
    /// Where each vertex's ring starts in `vertices` (n + 1 entries).
    starts: Vec<usize>,
    /// The rings, one after another, each sorted.
    vertices: Vec<u32>,
}

impl SecondRings {
    pub(crate) fn new(surface: &Surface, n: usize) -> Self {
        let mut starts = Vec::with_capacity(n + 1);
        let mut vertices = Vec::with_capacity(n * 20);
        starts.push(0);
        let mut ring: Vec<u32> = Vec::new();
        for v in 0..n as u32 {
            ring.clear();
            for u in surface.neighbours(v) {
                ring.push(u);
                ring.extend(surface.neighbours(u));
            }
            ring.sort_unstable();
            ring.dedup();
            ring.retain(|&u| u != v);
            vertices.extend_from_slice(&ring);
            starts.push(vertices.len());
        }
        Self { starts, vertices }
    }

    pub(crate) fn of(&self, v: u32) -> &[u32] {
        let v = v as usize;
        &self.vertices[self.starts[v]..self.starts[v + 1]]
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A flat grid of `side` × `side` vertices, unit spacing, two triangles a cell.
    pub(crate) fn grid(side: u32) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
        let positions = (0..side * side)
            .map(|i| [(i % side) as f64, (i / side) as f64, 0.0])
            .collect();
        let mut triangles = Vec::new();
        for y in 0..side - 1 {
            for x in 0..side - 1 {
                let v = y * side + x;
                triangles.push([v, v + 1, v + side + 1]);
                triangles.push([v, v + side + 1, v + side]);
            }
        }
        (positions, triangles)
    }

    /// The mirror x ↦ side − 1 − x of a grid is exact on its vertices; with a block of free
    /// vertices sent one to two edges off, settling brings every one back.
    #[test]
    fn free_vertices_off_the_mirror_settle_onto_it() {
        let side = 12;
        let (positions, triangles) = grid(side);
        let surface = Surface::new(positions.len(), &triangles);
        let mirror = |v: u32| (v / side) * side + (side - 1 - v % side);
        let truth: Vec<u32> = (0..side * side).map(mirror).collect();
        let mut images = truth.clone();
        let mut fixed = vec![true; images.len()];
        for y in 4..8 {
            for x in 3..7 {
                let v = (y * side + x) as usize;
                fixed[v] = false;
                // One or two edges off, in x or y.
                images[v] = truth[v] + if (x + y) % 2 == 0 { side } else { 1 };
                if x == 5 {
                    images[v] = truth[v] - 2;
                }
            }
        }
        let off = images.iter().zip(&truth).filter(|(a, b)| a != b).count();
        assert_eq!(off, 16);
        let moves = settle_free_vertices(&surface, &positions, &mut images, &fixed);
        assert!(moves >= 16, "{moves} moves");
        assert_eq!(images, truth, "every free vertex back on the mirror");
    }

    /// Fixed vertices never move, and a map that is already the mirror stays.
    #[test]
    fn fixed_vertices_and_an_exact_map_stay() {
        let side = 8;
        let (positions, triangles) = grid(side);
        let surface = Surface::new(positions.len(), &triangles);
        let truth: Vec<u32> = (0..side * side)
            .map(|v| (v / side) * side + (side - 1 - v % side))
            .collect();
        let mut images = truth.clone();
        let none_fixed = vec![false; images.len()];
        assert_eq!(
            settle_free_vertices(&surface, &positions, &mut images, &none_fixed),
            0
        );
        assert_eq!(images, truth);
        let mut shifted = truth.clone();
        shifted[20] = truth[21];
        let fixed = vec![true; images.len()];
        assert_eq!(
            settle_free_vertices(&surface, &positions, &mut shifted, &fixed),
            0
        );
        assert_eq!(shifted[20], truth[21]);
    }
}
