//! Cleaning and topology. Everything is linear (up to union-find's inverse Ackermann):
//! edges are found by bucketing half-edges on their lower vertex (a counting sort) and
//! sorting each vertex's few entries, never by a global sort or pairwise comparison.

use std::time::Instant;

use crate::report::{
    CleaningReport, ComponentSize, DroppedComponents, EulerCharacteristic, InputStatistics,
    Topology,
};
use crate::{LoadError, Location, MAX_VERTICES, Mesh, RawMesh};

/// A triangle with distinct indices is "zero area", and dropped, when
/// `|cross(b - a, c - a)| <= ZERO_AREA_RELATIVE * (|ab|² + |bc|² + |ca|²)`: the sine of
/// its largest angle is about 1e-12 or less, i.e. it is flat to rounding error. The test is
/// made with the vertices in increasing index order, so duplicates of a triangle agree.
pub const ZERO_AREA_RELATIVE: f64 = 1e-12;

/// Cleans a raw mesh into the one mesh the later stages analyse, counting every decision
/// in the [`CleaningReport`]:
///
/// 1. checks positions are finite and indices in range (errors name the triangle);
/// 2. measures the input as read ([`InputStatistics`]: the shared data README's numbers);
/// 3. drops degenerate triangles (a repeated index, or zero area: see
///    [`ZERO_AREA_RELATIVE`]), then duplicate triangles (same unordered vertex triple as an
///    earlier triangle, whatever the orientation; the first is kept), then vertices no
///    triangle references; surviving vertices and triangles keep their input order;
/// 4. measures the cleaned input: edges, boundary edges and loops, non-manifold edges and
///    vertices, connected components (by shared vertices), Euler characteristic;
/// 5. keeps only the largest component — most triangles, ties broken by most vertices,
///    then by the component whose first triangle comes first in the file — and reports the
///    others in `dropped_components` and `component_sizes`;
/// 6. measures the kept component, including orientability and (where defined) genus.
///
/// Triangle orientation is never changed. Errors: [`LoadError::EmptyMesh`] when no
/// triangle survives; the validation errors of step 1.
pub fn clean(raw: RawMesh) -> Result<Mesh, LoadError> {
    let start = Instant::now();
    validate(&raw)?;
    let nv = raw.positions.len();
    let tris = &raw.triangles;

    // 2. The input as read.
    let input_edges = EdgeTable::build(nv, tris);
    let duplicate = duplicate_flags(nv, tris);
    let mut referenced = vec![false; nv];
    for t in tris {
        for &v in t {
            referenced[v as usize] = true;
        }
    }
    let referenced_vertices = referenced.iter().filter(|&&r| r).count();
    // Roots are the lowest vertex of their set: count the referenced roots.
    let input_labels = component_labels(nv, tris);
    let input_components = (0..nv)
        .filter(|&v| referenced[v] && input_labels[v] == v as u32)
        .count();
    let input = InputStatistics {
        referenced_vertices,
        isolated_vertices: nv - referenced_vertices,
        edges: input_edges.len(),
        triangles: tris.len(),
        euler_characteristic: referenced_vertices as i64 - input_edges.len() as i64
            + tris.len() as i64,
        boundary_edges: input_edges.count_with(|n| n == 1),
        non_manifold_edges: input_edges.count_with(|n| n > 2),
        duplicate_triangles: duplicate.iter().filter(|&&d| d).count(),
        components: input_components,
    };

    // 3. Drop degenerate and duplicate triangles, then unreferenced vertices.
    let mut repeated = 0usize;
    let mut zero_area = 0usize;
    let mut duplicates = 0usize;
    let mut kept_raw: Vec<u32> = Vec::with_capacity(tris.len());
    for (t, tri) in tris.iter().enumerate() {
        let [a, b, c] = *tri;
        if a == b || b == c || a == c {
            repeated += 1;
        } else if is_zero_area(&raw.positions, *tri) {
            zero_area += 1;
        } else if duplicate[t] {
            duplicates += 1;
        } else {
            kept_raw.push(t as u32);
        }
    }
    if kept_raw.is_empty() {
        return Err(LoadError::EmptyMesh {
            path: raw.source.clone(),
            reason: if tris.is_empty() {
                "the file has no faces".into()
            } else {
                format!(
                    "all {} triangles are degenerate ({repeated} repeated index, {zero_area} \
                     zero area) or duplicate ({duplicates})",
                    tris.len()
                )
            },
        });
    }
    let mut new_of_old = vec![u32::MAX; nv];
    for &t in &kept_raw {
        for &v in &tris[t as usize] {
            new_of_old[v as usize] = 0;
        }
    }
    let mut old_of_new: Vec<u32> = Vec::with_capacity(referenced_vertices);
    for (old, slot) in new_of_old.iter_mut().enumerate() {
        if *slot == 0 {
            *slot = old_of_new.len() as u32;
            old_of_new.push(old as u32);
        }
    }
    let cleaned_tris: Vec<[u32; 3]> = kept_raw
        .iter()
        .map(|&t| tris[t as usize].map(|v| new_of_old[v as usize]))
        .collect();
    let ncv = old_of_new.len();

    // 4. The cleaned input, all components.
    let (cleaned_edges, labels) = if cleaned_tris.len() == tris.len() && ncv == nv {
        (input_edges, input_labels) // nothing changed: same triangles, same numbering
    } else {
        (
            EdgeTable::build(ncv, &cleaned_tris),
            component_labels(ncv, &cleaned_tris),
        )
    };
    let single = (0..ncv).filter(|&v| labels[v] == v as u32).count() == 1;
    // With one component the cleaned input is the kept mesh: measure it once, fully.
    let cleaned_topology = topology(ncv, &cleaned_tris, &cleaned_edges, single);

    // 5. Components, largest first.
    let mut comp_of_root = vec![u32::MAX; ncv];
    let mut comps: Vec<(ComponentSize, usize)> = Vec::new(); // size, first triangle
    let mut comp_of_vertex = vec![0u32; ncv];
    for (v, &root) in labels.iter().enumerate() {
        let slot = &mut comp_of_root[root as usize];
        if *slot == u32::MAX {
            *slot = comps.len() as u32;
            comps.push((ComponentSize::default(), usize::MAX));
        }
        comp_of_vertex[v] = *slot;
        comps[*slot as usize].0.vertices += 1;
    }
    for (t, tri) in cleaned_tris.iter().enumerate() {
        let c = &mut comps[comp_of_vertex[tri[0] as usize] as usize];
        c.0.triangles += 1;
        c.1 = c.1.min(t);
    }
    let mut order: Vec<usize> = (0..comps.len()).collect();
    order.sort_by(|&x, &y| {
        let (a, b) = (&comps[x], &comps[y]);
        b.0.triangles
            .cmp(&a.0.triangles)
            .then(b.0.vertices.cmp(&a.0.vertices))
            .then(a.1.cmp(&b.1))
    });
    let component_sizes: Vec<ComponentSize> = order.iter().map(|&c| comps[c].0).collect();
    let kept_comp = order[0] as u32;
    let dropped = DroppedComponents {
        components: comps.len() - 1,
        vertices: ncv - component_sizes[0].vertices,
        triangles: cleaned_tris.len() - component_sizes[0].triangles,
    };

    // 6. The kept component.
    let (positions, triangles, vertex_to_input, triangle_to_input, kept) = if comps.len() == 1 {
        let kept = cleaned_topology.clone();
        let positions = old_of_new
            .iter()
            .map(|&o| raw.positions[o as usize])
            .collect();
        let to_input = kept_raw
            .iter()
            .map(|&t| raw.triangle_to_input[t as usize])
            .collect();
        (positions, cleaned_tris, old_of_new, to_input, kept)
    } else {
        let mut local = vec![u32::MAX; ncv];
        let mut vertex_to_input = Vec::with_capacity(component_sizes[0].vertices);
        let mut positions = Vec::with_capacity(component_sizes[0].vertices);
        for v in 0..ncv {
            if comp_of_vertex[v] == kept_comp {
                local[v] = vertex_to_input.len() as u32;
                vertex_to_input.push(old_of_new[v]);
                positions.push(raw.positions[old_of_new[v] as usize]);
            }
        }
        let mut triangles = Vec::with_capacity(component_sizes[0].triangles);
        let mut triangle_to_input = Vec::with_capacity(component_sizes[0].triangles);
        for (t, tri) in cleaned_tris.iter().enumerate() {
            if comp_of_vertex[tri[0] as usize] == kept_comp {
                triangles.push(tri.map(|v| local[v as usize]));
                triangle_to_input.push(raw.triangle_to_input[kept_raw[t] as usize]);
            }
        }
        let edges = EdgeTable::build(positions.len(), &triangles);
        let kept = topology(positions.len(), &triangles, &edges, true);
        (
            positions,
            triangles,
            vertex_to_input,
            triangle_to_input,
            kept,
        )
    };

    let genus = genus(&kept);
    let report = CleaningReport {
        source: raw.source.clone(),
        format: raw.format,
        input_vertices: nv,
        input_faces: raw.input_faces,
        input_triangles: tris.len(),
        face_sizes: raw.face_sizes.clone(),
        strip_degenerate_triangles_skipped: raw.strip_degenerate_triangles_skipped,
        degenerate_faces_dropped: repeated + zero_area,
        repeated_index_faces_dropped: repeated,
        zero_area_faces_dropped: zero_area,
        duplicate_faces_dropped: duplicates,
        unreferenced_vertices_dropped: nv - ncv,
        non_manifold_edges: cleaned_topology.non_manifold_edges,
        non_manifold_vertices: cleaned_topology.non_manifold_vertices,
        boundary_edges: cleaned_topology.boundary_edges,
        boundary_loops: cleaned_topology.boundary_loops,
        components: comps.len(),
        component_sizes,
        euler_characteristic: EulerCharacteristic {
            input: input.euler_characteristic,
            cleaned: cleaned_topology.euler_characteristic,
            kept: kept.euler_characteristic,
        },
        genus,
        dropped_components: dropped,
        vertices: positions.len(),
        triangles: triangles.len(),
        input,
        kept,
    };
    tracing::debug!(
        path = %report.source.display(),
        degenerate = report.degenerate_faces_dropped,
        duplicate = report.duplicate_faces_dropped,
        unreferenced = report.unreferenced_vertices_dropped,
        components = report.components,
        vertices = report.vertices,
        triangles = report.triangles,
        euler = report.kept.euler_characteristic,
        elapsed_ms = start.elapsed().as_secs_f64() * 1e3,
        "cleaned mesh"
    );
    Ok(Mesh {
        positions,
        triangles,
        vertex_to_input,
        triangle_to_input,
        report,
    })
}

/// Step 1: nothing later may index out of bounds or see a NaN.
fn validate(raw: &RawMesh) -> Result<(), LoadError> {
    let path = || raw.source.clone();
    let nv = raw.positions.len();
    if nv > MAX_VERTICES {
        return Err(LoadError::Malformed {
            path: path(),
            at: Location::File,
            message: format!("{nv} vertices exceed 32-bit indices"),
        });
    }
    // Half-edge ids 3 t + k take 31 bits of a u32 (the last one is the direction).
    if raw.triangles.len() > (HALF_EDGE_MASK / 3) as usize {
        return Err(LoadError::Malformed {
            path: path(),
            at: Location::File,
            message: format!("{} triangles are more than supported", raw.triangles.len()),
        });
    }
    if raw.triangle_to_input.len() != raw.triangles.len() {
        return Err(LoadError::Malformed {
            path: path(),
            at: Location::File,
            message: format!(
                "triangle_to_input has {} entries for {} triangles",
                raw.triangle_to_input.len(),
                raw.triangles.len()
            ),
        });
    }
    if let Some(v) = raw
        .positions
        .iter()
        .position(|p| !p.iter().all(|c| c.is_finite()))
    {
        return Err(LoadError::NonFiniteCoordinate {
            path: path(),
            at: Location::Vertex(v),
            vertex: v,
        });
    }
    for (t, (tri, &face)) in raw.triangles.iter().zip(&raw.triangle_to_input).enumerate() {
        if let Some(&bad) = tri.iter().find(|&&v| v as usize >= nv) {
            return Err(LoadError::IndexOutOfRange {
                path: path(),
                at: Location::Triangle { triangle: t, face },
                face: face as usize,
                index: i64::from(bad),
                vertex_count: nv,
            });
        }
    }
    Ok(())
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Zero-area test of [`ZERO_AREA_RELATIVE`], on the vertices in increasing index order.
fn is_zero_area(positions: &[[f64; 3]], tri: [u32; 3]) -> bool {
    let mut s = tri;
    s.sort_unstable();
    let [p, q, r] = s.map(|v| positions[v as usize]);
    let (e1, e2, e3) = (sub(q, p), sub(r, p), sub(r, q));
    let cross = [
        e1[1] * e2[2] - e1[2] * e2[1],
        e1[2] * e2[0] - e1[0] * e2[2],
        e1[0] * e2[1] - e1[1] * e2[0],
    ];
    let scale = ZERO_AREA_RELATIVE * (dot(e1, e1) + dot(e2, e2) + dot(e3, e3));
    dot(cross, cross) <= scale * scale
}

/// Counting sort of `items` into `n` buckets by key: returns bucket offsets (n + 1) and
/// the payloads grouped by bucket, in item order within a bucket.
fn bucket<T: Copy + Default>(
    n: usize,
    items: impl Iterator<Item = (u32, T)> + Clone,
) -> (Vec<u32>, Vec<T>) {
    let mut offsets = vec![0u32; n + 1];
    for (key, _) in items.clone() {
        offsets[key as usize + 1] += 1;
    }
    for i in 0..n {
        offsets[i + 1] += offsets[i];
    }
    let mut fill = offsets.clone();
    let mut out = vec![T::default(); offsets[n] as usize];
    for (key, item) in items {
        let slot = &mut fill[key as usize];
        out[*slot as usize] = item;
        *slot += 1;
    }
    (offsets, out)
}

/// `flags[t]`: an earlier triangle has the same unordered vertex triple.
fn duplicate_flags(nv: usize, tris: &[[u32; 3]]) -> Vec<bool> {
    let sorted = tris.iter().enumerate().map(|(t, tri)| {
        let mut s = *tri;
        s.sort_unstable();
        (s[0], (s[1], s[2], t as u32))
    });
    let (offsets, mut entries) = bucket(nv, sorted);
    let mut flags = vec![false; tris.len()];
    for w in offsets.windows(2) {
        let group = &mut entries[w[0] as usize..w[1] as usize];
        if group.len() < 2 {
            continue;
        }
        group.sort_unstable();
        for pair in group.windows(2) {
            if (pair[0].0, pair[0].1) == (pair[1].0, pair[1].1) {
                flags[pair[1].2 as usize] = true;
            }
        }
    }
    flags
}

/// Low 31 bits of a [`EdgeTable`] half-edge entry: the half-edge id.
const HALF_EDGE_MASK: u32 = (1 << 31) - 1;

/// The undirected edges of a triangle list and their incident half-edges. Half-edge
/// `3 t + k` runs from corner k to corner (k + 1) % 3 of triangle t; self-edges (a
/// repeated index) are left out. Entries carry the half-edge id in their low 31 bits and,
/// in the top bit, whether it runs from `hi` to `lo` (so that orientation and corner
/// questions need no lookup in the triangle array).
struct EdgeTable {
    /// Edge e's half-edge entries are `half_edges[starts[e]..starts[e + 1]]`.
    starts: Vec<u32>,
    half_edges: Vec<u32>,
    /// Edge endpoints, `lo < hi`.
    lo: Vec<u32>,
    hi: Vec<u32>,
}

impl EdgeTable {
    fn build(nv: usize, tris: &[[u32; 3]]) -> EdgeTable {
        let half = tris.iter().enumerate().flat_map(|(t, tri)| {
            (0..3).filter_map(move |k| {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                let backward = u64::from(a > b) << 31;
                (a != b).then(|| {
                    (
                        a.min(b),
                        (u64::from(a.max(b)) << 32) | backward | (3 * t + k) as u64,
                    )
                })
            })
        });
        let (offsets, mut entries) = bucket(nv, half);
        let mut table = EdgeTable {
            starts: Vec::with_capacity(entries.len() / 2 + 1),
            half_edges: Vec::with_capacity(entries.len()),
            lo: Vec::with_capacity(entries.len() / 2),
            hi: Vec::with_capacity(entries.len() / 2),
        };
        for (lo, w) in offsets.windows(2).enumerate() {
            let group = &mut entries[w[0] as usize..w[1] as usize];
            group.sort_unstable();
            let mut previous = u32::MAX;
            for &entry in group.iter() {
                let hi = (entry >> 32) as u32;
                if hi != previous {
                    table.starts.push(table.half_edges.len() as u32);
                    table.lo.push(lo as u32);
                    table.hi.push(hi);
                    previous = hi;
                }
                table.half_edges.push(entry as u32);
            }
        }
        table.starts.push(table.half_edges.len() as u32);
        table
    }

    fn len(&self) -> usize {
        self.lo.len()
    }

    fn incident(&self, e: usize) -> &[u32] {
        &self.half_edges[self.starts[e] as usize..self.starts[e + 1] as usize]
    }

    fn count_with(&self, keep: impl Fn(usize) -> bool) -> usize {
        self.starts
            .windows(2)
            .filter(|w| keep((w[1] - w[0]) as usize))
            .count()
    }
}

/// Union-find with path halving.
struct UnionFind {
    parent: Vec<u32>,
}

impl UnionFind {
    fn new(n: usize) -> Self {
        UnionFind {
            parent: (0..n as u32).collect(),
        }
    }

    fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let grand = self.parent[self.parent[x as usize] as usize];
            self.parent[x as usize] = grand;
            x = grand;
        }
        x
    }

    fn union(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            // Lower root wins: keeps labels deterministic.
            let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
            self.parent[hi as usize] = lo;
        }
    }
}

/// Union-find over triangles that also tracks whether two triangles need opposite
/// orientations (parity), to decide orientability.
struct ParityUnionFind {
    parent: Vec<u32>,
    parity: Vec<bool>,
}

impl ParityUnionFind {
    fn new(n: usize) -> Self {
        ParityUnionFind {
            parent: (0..n as u32).collect(),
            parity: vec![false; n],
        }
    }

    /// Root of x and the parity of x relative to it.
    fn find(&mut self, x: u32) -> (u32, bool) {
        let mut root = x;
        let mut parity = false;
        while self.parent[root as usize] != root {
            parity ^= self.parity[root as usize];
            root = self.parent[root as usize];
        }
        let (mut cur, mut cur_parity) = (x, parity);
        while self.parent[cur as usize] != cur {
            let next = self.parent[cur as usize];
            let next_parity = cur_parity ^ self.parity[cur as usize];
            self.parent[cur as usize] = root;
            self.parity[cur as usize] = cur_parity;
            cur = next;
            cur_parity = next_parity;
        }
        (root, parity)
    }

    /// Requires flip(a) xor flip(b) == `differ`; false on a contradiction.
    fn relate(&mut self, a: u32, b: u32, differ: bool) -> bool {
        let ((ra, pa), (rb, pb)) = (self.find(a), self.find(b));
        if ra == rb {
            return (pa ^ pb) == differ;
        }
        self.parent[ra as usize] = rb;
        self.parity[ra as usize] = pa ^ pb ^ differ;
        true
    }
}

/// For each vertex, a label shared exactly by the vertices of its connected component.
fn component_labels(nv: usize, tris: &[[u32; 3]]) -> Vec<u32> {
    let mut uf = UnionFind::new(nv);
    for &[a, b, c] in tris {
        uf.union(a, b);
        uf.union(a, c);
    }
    (0..nv as u32).map(|v| uf.find(v)).collect()
}

/// Topology of a triangle list without repeated indices, all of whose `nv` vertices are
/// referenced. Orientability is computed when `orientability` is set.
fn topology(nv: usize, tris: &[[u32; 3]], edges: &EdgeTable, orientability: bool) -> Topology {
    let mut boundary_edges = 0usize;
    let mut non_manifold_edges = 0usize;
    let mut consistently_oriented = true;
    let mut corners = UnionFind::new(3 * tris.len());
    let mut boundary = UnionFind::new(nv);
    let mut on_boundary = vec![false; nv];
    let vertex_of = |c: u32| tris[(c / 3) as usize][(c % 3) as usize];
    let next_corner = |h: u32| h - h % 3 + (h % 3 + 1) % 3;
    let forward = |entry: u32| entry >> 31 == 0;
    for e in 0..edges.len() {
        let incident = edges.incident(e);
        let lo = edges.lo[e];
        match incident.len() {
            1 => {
                boundary_edges += 1;
                let hi = edges.hi[e];
                boundary.union(lo, hi);
                on_boundary[lo as usize] = true;
                on_boundary[hi as usize] = true;
            }
            2 => {
                if forward(incident[0]) == forward(incident[1]) {
                    consistently_oriented = false;
                }
            }
            _ => non_manifold_edges += 1,
        }
        // Join the corners at each endpoint across this edge: the fans of a vertex are the
        // groups of its corners connected this way.
        let (mut first_lo, mut first_hi) = (u32::MAX, u32::MAX);
        for &entry in incident {
            let h = entry & HALF_EDGE_MASK;
            let (from, to) = (h, next_corner(h));
            let (c_lo, c_hi) = if forward(entry) {
                (from, to)
            } else {
                (to, from)
            };
            if first_lo == u32::MAX {
                (first_lo, first_hi) = (c_lo, c_hi);
            } else {
                corners.union(first_lo, c_lo);
                corners.union(first_hi, c_hi);
            }
        }
    }
    let mut fans = vec![0u32; nv];
    for c in 0..3 * tris.len() as u32 {
        if corners.find(c) == c {
            fans[vertex_of(c) as usize] += 1;
        }
    }
    let non_manifold_vertices = fans.iter().filter(|&&f| f > 1).count();

    let boundary_vertices = on_boundary.iter().filter(|&&b| b).count();
    // Roots are the lowest vertex of their set, and sets of boundary vertices hold only
    // boundary vertices.
    let boundary_components = (0..nv as u32)
        .filter(|&v| on_boundary[v as usize] && boundary.find(v) == v)
        .count();
    let boundary_loops = boundary_edges + boundary_components - boundary_vertices;

    // A consistent orientation proves orientability; otherwise look for one.
    let orientable = (orientability && non_manifold_edges == 0).then(|| {
        if consistently_oriented {
            return true;
        }
        let mut parity = ParityUnionFind::new(tris.len());
        (0..edges.len()).all(|e| match edges.incident(e) {
            &[h1, h2] => {
                let same_direction = forward(h1) == forward(h2);
                parity.relate(
                    (h1 & HALF_EDGE_MASK) / 3,
                    (h2 & HALF_EDGE_MASK) / 3,
                    same_direction,
                )
            }
            _ => true,
        })
    });

    Topology {
        vertices: nv,
        edges: edges.len(),
        triangles: tris.len(),
        euler_characteristic: nv as i64 - edges.len() as i64 + tris.len() as i64,
        boundary_edges,
        boundary_loops,
        non_manifold_edges,
        non_manifold_vertices,
        consistently_oriented,
        orientable,
    }
}

/// `(2 - χ - b) / 2` for a manifold orientable component; `None` otherwise.
fn genus(t: &Topology) -> Option<u32> {
    if t.non_manifold_edges > 0 || t.non_manifold_vertices > 0 || t.orientable != Some(true) {
        return None;
    }
    let twice = 2 - t.euler_characteristic - t.boundary_loops as i64;
    (twice >= 0 && twice % 2 == 0)
        .then(|| u32::try_from(twice / 2).ok())
        .flatten()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procedural;
    use std::path::PathBuf;

    fn raw(positions: Vec<[f64; 3]>, triangles: Vec<[u32; 3]>) -> RawMesh {
        let n = triangles.len();
        RawMesh {
            source: PathBuf::from("synthetic.off"),
            positions,
            triangle_to_input: (0..n as u32).collect(),
            input_faces: n,
            triangles,
            ..RawMesh::default()
        }
    }

    #[test]
    fn duplicate_degenerate_unreferenced_and_two_components() {
        let positions = vec![
            [10.0, 0.0, 0.0], // 0..=2: a lone triangle, first in the file
            [11.0, 0.0, 0.0],
            [10.0, 1.0, 0.0],
            [99.0, 99.0, 99.0], // 3: referenced by nothing
            [0.0, 0.0, 0.0],    // 4..=7: a square of two triangles
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.5, 0.0, 0.0], // 8: on edge 4-5, only in a zero-area triangle
        ];
        let mut m = raw(
            positions,
            vec![
                [0, 1, 2], // face 0: the small component
                [4, 5, 6], // face 1: the square, as a quad ...
                [4, 6, 7], // ... fan-triangulated
                [5, 6, 4], // duplicate of [4, 5, 6]
                [5, 5, 6], // repeated index
                [4, 8, 5], // zero area
                [7, 6, 4], // duplicate of [4, 6, 7], reversed
            ],
        );
        m.triangle_to_input = vec![0, 1, 1, 2, 3, 4, 5];
        m.input_faces = 6;
        let mesh = clean(m).unwrap();
        let r = &mesh.report;
        assert_eq!(mesh.vertex_to_input, vec![4, 5, 6, 7]);
        assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(mesh.triangle_to_input, vec![1, 1]);
        assert_eq!(mesh.positions[2], [1.0, 1.0, 0.0]);
        assert_eq!((r.vertices, r.triangles), (4, 2));
        assert_eq!(r.input_vertices, 9);
        assert_eq!(r.input_faces, 6);
        assert_eq!(r.input_triangles, 7);
        assert_eq!(r.repeated_index_faces_dropped, 1);
        assert_eq!(r.zero_area_faces_dropped, 1);
        assert_eq!(r.degenerate_faces_dropped, 2);
        assert_eq!(r.duplicate_faces_dropped, 2);
        assert_eq!(r.unreferenced_vertices_dropped, 2); // 3 (isolated) and 8 (orphaned)
        assert_eq!(r.input.isolated_vertices, 1);
        assert_eq!(r.input.referenced_vertices, 8);
        assert_eq!(r.input.duplicate_triangles, 2);
        assert_eq!(r.input.components, 2);
        assert_eq!(r.components, 2);
        assert_eq!(
            r.component_sizes,
            vec![
                ComponentSize {
                    vertices: 4,
                    triangles: 2
                },
                ComponentSize {
                    vertices: 3,
                    triangles: 1
                }
            ]
        );
        assert_eq!(
            r.dropped_components,
            DroppedComponents {
                components: 1,
                vertices: 3,
                triangles: 1
            }
        );
        // cleaned: 7 vertices, 8 edges, 3 triangles; kept: a disk
        assert_eq!(r.euler_characteristic.cleaned, 2);
        assert_eq!(r.euler_characteristic.kept, 1);
        assert_eq!(r.boundary_edges, 7);
        assert_eq!(r.boundary_loops, 2);
        assert_eq!(r.kept.boundary_edges, 4);
        assert_eq!(r.kept.boundary_loops, 1);
        assert_eq!(r.kept.edges, 5);
        assert_eq!(r.genus, Some(0));
        assert!(r.kept.consistently_oriented);
        let text = r.to_string();
        assert!(text.contains("dropped:  2 degenerate triangles (1 repeated index, 1 zero area), 2 duplicate triangles, 2 unreferenced vertices"), "{text}");
        assert!(
            text.contains("dropped 1 components (3 vertices, 1 triangles)"),
            "{text}"
        );
        let json = serde_json::to_string(r).unwrap();
        let back: CleaningReport = serde_json::from_str(&json).unwrap();
        assert_eq!(back.component_sizes, r.component_sizes);
        assert_eq!(back.kept, r.kept);
    }

    #[test]
    fn closed_surfaces_have_euler_two() {
        let tetra = raw(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]],
        );
        let octa = raw(
            vec![
                [1.0, 0.0, 0.0],
                [-1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, -1.0, 0.0],
                [0.0, 0.0, 1.0],
                [0.0, 0.0, -1.0],
            ],
            vec![
                [0, 2, 4],
                [2, 1, 4],
                [1, 3, 4],
                [3, 0, 4],
                [2, 0, 5],
                [1, 2, 5],
                [3, 1, 5],
                [0, 3, 5],
            ],
        );
        let (p, t) = procedural::icosphere(2);
        for (name, m, edges) in [
            ("tetra", tetra, 6),
            ("octa", octa, 12),
            ("ico", raw(p, t), 480),
        ] {
            let r = clean(m).unwrap().report;
            assert_eq!(r.kept.euler_characteristic, 2, "{name}");
            assert_eq!(r.kept.edges, edges, "{name}");
            assert_eq!((r.boundary_edges, r.boundary_loops), (0, 0), "{name}");
            assert_eq!(
                (r.non_manifold_edges, r.non_manifold_vertices),
                (0, 0),
                "{name}"
            );
            assert!(r.kept.consistently_oriented, "{name}");
            assert_eq!(r.genus, Some(0), "{name}");
            assert_eq!(r.components, 1, "{name}");
        }
    }

    #[test]
    fn square_grid_has_one_boundary_loop() {
        let (p, t) = procedural::grid(4, 3, 2.0, 1.0);
        let r = clean(raw(p, t)).unwrap().report;
        assert_eq!(r.boundary_edges, 14);
        assert_eq!(r.boundary_loops, 1);
        assert_eq!(r.kept.euler_characteristic, 1);
        assert_eq!(r.genus, Some(0));
        assert_eq!(r.non_manifold_vertices, 0);
    }

    fn torus(n: u32, m: u32) -> RawMesh {
        let mut positions = Vec::new();
        for i in 0..n {
            for j in 0..m {
                let (u, v) = (
                    std::f64::consts::TAU * f64::from(i) / f64::from(n),
                    std::f64::consts::TAU * f64::from(j) / f64::from(m),
                );
                let rho = 2.0 + 0.5 * v.cos();
                positions.push([rho * u.cos(), rho * u.sin(), 0.5 * v.sin()]);
            }
        }
        let id = |i: u32, j: u32| (i % n) * m + (j % m);
        let mut triangles = Vec::new();
        for i in 0..n {
            for j in 0..m {
                let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
                triangles.push([a, b, c]);
                triangles.push([a, c, d]);
            }
        }
        raw(positions, triangles)
    }

    #[test]
    fn torus_has_genus_one() {
        let r = clean(torus(8, 6)).unwrap().report;
        assert_eq!(r.kept.euler_characteristic, 0);
        assert_eq!(r.kept.edges, 144);
        assert_eq!(r.boundary_loops, 0);
        assert_eq!(r.kept.orientable, Some(true));
        assert_eq!(r.genus, Some(1));
    }

    #[test]
    fn bow_tie_has_one_non_manifold_vertex() {
        let m = raw(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [-1.0, 0.0, 0.0],
                [-1.0, -1.0, 0.0],
            ],
            vec![[0, 1, 2], [0, 3, 4]],
        );
        let r = clean(m).unwrap().report;
        assert_eq!(r.non_manifold_vertices, 1);
        assert_eq!(r.non_manifold_edges, 0);
        assert_eq!(r.components, 1);
        assert_eq!(r.boundary_edges, 6);
        assert_eq!(r.boundary_loops, 2);
        assert_eq!(r.genus, None);
    }

    #[test]
    fn three_triangles_on_one_edge() {
        let m = raw(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.5, 1.0, 0.0],
                [0.5, -1.0, 0.0],
                [0.5, 0.0, 1.0],
            ],
            vec![[0, 1, 2], [1, 0, 3], [0, 1, 4]],
        );
        let r = clean(m).unwrap().report;
        assert_eq!(r.non_manifold_edges, 1);
        assert_eq!(r.non_manifold_vertices, 0);
        assert_eq!(r.boundary_edges, 6);
        assert_eq!(r.kept.orientable, None);
        assert_eq!(r.genus, None);
    }

    #[test]
    fn mobius_strip_is_not_orientable() {
        let n = 5u32;
        let mut positions = vec![[0.0; 3]; 2 * n as usize];
        for i in 0..n {
            let t = std::f64::consts::TAU * f64::from(i) / f64::from(n);
            let c = [2.0 * t.cos(), 2.0 * t.sin(), 0.0];
            let w = [
                0.5 * (t / 2.0).cos() * t.cos(),
                0.5 * (t / 2.0).cos() * t.sin(),
                0.5 * (t / 2.0).sin(),
            ];
            positions[i as usize] = [c[0] + w[0], c[1] + w[1], c[2] + w[2]];
            positions[(n + i) as usize] = [c[0] - w[0], c[1] - w[1], c[2] - w[2]];
        }
        let mut triangles = Vec::new();
        for i in 0..n {
            let (top, bottom) = (i, n + i);
            let (next_top, next_bottom) = if i + 1 < n {
                (i + 1, n + i + 1)
            } else {
                (n, 0)
            };
            triangles.push([top, bottom, next_bottom]);
            triangles.push([top, next_bottom, next_top]);
        }
        let r = clean(raw(positions, triangles)).unwrap().report;
        assert_eq!(r.kept.euler_characteristic, 0);
        assert_eq!(r.boundary_loops, 1);
        assert_eq!(r.boundary_edges, 10);
        assert_eq!(r.kept.orientable, Some(false));
        assert!(!r.kept.consistently_oriented);
        assert_eq!(r.genus, None);
    }

    #[test]
    fn inconsistent_but_orientable() {
        let m = raw(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.5, 1.0, 0.0],
                [0.5, -1.0, 0.0],
            ],
            vec![[0, 1, 2], [0, 1, 3]],
        );
        let mesh = clean(m).unwrap();
        assert!(!mesh.report.kept.consistently_oriented);
        assert_eq!(mesh.report.kept.orientable, Some(true));
        assert_eq!(mesh.report.genus, Some(0));
        // orientation is kept as in the input
        assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 1, 3]]);
    }

    #[test]
    fn ties_keep_the_component_first_in_the_file() {
        let m = raw(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [5.0, 0.0, 0.0],
                [6.0, 0.0, 0.0],
                [5.0, 1.0, 0.0],
            ],
            vec![[3, 4, 5], [0, 1, 2]],
        );
        let mesh = clean(m).unwrap();
        assert_eq!(mesh.vertex_to_input, vec![3, 4, 5]);
        assert_eq!(mesh.triangle_to_input, vec![0]);
        assert_eq!(mesh.report.dropped_components.components, 1);
    }

    #[test]
    fn empty_and_invalid_inputs_are_errors() {
        let e = clean(raw(vec![[0.0; 3]; 3], vec![])).unwrap_err();
        assert!(matches!(e, LoadError::EmptyMesh { .. }), "{e}");
        let e = clean(raw(vec![[0.0; 3]; 3], vec![[0, 1, 2], [0, 0, 1]])).unwrap_err();
        assert!(
            e.to_string().contains("1 repeated index, 1 zero area"),
            "{e}"
        );
        let e = clean(raw(vec![[0.0; 3]; 3], vec![[0, 1, 3]])).unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::IndexOutOfRange {
                    index: 3,
                    at: Location::Triangle {
                        triangle: 0,
                        face: 0
                    },
                    ..
                }
            ),
            "{e}"
        );
        let e = clean(raw(vec![[0.0, f64::NAN, 0.0]; 3], vec![[0, 1, 2]])).unwrap_err();
        assert!(
            matches!(e, LoadError::NonFiniteCoordinate { vertex: 0, .. }),
            "{e}"
        );
        let mut m = raw(vec![[0.0; 3]; 3], vec![[0, 1, 2]]);
        m.triangle_to_input.clear();
        assert!(matches!(clean(m).unwrap_err(), LoadError::Malformed { .. }));
    }

    #[test]
    fn zero_area_threshold_is_relative() {
        let flat = |eps: f64| {
            raw(
                vec![
                    [0.0, 0.0, 0.0],
                    [1.0e6, 0.0, 0.0],
                    [2.0e6, eps, 0.0],
                    [0.0, 1.0e6, 0.0],
                ],
                vec![[0, 1, 2], [0, 1, 3]],
            )
        };
        assert_eq!(clean(flat(0.0)).unwrap().report.zero_area_faces_dropped, 1);
        assert_eq!(
            clean(flat(1.0e-9)).unwrap().report.zero_area_faces_dropped,
            1
        );
        assert_eq!(clean(flat(1.0)).unwrap().report.zero_area_faces_dropped, 0);
    }
}
