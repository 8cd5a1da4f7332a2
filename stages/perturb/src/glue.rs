//! Glued contacts, the topological noise of SHREC'16: two regions close in space but far on
//! the surface are joined by a handle, so the diffusion and geodesic metrics take a short cut.
//!
//! 1. **Screening.** Vertices are drawn at random (seeded); from each, a Dijkstra search on
//!    the edge graph capped at the minimum detour marks the vertices that are *near on the
//!    surface*; the closest vertex in space that is not near is its partner, and the search
//!    is repeated from that partner to pull the first end closer. The edge graph is only a
//!    screen: it over-estimates geodesics, so a detour it reports is at least that long
//!    up to the ~10 % edge-graph error.
//! 2. **Choosing.** Candidates are taken by increasing gap, each end at least half the
//!    minimum detour (in space) from the ends chosen before; with
//!    [`ContactParams::asymmetric`] and a mirror map, a contact that its own mirror image
//!    would nearly repeat, or that repeats the mirror image of one chosen before, is skipped,
//!    so the noise breaks the symmetry. (On TOSCA's horse and cat every screened contact joins
//!    two mirror legs, so this is off by default.)
//! 3. **Gluing.** Around each end a patch of faces is grown by distance from the end until
//!    the contact radius, keeping it a topological disk (a face is added only when it meets
//!    the patch in one edge and a new vertex, or in two edges), touching only interior
//!    manifold vertices. Both patches are removed and their rims are stitched by a band of
//!    triangles (a zipper that adds the shorter rung each step). A disk removed takes 1 from
//!    χ and the band adds as many edges as faces, so each contact lowers χ by 2 and raises the
//!    genus by one; the band keeps every edge's two uses opposite, so orientation carries over.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap, HashSet};

use rand::Rng;
use rand::seq::index::sample;

use crate::PerturbError;
use crate::connectivity::Connectivity;

/// How many contacts to glue and of what size; lengths in units of √area, so they are
/// scale-free.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ContactParams {
    /// Contacts to glue (each adds one handle).
    pub count: usize,
    /// Radius of the patch removed at each end of a contact.
    pub size: f64,
    /// Largest distance in space between the two ends of a contact.
    pub max_gap: f64,
    /// Smallest edge-graph distance between the two ends: what makes the handle a short cut.
    pub min_detour: f64,
    /// Vertices drawn as screening starts (more finds more and closer contacts; each costs
    /// two capped Dijkstra searches).
    pub screened_vertices: usize,
    /// With a mirror map: skip contacts that their own mirror image nearly repeats (both ends'
    /// partners within the max gap of the other end, like knees glued together) and contacts
    /// that repeat the mirror image of one chosen before, so the noise breaks the symmetry.
    pub asymmetric: bool,
}

impl Default for ContactParams {
    fn default() -> Self {
        Self {
            count: 1,
            size: 0.02,
            max_gap: 0.1,
            min_detour: 0.3,
            screened_vertices: 256,
            asymmetric: false,
        }
    }
}

/// One glued contact, in the source mesh's vertex indices.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Contact {
    /// The two end vertices (removed with their patches).
    pub ends: [u32; 2],
    /// Distance in space between the ends, in units of √area.
    pub gap: f64,
    /// Faces removed at each end.
    pub removed_faces: [usize; 2],
    /// Each patch's rim: the kept vertices the band joins, in the removed faces' orientation.
    pub rims: [Vec<u32>; 2],
    /// Triangles of the band (the sum of the rim lengths).
    pub band_triangles: usize,
}

/// A mesh with its contacts glued.
#[derive(Debug, Clone)]
pub(crate) struct Glued {
    pub positions: Vec<[f64; 3]>,
    pub triangles: Vec<[u32; 3]>,
    /// Source vertex of every vertex kept.
    pub source_vertex: Vec<u32>,
    pub contacts: Vec<Contact>,
}

fn distance(p: [f64; 3], q: [f64; 3]) -> f64 {
    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
}

/// Total area of the triangles.
pub(crate) fn surface_area(positions: &[[f64; 3]], triangles: &[[u32; 3]]) -> f64 {
    triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|v| positions[v as usize]);
            let (u, w) = (
                [b[0] - a[0], b[1] - a[1], b[2] - a[2]],
                [c[0] - a[0], c[1] - a[1], c[2] - a[2]],
            );
            let n = [
                u[1] * w[2] - u[2] * w[1],
                u[2] * w[0] - u[0] * w[2],
                u[0] * w[1] - u[1] * w[0],
            ];
            0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
        })
        .sum()
}

/// Edge-graph distances from `source`, settled only up to `cap`: vertices farther than `cap`
/// are left at infinity. Hand-written because the screen needs the cap (graph crates'
/// Dijkstra searches run to the end and return hash maps).
fn capped_graph_distances(
    positions: &[[f64; 3]],
    connectivity: &Connectivity,
    source: u32,
    cap: f64,
) -> Vec<f64> {
    let mut settled = vec![f64::INFINITY; positions.len()];
    let mut heap = BinaryHeap::new();
    heap.push(Reverse((0f64.to_bits(), source)));
    while let Some(Reverse((bits, v))) = heap.pop() {
        let d = f64::from_bits(bits);
        if d > cap || settled[v as usize].is_finite() {
            continue;
        }
        settled[v as usize] = d;
        for &w in connectivity.neighbours(v) {
            if settled[w as usize].is_infinite() {
                let through = d + distance(positions[v as usize], positions[w as usize]);
                // Non-negative floats order like their bit patterns.
                heap.push(Reverse((through.to_bits(), w)));
            }
        }
    }
    settled
}

/// A screened pair of vertices close in space and far on the surface.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    ends: [u32; 2],
    gap: f64,
}

/// The vertex closest in space to `from` among interior manifold vertices not reached by a
/// search capped at the detour (so at least that far on the edge graph), within `max_gap`.
fn closest_far_vertex(
    positions: &[[f64; 3]],
    connectivity: &Connectivity,
    from: u32,
    detour: f64,
    max_gap: f64,
) -> Option<(u32, f64)> {
    let near = capped_graph_distances(positions, connectivity, from, detour);
    let origin = positions[from as usize];
    (0..positions.len() as u32)
        .filter(|&v| near[v as usize].is_infinite() && connectivity.interior_manifold[v as usize])
        .map(|v| (v, distance(origin, positions[v as usize])))
        .filter(|&(_, gap)| gap <= max_gap)
        .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
}

/// Screens `count` random starts for candidates, sorted by gap (ties by the ends' indices).
fn screen(
    positions: &[[f64; 3]],
    connectivity: &Connectivity,
    count: usize,
    (detour, max_gap): (f64, f64),
    rng: &mut impl Rng,
) -> Vec<Candidate> {
    let eligible: Vec<u32> = (0..positions.len() as u32)
        .filter(|&v| connectivity.interior_manifold[v as usize])
        .collect();
    let starts = sample(rng, eligible.len(), count.min(eligible.len()));
    let mut candidates: Vec<Candidate> = starts
        .iter()
        .filter_map(|i| {
            let start = eligible[i];
            let (partner, _) = closest_far_vertex(positions, connectivity, start, detour, max_gap)?;
            let (end, gap) = closest_far_vertex(positions, connectivity, partner, detour, max_gap)?;
            let ends = [end.min(partner), end.max(partner)];
            Some(Candidate { ends, gap })
        })
        .collect();
    candidates.sort_by(|a, b| a.gap.total_cmp(&b.gap).then(a.ends.cmp(&b.ends)));
    candidates.dedup_by_key(|c| c.ends);
    candidates
}

/// A disk of faces around a contact end.
struct Patch {
    faces: Vec<u32>,
    vertices: Vec<u32>,
    rim: Vec<u32>,
}

/// Grows a disk of faces around `centre` out to `radius` (distance from the centre to a face's
/// centroid; the centre's own faces always), through `allowed` vertices only. None when the
/// centre's fan cannot be taken whole or the rim is not one simple loop.
fn grow_patch(
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
    connectivity: &Connectivity,
    (centre, radius): (u32, f64),
    allowed: &dyn Fn(u32) -> bool,
) -> Option<Patch> {
    if !allowed(centre) {
        return None;
    }
    let centre_position = positions[centre as usize];
    let key = |f: u32| -> f64 {
        let t = triangles[f as usize];
        if t.contains(&centre) {
            return 0.0;
        }
        let [a, b, c] = t.map(|v| positions[v as usize]);
        let centroid = [0, 1, 2].map(|k| (a[k] + b[k] + c[k]) / 3.0);
        distance(centroid, centre_position)
    };
    let mut in_patch: HashSet<u32> = HashSet::new();
    let mut vertex_uses: HashMap<u32, u32> = HashMap::new();
    let mut heap = BinaryHeap::new();
    heap.push(Reverse((
        0f64.to_bits(),
        *connectivity.faces_of(centre).first()?,
    )));
    while let Some(Reverse((bits, f))) = heap.pop() {
        if f64::from_bits(bits) > radius {
            break;
        }
        let t = triangles[f as usize];
        if in_patch.contains(&f) || !t.iter().all(|&v| allowed(v)) {
            continue;
        }
        let shared: Vec<usize> = (0..3)
            .filter(|&c| {
                connectivity
                    .across(f, t[c], t[(c + 1) % 3])
                    .is_some_and(|g| in_patch.contains(&g))
            })
            .collect();
        let keeps_disk = match shared.as_slice() {
            [] => in_patch.is_empty(),
            [c] => !vertex_uses.contains_key(&t[(c + 2) % 3]),
            [_, _] => true,
            _ => false,
        };
        if !keeps_disk {
            continue;
        }
        in_patch.insert(f);
        for (c, &v) in t.iter().enumerate() {
            *vertex_uses.entry(v).or_default() += 1;
            if let Some(g) = connectivity.across(f, v, t[(c + 1) % 3])
                && !in_patch.contains(&g)
            {
                heap.push(Reverse((key(g).to_bits(), g)));
            }
        }
    }
    if !connectivity
        .faces_of(centre)
        .iter()
        .all(|f| in_patch.contains(f))
    {
        return None;
    }
    let mut next: HashMap<u32, u32> = HashMap::new();
    for &f in &in_patch {
        let t = triangles[f as usize];
        for c in 0..3 {
            let (a, b) = (t[c], t[(c + 1) % 3]);
            let inside = connectivity
                .across(f, a, b)
                .is_some_and(|g| in_patch.contains(&g));
            if !inside && next.insert(a, b).is_some() {
                return None;
            }
        }
    }
    let start = *next.keys().min()?;
    let mut rim = vec![start];
    let mut at = *next.get(&start)?;
    while at != start {
        if rim.len() > next.len() {
            return None;
        }
        rim.push(at);
        at = *next.get(&at)?;
    }
    if rim.len() != next.len() {
        return None;
    }
    let mut faces: Vec<u32> = in_patch.into_iter().collect();
    faces.sort_unstable();
    let mut vertices: Vec<u32> = vertex_uses.into_keys().collect();
    vertices.sort_unstable();
    Some(Patch {
        faces,
        vertices,
        rim,
    })
}

/// How far apart the walked shares of the two rims may get while zipping the band: any bound
/// below 1/2 keeps a rim from being walked once round while the other stands still (which
/// would make a rung twice); above 1/3 so the balancing step always satisfies it.
const BAND_BALANCE: f64 = 0.4;

/// The band joining two rims (each in its removed patch's orientation): `p` walked forward,
/// `q` backward, from their closest pair, adding the shorter rung each step (within
/// [`BAND_BALANCE`]), so every rim edge is used opposite to its kept face and every rung twice,
/// in opposite directions.
fn band(p: &[u32], q: &[u32], positions: &[[f64; 3]]) -> Vec<[u32; 3]> {
    let (m, n) = (p.len(), q.len());
    let at = |v: u32| positions[v as usize];
    let (mut i0, mut j0, mut best) = (0, 0, f64::INFINITY);
    for (i, &a) in p.iter().enumerate() {
        for (j, &b) in q.iter().enumerate() {
            let d = distance(at(a), at(b));
            if d < best {
                (i0, j0, best) = (i, j, d);
            }
        }
    }
    let mut triangles = Vec::with_capacity(m + n);
    let (mut i, mut j) = (0, 0);
    while i < m || j < n {
        let (pi, pi1) = (p[(i0 + i) % m], p[(i0 + i + 1) % m]);
        let (qj, qj1) = (q[(j0 + n - j % n) % n], q[(j0 + 2 * n - j - 1) % n]);
        // Walked shares after advancing each rim; a step may not put them more than
        // BAND_BALANCE apart (the balancing step always stays within 1/3 as rims have 3 or
        // more vertices), so no rung is made twice even when the rims are misaligned.
        let imbalance =
            |di: usize, dj: usize| ((i + di) as f64 / m as f64 - (j + dj) as f64 / n as f64).abs();
        let advance_p = if i == m {
            false
        } else if j == n {
            true
        } else if imbalance(1, 0) > BAND_BALANCE {
            false
        } else if imbalance(0, 1) > BAND_BALANCE {
            true
        } else {
            distance(at(pi1), at(qj)) <= distance(at(pi), at(qj1))
        };
        if advance_p {
            triangles.push([pi, pi1, qj]);
            i += 1;
        } else {
            triangles.push([qj1, qj, pi]);
            j += 1;
        }
    }
    triangles
}

/// Partner of `v` under the mirror map, if any.
fn mirrored(mirror: Option<&[Option<u32>]>, v: u32) -> Option<u32> {
    mirror?.get(v as usize).copied().flatten()
}

/// Glues `params.count` contacts into the mesh (module docs: screening, choosing, gluing).
/// `mirror` is the symmetry of the source mesh, used only to keep contacts asymmetric.
pub(crate) fn glue(
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
    params: &ContactParams,
    mirror: Option<&[Option<u32>]>,
    rng: &mut impl Rng,
) -> Result<Glued, PerturbError> {
    let scale = surface_area(positions, triangles).sqrt();
    let connectivity = Connectivity::build(positions.len(), triangles);
    let (radius, detour, max_gap) = (
        params.size * scale,
        params.min_detour * scale,
        params.max_gap * scale,
    );
    let candidates = screen(
        positions,
        &connectivity,
        params.screened_vertices,
        (detour, max_gap),
        rng,
    );
    let separation = 0.5 * detour;
    let at = |v: u32| positions[v as usize];
    let near_any = |v: Option<u32>, ends: &[u32], within: f64| {
        v.is_some_and(|v| ends.iter().any(|&e| distance(at(v), at(e)) < within))
    };
    let mut forbidden = vec![false; positions.len()];
    let mut chosen_ends: Vec<u32> = Vec::new();
    let mut patches: Vec<[Patch; 2]> = Vec::new();
    let mut contacts = Vec::new();
    for candidate in &candidates {
        if contacts.len() == params.count {
            break;
        }
        let [a, b] = candidate.ends;
        if near_any(Some(a), &chosen_ends, separation)
            || near_any(Some(b), &chosen_ends, separation)
        {
            continue;
        }
        if params.asymmetric {
            let (mirror_a, mirror_b) = (mirrored(mirror, a), mirrored(mirror, b));
            let self_mirror =
                near_any(mirror_a, &[b], max_gap) && near_any(mirror_b, &[a], max_gap);
            if self_mirror
                || near_any(mirror_a, &chosen_ends, separation)
                || near_any(mirror_b, &chosen_ends, separation)
            {
                continue;
            }
        }
        let allowed = |v: u32| connectivity.interior_manifold[v as usize] && !forbidden[v as usize];
        let Some(first) = grow_patch(positions, triangles, &connectivity, (a, radius), &allowed)
        else {
            continue;
        };
        let mut around_first: HashSet<u32> = first.vertices.iter().copied().collect();
        for &v in &first.vertices {
            around_first.extend(connectivity.neighbours(v));
        }
        let allowed_second = |v: u32| allowed(v) && !around_first.contains(&v);
        let Some(second) = grow_patch(
            positions,
            triangles,
            &connectivity,
            (b, radius),
            &allowed_second,
        ) else {
            continue;
        };
        for patch in [&first, &second] {
            for &v in &patch.vertices {
                forbidden[v as usize] = true;
                for &w in connectivity.neighbours(v) {
                    forbidden[w as usize] = true;
                }
            }
        }
        chosen_ends.extend([a, b]);
        contacts.push(Contact {
            ends: [a, b],
            gap: candidate.gap / scale,
            removed_faces: [first.faces.len(), second.faces.len()],
            rims: [first.rim.clone(), second.rim.clone()],
            band_triangles: first.rim.len() + second.rim.len(),
        });
        patches.push([first, second]);
    }
    if contacts.len() < params.count {
        return Err(PerturbError::NotEnoughContacts {
            asked: params.count,
            found: contacts.len(),
            candidates: candidates.len(),
        });
    }
    let removed: HashSet<u32> = patches
        .iter()
        .flat_map(|pair| pair.iter().flat_map(|p| p.faces.iter().copied()))
        .collect();
    let mut glued_triangles: Vec<[u32; 3]> = (0..triangles.len() as u32)
        .filter(|f| !removed.contains(f))
        .map(|f| triangles[f as usize])
        .collect();
    for [first, second] in &patches {
        glued_triangles.extend(band(&first.rim, &second.rim, positions));
    }
    let mut new_index = vec![u32::MAX; positions.len()];
    for t in &glued_triangles {
        for &v in t {
            new_index[v as usize] = 0;
        }
    }
    let mut source_vertex = Vec::new();
    for (v, slot) in new_index.iter_mut().enumerate() {
        if *slot == 0 {
            *slot = source_vertex.len() as u32;
            source_vertex.push(v as u32);
        }
    }
    for t in &mut glued_triangles {
        *t = t.map(|v| new_index[v as usize]);
    }
    for contact in &contacts {
        tracing::debug!(
            ends = ?contact.ends,
            gap = contact.gap,
            removed_faces = ?contact.removed_faces,
            band_triangles = contact.band_triangles,
            "glued contact"
        );
    }
    Ok(Glued {
        positions: source_vertex.iter().map(|&v| at(v)).collect(),
        triangles: glued_triangles,
        source_vertex,
        contacts,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn band_between_two_squares_uses_every_rim_edge_once_and_no_edge_twice_one_way() {
        // Two facing squares, the upper one's rim in its own (reversed) orientation.
        let positions = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 1.0],
            [1.0, 1.0, 1.0],
            [0.0, 1.0, 1.0],
        ];
        let lower = [0, 1, 2, 3];
        let upper = [4, 7, 6, 5];
        let triangles = band(&lower, &upper, &positions);
        assert_eq!(triangles.len(), 8);
        let mut directed = HashSet::new();
        for t in &triangles {
            for c in 0..3 {
                assert!(
                    directed.insert((t[c], t[(c + 1) % 3])),
                    "{t:?} repeats an edge"
                );
            }
        }
        for c in 0..4 {
            assert!(directed.contains(&(lower[c], lower[(c + 1) % 4])));
            assert!(directed.contains(&(upper[c], upper[(c + 1) % 4])));
        }
        // Every rung is used both ways: the band is a closed annulus.
        for &(a, b) in &directed {
            let rim_edge = (a < 4) == (b < 4);
            assert!(
                rim_edge || directed.contains(&(b, a)),
                "rung {a}-{b} used once"
            );
        }
        // Rungs are vertical: each joins a vertex to the one above it or a diagonal neighbour.
        for &(a, b) in directed.iter().filter(|(a, b)| (*a < 4) != (*b < 4)) {
            assert!(distance(positions[a as usize], positions[b as usize]) <= 2f64.sqrt() + 1e-12);
        }
    }

    #[test]
    fn band_between_misaligned_rims_makes_no_rung_twice() {
        // Regression: on TOSCA centaur1 the greedy zipper walked one rim all the way round
        // while the other stood still, making a rung twice (a non-manifold edge). Here one
        // vertex of the upper rim is much closer to the whole lower rim than the others, so
        // the shortest rung always advances the lower rim.
        let positions: Vec<[f64; 3]> = (0..12)
            .map(|k| {
                let angle = std::f64::consts::TAU * (k % 6) as f64 / 6.0;
                match k {
                    0..6 => [angle.cos(), angle.sin(), 0.0],
                    6 => [0.0, 0.0, 0.1],
                    _ => [10.0 + angle.cos(), angle.sin(), 0.0],
                }
            })
            .collect();
        let lower: Vec<u32> = (0..6).collect();
        let upper: Vec<u32> = (6..12).collect();
        let triangles = band(&lower, &upper, &positions);
        let mut directed = HashSet::new();
        for t in &triangles {
            for c in 0..3 {
                assert!(
                    directed.insert((t[c], t[(c + 1) % 3])),
                    "{t:?} repeats an edge"
                );
            }
        }
        for &(a, b) in &directed {
            let rim_edge = (a < 6) == (b < 6);
            assert!(
                rim_edge || directed.contains(&(b, a)),
                "rung {a}-{b} used once"
            );
        }
    }

    #[test]
    fn capped_search_stops_at_the_cap() {
        let (positions, triangles) = diffsym_loader::procedural::grid(10, 1, 10.0, 1.0);
        let c = Connectivity::build(positions.len(), &triangles);
        let d = capped_graph_distances(&positions, &c, 0, 3.5);
        assert_eq!(d[3], 3.0);
        assert!(d[4].is_infinite(), "vertex 4 is 4 away, beyond the cap");
        assert!((d[1] - 1.0).abs() < 1e-15);
    }
}
