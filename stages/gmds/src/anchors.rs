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
    let mut rings = Rings::new(n);
    let images = image_vertex.to_vec();
    let started = std::time::Instant::now();
    let nearest = NearestFixed::search(
        surface,
        positions,
        fixed,
        NEAREST_ANCHORS,
        radius,
        BALL_VERTICES,
    );
    let search_seconds = started.elapsed().as_secs_f64();
    let mut targets: Vec<(u32, [f64; 3])> = Vec::new();
    let (mut few, mut loose) = (0usize, 0usize);
    for v in (0..n as u32).filter(|&v| !fixed[v as usize]) {
        let anchors = nearest.of(v);
        if anchors.len() < MIN_ANCHORS {
            few += 1;
            continue;
        }
        match rigid_image(positions, anchors, &images, v) {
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
        search_seconds,
        seconds = started.elapsed().as_secs_f64(),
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

/// Most vertices a ball grown from a free vertex visits before the free vertex is left to
/// the search from every fixed vertex at once (a Dijkstra over labels, each vertex keeping
/// the first [`NEAREST_ANCHORS`] fixed vertices that reach it): enough for a free vertex
/// among many fixed ones to meet its anchors, few enough that one deep in a wide free region
/// stops early. Measured on david1's four dense maps (`diffsym run`, the anchors' debug
/// line, seconds of the search, the same maps throughout): a whole ball from every free vertex
/// took 8.3, 8.5, 12.6 and 0.2 s; the labels alone 3.6, 2.7, 0.9 and 4.3; balls of at most 16
/// vertices, then the labels, 2.3, 1.8, 1.2 and 3.0; of 32 1.1, 0.7, 0.3 and 0.4; of 64 0.5,
/// 0.6, 0.4 and 0.15; of 128 0.55, 0.75, 0.75 and 0.12; of 256 0.8, 1.4, 1.3 and 0.16; of
/// 1024 2.5, 3.2, 4.0 and 0.3.
pub const BALL_VERTICES: usize = 64;

/// The nearest fixed vertices along the edges of every free vertex. A free vertex among many
/// fixed ones meets them in a small ball of its own; the others (those whose ball would
/// outgrow [`BALL_VERTICES`]) are found together by a Dijkstra over (vertex, fixed vertex)
/// labels from every fixed vertex at once, each vertex keeping the first `k` fixed vertices
/// that reach it. One of a vertex's `k` nearest is among the `k` nearest of the neighbour its
/// shortest path leaves by (were it not, that neighbour's `k` nearer ones would be nearer the
/// vertex too), so every label a vertex keeps spreads on and no other need. A label stops
/// where it has come so far that it could be among the `k` nearest of none of those free
/// vertices: its way on to each is longer than what the vertex's `k` nearest are known to be
/// within (the radius, or less where a vertex whose ball found its `k` is near).
struct NearestFixed {
    /// Free vertex v's nearest fixed vertices with their distances, nearest first:
    /// `labels[v * k..v * k + count[v]]`.
    labels: Vec<(u32, f64)>,
    count: Vec<u32>,
    k: usize,
}

/// A label on its way: the distance it has come, the vertex it reached and the fixed vertex it
/// came from; ordered nearest first (then by vertex and source, so the search is the same
/// on every run).
type Label = Reverse<(Ordered, u32, u32)>;

impl NearestFixed {
    /// The `k` nearest `fixed` vertices, within `radius` along the edges, of every free vertex
    /// of `surface` (vertex `positions`), by balls of at most `ball_vertices` vertices and
    /// the labels for the rest.
    fn search(
        surface: &Surface,
        positions: &[[f64; 3]],
        fixed: &[bool],
        k: usize,
        radius: f64,
        ball_vertices: usize,
    ) -> Self {
        let n = fixed.len();
        let mut labels = vec![(0u32, 0.0f64); n * k];
        let mut count = vec![0u32; n];
        let mut ball = Ball::new(n);
        let mut far = vec![false; n];
        for v in (0..n as u32).filter(|&v| !fixed[v as usize]) {
            let own = &mut labels[v as usize * k..(v as usize + 1) * k];
            let mut found = 0;
            let whole = ball.grow(surface, positions, v, radius, ball_vertices, |u, d| {
                if fixed[u as usize] {
                    own[found] = (u, d);
                    found += 1;
                }
                found >= k
            });
            if whole {
                count[v as usize] = found as u32;
            } else {
                far[v as usize] = true;
            }
        }
        if far.iter().any(|&f| f) {
            // A far vertex's k nearest lie no farther than a vertex u's k nearest plus the way
            // to u: the bound from the free vertices whose balls found k, capped at the radius.
            let known: Vec<f64> = (0..n)
                .map(|v| match (fixed[v] || far[v], count[v] as usize == k) {
                    (false, true) => labels[v * k + k - 1].1,
                    _ => f64::INFINITY,
                })
                .collect();
            let reach: Vec<f64> = spread_least(surface, positions, known, radius)
                .into_iter()
                .zip(&far)
                .map(|(bound, &far)| if far { bound.min(radius) } else { f64::NAN })
                .collect();
            let (spread, spread_count) = spread_labels(surface, positions, fixed, &reach, k);
            for v in (0..n).filter(|&v| far[v]) {
                labels[v * k..(v + 1) * k].copy_from_slice(&spread[v * k..(v + 1) * k]);
                count[v] = spread_count[v];
            }
        }
        Self { labels, count, k }
    }

    /// Vertex `v`'s nearest fixed vertices with their distances, nearest first.
    fn of(&self, v: u32) -> &[(u32, f64)] {
        let start = v as usize * self.k;
        &self.labels[start..start + self.count[v as usize] as usize]
    }
}

/// The `k` nearest `fixed` vertices of every wanted vertex v, those within `reach[v]` (NaN
/// for a vertex not wanted) along the edges, by the labels of [`NearestFixed`]: every
/// vertex's labels (`k` slots each, nearest first) and how many it kept; a vertex not on the
/// way to a wanted one within its reach may keep fewer.
fn spread_labels(
    surface: &Surface,
    positions: &[[f64; 3]],
    fixed: &[bool],
    reach: &[f64],
    k: usize,
) -> (Vec<(u32, f64)>, Vec<u32>) {
    let n = fixed.len();
    let mut labels = vec![(0u32, 0.0f64); n * k];
    let mut count = vec![0u32; n];
    let has = |labels: &[(u32, f64)], count: &[u32], v: u32, source: u32| {
        let start = v as usize * k;
        labels[start..start + count[v as usize] as usize]
            .iter()
            .any(|&(u, _)| u == source)
    };
    // A label at w that has come `d` is of use only if d + (w to v) is within v's reach for
    // some wanted v: d ≤ the largest reach[v] − (w to v), found by a search from every
    // wanted vertex at once on the negated slack. The margin keeps a label at the reach, up
    // to rounding.
    let farthest = reach
        .iter()
        .copied()
        .filter(|r| !r.is_nan())
        .fold(0.0, f64::max);
    let start: Vec<f64> = reach
        .iter()
        .map(|&r| if r.is_nan() { f64::INFINITY } else { -r })
        .collect();
    let slack: Vec<f64> = spread_least(surface, positions, start, 0.0)
        .into_iter()
        .map(|s| -s)
        .collect();
    let margin = 1e-9 * farthest;
    let useful = |w: u32, d: f64| d <= slack[w as usize] + margin;
    let mut heap: BinaryHeap<Label> = (0..n as u32)
        .filter(|&v| fixed[v as usize] && useful(v, 0.0))
        .map(|v| Reverse((Ordered(0.0), v, v)))
        .collect();
    while let Some(Reverse((Ordered(d), v, source))) = heap.pop() {
        let kept = count[v as usize] as usize;
        if kept >= k || has(&labels, &count, v, source) {
            continue;
        }
        labels[v as usize * k + kept] = (source, d);
        count[v as usize] += 1;
        for w in surface.neighbours(v) {
            let next = d + chord(positions, v, w);
            // Within the slack is within the farthest reach: no other bound is needed.
            if useful(w, next)
                && (count[w as usize] as usize) < k
                && !has(&labels, &count, w, source)
            {
                heap.push(Reverse((Ordered(next), w, source)));
            }
        }
    }
    (labels, count)
}

/// A bounded Dijkstra over the edges from one vertex, reusing its arrays from one source to
/// the next.
struct Ball {
    distance: Vec<f64>,
    touched: Vec<u32>,
    /// Ties go to the larger vertex, as in the ball of the build before the labels, so the
    /// anchors (and the maps) stay the same where two paths tie.
    heap: BinaryHeap<(Reverse<Ordered>, u32)>,
}

impl Ball {
    fn new(n: usize) -> Self {
        Self {
            distance: vec![f64::INFINITY; n],
            touched: Vec::new(),
            heap: BinaryHeap::new(),
        }
    }

    /// Calls `visit(u, d)` once for every vertex u within `radius` of `source` along the
    /// edges, nearest first, d its distance, until it returns true or `most` vertices were
    /// visited; false in the last case (unless that was the last vertex within the radius or
    /// `visit` returned true).
    fn grow(
        &mut self,
        surface: &Surface,
        positions: &[[f64; 3]],
        source: u32,
        radius: f64,
        most: usize,
        mut visit: impl FnMut(u32, f64) -> bool,
    ) -> bool {
        for &u in &self.touched {
            self.distance[u as usize] = f64::INFINITY;
        }
        self.touched.clear();
        self.heap.clear();
        self.distance[source as usize] = 0.0;
        self.touched.push(source);
        self.heap.push((Reverse(Ordered(0.0)), source));
        let mut visited = 0;
        while let Some((Reverse(Ordered(d)), u)) = self.heap.pop() {
            if d > self.distance[u as usize] {
                continue;
            }
            if visited == most {
                return false;
            }
            visited += 1;
            if visit(u, d) {
                return true;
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
        true
    }
}

/// The least of `start[u]` + (u to v along the edges) over every vertex u, for every vertex
/// v, where that is at most `ceiling` (infinite elsewhere): a Dijkstra from every vertex with
/// a finite start at once (the starts may be negative; the edges are not).
fn spread_least(
    surface: &Surface,
    positions: &[[f64; 3]],
    start: Vec<f64>,
    ceiling: f64,
) -> Vec<f64> {
    let mut value = start;
    let mut heap: BinaryHeap<Reverse<(Ordered, u32)>> = value
        .iter()
        .enumerate()
        .filter(|(_, x)| x.is_finite())
        .map(|(v, &x)| Reverse((Ordered(x), v as u32)))
        .collect();
    while let Some(Reverse((Ordered(x), u))) = heap.pop() {
        if x > value[u as usize] {
            continue;
        }
        for w in surface.neighbours(u) {
            let next = x + chord(positions, u, w);
            if next <= ceiling && next < value[w as usize] {
                value[w as usize] = next;
                heap.push(Reverse((Ordered(next), w)));
            }
        }
    }
    value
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

    /// The `k` nearest fixed vertices of one vertex by a whole ball from it alone, nearest
    /// first, within `radius`: what [`NearestFixed`] must find for every free vertex.
    fn nearest_by_own_ball(
        surface: &Surface,
        positions: &[[f64; 3]],
        fixed: &[bool],
        v: u32,
        k: usize,
        radius: f64,
    ) -> Vec<(u32, f64)> {
        let mut found = Vec::new();
        let whole =
            Ball::new(fixed.len()).grow(surface, positions, v, radius, usize::MAX, |u, d| {
                if fixed[u as usize] {
                    found.push((u, d));
                }
                found.len() == k
            });
        assert!(whole);
        found
    }

    /// On a jittered grid (so that no two paths tie), the search from every fixed vertex at
    /// once finds for every free vertex the same nearest fixed vertices, at the same distances, as
    /// a ball grown from the vertex itself; fewer than `k` where the radius holds fewer.
    #[test]
    fn every_vertexs_nearest_fixed_vertices_are_its_own_balls() {
        let side = 24;
        let (mut positions, triangles) = grid(side);
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        for p in &mut positions {
            for c in &mut p[..2] {
                state = state
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1);
                *c += 0.3 * ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5);
            }
        }
        let surface = Surface::new(positions.len(), &triangles);
        let n = positions.len();
        // Fixed: every 7th vertex, and a solid block, so that some vertices meet k anchors
        // at once and others run out of radius.
        let fixed: Vec<bool> = (0..n)
            .map(|v| v % 7 == 0 || (v % side as usize) < 6 && v / (side as usize) < 6)
            .collect();
        let (k, radius) = (5, 3.5);
        // Labels for every free vertex, for some, and balls for all.
        for ball_vertices in [0, 12, BALL_VERTICES] {
            let nearest =
                NearestFixed::search(&surface, &positions, &fixed, k, radius, ball_vertices);
            let (mut full, mut short) = (0, 0);
            for v in (0..n as u32).filter(|&v| !fixed[v as usize]) {
                let want = nearest_by_own_ball(&surface, &positions, &fixed, v, k, radius);
                let got = nearest.of(v);
                assert_eq!(
                    got.len(),
                    want.len(),
                    "vertex {v}: {got:?} against {want:?}"
                );
                for (g, w) in got.iter().zip(&want) {
                    assert!(
                        g.0 == w.0 && (g.1 - w.1).abs() < 1e-12,
                        "balls of {ball_vertices}, vertex {v}: {got:?} against {want:?}"
                    );
                }
                if got.len() == k {
                    full += 1;
                } else {
                    short += 1;
                }
            }
            assert!(
                full > 100 && short > 10,
                "{full} vertices with k anchors, {short} fewer"
            );
        }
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
