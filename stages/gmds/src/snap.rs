//! Snapping a dense map onto a symmetry of the triangulation itself.
//!
//! Many meshes are triangulated symmetrically: TOSCA's and SHREC'16's were built that way,
//! and so are template fits. There, the true symmetry is a map of vertices to vertices that
//! carries every triangle onto a triangle — a combinatorial automorphism — and the metric
//! map of GMDS and the polish, however good, is only near it (an edge length or two off, more
//! where the pose stretches the surface).
//!
//! Such an automorphism is fixed by where it sends one triangle: each triangle across an edge
//! from a mapped one must go to the triangle across the image edge. So from seed triangles
//! whose images the metric map suggests, the map is grown triangle by triangle over the
//! mesh; steps whose new corner and its image differ in valence or boundary status are
//! deferred until no other is left. A seed is kept only when its trial region grows without
//! conflict and with few deferred steps, is not the identity (nor, on a regular patch, a
//! shift of it by an edge or two), and stays within two rings of the metric map. The kept
//! seeds' regions vote, each vertex among the regions that reach it through the fewest
//! deferred steps (those seeded in its own piece of symmetric triangulation, not beyond a
//! seam), and a vertex takes its combinatorial image only when the vote is clear, every
//! triangle around it lands on a triangle, nothing else claims the same image, and its
//! connected piece of snapped vertices lies near the metric map. From the vertices so
//! accepted, which are exact, the map then grows once more, over steps whose valences match
//! or whose new corner gets the image the vote gave it, into parts the regions reached only
//! patchily. Everywhere else the metric map stands (and
//! [`crate::spectral::place_free_vertices`] then places those vertices again with the
//! snapped ones as evidence). On a mesh whose halves are triangulated differently
//! few steps pass the checks, and the map is left as it was.

use crate::Surface;

/// Steps a trial growth takes before its seed is judged.
const TRIAL_STEPS: usize = 200;
/// Seeds tried in all.
const MAX_SEEDS: usize = 256;
/// Regions grown (from the accepted seeds) and voting.
const REGIONS: usize = 24;
/// A trial region is kept when it has no conflict, is not the identity, grows at least
/// [`MIN_GROWN`] vertices, defers at most one step in [`DEFERRED_PER`], and lies within
/// [`AGREEMENT_RINGS`] of the metric map on at least this fraction of its vertices.
/// Measured: right trials defer 0-2 steps in 200 on TOSCA's (up to 16 on glued kid08's, which
/// one in 20 left unsnapped), wrong ones 60-120.
const MIN_AGREEMENT: f64 = 0.7;
/// See [`MIN_AGREEMENT`].
const MIN_GROWN: usize = 40;
/// See [`MIN_AGREEMENT`].
const DEFERRED_PER: usize = 8;
/// How far, in rings, a combinatorial image may be from the metric one and still agree in a
/// trial. Eight rings took kid03 from 0.052 to 0.013 but let a uniformly split grid snap a
/// third of itself onto its other reflection (the transpose) where it nears the metric map.
const AGREEMENT_RINGS: usize = 2;
/// Seed images are tried at the triangles around the vertices this many rings from the
/// metric image of the seed's first corner (david1's metric map is six rings off on
/// average; with one ring, nothing of it snapped).
const CANDIDATE_RINGS: usize = 6;
/// A connected piece of the snapped vertices is kept when at least this fraction of it lies
/// within [`PIECE_RINGS`] of the metric map. Measured on TOSCA: pieces grown past a spot
/// triangulated differently (david2, horse1) have none of their vertices there; right ones
/// 49-100 % (horse1's legs, where the metric map is poorest, 49-65 %; within two rings, they
/// had only 4-8 %, and leaving them out cost horse1 0.0066 → 0.0105).
const PIECE_AGREEMENT: f64 = 0.4;
/// See [`PIECE_AGREEMENT`].
const PIECE_RINGS: usize = 8;

/// A vertex map after [`snap_to_triangulation`].
#[derive(Debug, Clone, PartialEq)]
pub struct Snapped {
    /// The image of every vertex: its combinatorial image where it was accepted, else the
    /// metric one.
    pub image_vertex: Vec<u32>,
    /// Per vertex, whether its image comes from the triangulation's symmetry.
    pub snapped: Vec<bool>,
    /// Regions grown from accepted seeds.
    pub regions: usize,
    /// Whether the symmetry reverses the triangles' orientation (a reflection); `None` when
    /// no region was grown.
    pub reverses_orientation: Option<bool>,
}

impl Snapped {
    /// Fraction of the vertices whose image comes from the triangulation's symmetry.
    pub fn fraction(&self) -> f64 {
        self.snapped.iter().filter(|&&s| s).count() as f64 / self.snapped.len().max(1) as f64
    }
}

const NONE: u32 = u32::MAX;

/// (√5 − 1) / 2: the seeds' stride, as a fraction of the triangle count.
const GOLDEN_SECTION: f64 = 0.618_033_988_749_895;

/// The mesh's combinatorics: directed edges to their triangles, valences, boundary flags.
struct Combinatorics<'a> {
    triangles: &'a [[u32; 3]],
    /// Per vertex a, each directed edge a → b, as it runs in its triangle's corner order,
    /// with that triangle; [`NONE`] where two triangles run the same way (a non-manifold or
    /// flipped spot). A short list per vertex, scanned: far faster than hashing the pair.
    /// Vertex a's list is `directed[directed_start[a]..directed_start[a + 1]]`: one array,
    /// so a lookup does not chase a pointer per vertex.
    directed: Vec<(u32, u32)>,
    directed_start: Vec<usize>,
    /// Per vertex: its valence and boundary status, which a vertex and its image share.
    signature: Vec<u64>,
    neighbours: Vec<Vec<u32>>,
    /// Per half-edge 3f + k (triangle f's corner k to corner k + 1), the half-edge that runs
    /// the other way in the triangle across ([`Combinatorics::triangle`] of the reversed
    /// pair), or [`NONE`]: a growth steps across an edge without searching for the triangle.
    twin: Vec<u32>,
}

impl<'a> Combinatorics<'a> {
    fn new(n: usize, triangles: &'a [[u32; 3]]) -> Self {
        let mut directed: Vec<Vec<(u32, u32)>> = vec![Vec::new(); n];
        let mut neighbours = vec![Vec::new(); n];
        for (f, t) in triangles.iter().enumerate() {
            for c in 0..3 {
                let (a, b) = (t[c], t[(c + 1) % 3]);
                let out = &mut directed[a as usize];
                match out.iter_mut().find(|(to, _)| *to == b) {
                    Some((_, face)) => *face = NONE,
                    None => out.push((b, f as u32)),
                }
                neighbours[a as usize].push(b);
                neighbours[b as usize].push(a);
            }
        }
        for list in &mut neighbours {
            list.sort_unstable();
            list.dedup();
        }
        let valence: Vec<u64> = neighbours.iter().map(|l| l.len() as u64).collect();
        let mut boundary = vec![false; n];
        for (a, out) in directed.iter().enumerate() {
            for &(b, _) in out {
                if !directed[b as usize].iter().any(|&(to, _)| to as usize == a) {
                    boundary[a] = true;
                    boundary[b as usize] = true;
                }
            }
        }
        let signature = (0..n)
            .map(|v| valence[v] << 1 | u64::from(boundary[v]))
            .collect();
        let mut directed_start = Vec::with_capacity(n + 1);
        directed_start.push(0);
        for out in &directed {
            directed_start.push(directed_start.last().copied().unwrap_or(0) + out.len());
        }
        let mut mesh = Self {
            triangles,
            directed: directed.concat(),
            directed_start,
            signature,
            neighbours,
            twin: Vec::new(),
        };
        mesh.twin = (0..3 * triangles.len() as u32)
            .map(|h| {
                let (a, b) = mesh.ends(h);
                mesh.triangle(b, a)
                    .map_or(NONE, |g| 3 * g + mesh.corner(g, b, a))
            })
            .collect();
        mesh
    }

    /// The tail and head of half-edge `h`.
    fn ends(&self, h: u32) -> (u32, u32) {
        let t = self.triangles[(h / 3) as usize];
        let k = (h % 3) as usize;
        (t[k], t[(k + 1) % 3])
    }

    /// The corner k of `face` at which its edge a → b starts (0 if it has none: `face` is
    /// always one [`Combinatorics::triangle`] found for a → b).
    fn corner(&self, face: u32, a: u32, b: u32) -> u32 {
        let t = self.triangles[face as usize];
        (0..3)
            .find(|&k| t[k] == a && t[(k + 1) % 3] == b)
            .unwrap_or(0) as u32
    }

    /// The triangle in which the directed edge a → b runs, if exactly one does.
    fn triangle(&self, a: u32, b: u32) -> Option<u32> {
        let a = a as usize;
        self.directed[self.directed_start[a]..self.directed_start[a + 1]]
            .iter()
            .find(|&&(to, _)| to == b)
            .map(|&(_, face)| face)
            .filter(|&f| f != NONE)
    }

    fn third(&self, face: u32, a: u32, b: u32) -> u32 {
        let t = self.triangles[face as usize];
        t.into_iter().find(|&x| x != a && x != b).unwrap_or(t[0])
    }

    /// Whether w is v or lies within two edges of it.
    fn within_two_rings(&self, v: u32, w: u32) -> bool {
        let near = |a: u32| a == w || self.neighbours[a as usize].binary_search(&w).is_ok();
        near(v) || self.neighbours[v as usize].iter().any(|&u| near(u))
    }

    fn alike(&self, v: u32, w: u32) -> bool {
        self.signature[v as usize] == self.signature[w as usize]
    }

    /// The triangle across the image of the directed edge x → y (which runs in a mapped
    /// triangle), given the images of x and y.
    fn image_across(&self, ix: u32, iy: u32, reverses: bool) -> Option<u32> {
        if reverses {
            self.triangle(ix, iy)
        } else {
            self.triangle(iy, ix)
        }
    }
}

/// What a growth does with a step whose new corner and its image differ in valence or
/// boundary.
#[derive(Debug, Clone, Copy)]
enum Deferral<'a> {
    /// Takes it when no other step is left: near a spot triangulated differently, the region
    /// arrives from every side first, and a wrong step there reaches little.
    Last,
    /// Takes it only where these images (the regions' vote) give the new corner the same
    /// image: two lines of evidence agree.
    WhereVoted(&'a [u32]),
    /// Never takes it: the growth stays in its seed's own piece of symmetric triangulation.
    Never,
}

/// A growing combinatorial map with the means to undo a trial.
struct Growth {
    image: Vec<u32>,
    /// Per assigned vertex, how many deferred steps lie on the path that reached it: 0 for
    /// the seed's own piece of symmetric triangulation, more beyond each spot triangulated
    /// differently that the growth went through.
    depth: Vec<u16>,
    contested: Vec<bool>,
    face_stamp: Vec<u32>,
    stamp: u32,
    /// Vertices assigned and vertices contested since the last [`Growth::undo`].
    assigned: Vec<u32>,
    newly_contested: Vec<u32>,
    /// Steps to take, each a half-edge x → y of a mapped triangle (3f + k), with the
    /// half-edge between the images of x and y in the image triangle, [`NONE`] where not yet
    /// known (the triangle across is then searched for).
    queue: std::collections::VecDeque<(u32, u32)>,
    doubtful: std::collections::VecDeque<(u32, u32)>,
    /// Steps deferred in the last growth (valence or boundary differing).
    deferred: usize,
}

impl Growth {
    fn new(n: usize, faces: usize) -> Self {
        Self {
            image: vec![NONE; n],
            depth: vec![0; n],
            contested: vec![false; n],
            face_stamp: vec![0; faces],
            stamp: 0,
            assigned: Vec::new(),
            newly_contested: Vec::new(),
            queue: std::collections::VecDeque::new(),
            doubtful: std::collections::VecDeque::new(),
            deferred: 0,
        }
    }

    fn undo(&mut self) {
        for v in self.assigned.drain(..) {
            self.image[v as usize] = NONE;
        }
        for v in self.newly_contested.drain(..) {
            self.contested[v as usize] = false;
        }
    }

    /// Grows the map from `seed`, whose corners go to `corners`, for at most `limit`
    /// triangle steps.
    fn grow(
        &mut self,
        mesh: &Combinatorics<'_>,
        seed: u32,
        corners: [u32; 3],
        reverses: bool,
        limit: usize,
    ) {
        self.grow_with(mesh, seed, corners, reverses, limit, Deferral::Last);
    }

    /// [`Growth::grow`], with steps whose valences differ taken as `deferral` says.
    fn grow_with(
        &mut self,
        mesh: &Combinatorics<'_>,
        seed: u32,
        corners: [u32; 3],
        reverses: bool,
        limit: usize,
        deferral: Deferral<'_>,
    ) {
        self.stamp += 1;
        let t = mesh.triangles[seed as usize];
        for (v, w) in t.into_iter().zip(corners) {
            self.assign(v, w, 0);
        }
        self.face_stamp[seed as usize] = self.stamp;
        self.queue.clear();
        self.doubtful.clear();
        self.deferred = 0;
        self.queue.extend((0..3).map(|k| (3 * seed + k, NONE)));
        self.spread(mesh, reverses, limit, deferral);
    }

    /// Grows the map from the vertices `accepted`, whose images `image` are taken as
    /// exact, over steps whose new corner matches its image in valence and boundary, or
    /// else gets the image the regions' vote gave it (`image` where not accepted).
    fn grow_from(
        &mut self,
        mesh: &Combinatorics<'_>,
        image: &[u32],
        accepted: &[bool],
        reverses: bool,
    ) {
        self.stamp += 1;
        self.queue.clear();
        self.doubtful.clear();
        self.deferred = 0;
        for (v, (&w, &a)) in image.iter().zip(accepted).enumerate() {
            if a {
                self.assign(v as u32, w, 0);
            }
        }
        for (f, t) in mesh.triangles.iter().enumerate() {
            if t.iter().all(|&v| accepted.get(v as usize) == Some(&true)) {
                self.face_stamp[f] = self.stamp;
                self.queue.extend((0..3).map(|k| (3 * f as u32 + k, NONE)));
            }
        }
        self.spread(mesh, reverses, usize::MAX, Deferral::WhereVoted(image));
    }

    /// Takes the queued steps, at most `limit`; steps whose new corner and its image differ
    /// in valence or boundary as `deferral` says.
    fn spread(
        &mut self,
        mesh: &Combinatorics<'_>,
        reverses: bool,
        limit: usize,
        deferral: Deferral<'_>,
    ) {
        let mut steps = 0;
        loop {
            let (h, image_h, doubtful) = match self.queue.pop_front() {
                Some((h, image_h)) => (h, image_h, false),
                None => match self.doubtful.pop_front() {
                    Some((h, image_h)) => (h, image_h, true),
                    None => break,
                },
            };
            if steps >= limit {
                break;
            }
            // A trial already doomed (a conflict, or more deferred steps than it may have
            // once grown to its limit) stops here: the judgement would refuse it anyway.
            if limit != usize::MAX
                && (!self.newly_contested.is_empty() || self.deferred * DEFERRED_PER > limit + 3)
            {
                break;
            }
            // The triangle across x → y runs y → x → z, from its corner k on.
            let back = mesh.twin[h as usize];
            if back == NONE {
                continue;
            }
            let (across, k) = (back / 3, back % 3);
            if self.face_stamp[across as usize] == self.stamp {
                continue;
            }
            let (x, y) = mesh.ends(h);
            let (ix, iy) = (self.image[x as usize], self.image[y as usize]);
            if ix == NONE || iy == NONE || self.contested[x as usize] || self.contested[y as usize]
            {
                continue;
            }
            // The image triangle across runs iy → ix → iz (ix → iy → iz where the map
            // reverses), from its corner k_image on.
            let image_back = if image_h == NONE {
                mesh.image_across(ix, iy, reverses).map_or(NONE, |g| {
                    let (a, b) = if reverses { (ix, iy) } else { (iy, ix) };
                    3 * g + mesh.corner(g, a, b)
                })
            } else {
                mesh.twin[image_h as usize]
            };
            if image_back == NONE {
                continue;
            }
            let (image_face, k_image) = (image_back / 3, image_back % 3);
            let z = mesh.triangles[across as usize][((k + 2) % 3) as usize];
            let iz = mesh.triangles[image_face as usize][((k_image + 2) % 3) as usize];
            if !doubtful && !mesh.alike(z, iz) {
                match deferral {
                    Deferral::Last => {
                        self.deferred += 1;
                        self.doubtful.push_back((h, image_h));
                        continue;
                    }
                    Deferral::WhereVoted(votes) if votes.get(z as usize) == Some(&iz) => {}
                    Deferral::WhereVoted(_) | Deferral::Never => continue,
                }
            }
            self.face_stamp[across as usize] = self.stamp;
            steps += 1;
            let depth = self.depth[x as usize]
                .max(self.depth[y as usize])
                .saturating_add(u16::from(doubtful));
            match self.image[z as usize] {
                NONE => self.assign(z, iz, depth),
                current if current == iz => {}
                _ => {
                    if !self.contested[z as usize] {
                        self.contested[z as usize] = true;
                        self.newly_contested.push(z);
                    }
                    continue;
                }
            }
            // Its edges x → z and z → y, with their images' half-edges: ix → iz and iz → iy
            // (iz → ix and iy → iz where the map reverses).
            let next = |j: u32| 3 * across + (k + j) % 3;
            let image_next = |j: u32| 3 * image_face + (k_image + j) % 3;
            let (image_xz, image_zy) = if reverses {
                (image_next(2), image_next(1))
            } else {
                (image_next(1), image_next(2))
            };
            self.queue.push_back((next(1), image_xz));
            self.queue.push_back((next(2), image_zy));
        }
    }

    fn assign(&mut self, v: u32, w: u32, depth: u16) {
        if self.image[v as usize] == NONE {
            self.image[v as usize] = w;
            self.depth[v as usize] = depth;
            self.assigned.push(v);
        }
    }
}

/// The trial growths of one seed.
struct Trial<'a> {
    mesh: &'a Combinatorics<'a>,
    surface: &'a Surface,
    /// The metric map.
    metric: &'a [u32],
}

impl Trial<'_> {
    /// The image of triangle `seed` (and the orientation) whose trial growth agrees best with
    /// the metric map, among the triangles around the metric image of its first corner; `None`
    /// when no trial is conflict-free, not the identity, and agrees well enough.
    fn best_image(
        &self,
        growth: &mut Growth,
        rings: &mut Rings,
        seed: u32,
        orientations: &[bool],
    ) -> Option<([u32; 3], bool)> {
        let mesh = self.mesh;
        let corners = mesh.triangles[seed as usize];
        let first = self.metric[corners[0] as usize];
        let mut candidates: Vec<u32> = rings
            .around(mesh, first, CANDIDATE_RINGS)
            .into_iter()
            .flat_map(|w| self.surface.fan(w))
            .collect();
        candidates.sort_unstable();
        candidates.dedup();
        let mut best: Option<(usize, [u32; 3], bool)> = None;
        for &face in &candidates {
            let [p, q, r] = mesh.triangles[face as usize];
            for &reverses in orientations {
                let rotations = if reverses {
                    [[p, r, q], [r, q, p], [q, p, r]]
                } else {
                    [[p, q, r], [q, r, p], [r, p, q]]
                };
                for image in rotations {
                    if !corners.iter().zip(image).all(|(&v, w)| mesh.alike(v, w)) {
                        continue;
                    }
                    growth.grow(mesh, seed, image, reverses, TRIAL_STEPS);
                    let grown = growth.assigned.len();
                    let conflicts = growth.newly_contested.len();
                    let deferred = growth.deferred;
                    let fixed = growth
                        .assigned
                        .iter()
                        .filter(|&&v| mesh.within_two_rings(v, growth.image[v as usize]))
                        .count();
                    // A region of (nearly) fixed points is the identity, which every
                    // triangulation has, or on a regular patch a shift of it by an edge or
                    // two. Few deferred steps: the region grows over a symmetric
                    // triangulation, not a wrong correspondence, whose valences soon stop
                    // matching.
                    if conflicts > 0
                        || 2 * fixed > grown
                        || grown < MIN_GROWN
                        || deferred * DEFERRED_PER > grown
                    {
                        growth.undo();
                        continue;
                    }
                    // Closeness scores AGREEMENT_RINGS + 1 − rings for each agreeing vertex,
                    // so that among regions that all agree, the one nearest the metric map
                    // wins (on a regular patch, shifted copies of the symmetry agree too).
                    let (mut agreeing, mut closeness) = (0, 0);
                    for &v in &growth.assigned {
                        let w = growth.image[v as usize];
                        if let Some(rings) =
                            rings.distance(mesh, self.metric[v as usize], w, AGREEMENT_RINGS)
                        {
                            agreeing += 1;
                            closeness += AGREEMENT_RINGS + 1 - rings;
                        }
                    }
                    growth.undo();
                    tracing::trace!(grown, agreeing, closeness, deferred, "trial");
                    if agreeing as f64 >= MIN_AGREEMENT * grown as f64
                        && best.is_none_or(|(c, _, _)| closeness > c)
                    {
                        best = Some((closeness, image, reverses));
                    }
                }
            }
        }
        best.map(|(_, image, reverses)| (image, reverses))
    }
}

/// Whether the map reverses the triangles' orientation, by the vote of the triangles it
/// carries exactly onto triangles; `None` without a clear majority (two to one).
fn orientation(mesh: &Combinatorics<'_>, image_vertex: &[u32]) -> Option<bool> {
    let (mut reversing, mut preserving) = (0usize, 0usize);
    for t in mesh.triangles {
        let [a, b, c] = t.map(|v| image_vertex.get(v as usize).copied().unwrap_or(NONE));
        if a == NONE || a == b || b == c || a == c || t.contains(&a) && t.contains(&b) {
            continue;
        }
        if mesh
            .triangle(b, a)
            .is_some_and(|f| mesh.third(f, a, b) == c)
        {
            reversing += 1;
        } else if mesh
            .triangle(a, b)
            .is_some_and(|f| mesh.third(f, a, b) == c)
        {
            preserving += 1;
        }
    }
    tracing::trace!(reversing, preserving, "orientation vote");
    if reversing > 2 * preserving && reversing > 0 {
        Some(true)
    } else if preserving > 2 * reversing && preserving > 0 {
        Some(false)
    } else {
        None
    }
}

/// Ring distances between vertices by breadth-first search, with a reusable visit stamp.
struct Rings {
    stamp: Vec<u32>,
    current: u32,
    frontier: Vec<u32>,
    next: Vec<u32>,
}

impl Rings {
    fn new(n: usize) -> Self {
        Self {
            stamp: vec![0; n],
            current: 0,
            frontier: Vec::new(),
            next: Vec::new(),
        }
    }

    /// The vertices within `rings` rings of `a`, `a` first.
    fn around(&mut self, mesh: &Combinatorics<'_>, a: u32, rings: usize) -> Vec<u32> {
        self.current += 1;
        self.stamp[a as usize] = self.current;
        let mut found = vec![a];
        let mut start = 0;
        for _ in 0..rings {
            let end = found.len();
            for i in start..end {
                for &w in &mesh.neighbours[found[i] as usize] {
                    if self.stamp[w as usize] != self.current {
                        self.stamp[w as usize] = self.current;
                        found.push(w);
                    }
                }
            }
            start = end;
        }
        found
    }

    /// How many rings from `a` the vertex `b` lies, if within `rings`.
    fn distance(
        &mut self,
        mesh: &Combinatorics<'_>,
        a: u32,
        b: u32,
        rings: usize,
    ) -> Option<usize> {
        if a == b {
            return Some(0);
        }
        self.current += 1;
        self.frontier.clear();
        self.frontier.push(a);
        self.stamp[a as usize] = self.current;
        for ring in 1..=rings {
            self.next.clear();
            for &u in &self.frontier {
                for &w in &mesh.neighbours[u as usize] {
                    if w == b {
                        return Some(ring);
                    }
                    if self.stamp[w as usize] != self.current {
                        self.stamp[w as usize] = self.current;
                        self.next.push(w);
                    }
                }
            }
            std::mem::swap(&mut self.frontier, &mut self.next);
        }
        None
    }
}

/// [`Snapper::alike_images`] on the combinatorics `mesh`.
fn alike_under(mesh: &Combinatorics<'_>, image_vertex: &[u32]) -> Vec<bool> {
    image_vertex
        .iter()
        .enumerate()
        .map(|(v, &w)| (w as usize) < image_vertex.len() && mesh.alike(v as u32, w))
        .collect()
}

/// Snaps the vertex map `image_vertex` (one image vertex per vertex of the consistently
/// oriented `surface`) onto a combinatorial automorphism of the triangulation near it, where
/// the triangulation has one; see the module's documentation. [`Snapper`] snaps several maps
/// of one mesh, growing each region once.
pub fn snap_to_triangulation(surface: &Surface, image_vertex: &[u32]) -> Snapped {
    Snapper::with_vertices(surface, image_vertex.len()).snap(image_vertex)
}

/// Most regions a [`Snapper`] keeps, two maps' worth: a region of a 50,000-vertex mesh takes
/// 0.4 MB.
const KEPT_REGIONS: usize = 2 * REGIONS;

/// A region grown from one seed, as a vote: each vertex's image ([`NONE`] where unreached or
/// contested) and the deferred steps on the path that reached it.
type Region = std::rc::Rc<[(u32, u16)]>;

/// [`snap_to_triangulation`] for several maps of one mesh: the mesh's combinatorics are built
/// once, and a region is grown once. A region depends only on its seed triangle, the seed's
/// image and the orientation, and the rounds of one dense map find mostly the same seeds
/// again (david1: 24 regions a round, every round but the first the same).
pub struct Snapper<'a> {
    surface: &'a Surface,
    mesh: Combinatorics<'a>,
    growth: Growth,
    rings: Rings,
    /// Regions grown, by (seed, the images of its corners, reverses).
    regions: std::collections::HashMap<(u32, [u32; 3], bool), Region>,
}

impl<'a> Snapper<'a> {
    /// A snapper for maps of the vertices of `surface`.
    pub fn new(surface: &'a Surface) -> Self {
        Self::with_vertices(surface, surface.fans.len())
    }

    /// A snapper for maps of `n` vertices on the triangles of `surface`.
    fn with_vertices(surface: &'a Surface, n: usize) -> Self {
        let triangles = surface.triangles();
        Self {
            surface,
            mesh: Combinatorics::new(n, triangles),
            growth: Growth::new(n, triangles.len()),
            rings: Rings::new(n),
            regions: std::collections::HashMap::new(),
        }
    }

    /// The region grown from `seed` with its corners sent to `image`, and whether it was
    /// grown before.
    fn region(&mut self, seed: u32, image: [u32; 3], reverses: bool) -> (Region, bool) {
        if let Some(region) = self.regions.get(&(seed, image, reverses)) {
            return (region.clone(), true);
        }
        let growth = &mut self.growth;
        growth.grow(&self.mesh, seed, image, reverses, usize::MAX);
        let region: Region = (0..growth.image.len())
            .map(|v| {
                if growth.contested[v] {
                    (NONE, 0)
                } else {
                    (growth.image[v], growth.depth[v])
                }
            })
            .collect();
        growth.undo();
        if self.regions.len() < KEPT_REGIONS {
            self.regions.insert((seed, image, reverses), region.clone());
        }
        (region, false)
    }

    /// The mesh whose maps this snapper snaps.
    pub fn surface(&self) -> &'a Surface {
        self.surface
    }

    /// Per vertex, whether `image_vertex` sends it to a vertex of its own valence and boundary
    /// status (the signature the snap's steps compare), as any image under an automorphism of
    /// the triangulation must be.
    pub fn alike_images(&self, image_vertex: &[u32]) -> Vec<bool> {
        if image_vertex.len() != self.growth.image.len() {
            let mesh = Combinatorics::new(image_vertex.len(), self.surface.triangles());
            return alike_under(&mesh, image_vertex);
        }
        alike_under(&self.mesh, image_vertex)
    }

    /// [`snap_to_triangulation`] of `image_vertex`, which has one image per vertex of the mesh.
    pub fn snap(&mut self, image_vertex: &[u32]) -> Snapped {
        let n = image_vertex.len();
        if n != self.growth.image.len() {
            return Snapper::with_vertices(self.surface, n).snap(image_vertex);
        }
        let surface = self.surface;
        let triangles = surface.triangles();
        let mut reverses_orientation = orientation(&self.mesh, image_vertex);
        // Seeds spread over the mesh by a stride coprime to the triangle count, near the golden
        // section of it: files list triangles in spatially coherent order, and the multiples of
        // such a stride fill the list evenly (a stride near half of it alternated between two
        // runs of neighbouring triangles, so all seeds fell in two spots).
        let faces = triangles.len();
        let stride = (0..)
            .map(|k| (faces as f64 * GOLDEN_SECTION) as usize + k)
            .find(|&s| gcd(s, faces.max(1)) == 1)
            .unwrap_or(1);
        // Each accepted seed grows its own region over the whole mesh; the regions vote.
        let mut votes: Vec<Region> = Vec::new();
        let mut reused = 0;
        let mut tried = 0;
        let mut index = 0usize;
        for _ in 0..faces {
            if tried >= MAX_SEEDS || votes.len() >= REGIONS {
                break;
            }
            index = (index + stride) % faces.max(1);
            if triangles[index].iter().any(|&v| v as usize >= n) {
                continue;
            }
            tried += 1;
            let orientations: &[bool] = match reverses_orientation {
                Some(true) => &[true],
                Some(false) => &[false],
                None => &[true, false],
            };
            let trial = Trial {
                mesh: &self.mesh,
                surface,
                metric: image_vertex,
            };
            if let Some((image, reverses)) = trial.best_image(
                &mut self.growth,
                &mut self.rings,
                index as u32,
                orientations,
            ) {
                let (region, again) = self.region(index as u32, image, reverses);
                votes.push(region);
                reused += usize::from(again);
                reverses_orientation = Some(reverses);
            }
        }
        let regions = votes.len();
        let (mesh, growth, rings) = (&self.mesh, &mut self.growth, &mut self.rings);
        // A vertex's image: among the regions that reach it through the fewest deferred steps,
        // the one most give it, if at least two do, a third of those, and twice as many as give
        // any other. A region seeded in the vertex's own piece of symmetric triangulation reaches
        // it directly; one seeded beyond a seam gets there only through steps whose valences
        // differ, and what it grows past a seam is often a wrong correspondence.
        let mut ballot: Vec<(u32, usize)> = Vec::with_capacity(regions);
        let mut image: Vec<u32> = (0..n)
            .map(|v| {
                ballot.clear();
                let shallowest = votes
                    .iter()
                    .filter(|region| region[v].0 != NONE)
                    .map(|region| region[v].1)
                    .min()
                    .unwrap_or(0);
                let mut reached = 0;
                for region in &votes {
                    let (w, depth) = region[v];
                    if w == NONE || depth > shallowest {
                        continue;
                    }
                    reached += 1;
                    match ballot.iter_mut().find(|(x, _)| *x == w) {
                        Some((_, count)) => *count += 1,
                        None => ballot.push((w, 1)),
                    }
                }
                ballot.sort_unstable_by_key(|&(_, count)| std::cmp::Reverse(count));
                let runner_up = ballot.get(1).map_or(0, |&(_, count)| count);
                match ballot.first() {
                    Some(&(w, count))
                        if count >= 2 && count >= 2 * runner_up && 3 * count >= reached =>
                    {
                        w
                    }
                    _ => NONE,
                }
            })
            .collect();
        // Acceptance: every triangle around the vertex lands on a triangle, and the image is
        // claimed once.
        let mut snapped: Vec<bool> = image.iter().map(|&w| w != NONE).collect();
        if let Some(reverses) = reverses_orientation {
            for t in triangles {
                let [a, b, c] = t.map(|v| image[v as usize]);
                let lands = [a, b, c].iter().all(|&w| w != NONE)
                    && if reverses {
                        mesh.triangle(b, a)
                    } else {
                        mesh.triangle(a, b)
                    }
                    .is_some_and(|f| mesh.third(f, a, b) == c);
                if !lands {
                    for &v in t {
                        snapped[v as usize] = false;
                    }
                }
            }
        }
        // Each connected piece of the snapped vertices must agree with the metric map on a part
        // of it; a piece that does not was grown past a spot triangulated differently.
        let mut piece = vec![NONE; n];
        let mut members = Vec::new();
        for start in 0..n {
            if !snapped[start] || piece[start] != NONE {
                continue;
            }
            members.clear();
            members.push(start as u32);
            piece[start] = start as u32;
            let mut next = 0;
            while let Some(&v) = members.get(next) {
                next += 1;
                for &w in &mesh.neighbours[v as usize] {
                    if snapped[w as usize] && piece[w as usize] == NONE {
                        piece[w as usize] = start as u32;
                        members.push(w);
                    }
                }
            }
            let agreeing = members
                .iter()
                .filter(|&&v| {
                    rings
                        .distance(
                            mesh,
                            image_vertex[v as usize],
                            image[v as usize],
                            PIECE_RINGS,
                        )
                        .is_some()
                })
                .count();
            tracing::trace!(size = members.len(), agreeing, "snapped piece");
            if (agreeing as f64) < PIECE_AGREEMENT * members.len() as f64 {
                for &v in &members {
                    snapped[v as usize] = false;
                }
            }
        }
        drop_double_claims(&image, &mut snapped);
        // The accepted vertices are exact. From them the map grows once more, over steps whose
        // valences match or whose new corner gets the image the vote gave it: into parts the
        // regions reached patchily (past seams, in several versions), where the votes were
        // mostly right but too few triangles landed. A vertex this growth contests, or whose
        // image it claims twice, is dropped.
        if let Some(reverses) = reverses_orientation {
            growth.grow_from(mesh, &image, &snapped, reverses);
            for v in 0..n {
                let w = growth.image[v];
                snapped[v] = w != NONE && !growth.contested[v];
                image[v] = if snapped[v] { w } else { NONE };
            }
            growth.undo();
            drop_double_claims(&image, &mut snapped);
        }
        let image_vertex: Vec<u32> = (0..n)
            .map(|v| {
                if snapped[v] {
                    image[v]
                } else {
                    image_vertex[v]
                }
            })
            .collect();
        let result = Snapped {
            image_vertex,
            snapped,
            regions,
            reverses_orientation,
        };
        tracing::debug!(
            regions,
            seeds = tried,
            reused,
            fraction = result.fraction(),
            "snap to the triangulation's symmetry"
        );
        result
    }
}

/// Seed triangles [`triangulation_reflection`] tries, each against every triangle of the
/// mesh whose corners match the seed's in valence, boundary and the valences around them.
const SEARCH_SEEDS: usize = 24;
/// [`triangulation_reflection`] stops trying seeds once its pieces reach this fraction of the
/// vertices.
const SEARCH_ENOUGH: f64 = 0.9;
/// The least fraction of the vertices the pieces of [`triangulation_reflection`] must reach
/// to be returned.
const SEARCH_LEAST: f64 = 0.2;
/// A piece of [`triangulation_reflection`] joins those before it when the joined images send
/// at least this fraction of its images that fall among them back where they came from (a
/// reflection is an involution): the same symmetry seen from another seed, not a different
/// one ([`agrees`]).
const PIECES_AGREE: f64 = 0.9;
/// A trial of [`triangulation_reflection`] that passes at [`TRIAL_STEPS`] is grown this many
/// times further and judged again before it is grown over its whole piece: on a regular
/// patch a shifted copy of the reflection (a glide) survives the first judgement and dies
/// here (measured on TOSCA david1: without it, 822 full growths and 40 s).
const SEARCH_LONGER: usize = 8;

/// The triangulation's own orientation-reversing symmetry, found from the triangulation
/// alone. Why: where no metric map comes near the true reflection (a glued kid whose search
/// found only wrong candidates), no metric map can propose the seeds' images, so every
/// triangle of the mesh is tried as the image of a few seed triangles. Each seed's best trial
/// grows over its own piece of symmetric triangulation only (never across a step whose
/// valences differ, so not past a glued contact or a seam); the seeds' pieces are joined in
/// seed order where they agree with those before them (`PIECES_AGREE`), and a seed inside
/// what is joined already is skipped.
/// Returned as [`snap_to_triangulation`] leaves a map: the joined vertices snapped, every
/// other one given the image of the nearest snapped vertex. `None` when the pieces reach
/// less than `SEARCH_LEAST` of the vertices (a mesh whose halves are triangulated
/// differently).
pub fn triangulation_reflection(surface: &Surface) -> Option<Snapped> {
    let n = surface.fans.len();
    let triangles = surface.triangles();
    let faces = triangles.len();
    let mesh = Combinatorics::new(n, triangles);
    // Around each vertex, its neighbours' signatures (sorted, so independent of where the
    // ring starts and of its direction): a seed corner's image must match it, which leaves
    // few of the mesh's triangles to try.
    let ring: Vec<Vec<u64>> = mesh
        .neighbours
        .iter()
        .map(|around| {
            let mut ring: Vec<u64> = around.iter().map(|&w| mesh.signature[w as usize]).collect();
            ring.sort_unstable();
            ring
        })
        .collect();
    let matches = |v: u32, w: u32| mesh.alike(v, w) && ring[v as usize] == ring[w as usize];
    let mut growth = Growth::new(n, faces);
    let stride = (0..)
        .map(|k| (faces as f64 * GOLDEN_SECTION) as usize + k)
        .find(|&s| gcd(s, faces.max(1)) == 1)
        .unwrap_or(1);
    // Whether the trial just grown is refused, as [`Trial::best_image`] refuses its own
    // (less the agreement with a metric map, which there is none of here).
    let refused = |growth: &Growth| {
        let grown = growth.assigned.len();
        let fixed = growth
            .assigned
            .iter()
            .filter(|&&v| mesh.within_two_rings(v, growth.image[v as usize]))
            .count();
        !growth.newly_contested.is_empty() || 2 * fixed > grown || grown < MIN_GROWN
    };
    let piece_of = |growth: &Growth| -> Vec<(u32, u32)> {
        growth
            .assigned
            .iter()
            .filter(|&&v| !growth.contested[v as usize])
            .map(|&v| (v, growth.image[v as usize]))
            .collect()
    };
    let mut image_vertex = vec![NONE; n];
    let mut claimed = vec![false; n];
    let (mut index, mut trials, mut joined, mut reached) = (0usize, 0usize, 0usize, 0usize);
    for _ in 0..SEARCH_SEEDS.min(faces) {
        index = (index + stride) % faces.max(1);
        let seed = index as u32;
        let corners = triangles[index];
        if corners
            .iter()
            .any(|&v| v as usize >= n || image_vertex[v as usize] != NONE)
        {
            continue;
        }
        let mut best: Option<Vec<(u32, u32)>> = None;
        for &[p, q, r] in triangles {
            for image in [[p, r, q], [r, q, p], [q, p, r]] {
                if !corners.iter().zip(image).all(|(&v, w)| matches(v, w)) {
                    continue;
                }
                trials += 1;
                let mut doomed = false;
                for limit in [TRIAL_STEPS, SEARCH_LONGER * TRIAL_STEPS] {
                    if !doomed {
                        growth.grow_with(&mesh, seed, image, true, limit, Deferral::Never);
                        doomed = refused(&growth);
                        growth.undo();
                    }
                }
                if doomed {
                    continue;
                }
                growth.grow_with(&mesh, seed, image, true, usize::MAX, Deferral::Never);
                let piece = piece_of(&growth);
                growth.undo();
                if best.as_ref().is_none_or(|b| piece.len() > b.len()) {
                    best = Some(piece);
                }
            }
        }
        let Some(piece) = best else {
            continue;
        };
        if reached > 0 && !agrees(&mesh, &image_vertex, &piece) {
            continue;
        }
        joined += 1;
        for (v, w) in piece {
            if image_vertex[v as usize] == NONE && !claimed[w as usize] {
                image_vertex[v as usize] = w;
                claimed[w as usize] = true;
                reached += 1;
            }
        }
        if reached as f64 >= SEARCH_ENOUGH * n as f64 {
            break;
        }
    }
    tracing::debug!(trials, joined, reached, "triangulation reflection");
    if (reached as f64) < SEARCH_LEAST * n as f64 {
        return None;
    }
    let snapped: Vec<bool> = image_vertex.iter().map(|&w| w != NONE).collect();
    // The vertices not reached take the image of the nearest reached one (breadth first).
    let mut queue: std::collections::VecDeque<u32> =
        (0..n as u32).filter(|&v| snapped[v as usize]).collect();
    while let Some(v) = queue.pop_front() {
        for &w in &mesh.neighbours[v as usize] {
            if image_vertex[w as usize] == NONE {
                image_vertex[w as usize] = image_vertex[v as usize];
                queue.push_back(w);
            }
        }
    }
    // A vertex of a piece of the mesh the region never reached keeps itself.
    for (v, w) in image_vertex.iter_mut().enumerate() {
        if *w == NONE {
            *w = v as u32;
        }
    }
    Some(Snapped {
        image_vertex,
        snapped,
        regions: joined,
        reverses_orientation: Some(true),
    })
}

/// Whether `piece` agrees with the images joined so far (`PIECES_AGREE`): a reflection is
/// an involution, so where the piece sends a vertex into what is joined, the joined image
/// there must be that vertex again (or a neighbour of it). Measured: the wrong pieces (on
/// regular patches of TOSCA horse1 and david1, 44-169 vertices) send all their images into
/// joined vertices and none back; a right piece that is its own mirror (kid12's second, 3,021
/// vertices) sends none there and joins unchecked. Adjacency is no test: across a glued
/// contact a piece's vertices neighbour joined ones whose images lie far from theirs
/// (kid12: 1 of 17 such pairs near).
fn agrees(mesh: &Combinatorics<'_>, joined: &[u32], piece: &[(u32, u32)]) -> bool {
    let (mut checked, mut agreeing) = (0usize, 0usize);
    for &(v, w) in piece {
        let back = joined[w as usize];
        if back == NONE {
            continue;
        }
        checked += 1;
        agreeing +=
            usize::from(back == v || mesh.neighbours[v as usize].binary_search(&back).is_ok());
    }
    tracing::trace!(size = piece.len(), checked, agreeing, "triangulation piece");
    agreeing as f64 >= PIECES_AGREE * checked as f64
}

/// Unsnaps every vertex whose image another snapped vertex shares.
fn drop_double_claims(image: &[u32], snapped: &mut [bool]) {
    let mut claims = vec![0u32; image.len()];
    for (v, &w) in image.iter().enumerate() {
        if snapped[v] {
            claims[w as usize] += 1;
        }
    }
    for (v, &w) in image.iter().enumerate() {
        if snapped[v] && claims[w as usize] > 1 {
            snapped[v] = false;
        }
    }
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { gcd(b, a % b) }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SIDE: u32 = 31;

    /// A planar grid of SIDE × SIDE vertices; `mirrored` splits the cells left of the middle
    /// column by one diagonal and those right of it by the mirrored one, so that the left-right
    /// reflection carries triangles onto triangles; otherwise every cell is split alike and it
    /// does not.
    fn grid(mirrored: bool) -> Surface {
        grid_with_seam(mirrored, 0..0)
    }

    /// [`grid`], with the cells left of the middle in the rows of `seam` split in four around
    /// a centre vertex (numbered after the grid's): a band triangulated differently left and
    /// right, which the reflection does not preserve, between two pieces it does.
    fn grid_with_seam(mirrored: bool, seam: std::ops::Range<u32>) -> Surface {
        let at = |i: u32, j: u32| j * SIDE + i;
        let mut triangles = Vec::new();
        let mut vertices = SIDE * SIDE;
        for j in 0..SIDE - 1 {
            for i in 0..SIDE - 1 {
                let (v00, v10, v01, v11) = (at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1));
                if seam.contains(&j) && i < (SIDE - 1) / 2 {
                    let c = vertices;
                    vertices += 1;
                    triangles.extend([[v00, v10, c], [v10, v11, c], [v11, v01, c], [v01, v00, c]]);
                } else if mirrored && i >= (SIDE - 1) / 2 {
                    triangles.push([v00, v10, v01]);
                    triangles.push([v10, v11, v01]);
                } else {
                    triangles.push([v00, v10, v11]);
                    triangles.push([v00, v11, v01]);
                }
            }
        }
        Surface::new(vertices as usize, &triangles)
    }

    fn reflection() -> Vec<u32> {
        (0..SIDE * SIDE)
            .map(|v| (v / SIDE) * SIDE + (SIDE - 1 - v % SIDE))
            .collect()
    }

    /// The reflection with every seventh image moved one vertex along its row: a metric map
    /// an edge length off in places.
    fn near_reflection() -> Vec<u32> {
        reflection()
            .into_iter()
            .enumerate()
            .map(|(v, w)| if v % 7 == 3 && w % SIDE > 0 { w - 1 } else { w })
            .collect()
    }

    /// Each half-edge's twin runs the same edge the other way, the twin of the twin is the
    /// half-edge itself, and exactly the grid's border edges have none.
    #[test]
    fn every_inner_half_edge_has_its_reverse_as_twin() {
        let surface = grid(true);
        let mesh = Combinatorics::new(surface.fans.len(), surface.triangles());
        let mut border = 0;
        for h in 0..mesh.twin.len() as u32 {
            let (a, b) = mesh.ends(h);
            match mesh.twin[h as usize] {
                NONE => {
                    border += 1;
                    let on_border = |v: u32| {
                        [0, SIDE - 1].contains(&(v % SIDE)) || [0, SIDE - 1].contains(&(v / SIDE))
                    };
                    assert!(
                        on_border(a) && on_border(b),
                        "{a} → {b} inside without a twin"
                    );
                }
                twin => {
                    assert_eq!(mesh.ends(twin), (b, a));
                    assert_eq!(mesh.twin[twin as usize], h);
                }
            }
        }
        assert_eq!(border, 4 * (SIDE as usize - 1));
    }

    /// A snapper that snaps several maps of one mesh in turn gives each what a fresh snap
    /// gives it, and grows no region again for a map it has snapped before. The grid split
    /// all one way has two symmetries, the transpose (a reflection) and the half turn, which
    /// grow different regions from the same seeds.
    #[test]
    fn a_snapper_snaps_each_map_as_a_fresh_snap_does() {
        let surface = grid(false);
        let near = |symmetry: &dyn Fn(u32, u32) -> (u32, u32)| -> Vec<u32> {
            (0..SIDE * SIDE)
                .map(|v| {
                    let (i, j) = symmetry(v % SIDE, v / SIDE);
                    let i = if v % 7 == 3 && i > 0 { i - 1 } else { i };
                    j * SIDE + i
                })
                .collect()
        };
        let transpose = near(&|i, j| (j, i));
        let half_turn = near(&|i, j| (SIDE - 1 - i, SIDE - 1 - j));
        let maps = [transpose.clone(), half_turn, transpose];
        let mut snapper = Snapper::new(&surface);
        let mut grown = Vec::new();
        let mut snaps = Vec::new();
        for map in &maps {
            let snapped = snapper.snap(map);
            assert_eq!(snapped, snap_to_triangulation(&surface, map));
            snaps.push(snapped);
            grown.push(snapper.regions.len());
        }
        assert_eq!(snaps[0].reverses_orientation, Some(true));
        assert_eq!(snaps[1].reverses_orientation, Some(false));
        assert!(
            snaps[0].fraction() > 0.9 && snaps[1].fraction() > 0.9,
            "snapped {} and {}",
            snaps[0].fraction(),
            snaps[1].fraction()
        );
        assert_eq!(grown[2], grown[1], "the first map's regions grown again");
    }

    #[test]
    fn a_symmetric_triangulation_snaps_to_its_exact_reflection() {
        let surface = grid(true);
        let truth = reflection();
        let metric = near_reflection();
        let wrong_before = metric.iter().zip(&truth).filter(|(a, b)| a != b).count();
        assert!(wrong_before > 100, "{wrong_before} images off before");
        let snapped = snap_to_triangulation(&surface, &metric);
        assert_eq!(snapped.reverses_orientation, Some(true));
        assert_eq!(
            snapped.image_vertex, truth,
            "every image exact after the snap"
        );
        assert!(snapped.fraction() == 1.0, "snapped {}", snapped.fraction());
    }

    #[test]
    fn pieces_beyond_a_seam_take_the_images_of_their_own_regions() {
        // Growth from the larger piece below the seam crosses it only by steps whose valences
        // differ, and what it grows above is a wrong correspondence, the same for all its
        // regions, which outnumber those seeded above; those, which reach the piece above
        // directly, must decide there.
        let seam = 20..23;
        let surface = grid_with_seam(true, seam.clone());
        let n = surface.fans.len();
        let grid_vertices = (SIDE * SIDE) as usize;
        // The centres have no partner; the metric map sends them to their first neighbour's.
        let mut metric = near_reflection();
        let truth = reflection();
        for c in grid_vertices..n {
            let corner = surface.neighbours(c as u32).next().unwrap_or(0);
            metric.push(truth[corner as usize]);
        }
        let snapped = snap_to_triangulation(&surface, &metric);
        let on_seam =
            |v: usize| v >= grid_vertices || (seam.start..=seam.end).contains(&(v as u32 / SIDE));
        let wrong = (0..grid_vertices)
            .filter(|&v| snapped.snapped[v] && snapped.image_vertex[v] != truth[v])
            .count();
        assert_eq!(wrong, 0, "vertices snapped onto a wrong image");
        let off_seam: Vec<usize> = (0..n).filter(|&v| !on_seam(v)).collect();
        let exact = off_seam.iter().filter(|&&v| snapped.snapped[v]).count();
        assert!(
            exact as f64 >= 0.9 * off_seam.len() as f64,
            "{exact} of the {} vertices off the seam snapped",
            off_seam.len()
        );
    }

    #[test]
    fn a_triangulation_without_the_symmetry_keeps_its_metric_map() {
        let surface = grid(false);
        let metric = near_reflection();
        let snapped = snap_to_triangulation(&surface, &metric);
        // The reflection flips every cell's diagonal, so it carries no triangle onto a
        // triangle: nothing may be snapped, and the metric map stands.
        assert!(
            snapped.fraction() < 0.02,
            "snapped {} of a triangulation the reflection does not preserve",
            snapped.fraction()
        );
        let changed = snapped
            .image_vertex
            .iter()
            .zip(&metric)
            .filter(|(a, b)| a != b)
            .count();
        assert!(changed <= 20, "{changed} images changed");
    }

    #[test]
    fn the_identity_is_never_the_snapped_symmetry() {
        // A metric map that is the identity, and a triangulation that has the identity (as
        // all do): regions of fixed points are refused.
        let surface = grid(true);
        let identity: Vec<u32> = (0..SIDE * SIDE).collect();
        let snapped = snap_to_triangulation(&surface, &identity);
        assert_eq!(snapped.fraction(), 0.0);
        assert_eq!(snapped.image_vertex, identity);
    }

    /// A SIDE × SIDE grid whose cells are split by diagonals chosen by a fixed pseudo-random
    /// sequence: irregular, so that it has none of a regular lattice's many symmetries.
    /// `mirrored`: the cells right of the middle take the mirror images of those left of it,
    /// so that the left-right reflection is the triangulation's one symmetry (but the
    /// identity); otherwise it has none. The cells left of the middle in the rows of `seam`
    /// are split in four around a centre vertex, as in [`grid_with_seam`].
    fn scrambled_grid(mirrored: bool, seam: std::ops::Range<u32>) -> Surface {
        let at = |i: u32, j: u32| j * SIDE + i;
        let mut state = 0x2545_f491_u32;
        let mut diagonal = |_: u32| {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state & 1 == 0
        };
        let half = (SIDE - 1) / 2;
        let mut triangles = Vec::new();
        let mut vertices = SIDE * SIDE;
        for j in 0..SIDE - 1 {
            let left: Vec<bool> = (0..SIDE - 1).map(&mut diagonal).collect();
            for i in 0..SIDE - 1 {
                let (v00, v10, v01, v11) = (at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1));
                // The mirror image of a cell split along one diagonal is split along the other.
                let anti = if mirrored && i >= half {
                    !left[(SIDE - 2 - i) as usize]
                } else {
                    left[i as usize]
                };
                if seam.contains(&j) && i < half {
                    let c = vertices;
                    vertices += 1;
                    triangles.extend([[v00, v10, c], [v10, v11, c], [v11, v01, c], [v01, v00, c]]);
                } else if anti {
                    triangles.extend([[v00, v10, v01], [v10, v11, v01]]);
                } else {
                    triangles.extend([[v00, v10, v11], [v00, v11, v01]]);
                }
            }
        }
        Surface::new(vertices as usize, &triangles)
    }

    #[test]
    fn the_triangulations_reflection_is_found_without_a_metric_map() {
        let surface = scrambled_grid(true, 0..0);
        let truth = reflection();
        let found = triangulation_reflection(&surface).expect("the mirrored grid's reflection");
        assert_eq!(found.reverses_orientation, Some(true));
        let wrong = (0..truth.len())
            .filter(|&v| found.snapped[v] && found.image_vertex[v] != truth[v])
            .count();
        assert_eq!(wrong, 0, "vertices given a wrong image");
        assert!(found.fraction() >= 0.9, "reached {}", found.fraction());
    }

    #[test]
    fn the_pieces_on_both_sides_of_a_seam_are_joined() {
        // The seam's band is triangulated differently left and right, so no growth crosses
        // it: the pieces above and below are found from seeds of their own and joined.
        let seam = 12..15;
        let surface = scrambled_grid(true, seam.clone());
        let grid_vertices = (SIDE * SIDE) as usize;
        let truth = reflection();
        let found = triangulation_reflection(&surface).expect("the reflection off the seam");
        let wrong = (0..grid_vertices)
            .filter(|&v| found.snapped[v] && found.image_vertex[v] != truth[v])
            .count();
        assert_eq!(wrong, 0, "vertices given a wrong image");
        let row = |v: usize| v as u32 / SIDE;
        let above: Vec<usize> = (0..grid_vertices)
            .filter(|&v| row(v) > seam.end + 1)
            .collect();
        let below: Vec<usize> = (0..grid_vertices)
            .filter(|&v| row(v) + 1 < seam.start)
            .collect();
        for (side, piece) in [("above", above), ("below", below)] {
            let reached = piece.iter().filter(|&&v| found.snapped[v]).count();
            assert!(
                reached as f64 >= 0.9 * piece.len() as f64,
                "{reached} of the {} vertices {side} the seam reached",
                piece.len()
            );
        }
    }

    #[test]
    fn a_triangulation_without_a_reflection_has_none_to_find() {
        assert!(triangulation_reflection(&scrambled_grid(false, 0..0)).is_none());
    }

    /// Vertex positions of [`scrambled_grid`]: grid vertices at their (column, row), each
    /// seam centre at its cell's centre.
    fn scrambled_grid_positions(seam: std::ops::Range<u32>) -> Vec<[f64; 3]> {
        let mut positions: Vec<[f64; 3]> = (0..SIDE * SIDE)
            .map(|v| [(v % SIDE) as f64, (v / SIDE) as f64, 0.0])
            .collect();
        for j in seam {
            for i in 0..(SIDE - 1) / 2 {
                positions.push([i as f64 + 0.5, j as f64 + 0.5, 0.0]);
            }
        }
        positions
    }

    #[test]
    fn the_triangulation_map_places_its_unreached_vertices_whatever_the_second_start() {
        // The seam's band is not reached: its vertices are placed by a functional map, from
        // the nearest reached images and from a second start (a wrong map, the identity, or
        // the right one), and the placement with the lower functional residual is kept. On
        // this flat grid every start ends exact (measured: 107 free vertices, all exact,
        // residual 0.0006 each), so a wrong second start must not cost any of them.
        let seam = 12..15;
        let surface = scrambled_grid(true, seam.clone());
        let positions = scrambled_grid_positions(seam);
        let n = positions.len();
        let operators = diffsym_laplacian::assemble(&positions, surface.triangles()).unwrap();
        let basis = diffsym_eigensolver::solve(
            &operators,
            &diffsym_eigensolver::EigenParams {
                count: 30,
                ..Default::default()
            },
            faer::Par::Seq,
        )
        .unwrap();
        let embedding =
            diffsym_distance::DiffusionEmbedding::new(&basis, &Default::default()).unwrap();
        let sources: Vec<u32> = (0..n as u32).step_by(7).collect();
        let dense = |second: Option<&[u32]>| {
            crate::triangulation_dense_map(
                &embedding,
                basis.vectors.as_ref(),
                &operators.mass,
                &positions,
                &surface,
                &sources,
                second,
                faer::Par::Seq,
            )
            .unwrap()
            .expect("the reflection off the seam")
        };
        let found = triangulation_reflection(&surface).unwrap();
        let truth = reflection();
        let free: Vec<usize> = (0..truth.len()).filter(|&v| !found.snapped[v]).collect();
        let exact = |map: &crate::DenseMap| {
            free.iter()
                .filter(|&&v| map.image_vertex[v] == truth[v])
                .count() as f64
                / free.len() as f64
        };
        let identity: Vec<u32> = (0..n as u32).collect();
        let mut mirror = identity.clone();
        mirror[..truth.len()].copy_from_slice(&truth);
        let own = dense(None);
        let from_identity = dense(Some(&identity));
        let from_mirror = dense(Some(&mirror));
        eprintln!(
            "{} free grid vertices exact: own {:.3} (residual {:.4}), second start the \
             identity {:.3} ({:.4}), the mirror {:.3} ({:.4})",
            free.len(),
            exact(&own),
            own.functional_residual,
            exact(&from_identity),
            from_identity.functional_residual,
            exact(&from_mirror),
            from_mirror.functional_residual
        );
        assert!(free.len() > 50, "{} free", free.len());
        for map in [&own, &from_identity, &from_mirror] {
            assert!(exact(map) > 0.99, "{}", exact(map));
            assert!(map.functional_residual <= own.functional_residual);
        }
    }
}
