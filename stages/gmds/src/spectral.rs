//! Spectral polishing of a dense map, after GMDS (ZoomOut, Melzi et al. 2019, applied to a
//! self-map): the vertex map is re-expressed as a functional map C on the Laplace-Beltrami
//! eigenbasis, Φ(f(x)) ≈ Φ(x) C, fitted on the dense samples with a basis that grows from a
//! few eigenfunctions to all of them, and every vertex then goes to the place whose
//! eigenfunction values best match Φ(x) C.
//!
//! Why: GMDS works with the diffusion embedding, whose weights e^{-λ t} all but erase the
//! eigenfunctions above the first few dozen, so below the sample spacing its map is
//! interpolated rather than measured; the unweighted eigenfunctions, up to the hundredth,
//! still tell neighbouring vertices apart. And C is fitted over the whole shape at once, so a
//! region the map got wrong is pulled back by the rest when the basis is still small.

use std::time::Instant;

use diffsym_distance::SurfacePoint;
use diffsym_distance::diffusion::{squared_distance, squared_distance_below};
use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatRef, Par, Side};

use crate::{GmdsError, Surface};

/// Parameters of the spectral polish; `Default` is the project's measured choice. Measured over
/// the 26 scored TOSCA and SHREC'16 meshes after GMDS (`diffsym run` + `diffsym eval`, TOSCA /
/// kids median d_C; 0.034 / 0.111 without the polish): a first fit on 30 eigenfunctions gave
/// 0.022 / 0.090 with no TOSCA mesh above 0.05; on 20, 0.022 / 0.090 with horse1 and horse2
/// above 0.05; on 10, 0.022 / 0.079 with four TOSCA meshes above 0.05.
#[derive(Debug, Clone, PartialEq)]
pub struct SpectralParams {
    /// Eigenfunctions in the first fit (the constant one included).
    pub first: usize,
    /// Eigenfunctions added per round, up to all of the basis.
    pub step: usize,
    /// Rounds on every vertex after the sample rounds, on the whole basis: C fitted to the
    /// vertex map with the mass matrix (C = ΦᵀAΦ∘f, the basis being A-orthonormal), then
    /// every vertex moved to the place nearest Φ(v) C (ZoomOut's step at a fixed size).
    /// Measured (`diffsym run` + `diffsym eval`): 3 rounds took the TOSCA median d_C from
    /// 0.0115 to 0.0109 and lowered 14 of the 15 kids' (kid12 +0.0003), for 0.25-0.5 s a map;
    /// growing the basis again from 30 on every vertex, as ZoomOut does, gave 0.0102 for
    /// 2.7 s a map, and pyFM's ZoomOut from the same maps (global nearest neighbours in 100
    /// dimensions) 0.0075 for 15-130 s a mesh.
    pub vertex_rounds: usize,
    /// Rounds (at least one) of [`place_free_vertices`] after the snap, with C fitted on the
    /// snapped map.
    /// Measured (`diffsym run` + `diffsym eval` over TOSCA and SHREC'16): 2 rounds took the
    /// TOSCA median d_C from 0.0050 to 0.0046 and the kids' (01-14) from 0.0169 to 0.0123
    /// (before the snap's last growth from its accepted vertices); 4 rounds: 0.0044, 0.0123.
    /// 3 rounds, measured again on the current stages (`diffsym run` on the 27 shared meshes
    /// and centaur2's glued copy, Euclidean error to the true partners over every vertex, in
    /// √area): median 0.00190 → 0.00186, 11 better and 9 worse (the worst david1 0.00202 →
    /// 0.00213), and the glued copy 0.00901 → 0.00734, its glued hand placed (140 vertices
    /// more than 0.1·√area off → 0); 4 rounds: median 0.00193, the glued copy 0.00754.
    /// The third round costs david1's GMDS stage 1.17× (36.2 s against 31.0 s).
    pub free_rounds: usize,
}

impl Default for SpectralParams {
    fn default() -> Self {
        Self {
            first: 30,
            step: 5,
            vertex_rounds: 3,
            free_rounds: 3,
        }
    }
}

/// A vertex map after the spectral polish.
#[derive(Debug, Clone)]
pub struct SpectralMap {
    /// The image of every vertex as a surface point.
    pub vertices: Vec<SurfacePoint>,
    /// The image of every vertex as its nearest vertex.
    pub image_vertex: Vec<u32>,
    /// Rounds of fit and re-assignment on the samples.
    pub rounds: usize,
    /// Seconds spent.
    pub seconds: f64,
}

/// Rows of the eigenbasis, contiguous per vertex (the walks read one vertex at a time).
struct Rows {
    values: Vec<f64>,
    width: usize,
}

impl Rows {
    fn new(vectors: MatRef<'_, f64>) -> Self {
        let (n, k) = (vectors.nrows(), vectors.ncols());
        let mut values = vec![0.0; n * k];
        for c in 0..k {
            for (r, &x) in vectors.col(c).iter().enumerate() {
                values[r * k + c] = x;
            }
        }
        Self { values, width: k }
    }

    fn row(&self, v: u32, k: usize) -> &[f64] {
        let start = v as usize * self.width;
        &self.values[start..start + k]
    }

    fn squared_distance(&self, v: u32, target: &[f64]) -> f64 {
        squared_distance(self.row(v, target.len()), target)
    }

    /// [`Rows::squared_distance`] where it is below `bound` ([`squared_distance_below`]).
    fn squared_distance_below(&self, v: u32, target: &[f64], bound: f64) -> Option<f64> {
        squared_distance_below(self.row(v, target.len()), target, bound)
    }
}

/// Polishes the vertex map `initial` (one image vertex per vertex) with the eigenbasis
/// `vectors` (n × k, A-orthonormal, ascending): fits C on the samples `sources` with
/// `params.first`, then `params.step` more, eigenfunctions per round, re-assigning each
/// sample's image between rounds, and places every vertex with the final C.
pub fn spectral_polish(
    vectors: MatRef<'_, f64>,
    mass: &[f64],
    surface: &Surface,
    sources: &[u32],
    initial: &[u32],
    params: &SpectralParams,
    par: Par,
) -> Result<SpectralMap, GmdsError> {
    let clock = Instant::now();
    let polished = polish_image_vertices(vectors, mass, surface, sources, initial, params, par)?;
    let vertices = nearest_points(
        &polished.rows,
        surface,
        &polished.targets,
        &polished.image_vertex,
    )?;
    let seconds = clock.elapsed().as_secs_f64();
    tracing::debug!(
        basis = vectors.ncols(),
        rounds = polished.rounds,
        seconds,
        "spectral polish"
    );
    Ok(SpectralMap {
        vertices,
        image_vertex: polished.image_vertex,
        rounds: polished.rounds,
        seconds,
    })
}

/// [`spectral_polish`]'s image vertices, before they become surface points: what the dense
/// map needs, which places its vertices again after the snap.
pub(crate) struct PolishedVertices {
    pub(crate) image_vertex: Vec<u32>,
    pub(crate) rounds: usize,
    /// The basis by rows, and every vertex's Φ(v) C under the last C.
    rows: Rows,
    targets: Mat<f64>,
}

/// [`spectral_polish`] up to the image vertices.
pub(crate) fn polish_image_vertices(
    vectors: MatRef<'_, f64>,
    mass: &[f64],
    surface: &Surface,
    sources: &[u32],
    initial: &[u32],
    params: &SpectralParams,
    par: Par,
) -> Result<PolishedVertices, GmdsError> {
    let (n, k) = (vectors.nrows(), vectors.ncols());
    if initial.len() != n || mass.len() != n {
        return Err(GmdsError::BadInput(format!(
            "{} image vertices and {} masses for {n} vertices",
            initial.len(),
            mass.len()
        )));
    }
    if let Some(&v) = sources.iter().chain(initial).find(|&&v| v as usize >= n) {
        return Err(GmdsError::BadInput(format!(
            "vertex {v} outside the mesh of {n} vertices"
        )));
    }
    let m = sources.len();
    if k < 2 || m < k {
        return Err(GmdsError::BadInput(format!(
            "{m} samples cannot fit a functional map on {k} eigenfunctions"
        )));
    }
    let rows = Rows::new(vectors);
    let source_rows = Mat::from_fn(m, k, |i, c| vectors[(sources[i] as usize, c)]);
    let mut images: Vec<u32> = sources.iter().map(|&s| initial[s as usize]).collect();
    let mut rounds = 0;
    let mut size = params.first.clamp(2, k);
    let map = loop {
        let map = fit(source_rows.as_ref(), &rows, &images, size, par)?;
        rounds += 1;
        let targets = product(source_rows.as_ref(), map.as_ref(), size, par);
        // Each sample's image: the best of its current image and the nearest sample to its
        // target in the basis, walked downhill over the mesh from there.
        let nearest = nearest_rows(targets.as_ref(), source_rows.as_ref(), size, par);
        let mut target = vec![0.0; size];
        for i in 0..m {
            for (c, t) in target.iter_mut().enumerate() {
                *t = targets[(i, c)];
            }
            let start = better_start(&rows, &target, images[i], sources[nearest[i]]);
            images[i] = descend(&rows, surface, &target, start).0;
        }
        if size == k {
            break map;
        }
        size = (size + params.step.max(1)).min(k);
    };
    // Every vertex: from its own earlier image or its sample's new one, downhill.
    let owner = owners(surface, sources, n);
    let targets_of = |map: &Mat<f64>| {
        let mut all = Mat::<f64>::zeros(n, k);
        matmul(
            all.as_mut(),
            Accum::Replace,
            vectors,
            map.as_ref(),
            1.0,
            par,
        );
        all
    };
    let mut all_targets = targets_of(&map);
    let mut target = vec![0.0; k];
    let mut image_vertex: Vec<u32> = (0..n)
        .map(|v| {
            load_row(&mut target, &all_targets, v);
            let from_sample = owner[v].map_or(initial[v], |i| images[i as usize]);
            let start = better_start(&rows, &target, initial[v], from_sample);
            descend(&rows, surface, &target, start).0
        })
        .collect();
    for _ in 0..params.vertex_rounds {
        all_targets = targets_of(&fit_on_vertices(vectors, mass, &rows, &image_vertex, par)?);
        rounds += 1;
        for (v, image) in image_vertex.iter_mut().enumerate() {
            load_row(&mut target, &all_targets, v);
            *image = descend(&rows, surface, &target, *image).0;
        }
    }
    Ok(PolishedVertices {
        image_vertex,
        rounds,
        rows,
        targets: all_targets,
    })
}

/// Rounds of [`polish_from_neighbours`] where the snap found no symmetry of the
/// triangulation. Measured (`diffsym run`, Euclidean error to the true partners over √area,
/// every vertex) on TOSCA centaur1 and on `diffsym perturb --retriangulate` copies of cat0,
/// centaur1, david2 and kid00: 4 rounds took the median from 0.0103 to 0.0092 (cat0's copy
/// 0.0057 → 0.0018, kid00's 0.0014 → 0.0006), 8 rounds a little further on three of them
/// (cat0's copy 0.0016), for about 0.5 s on centaur1's 15,768 vertices.
pub const NEIGHBOUR_ROUNDS: usize = 8;

/// ZoomOut's step at the whole basis (C fitted on every vertex, as in [`spectral_polish`]'s
/// vertex rounds), each vertex walking downhill from the best of its own image and its
/// neighbours' images (the nearest Φ(v) C in the basis): a walk from its own image alone stops
/// in the first local minimum, and a neighbour whose walk found the right basin hands it on.
/// `rounds` times, vertices in index order, each seeing the images its neighbours took before
/// it in the same round.
pub fn polish_from_neighbours(
    vectors: MatRef<'_, f64>,
    mass: &[f64],
    surface: &Surface,
    initial: &[u32],
    rounds: usize,
    par: Par,
) -> Result<SpectralMap, GmdsError> {
    let clock = Instant::now();
    let (n, k) = (vectors.nrows(), vectors.ncols());
    check_partial_map(n, mass, initial, &vec![false; n], &[])?;
    let rows = Rows::new(vectors);
    let mut image_vertex = initial.to_vec();
    let mut target = vec![0.0; k];
    let mut all_targets = Mat::<f64>::zeros(n, k);
    let mut moved = 0;
    for _ in 0..rounds {
        let map = fit_on_vertices(vectors, mass, &rows, &image_vertex, par)?;
        matmul(
            all_targets.as_mut(),
            Accum::Replace,
            vectors,
            map.as_ref(),
            1.0,
            par,
        );
        for v in 0..n {
            load_row(&mut target, &all_targets, v);
            let image = descend_from_neighbours(&rows, surface, &target, &image_vertex, v as u32);
            if image != image_vertex[v] {
                moved += 1;
            }
            image_vertex[v] = image;
        }
    }
    let vertices = nearest_points(&rows, surface, &all_targets, &image_vertex)?;
    let seconds = clock.elapsed().as_secs_f64();
    tracing::debug!(
        basis = k,
        rounds,
        moved,
        seconds,
        "polish from the neighbours' images"
    );
    Ok(SpectralMap {
        vertices,
        image_vertex,
        rounds,
        seconds,
    })
}

/// Places again the vertices of `image_vertex` not `fixed`, after the snap: C is fitted on
/// every vertex (ZoomOut's step, as in [`spectral_polish`]'s vertex rounds), the fixed ones
/// exact, and each free vertex walks downhill to the place nearest Φ(v) C from the best of
/// its own image and its neighbours' (as in [`polish_from_neighbours`]: a fixed neighbour's
/// exact image lies beside the free vertex's true one); `params.free_rounds` times. With
/// `second_start` (another map's image of every vertex), the free vertices start from their
/// images there instead.
/// Returns every vertex's image as a vertex and as a surface point (the fixed ones at their
/// vertex).
// Every argument is a different piece of one map's data; a struct around them would only
// move the list.
#[allow(clippy::too_many_arguments)]
pub fn place_free_vertices(
    vectors: MatRef<'_, f64>,
    mass: &[f64],
    surface: &Surface,
    image_vertex: &[u32],
    fixed: &[bool],
    second_start: Option<&[u32]>,
    params: &SpectralParams,
    par: Par,
) -> Result<(Vec<u32>, Vec<SurfacePoint>), GmdsError> {
    let (n, k) = (vectors.nrows(), vectors.ncols());
    if second_start.is_some_and(|s| s.len() != n || s.iter().any(|&v| v as usize >= n)) {
        return Err(GmdsError::BadInput(format!(
            "a second start that is not an image of each of {n} vertices"
        )));
    }
    check_partial_map(n, mass, image_vertex, fixed, &[])?;
    let rows = Rows::new(vectors);
    let mut images = image_vertex.to_vec();
    let mut targets = Mat::<f64>::zeros(n, k);
    let mut target = vec![0.0; k];
    if let Some(second) = second_start {
        for v in (0..n).filter(|&v| !fixed[v]) {
            images[v] = second[v];
        }
    }
    for _ in 0..params.free_rounds.max(1) {
        let map = fit_on_vertices(vectors, mass, &rows, &images, par)?;
        matmul(
            targets.as_mut(),
            Accum::Replace,
            vectors,
            map.as_ref(),
            1.0,
            par,
        );
        for v in (0..n).filter(|&v| !fixed[v]) {
            load_row(&mut target, &targets, v);
            images[v] = descend_from_neighbours(&rows, surface, &target, &images, v as u32);
        }
    }
    let mut points = Vec::with_capacity(n);
    for v in 0..n {
        let point = if fixed[v] {
            surface.vertex_point(images[v])
        } else {
            load_row(&mut target, &targets, v);
            closest_point(&rows, surface, &target, images[v])
                .or_else(|| surface.vertex_point(images[v]))
        };
        points.push(point.ok_or_else(|| {
            GmdsError::BadInput(format!("vertex {} is on no triangle", images[v]))
        })?);
    }
    Ok((images, points))
}

/// Checks a map of `n` vertices that is fixed in part: one image, flag and mass per vertex,
/// and every image (and every vertex of `others`) inside the mesh.
fn check_partial_map(
    n: usize,
    mass: &[f64],
    image_vertex: &[u32],
    fixed: &[bool],
    others: &[u32],
) -> Result<(), GmdsError> {
    if image_vertex.len() != n || fixed.len() != n || mass.len() != n {
        return Err(GmdsError::BadInput(format!(
            "{} image vertices, {} flags and {} masses for {n} vertices",
            image_vertex.len(),
            fixed.len(),
            mass.len()
        )));
    }
    if let Some(&v) = image_vertex
        .iter()
        .chain(others)
        .find(|&&v| v as usize >= n)
    {
        return Err(GmdsError::BadInput(format!(
            "vertex {v} outside the mesh of {n} vertices"
        )));
    }
    Ok(())
}

/// Copies row `v` of `rows` into `target`.
fn load_row(target: &mut [f64], rows: &Mat<f64>, v: usize) {
    for (c, t) in target.iter_mut().enumerate() {
        *t = rows[(v, c)];
    }
}

/// C (size × size) minimising ‖Φ_S C − Φ_{f(S)}‖ over the samples, projected onto the
/// orthogonal matrices ([`orthogonal_least_squares`]).
fn fit(
    source_rows: MatRef<'_, f64>,
    rows: &Rows,
    images: &[u32],
    size: usize,
    par: Par,
) -> Result<Mat<f64>, GmdsError> {
    let right = gathered_rows(rows, images, size, |_| 1.0);
    orthogonal_least_squares(source_rows.subcols(0, size), right.as_ref(), par)
}

/// The orthogonal C nearest the least-squares solution of `left` C ≈ `right`, by the normal
/// equations (the sampled eigenfunctions are close to orthogonal, so they are well
/// conditioned).
fn orthogonal_least_squares(
    left: MatRef<'_, f64>,
    right: MatRef<'_, f64>,
    par: Par,
) -> Result<Mat<f64>, GmdsError> {
    let size = left.ncols();
    let mut gram = Mat::<f64>::zeros(size, size);
    matmul(
        gram.as_mut(),
        Accum::Replace,
        left.transpose(),
        left,
        1.0,
        par,
    );
    // A relative ridge keeps the solve defined if the samples miss an eigenfunction.
    let scale = (0..size).map(|i| gram[(i, i)]).fold(0.0, f64::max);
    for i in 0..size {
        gram[(i, i)] += 1e-10 * scale.max(f64::MIN_POSITIVE);
    }
    let mut rhs = Mat::<f64>::zeros(size, right.ncols());
    matmul(
        rhs.as_mut(),
        Accum::Replace,
        left.transpose(),
        right,
        1.0,
        par,
    );
    let llt = gram
        .llt(Side::Lower)
        .map_err(|e| GmdsError::BadInput(format!("functional map fit failed: {e:?}")))?;
    // A near-isometry's functional map on an A-orthonormal basis is orthogonal: the nearest
    // orthogonal matrix (U Vᵀ of its SVD) keeps a region the samples got wrong from bending
    // the fit (measured: TOSCA median d_C 0.030 without, 0.022 with; horse1 0.080 → 0.049).
    nearest_orthogonal(llt.solve(rhs.as_ref()).as_ref(), par)
}

/// U Vᵀ of the SVD of `map`: the orthogonal matrix nearest it in the Frobenius norm.
fn nearest_orthogonal(map: MatRef<'_, f64>, par: Par) -> Result<Mat<f64>, GmdsError> {
    let svd = map
        .svd()
        .map_err(|e| GmdsError::BadInput(format!("functional map SVD failed: {e:?}")))?;
    let mut orthogonal = Mat::<f64>::zeros(map.nrows(), map.ncols());
    matmul(
        orthogonal.as_mut(),
        Accum::Replace,
        svd.U(),
        svd.V().transpose(),
        1.0,
        par,
    );
    Ok(orthogonal)
}

/// C = ΦᵀAΦ∘f on every vertex (the least-squares C of Φ C ≈ Φ∘f under the mass matrix, for
/// an A-orthonormal basis), projected onto the orthogonal matrices as [`fit`] does.
fn fit_on_vertices(
    vectors: MatRef<'_, f64>,
    mass: &[f64],
    rows: &Rows,
    images: &[u32],
    par: Par,
) -> Result<Mat<f64>, GmdsError> {
    let k = vectors.ncols();
    let weighted_images = gathered_rows(rows, images, k, |v| mass[v]);
    let mut map = Mat::<f64>::zeros(k, k);
    matmul(
        map.as_mut(),
        Accum::Replace,
        vectors.transpose(),
        weighted_images.as_ref(),
        1.0,
        par,
    );
    nearest_orthogonal(map.as_ref(), par)
}

/// The first `size` basis values of each vertex of `vertices` as the rows of a matrix, the
/// i-th scaled by `scale(i)`: filled a whole basis row at a time, since reading one value of
/// a scattered row per element touched a new cache line each.
fn gathered_rows(
    rows: &Rows,
    vertices: &[u32],
    size: usize,
    scale: impl Fn(usize) -> f64,
) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(vertices.len(), size);
    for (i, &v) in vertices.iter().enumerate() {
        let factor = scale(i);
        for (c, &x) in rows.row(v, size).iter().enumerate() {
            out[(i, c)] = factor * x;
        }
    }
    out
}

/// Φ_S[:, :size] C.
fn product(source_rows: MatRef<'_, f64>, map: MatRef<'_, f64>, size: usize, par: Par) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(source_rows.nrows(), size);
    matmul(
        out.as_mut(),
        Accum::Replace,
        source_rows.subcols(0, size),
        map,
        1.0,
        par,
    );
    out
}

/// For each row of `targets`, the index of the nearest row of `points` (first `size`
/// columns), by ‖p‖² − 2 p·t in one product.
fn nearest_rows(
    targets: MatRef<'_, f64>,
    points: MatRef<'_, f64>,
    size: usize,
    par: Par,
) -> Vec<usize> {
    let points = points.subcols(0, size);
    let norms: Vec<f64> = (0..points.nrows())
        .map(|j| points.row(j).iter().map(|x| x * x).sum())
        .collect();
    let mut dots = Mat::<f64>::zeros(targets.nrows(), points.nrows());
    matmul(
        dots.as_mut(),
        Accum::Replace,
        targets,
        points.transpose(),
        1.0,
        par,
    );
    // Column by column (faer is column-major: a target's products with every point lie a
    // column apart), keeping the first of equal minima as a scan along each row would.
    let mut nearest = vec![0; targets.nrows()];
    let mut best = vec![f64::INFINITY; targets.nrows()];
    for (a, &norm) in norms.iter().enumerate() {
        for (i, &dot) in dots.col(a).iter().enumerate() {
            let value = norm - 2.0 * dot;
            if a == 0 || value.total_cmp(&best[i]).is_lt() {
                best[i] = value;
                nearest[i] = a;
            }
        }
    }
    nearest
}

/// Whichever of two vertices lies nearer `target` in the basis.
fn better_start(rows: &Rows, target: &[f64], a: u32, b: u32) -> u32 {
    if rows.squared_distance(b, target) < rows.squared_distance(a, target) {
        b
    } else {
        a
    }
}

/// Every vertex's image as the surface point nearest its row of `targets` in the basis,
/// searched around its image vertex (that vertex where no point is found).
fn nearest_points(
    rows: &Rows,
    surface: &Surface,
    targets: &Mat<f64>,
    image_vertex: &[u32],
) -> Result<Vec<SurfacePoint>, GmdsError> {
    let mut target = vec![0.0; targets.ncols()];
    image_vertex
        .iter()
        .enumerate()
        .map(|(v, &vertex)| {
            load_row(&mut target, targets, v);
            closest_point(rows, surface, &target, vertex)
                .or_else(|| surface.vertex_point(vertex))
                .ok_or_else(|| GmdsError::BadInput(format!("vertex {vertex} is on no triangle")))
        })
        .collect()
}

/// [`descend`] from the best of `v`'s own image and its neighbours' images in `images`.
fn descend_from_neighbours(
    rows: &Rows,
    surface: &Surface,
    target: &[f64],
    images: &[u32],
    v: u32,
) -> u32 {
    let mut start = images[v as usize];
    let mut best = rows.squared_distance(start, target);
    for u in surface.neighbours(v) {
        let candidate = images[u as usize];
        if let Some(d) = rows.squared_distance_below(candidate, target, best) {
            best = d;
            start = candidate;
        }
    }
    descend(rows, surface, target, start).0
}

/// Most steps of one downhill walk: far more than any walk needs from a start a few rings
/// off, and a bound if the basis were degenerate.
const MAX_WALK: usize = 100_000;

/// Walks from `start` to a neighbour nearer `target` in the basis until none is: the
/// eigenfunctions are smooth on the mesh, so their distance to a point has few local minima.
///
/// A vertex measured at the step before lies no nearer than the best then, so never
/// strictly nearer than the best now: it is skipped, not measured again (the vertex walked
/// from and the two neighbours it shares with the new one, about half of each step's).
fn descend(rows: &Rows, surface: &Surface, target: &[f64], start: u32) -> (u32, f64) {
    let mut here = start;
    let mut best = rows.squared_distance(here, target);
    let mut from = u32::MAX;
    for _ in 0..MAX_WALK {
        let mut next = here;
        for w in surface.neighbours(here) {
            // No vertex has the index u32::MAX, so the first step skips nothing.
            if w == from || surface.neighbours(from).any(|u| u == w) {
                continue;
            }
            if let Some(d) = rows.squared_distance_below(w, target, best) {
                best = d;
                next = w;
            }
        }
        if next == here {
            break;
        }
        from = here;
        here = next;
    }
    (here, best)
}

/// For each vertex, the sample it is nearest to along the mesh's edges (breadth first from
/// all samples at once); `None` for vertices no sample reaches.
fn owners(surface: &Surface, sources: &[u32], n: usize) -> Vec<Option<u32>> {
    let mut owner = vec![None; n];
    let mut queue = std::collections::VecDeque::with_capacity(n);
    for (i, &s) in sources.iter().enumerate() {
        if owner[s as usize].is_none() {
            owner[s as usize] = Some(i as u32);
            queue.push_back(s);
        }
    }
    while let Some(v) = queue.pop_front() {
        for w in surface.neighbours(v) {
            if owner[w as usize].is_none() {
                owner[w as usize] = owner[v as usize];
                queue.push_back(w);
            }
        }
    }
    owner
}

/// The point of `vertex`'s fan whose interpolated eigenfunction values lie nearest
/// `target`: the image below vertex resolution.
fn closest_point(
    rows: &Rows,
    surface: &Surface,
    target: &[f64],
    vertex: u32,
) -> Option<SurfacePoint> {
    let k = target.len();
    let mut best: Option<(f64, SurfacePoint)> = None;
    for face in surface.fan(vertex) {
        let t = surface.triangles()[face as usize];
        let [a, b, c] = t.map(|v| rows.row(v, k));
        // p(u, w) = a + u (b − a) + w (c − a); minimise ‖p − target‖² over the triangle.
        let [e1e1, e1e2, e2e2, e1r, e2r] = triangle_products(a, b, c, target);
        // ‖a + u e1 + w e2 − target‖² less ‖target − a‖², added back once per triangle.
        let cost = |u: f64, w: f64| {
            -2.0 * (u * e1r + w * e2r) + u * u * e1e1 + 2.0 * u * w * e1e2 + w * w * e2e2
        };
        let det = e1e1 * e2e2 - e1e2 * e1e2;
        // The corners, the interior minimum and one minimum per edge: at most 7.
        let mut candidates = [(0.0, 0.0); 7];
        candidates[1] = (1.0, 0.0);
        candidates[2] = (0.0, 1.0);
        let mut count = 3;
        let mut push = |c: (f64, f64)| {
            candidates[count] = c;
            count += 1;
        };
        if det > 0.0 {
            let u = (e2e2 * e1r - e1e2 * e2r) / det;
            let w = (e1e1 * e2r - e1e2 * e1r) / det;
            if u >= 0.0 && w >= 0.0 && u + w <= 1.0 {
                push((u, w));
            }
        }
        // The three edges, each minimised along its segment.
        if e1e1 > 0.0 {
            push(((e1r / e1e1).clamp(0.0, 1.0), 0.0));
        }
        if e2e2 > 0.0 {
            push((0.0, (e2r / e2e2).clamp(0.0, 1.0)));
        }
        // The edge b → c: (u, w) = (1 − s, s).
        let along = e1e1 - 2.0 * e1e2 + e2e2;
        if along > 0.0 {
            let s = ((e2r - e1r) + (e1e1 - e1e2)) / along;
            let s = s.clamp(0.0, 1.0);
            push((1.0 - s, s));
        }
        let r2 = squared_distance(target, a);
        for &(u, w) in &candidates[..count] {
            let d = r2 + cost(u, w);
            if best.as_ref().is_none_or(|(bd, _)| d < *bd) {
                best = Some((
                    d,
                    SurfacePoint {
                        face,
                        barycentric: on_triangle([1.0 - u - w, u, w]),
                    },
                ));
            }
        }
    }
    best.map(|(_, p)| p)
}

/// The products [e1·e1, e1·e2, e2·e2, e1·r, e2·r] of e1 = b − a, e2 = c − a and
/// r = target − a, each summed in four interleaved lanes, as [`squared_distance`] is.
fn triangle_products(a: &[f64], b: &[f64], c: &[f64], target: &[f64]) -> [f64; 5] {
    let mut lanes = [[0.0; 4]; 5];
    let mut tail = [0.0; 5];
    let chunks = a
        .as_chunks::<4>()
        .0
        .iter()
        .zip(b.as_chunks::<4>().0)
        .zip(c.as_chunks::<4>().0)
        .zip(target.as_chunks::<4>().0);
    for (((a, b), c), t) in chunks {
        for l in 0..4 {
            let (e1, e2, r) = (b[l] - a[l], c[l] - a[l], t[l] - a[l]);
            lanes[0][l] += e1 * e1;
            lanes[1][l] += e1 * e2;
            lanes[2][l] += e2 * e2;
            lanes[3][l] += e1 * r;
            lanes[4][l] += e2 * r;
        }
    }
    let k = a.len().min(b.len()).min(c.len()).min(target.len());
    for i in k / 4 * 4..k {
        let (e1, e2, r) = (b[i] - a[i], c[i] - a[i], target[i] - a[i]);
        tail[0] += e1 * e1;
        tail[1] += e1 * e2;
        tail[2] += e2 * e2;
        tail[3] += e1 * r;
        tail[4] += e2 * r;
    }
    std::array::from_fn(|s| (lanes[s][0] + lanes[s][1]) + (lanes[s][2] + lanes[s][3]) + tail[s])
}

/// Barycentric weights clamped to the triangle (rounding can leave −1e-17) and summing to 1.
fn on_triangle(weights: [f64; 3]) -> [f64; 3] {
    let clamped = weights.map(|w| w.max(0.0));
    let sum: f64 = clamped.iter().sum();
    if sum > 0.0 {
        clamped.map(|w| w / sum)
    } else {
        [1.0, 0.0, 0.0]
    }
}

/// A start for the vertices of `image_vertex` not `fixed`: C fitted (under the mass matrix)
/// on the fixed vertices alone and on only the first `size` eigenfunctions, then each free
/// vertex sent to the place nearest Φ(v) C, found from the nearest of the samples `sources`
/// and walked downhill over the mesh from there; the fixed vertices keep their images.
/// `None` when there is nothing to fit or to place (fewer fixed vertices than `size`, no
/// free vertex, no sample).
/// Why: a map wrong on a whole region stays wrong when its free vertices walk from their
/// own images (centaur2's glued copy: every candidate keeps the human upper body in place
/// while the horse body, snapped, is reflected); the lowest eigenfunctions reach over the
/// whole shape, so a C fitted on them where the map is exact carries its symmetry into the
/// region it missed.
// Every argument is a different piece of one map's data; a struct around them would only
// move the list.
#[allow(clippy::too_many_arguments)]
pub fn functional_start(
    vectors: MatRef<'_, f64>,
    mass: &[f64],
    surface: &Surface,
    sources: &[u32],
    image_vertex: &[u32],
    fixed: &[bool],
    size: usize,
    par: Par,
) -> Result<Option<Vec<u32>>, GmdsError> {
    let (n, k) = (vectors.nrows(), vectors.ncols());
    check_partial_map(n, mass, image_vertex, fixed, sources)?;
    let size = size.min(k);
    let fixed_vertices: Vec<u32> = (0..n as u32).filter(|&v| fixed[v as usize]).collect();
    let free: Vec<u32> = (0..n as u32).filter(|&v| !fixed[v as usize]).collect();
    if size == 0 || fixed_vertices.len() < size || free.is_empty() || sources.is_empty() {
        return Ok(None);
    }
    let mut images = image_vertex.to_vec();
    let rows = Rows::new(vectors);
    let weight = |i: usize| mass[fixed_vertices[i] as usize].sqrt();
    let fixed_images: Vec<u32> = fixed_vertices
        .iter()
        .map(|&v| image_vertex[v as usize])
        .collect();
    let left = gathered_rows(&rows, &fixed_vertices, size, weight);
    let right = gathered_rows(&rows, &fixed_images, size, weight);
    let map = orthogonal_least_squares(left.as_ref(), right.as_ref(), par)?;
    let source_rows = gathered_rows(&rows, sources, size, |_| 1.0);
    let mut target = vec![0.0; size];
    // In blocks, so the products with the samples stay small on large meshes.
    for block in free.chunks(1024) {
        let block_rows = gathered_rows(&rows, block, size, |_| 1.0);
        let targets = product(block_rows.as_ref(), map.as_ref(), size, par);
        let nearest = nearest_rows(targets.as_ref(), source_rows.as_ref(), size, par);
        for (i, &v) in block.iter().enumerate() {
            load_row(&mut target, &targets, i);
            images[v as usize] = descend(&rows, surface, &target, sources[nearest[i]]).0;
        }
    }
    Ok(Some(images))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values with no pattern the lanes could hide an error behind.
    fn values(len: usize, seed: f64) -> Vec<f64> {
        (0..len)
            .map(|i| ((i as f64 + seed) * 1.618_033_988_75).sin() * (1.0 + i as f64 * 0.1))
            .collect()
    }

    /// The walk as first written: every neighbour measured at every step.
    fn descend_measuring_all(
        rows: &Rows,
        surface: &Surface,
        target: &[f64],
        start: u32,
    ) -> (u32, f64) {
        let mut here = start;
        let mut best = rows.squared_distance(here, target);
        loop {
            let mut next = here;
            for w in surface.neighbours(here) {
                let d = rows.squared_distance(w, target);
                if d < best {
                    best = d;
                    next = w;
                }
            }
            if next == here {
                return (here, best);
            }
            here = next;
        }
    }

    #[test]
    fn the_walk_that_skips_measured_vertices_ends_where_measuring_all_does() {
        // A 16 × 16 grid of squares split into triangles, and a basis of waves with many
        // local minima, so walks are long and branch.
        let side = 17;
        let mut triangles = Vec::new();
        for y in 0..side - 1 {
            for x in 0..side - 1 {
                let v = (y * side + x) as u32;
                let s = side as u32;
                triangles.push([v, v + 1, v + s + 1]);
                triangles.push([v, v + s + 1, v + s]);
            }
        }
        let n = side * side;
        let surface = Surface::new(n, &triangles);
        let vectors = Mat::from_fn(n, 6, |v, c| {
            let (x, y) = ((v % side) as f64, (v / side) as f64);
            ((c as f64 + 1.0) * 0.37 * x + (c as f64 * 0.61 + 0.2) * y).sin()
        });
        let rows = Rows::new(vectors.as_ref());
        let mut walks = 0;
        for t in (0..n).step_by(7) {
            let target: Vec<f64> = rows
                .row(t as u32, 6)
                .iter()
                .map(|x| x * 0.9 + 0.05)
                .collect();
            for start in (0..n as u32).step_by(5) {
                let expected = descend_measuring_all(&rows, &surface, &target, start);
                assert_eq!(
                    descend(&rows, &surface, &target, start),
                    expected,
                    "target {t}, start {start}"
                );
                walks += usize::from(expected.0 != start);
            }
        }
        assert!(walks > 500, "only {walks} walks moved");
    }

    #[test]
    fn the_nearest_rows_are_the_first_of_the_smallest_distances() {
        let (m, p, size) = (7, 40, 5);
        let targets = Mat::from_fn(m, size + 1, |i, c| values(size + 1, i as f64)[c]);
        let mut points = Mat::from_fn(p, size + 1, |j, c| values(size + 1, 0.37 * j as f64)[c]);
        // Two equal points: the earlier is the nearest to a target on top of them.
        for c in 0..=size {
            points[(31, c)] = targets[(2, c)];
            points[(12, c)] = targets[(2, c)];
        }
        let nearest = nearest_rows(targets.subcols(0, size), points.as_ref(), size, Par::Seq);
        for (i, &got) in nearest.iter().enumerate() {
            let distance = |j: usize| -> f64 {
                (0..size)
                    .map(|c| (targets[(i, c)] - points[(j, c)]).powi(2))
                    .sum()
            };
            let best = (0..p).map(distance).fold(f64::INFINITY, f64::min);
            assert!(distance(got) <= best + 1e-12, "target {i}: {got}");
        }
        assert_eq!(nearest[2], 12);
    }

    #[test]
    fn the_lane_sums_equal_the_plain_ones_at_every_length() {
        for len in [0, 1, 3, 4, 5, 8, 15, 16, 17, 100, 101] {
            let (a, b, c, t) = (
                values(len, 0.0),
                values(len, 1.0),
                values(len, 2.0),
                values(len, 3.0),
            );
            let plain: f64 = a.iter().zip(&b).map(|(x, y)| (x - y) * (x - y)).sum();
            let scale = 1.0 + plain;
            assert!(
                (squared_distance(&a, &b) - plain).abs() <= 1e-13 * scale,
                "length {len}"
            );
            let mut expected = [0.0; 5];
            for i in 0..len {
                let (e1, e2, r) = (b[i] - a[i], c[i] - a[i], t[i] - a[i]);
                expected[0] += e1 * e1;
                expected[1] += e1 * e2;
                expected[2] += e2 * e2;
                expected[3] += e1 * r;
                expected[4] += e2 * r;
            }
            let got = triangle_products(&a, &b, &c, &t);
            for s in 0..5 {
                let scale = 1.0 + expected[s].abs();
                assert!(
                    (got[s] - expected[s]).abs() <= 1e-12 * scale,
                    "length {len}, product {s}: {} against {}",
                    got[s],
                    expected[s]
                );
            }
        }
    }
}
