//! The free vertices of a vertex map placed by the local rigid motion of their anchors: each
//! free vertex goes where the motion that best carries the fixed (snapped) vertices around it
//! onto their images carries it.
//!
//! A reflection is an isometry, and over a small enough piece of a bent shape an isometry is
//! a rigid motion (rotation or reflection, and a shift) of space. Where the snap fixed most of
//! a neighbourhood, the fixed vertices pin that motion down far more finely than a functional
//! map on a truncated eigenbasis places a vertex. Measured on SHREC'16 kid08, whose lips are
//! glued and re-triangulated unlike each other: a functional placement left the free vertices
//! of the mouth 0.014·√area from their true partners on average (half the map's error), which
//! the local stress of [`crate::settle`], moving a vertex two rings at most, cannot undo.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use faer::Mat;

use crate::Surface;
use crate::settle::chord;

/// Radius of the neighbourhood whose fixed vertices set a free vertex's motion, in units of
/// √area (surface distance along the edges). Measured on kid08's placed map with every fixed
/// vertex within the radius as an anchor (a prototype of this fit, before the nearest
/// [`NEAREST_ANCHORS`] and the misfit bound), mean Euclidean error to the true partners over
/// every vertex, in √area (0.0018 as placed): 0.05 gave 0.00103, 0.10 gave 0.00059 and 0.15
/// gave 0.00068.
pub const ANCHOR_RADIUS: f64 = 0.1;

/// Fewest fixed vertices in the neighbourhood for the motion to be fitted: a rigid motion has
/// six degrees of freedom, and the anchors of a strip one or two rings wide are nearly
/// collinear.
pub const MIN_ANCHORS: usize = 8;

/// Fixed vertices, nearest first, whose motion places a free vertex: enough to pin a rigid
/// motion down on a curved patch, few enough that the patch stays small where the snap fixed
/// most vertices.
pub const NEAREST_ANCHORS: usize = 24;

/// Largest misfit of the fitted motion on its anchors, in median edge lengths, for it to
/// place the free vertex: half an edge, so that the motion tells a vertex from its
/// neighbours. A patch bent between its anchors (a joint, a free region so wide that the
/// nearest anchors lie across it) is no rigid motion, and keeps its image. Measured on table
/// 1's GMDS maps (diffusion metric, d_C): a tolerance of one edge took kid07 to 0.00128 and
/// kid12 to 0.00275 but centaur2's clean and glued maps from 0.00537 and 0.00824 to 0.00546
/// and 0.00847; half an edge took them to 0.00529 and 0.00829, kid07 to 0.00140, kid12 to
/// 0.00280.
pub const FIT_TOLERANCE: f64 = 0.5;

/// How far from its current image a free vertex may move, in rings: as far as a functional
/// placement's errors reach on the glued kids (a few edges), and no further, so that the
/// motion of a neighbourhood bent since cannot throw the vertex onto a part nearby in space.
pub const CANDIDATE_RINGS: usize = 8;

/// Most windows of [`CANDIDATE_RINGS`] a free vertex walks through towards its anchors' image
/// of it. Measured with every fixed vertex within the radius as an anchor, table 1's GMDS maps
/// (d_C, diffusion / geodesic): one window left kid07 at 0.00150 / 0.00143, four took it to
/// 0.00141 / 0.00141 (kid08 and kid11 the same to 0.00001; kid12 0.00329 → 0.00344 in both).
pub const ANCHOR_WALKS: usize = 4;

/// Places each free vertex of `image_vertex` (those not `fixed`) on the mesh `surface` with
/// vertex `positions` by its anchors: its [`NEAREST_ANCHORS`] nearest fixed vertices along
/// the edges within [`ANCHOR_RADIUS`]·√area, weighted by exp(−(2d/D)²) of their distance d
/// (D the farthest one's). The rigid motion (an orthogonal map and a shift, reflections
/// included) that carries them nearest their images in the least squares sense (weighted
/// Kabsch fit) moves the free vertex to a point in space; where the motion carries the
/// anchors to within [`FIT_TOLERANCE`] median edges of their images (root mean square), the
/// vertex walks, at most [`ANCHOR_WALKS`] times, to the vertex nearest that point within
/// [`CANDIDATE_RINGS`] of its current image. A vertex with fewer than [`MIN_ANCHORS`]
/// anchors, or a larger misfit, keeps its image. Every free vertex is placed from the fixed
/// ones alone, so the order does not matter. Returns how many images changed.
pub fn place_by_anchors(
    surface: &Surface,
    positions: &[[f64; 3]],
    image_vertex: &mut [u32],
    fixed: &[bool],
) -> usize {
    let n = image_vertex.len();
    if positions.len() != n || fixed.len() != n || image_vertex.iter().any(|&w| w as usize >= n) {
        return 0;
    }
    if !fixed.iter().any(|&f| f) {
        return 0;
    }
    let radius = ANCHOR_RADIUS * surface_area(surface, positions).sqrt();
    let tolerance = FIT_TOLERANCE * median_edge(surface, positions);
    let mut ball = Ball::new(n);
    let mut rings = Rings::new(n);
    let images = image_vertex.to_vec();
    let mut anchors: Vec<(u32, f64)> = Vec::new();
    let mut targets: Vec<(u32, [f64; 3])> = Vec::new();
    let (mut few, mut loose) = (0usize, 0usize);
    // A vertex with no fixed vertex within the radius has none to fit: the one search from
    // every fixed vertex at once spares it a whole ball (on david1, whose glued copy's snap
    // leaves most of the body free, these were most of the cost). The margin keeps a vertex
    // whose only anchors lie at the radius, up to rounding.
    let nearest_fixed = ball.distances_to(surface, positions, fixed, radius);
    for v in (0..n as u32).filter(|&v| !fixed[v as usize]) {
        if nearest_fixed[v as usize] > radius * (1.0 + 1e-9) {
            few += 1;
            continue;
        }
        anchors.clear();
        ball.grow(surface, positions, v, radius, |u, d| {
            if fixed[u as usize] {
                anchors.push((u, d));
            }
            anchors.len() >= NEAREST_ANCHORS
        });
        if anchors.len() < MIN_ANCHORS {
            few += 1;
            continue;
        }
        match rigid_image(positions, &anchors, &images, v) {
            Some((target, misfit)) if misfit <= tolerance => targets.push((v, target)),
            Some(_) => loose += 1,
            None => few += 1,
        }
    }
    for walk in 0..ANCHOR_WALKS {
        let mut moved = 0;
        for &(v, target) in &targets {
            let current = image_vertex[v as usize];
            let distance = |c: u32| {
                let p = positions[c as usize];
                (p[0] - target[0]).powi(2) + (p[1] - target[1]).powi(2) + (p[2] - target[2]).powi(2)
            };
            let mut best = (distance(current), current);
            for &c in rings.around(surface, current, CANDIDATE_RINGS) {
                let d = distance(c);
                if d < best.0 {
                    best = (d, c);
                }
            }
            if best.1 != current {
                image_vertex[v as usize] = best.1;
                moved += 1;
            }
        }
        tracing::trace!(
            walk,
            moved,
            "free vertices walked towards their anchors' images"
        );
        if moved == 0 {
            break;
        }
    }
    // Only the vertices with a target move; one that walked away and back is unchanged.
    let changed = targets
        .iter()
        .filter(|&&(v, _)| image_vertex[v as usize] != images[v as usize])
        .count();
    tracing::debug!(
        changed,
        placed = targets.len(),
        few,
        loose,
        radius,
        "free vertices placed by their anchors"
    );
    changed
}

/// Where the weighted rigid motion carrying the `anchors` (vertex, distance to `v`, nearest
/// first) onto their `images` takes vertex `v`, with the motion's misfit on the anchors (the
/// weighted root mean square distance between a moved anchor and its image); `None` where the
/// fit is degenerate. An anchor at distance d weighs exp(−(2d/D)²), D the farthest anchor's.
fn rigid_image(
    positions: &[[f64; 3]],
    anchors: &[(u32, f64)],
    images: &[u32],
    v: u32,
) -> Option<([f64; 3], f64)> {
    let reach = anchors.iter().map(|&(_, d)| d).fold(0.0, f64::max);
    if reach.is_nan() || reach <= 0.0 {
        return None;
    }
    let weights: Vec<f64> = anchors
        .iter()
        .map(|&(_, d)| (-(2.0 * d / reach).powi(2)).exp())
        .collect();
    let total: f64 = weights.iter().sum();
    let source = |u: u32| positions[u as usize];
    let image = |u: u32| positions[images[u as usize] as usize];
    let centroid = |of: &dyn Fn(u32) -> [f64; 3]| -> [f64; 3] {
        let mut c = [0.0; 3];
        for (&(u, _), &w) in anchors.iter().zip(&weights) {
            let p = of(u);
            for k in 0..3 {
                c[k] += w * p[k] / total;
            }
        }
        c
    };
    let (ps, qs) = (centroid(&source), centroid(&image));
    // The weighted cross-covariance Σ w (p − p̄)(q − q̄)ᵀ = U S Vᵀ; the orthogonal map nearest
    // carrying the p onto the q is V Uᵀ (a reflection where det < 0, as a symmetry may be).
    let covariance = Mat::<f64>::from_fn(3, 3, |i, j| {
        anchors
            .iter()
            .zip(&weights)
            .map(|(&(u, _), &w)| w * (source(u)[i] - ps[i]) * (image(u)[j] - qs[j]))
            .sum()
    });
    let svd = covariance.svd().ok()?;
    let (left, right) = (svd.U(), svd.V());
    let motion: [[f64; 3]; 3] = std::array::from_fn(|i| {
        std::array::from_fn(|j| (0..3).map(|k| right[(i, k)] * left[(j, k)]).sum())
    });
    let moved = |p: [f64; 3]| -> [f64; 3] {
        let offset = [p[0] - ps[0], p[1] - ps[1], p[2] - ps[2]];
        std::array::from_fn(|i| qs[i] + (0..3).map(|j| motion[i][j] * offset[j]).sum::<f64>())
    };
    let misfit = (anchors
        .iter()
        .zip(&weights)
        .map(|(&(u, _), &w)| {
            let (m, q) = (moved(source(u)), image(u));
            w * ((m[0] - q[0]).powi(2) + (m[1] - q[1]).powi(2) + (m[2] - q[2]).powi(2))
        })
        .sum::<f64>()
        / total)
        .sqrt();
    let target = moved(positions[v as usize]);
    (target.iter().all(|c| c.is_finite()) && misfit.is_finite()).then_some((target, misfit))
}

/// The median length of the mesh's edges (each counted from both its triangles).
fn median_edge(surface: &Surface, positions: &[[f64; 3]]) -> f64 {
    let mut lengths: Vec<f64> = surface
        .triangles()
        .iter()
        .flat_map(|t| (0..3).map(move |c| chord(positions, t[c], t[(c + 1) % 3])))
        .collect();
    if lengths.is_empty() {
        return 0.0;
    }
    let middle = lengths.len() / 2;
    *lengths.select_nth_unstable_by(middle, f64::total_cmp).1
}

/// The area of the mesh, the sum of its triangles'.
fn surface_area(surface: &Surface, positions: &[[f64; 3]]) -> f64 {
    surface
        .triangles()
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|v| positions[v as usize]);
            let (e, f) = (
                [b[0] - a[0], b[1] - a[1], b[2] - a[2]],
                [c[0] - a[0], c[1] - a[1], c[2] - a[2]],
            );
            let cross = [
                e[1] * f[2] - e[2] * f[1],
                e[2] * f[0] - e[0] * f[2],
                e[0] * f[1] - e[1] * f[0],
            ];
            0.5 * (cross[0].powi(2) + cross[1].powi(2) + cross[2].powi(2)).sqrt()
        })
        .sum()
}

/// A bounded Dijkstra over the edges, reusing its arrays from one source to the next.
struct Ball {
    distance: Vec<f64>,
    touched: Vec<u32>,
    heap: BinaryHeap<(Reverse<Ordered>, u32)>,
}

/// An f64 ordered by `total_cmp`, for the heap.
#[derive(Clone, Copy, PartialEq)]
struct Ordered(f64);

impl Eq for Ordered {}

impl PartialOrd for Ordered {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Ordered {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

impl Ball {
    fn new(n: usize) -> Self {
        Self {
            distance: vec![f64::INFINITY; n],
            touched: Vec::new(),
            heap: BinaryHeap::new(),
        }
    }

    /// Every vertex's distance along the edges to the nearest `sources` vertex, infinite
    /// beyond `radius`.
    fn distances_to(
        &mut self,
        surface: &Surface,
        positions: &[[f64; 3]],
        sources: &[bool],
        radius: f64,
    ) -> Vec<f64> {
        let mut distance = vec![f64::INFINITY; sources.len()];
        self.heap.clear();
        for (v, _) in sources.iter().enumerate().filter(|(_, s)| **s) {
            distance[v] = 0.0;
            self.heap.push((Reverse(Ordered(0.0)), v as u32));
        }
        while let Some((Reverse(Ordered(d)), u)) = self.heap.pop() {
            if d > distance[u as usize] {
                continue;
            }
            for w in surface.neighbours(u) {
                let next = d + chord(positions, u, w);
                if next <= radius && next < distance[w as usize] {
                    distance[w as usize] = next;
                    self.heap.push((Reverse(Ordered(next)), w));
                }
            }
        }
        distance
    }

    /// Calls `visit(u, d)` once for every vertex u within `radius` of `source` along the
    /// edges, nearest first, d its distance, until it returns true.
    fn grow(
        &mut self,
        surface: &Surface,
        positions: &[[f64; 3]],
        source: u32,
        radius: f64,
        mut visit: impl FnMut(u32, f64) -> bool,
    ) {
        for &u in &self.touched {
            self.distance[u as usize] = f64::INFINITY;
        }
        self.touched.clear();
        self.heap.clear();
        self.distance[source as usize] = 0.0;
        self.touched.push(source);
        self.heap.push((Reverse(Ordered(0.0)), source));
        while let Some((Reverse(Ordered(d)), u)) = self.heap.pop() {
            if d > self.distance[u as usize] {
                continue;
            }
            if visit(u, d) {
                return;
            }
            for w in surface.neighbours(u) {
                let next = d + chord(positions, u, w);
                if next <= radius && next < self.distance[w as usize] {
                    if self.distance[w as usize].is_infinite() {
                        self.touched.push(w);
                    }
                    self.distance[w as usize] = next;
                    self.heap.push((Reverse(Ordered(next)), w));
                }
            }
        }
    }
}

/// The vertices within a number of rings of a vertex, reusing its arrays.
struct Rings {
    seen: Vec<bool>,
    found: Vec<u32>,
}

impl Rings {
    fn new(n: usize) -> Self {
        Self {
            seen: vec![false; n],
            found: Vec::new(),
        }
    }

    /// The vertices within `rings` edges of `v`, `v` first.
    fn around(&mut self, surface: &Surface, v: u32, rings: usize) -> &[u32] {
        for &u in &self.found {
            self.seen[u as usize] = false;
        }
        self.found.clear();
        self.found.push(v);
        self.seen[v as usize] = true;
        let mut start = 0;
        for _ in 0..rings {
            let end = self.found.len();
            for i in start..end {
                let u = self.found[i];
                for w in surface.neighbours(u) {
                    if !self.seen[w as usize] {
                        self.seen[w as usize] = true;
                        self.found.push(w);
                    }
                }
            }
            start = end;
        }
        &self.found
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::settle::tests::grid;

    /// A flat grid's mirror x ↦ side − 1 − x, fixed everywhere but a block sent three to five
    /// edges off (beyond the settle's reach): every free vertex is placed back on the mirror.
    #[test]
    fn free_vertices_far_off_the_mirror_are_placed_on_it_by_their_anchors() {
        let side = 40;
        let (positions, triangles) = grid(side);
        let surface = Surface::new(positions.len(), &triangles);
        let mirror = |v: u32| (v / side) * side + (side - 1 - v % side);
        let truth: Vec<u32> = (0..side * side).map(mirror).collect();
        let mut images = truth.clone();
        let mut fixed = vec![true; images.len()];
        for y in 12..16 {
            for x in 4..8 {
                let v = (y * side + x) as usize;
                fixed[v] = false;
                images[v] = truth[v] + 3 * side + if x % 2 == 0 { 2 } else { 0 };
            }
        }
        let off = images.iter().zip(&truth).filter(|(a, b)| a != b).count();
        assert_eq!(off, 16);
        let changed = place_by_anchors(&surface, &positions, &mut images, &fixed);
        assert_eq!(changed, 16);
        assert_eq!(images, truth, "every free vertex back on the mirror");
    }

    /// The search from every fixed vertex at once gives each vertex the distance to its
    /// nearest one that a ball from the vertex itself finds, infinite beyond the radius.
    #[test]
    fn the_distance_to_the_nearest_fixed_vertex_is_the_balls() {
        let side = 20;
        let (positions, triangles) = grid(side);
        let surface = Surface::new(positions.len(), &triangles);
        let n = positions.len();
        let fixed: Vec<bool> = (0..n).map(|v| v % 37 == 0 || v == 210).collect();
        let radius = 4.5;
        let mut ball = Ball::new(n);
        let nearest = ball.distances_to(&surface, &positions, &fixed, radius);
        for v in 0..n as u32 {
            let mut first = f64::INFINITY;
            ball.grow(&surface, &positions, v, radius, |u, d| {
                if fixed[u as usize] {
                    first = d;
                }
                fixed[u as usize]
            });
            let got = nearest[v as usize];
            assert!(
                (got - first).abs() < 1e-12 || (got.is_infinite() && first.is_infinite()),
                "vertex {v}: {got} against {first}"
            );
        }
        assert!(nearest.iter().any(|d| d.is_infinite()) && nearest.iter().any(|&d| d > 2.0));
    }

    /// Without anchors nothing moves, and fixed vertices never do.
    #[test]
    fn vertices_without_enough_anchors_and_fixed_ones_keep_their_images() {
        let side = 30;
        let (positions, triangles) = grid(side);
        let surface = Surface::new(positions.len(), &triangles);
        let shifted: Vec<u32> = (0..side * side)
            .map(|v| (v / side) * side + (side - 1 - v % side))
            .map(|w| if w % side > 0 { w - 1 } else { w })
            .collect();
        let mut images = shifted.clone();
        let none_fixed = vec![false; images.len()];
        assert_eq!(
            place_by_anchors(&surface, &positions, &mut images, &none_fixed),
            0
        );
        assert_eq!(images, shifted);
        let fixed = vec![true; images.len()];
        assert_eq!(
            place_by_anchors(&surface, &positions, &mut images, &fixed),
            0
        );
        assert_eq!(images, shifted);
    }

    /// The fit keeps the orientation of a reflection: anchors mirrored across the plane x = c
    /// carry a vertex to its own mirror image, not to a rotated copy.
    #[test]
    fn the_fitted_motion_of_mirrored_anchors_is_the_mirror() {
        let positions: Vec<[f64; 3]> = (0..27)
            .map(|i| [(i % 3) as f64, ((i / 3) % 3) as f64, (i / 9) as f64 * 0.5])
            .chain(std::iter::once([0.3, 0.8, 0.2]))
            .chain((0..27).map(|i| {
                [
                    6.0 - (i % 3) as f64,
                    ((i / 3) % 3) as f64,
                    (i / 9) as f64 * 0.5,
                ]
            }))
            .chain(std::iter::once([5.7, 0.8, 0.2]))
            .collect();
        let images: Vec<u32> = (0..56).map(|i| (i + 28) % 56).collect();
        let anchors: Vec<(u32, f64)> = (0..27).map(|u| (u, 0.1)).collect();
        let (target, misfit) = rigid_image(&positions, &anchors, &images, 27).expect("a fit");
        assert!(misfit < 1e-9, "misfit {misfit}");
        for (t, want) in target.iter().zip([5.7, 0.8, 0.2]) {
            assert!((t - want).abs() < 1e-9, "{target:?}");
        }
    }
}
