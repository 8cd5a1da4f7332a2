//! Islands of a vertex map regrown from their rims: a patch of vertices whose images agree
//! with each other but not with the images around the patch is placed again, vertex by
//! vertex inwards from its rim, from the images of its neighbours outside it.
//!
//! A reflection is an isometry, so it keeps the distance between two neighbours; where a map
//! sends two neighbours far apart, it is torn there. The tears cut the mesh into pieces on
//! each of which the map is continuous. The largest piece is the body of the map; a small
//! piece beside it is an island: the placement put a whole patch somewhere else (measured on
//! david1: 295 vertices of a hand sent 0.52·√area from their true partners, a third of the
//! map's error), where nothing local, such as [`crate::settle`], can reach. An island is
//! kept regrown only where that cuts its local stress (the settle's, over the island's
//! vertices) by [`REGROW_GAIN`] or more: a piece torn off by a true change of the shape
//! between the two sides, or a correct piece beside a wrong rim, gains far less.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use crate::Surface;
use crate::settle::{SecondRings, chord};

/// An edge is torn where its ends' images lie further apart than this many times the edge's
/// length plus the mesh's median edge length. The added median lets images a ring or two off
/// their true places pass: only a tear many edges long cuts.
pub const TEAR_STRETCH: f64 = 2.0;

/// Largest island regrown, as a fraction of the vertices: a larger piece is a part of the
/// map in its own right (a limb the map swapped whole), not a stray patch.
pub const MAX_ISLAND_FRACTION: f64 = 0.1;

/// Least factor by which the regrown island's local stress must fall below its stress as
/// placed for the regrowth to be kept. Measured on the table-1 maps of the 27 shared meshes
/// and the 12 glued TOSCA copies (both metrics, 2,139 islands, Euclidean error to the true
/// partners summed over the island's vertices, in units of √area): keeping every regrowth
/// that lowers the stress at all gains 2,022 and loses 255 (a correct hand of david1 beside a
/// wrong wrist: 17); a factor of 10 keeps 1,331 of them, gaining 1,946 and losing 20; a
/// factor of 20 gains only 503.
pub const REGROW_GAIN: f64 = 10.0;

/// What [`regrow_islands`] did.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Regrown {
    /// Islands that were regrown and kept.
    pub islands: usize,
    /// Islands regrown and left as they were, their stress not cut by [`REGROW_GAIN`].
    pub declined: usize,
    /// The vertices of the kept islands, ascending.
    pub vertices: Vec<u32>,
}

/// Regrows the islands of `image_vertex` on the mesh `surface` with vertex `positions`.
/// The pieces are those of the mesh's edges not torn ([`TEAR_STRETCH`]); an island is a piece
/// other than the largest, of at most [`MAX_ISLAND_FRACTION`] of the vertices, and the largest
/// piece anchors. Vertices snapped onto the triangulation's own symmetry are not exempt: a
/// snap can be wrong as a whole patch (measured with them exempt: david1 kept its wrong hand,
/// mean Euclidean error 0.0050·√area against 0.0020 with them regrown). An island with a vertex
/// next to an anchored one is regrown (larger islands first): the unplaced vertex with the
/// most anchored neighbours takes, among the images of those neighbours and their second
/// rings, the image c that minimises Σ_u (|x_c − x_f(u)| − |x_v − x_u|)² over the anchored
/// u of its own second ring, and is anchored; until every vertex of the island is placed.
/// The regrowth is kept where it cuts the island's local stress by [`REGROW_GAIN`], and a
/// kept island anchors the ones beyond it.
pub fn regrow_islands(
    surface: &Surface,
    positions: &[[f64; 3]],
    image_vertex: &mut [u32],
) -> Regrown {
    let n = image_vertex.len();
    if n == 0 || positions.len() != n || image_vertex.iter().any(|&w| w as usize >= n) {
        return Regrown::default();
    }
    let chord = |a: u32, b: u32| chord(positions, a, b);
    let neighbours: Vec<Vec<u32>> = (0..n as u32)
        .map(|v| {
            let mut ring: Vec<u32> = surface.neighbours(v).filter(|&u| u != v).collect();
            ring.sort_unstable();
            ring
        })
        .collect();
    let pieces = Pieces::of(&neighbours, image_vertex, &chord);
    let Some(body) = pieces.largest() else {
        return Regrown::default();
    };
    let rings = SecondRings::new(surface, n);
    let mut anchored: Vec<bool> = pieces.label.iter().map(|&piece| piece == body).collect();
    let mut islands: Vec<Vec<u32>> = pieces
        .members()
        .into_iter()
        .enumerate()
        .filter(|&(piece, ref members)| {
            piece as u32 != body && members.len() as f64 <= MAX_ISLAND_FRACTION * n as f64
        })
        .map(|(_, members)| members)
        .collect();
    islands.sort_by_key(|members| (Reverse(members.len()), members[0]));
    let mut island_of = vec![u32::MAX; n];
    for (i, members) in islands.iter().enumerate() {
        for &v in members {
            island_of[v as usize] = i as u32;
        }
    }
    // The islands next to an anchored vertex, the first in `islands`' order (larger first)
    // on top; an island joins once, when it first touches an anchored vertex.
    let mut queued = vec![false; islands.len()];
    let mut ready: BinaryHeap<Reverse<u32>> = BinaryHeap::new();
    for (i, members) in islands.iter().enumerate() {
        if members.iter().any(|&v| touches(&neighbours, &anchored, v)) {
            queued[i] = true;
            ready.push(Reverse(i as u32));
        }
    }
    // The local stress of v under `map`: the settle's, over v's whole second ring.
    let stress_of = |map: &[u32], v: u32| -> f64 {
        rings
            .of(v)
            .iter()
            .map(|&u| (chord(map[v as usize], map[u as usize]) - chord(v, u)).powi(2))
            .sum()
    };
    let anchored_around = |anchored: &[bool], v: u32| {
        neighbours[v as usize]
            .iter()
            .filter(|&&u| anchored[u as usize])
            .count()
    };
    let mut trial = image_vertex.to_vec();
    let mut done = Regrown::default();
    let mut candidates: Vec<u32> = Vec::new();
    while let Some(Reverse(next)) = ready.pop() {
        let island = std::mem::take(&mut islands[next as usize]);
        let before: f64 = island.iter().map(|&v| stress_of(image_vertex, v)).sum();
        // Inwards from the rim: the vertex with the most anchored neighbours first.
        let mut queue: BinaryHeap<(usize, Reverse<u32>)> = island
            .iter()
            .filter(|&&v| touches(&neighbours, &anchored, v))
            .map(|&v| (anchored_around(&anchored, v), Reverse(v)))
            .collect();
        while let Some((_, Reverse(v))) = queue.pop() {
            if anchored[v as usize] {
                continue;
            }
            candidates.clear();
            for &u in neighbours[v as usize]
                .iter()
                .filter(|&&u| anchored[u as usize])
            {
                let image = trial[u as usize];
                candidates.push(image);
                candidates.extend_from_slice(rings.of(image));
            }
            candidates.sort_unstable();
            candidates.dedup();
            let ring = rings.of(v);
            let stress = |c: u32| -> f64 {
                ring.iter()
                    .filter(|&&u| anchored[u as usize])
                    .map(|&u| (chord(c, trial[u as usize]) - chord(v, u)).powi(2))
                    .sum()
            };
            let mut best = (f64::INFINITY, trial[v as usize]);
            for &c in &candidates {
                let s = stress(c);
                if s < best.0 {
                    best = (s, c);
                }
            }
            trial[v as usize] = best.1;
            anchored[v as usize] = true;
            for &w in &neighbours[v as usize] {
                if !anchored[w as usize] && pieces.label[w as usize] == pieces.label[v as usize] {
                    queue.push((anchored_around(&anchored, w), Reverse(w)));
                }
            }
        }
        let after: f64 = island.iter().map(|&v| stress_of(&trial, v)).sum();
        let kept = after * REGROW_GAIN < before;
        if kept {
            for &v in &island {
                image_vertex[v as usize] = trial[v as usize];
            }
            done.islands += 1;
            done.vertices.extend_from_slice(&island);
            for &w in island.iter().flat_map(|&v| &neighbours[v as usize]) {
                let j = island_of[w as usize];
                if j != u32::MAX && !queued[j as usize] {
                    queued[j as usize] = true;
                    ready.push(Reverse(j));
                }
            }
        } else {
            for &v in &island {
                trial[v as usize] = image_vertex[v as usize];
                anchored[v as usize] = false;
            }
            done.declined += 1;
        }
        tracing::trace!(
            vertices = island.len(),
            before,
            after,
            kept,
            "island regrown"
        );
    }
    done.vertices.sort_unstable();
    tracing::debug!(
        islands = done.islands,
        declined = done.declined,
        vertices = done.vertices.len(),
        "islands of the vertex map regrown"
    );
    done
}

/// Whether `v` has an anchored neighbour.
fn touches(neighbours: &[Vec<u32>], anchored: &[bool], v: u32) -> bool {
    neighbours[v as usize].iter().any(|&u| anchored[u as usize])
}

/// The pieces of a mesh on which a vertex map is continuous: the components of the edges it
/// does not tear ([`TEAR_STRETCH`]).
struct Pieces {
    /// Per vertex, its piece (0-based, dense).
    label: Vec<u32>,
    /// Vertices per piece.
    sizes: Vec<usize>,
}

impl Pieces {
    fn of(neighbours: &[Vec<u32>], image_vertex: &[u32], chord: &impl Fn(u32, u32) -> f64) -> Self {
        let n = neighbours.len();
        let mut lengths: Vec<f64> = neighbours
            .iter()
            .enumerate()
            .flat_map(|(v, ring)| {
                ring.iter()
                    .filter(move |&&u| (u as usize) > v)
                    .map(move |&u| chord(v as u32, u))
            })
            .collect();
        let median = if lengths.is_empty() {
            0.0
        } else {
            let middle = lengths.len() / 2;
            *lengths.select_nth_unstable_by(middle, f64::total_cmp).1
        };
        let mut parent: Vec<u32> = (0..n as u32).collect();
        fn root(parent: &mut [u32], mut v: u32) -> u32 {
            while parent[v as usize] != v {
                let up = parent[parent[v as usize] as usize];
                parent[v as usize] = up;
                v = up;
            }
            v
        }
        for (v, ring) in neighbours.iter().enumerate() {
            let v = v as u32;
            for &u in ring.iter().filter(|&&u| u > v) {
                let stretch = chord(image_vertex[v as usize], image_vertex[u as usize]);
                if stretch <= TEAR_STRETCH * (chord(v, u) + median) {
                    let (a, b) = (root(&mut parent, v), root(&mut parent, u));
                    if a != b {
                        parent[a.max(b) as usize] = a.min(b);
                    }
                }
            }
        }
        let mut label = vec![u32::MAX; n];
        let mut sizes = Vec::new();
        let mut of_root = vec![u32::MAX; n];
        for v in 0..n as u32 {
            let r = root(&mut parent, v) as usize;
            if of_root[r] == u32::MAX {
                of_root[r] = sizes.len() as u32;
                sizes.push(0);
            }
            label[v as usize] = of_root[r];
            sizes[of_root[r] as usize] += 1;
        }
        Self { label, sizes }
    }

    /// The largest piece (the first of the largest where several tie).
    fn largest(&self) -> Option<u32> {
        let most = *self.sizes.iter().max()?;
        self.sizes.iter().position(|&s| s == most).map(|p| p as u32)
    }

    /// Each piece's vertices, ascending.
    fn members(&self) -> Vec<Vec<u32>> {
        let mut members: Vec<Vec<u32>> =
            self.sizes.iter().map(|&s| Vec::with_capacity(s)).collect();
        for (v, &piece) in self.label.iter().enumerate() {
            members[piece as usize].push(v as u32);
        }
        members
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::settle::tests::grid;

    /// The mirror x ↦ side − 1 − x of a `side`-grid.
    fn mirror(side: u32) -> Vec<u32> {
        (0..side * side)
            .map(|v| (v / side) * side + (side - 1 - v % side))
            .collect()
    }

    /// A 3 × 3 patch of the mirror map moved whole, 6 cells along y, is an island: it is
    /// regrown onto the mirror exactly, and nothing else moves.
    #[test]
    fn a_patch_placed_elsewhere_is_regrown_onto_the_mirror() {
        let side = 16;
        let (positions, triangles) = grid(side);
        let surface = Surface::new(positions.len(), &triangles);
        let truth = mirror(side);
        let mut images = truth.clone();
        let mut patch = Vec::new();
        for y in 5..8 {
            for x in 9..12 {
                let v = y * side + x;
                images[v as usize] = truth[v as usize] + 6 * side;
                patch.push(v);
            }
        }
        let done = regrow_islands(&surface, &positions, &mut images);
        assert_eq!(done.islands, 1, "{done:?}");
        patch.sort_unstable();
        assert_eq!(done.vertices, patch);
        assert_eq!(
            images, truth,
            "the patch back on the mirror, the rest as it was"
        );
    }

    /// A map without tears has no islands, and nothing moves.
    #[test]
    fn an_untorn_map_stays() {
        let side = 12;
        let (positions, triangles) = grid(side);
        let surface = Surface::new(positions.len(), &triangles);
        let truth = mirror(side);
        let mut images = truth.clone();
        assert_eq!(
            regrow_islands(&surface, &positions, &mut images),
            Regrown::default()
        );
        assert_eq!(images, truth);
    }

    /// A 6 × 6 patch moved whole (36 of 256 vertices, above [`MAX_ISLAND_FRACTION`]) is a
    /// piece of its own, not an island: it stays.
    #[test]
    fn a_piece_larger_than_an_island_stays() {
        let side = 16;
        let (positions, triangles) = grid(side);
        let surface = Surface::new(positions.len(), &triangles);
        let truth = mirror(side);
        let mut images = truth.clone();
        for y in 1..7 {
            for x in 4..10 {
                let v = (y * side + x) as usize;
                images[v] = truth[v] + 8 * side;
            }
        }
        let placed = images.clone();
        let done = regrow_islands(&surface, &positions, &mut images);
        assert_eq!(done, Regrown::default());
        assert_eq!(images, placed);
    }
}
