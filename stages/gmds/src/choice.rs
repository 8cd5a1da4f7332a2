//! Which coarse symmetries become dense maps, and which dense map is the best: the screen
//! ([`screen`]) ranks the search's best few by how near a functional isometry GMDS takes them,
//! the nearest are refined ([`dense_map`]), and a map the triangulation confirms (most of its
//! vertices snapped onto the triangulation's own symmetry) is preferred.

use diffsym_distance::{DiffusionEmbedding, DistanceMatrix, SurfacePoint};
use diffsym_sampler::Sampling;
use diffsym_search::{SearchParams, Symmetry};
use faer::{MatRef, Par};

use crate::{
    DenseMap, GeodesicSamples, GmdsError, GmdsParams, Surface, dense_map, nearest_isometry, screen,
    triangulation_dense_map,
};

/// Fraction of snapped vertices from which the triangulation confirms a dense map. A snapped
/// vertex lies on a path of valence-matched steps from a region whose images the map's own
/// images agree with, so on a mesh triangulated symmetrically the true reflection snaps most
/// of its vertices (measured: 0.65-1.0 on the 23 of the 27 shared meshes whose best map is
/// right and whose triangulation is symmetric). A partly wrong map snaps the parts it gets
/// right (the second maps of michael1 and michael2, planes 11-12° off: 0.61 and 0.59), so
/// confirmation only puts confirmed maps before the others and the functional residual
/// decides within each group (ties broken by the involution: [`crate::nearest_isometry`]).
pub const CONFIRMED_SNAP: f64 = 0.5;

/// One mesh's data that the screen and the dense maps read.
#[derive(Clone, Copy)]
pub struct MeshData<'a> {
    /// The diffusion embedding the screen and the extension to every vertex measure with.
    pub embedding: &'a DiffusionEmbedding,
    /// Under the geodesic metric: GMDS on the samples measures with the geodesics.
    pub geodesic: Option<GeodesicSamples<'a>>,
    /// The eigenbasis, n × k, orthonormal under `mass`.
    pub eigenvectors: MatRef<'a, f64>,
    /// The lumped mass of every vertex.
    pub mass: &'a [f64],
    /// Vertex positions.
    pub positions: &'a [[f64; 3]],
    /// The triangulation.
    pub surface: &'a Surface,
    /// The dense samples' vertices.
    pub sources: &'a [u32],
    /// The samples' Voronoi cell areas.
    pub cell_area: &'a [f64],
}

/// How many candidates the screen scores and how many dense maps are made from them.
#[derive(Clone, Copy, Debug)]
pub struct Selection {
    /// Dense maps made from the screened candidates nearest a functional isometry.
    pub refine: usize,
    /// Candidates screened (at least `refine`). When none of the first `refine` dense maps
    /// is confirmed, twice as many are screened and up to twice as many refined.
    pub screen: usize,
}

/// What [`choose_dense_maps`] found.
pub struct Chosen {
    /// (candidate id, functional residual of its screened map) of every screened candidate,
    /// nearest a functional isometry first.
    pub residuals: Vec<(usize, f64)>,
    /// (candidate id, dense map) of every refined candidate, the best first: the confirmed
    /// ones ([`CONFIRMED_SNAP`]) before the others, each group by the dense map's functional
    /// residual, and first of all the leading group's [`crate::nearest_isometry`] (the
    /// involution decides between residuals within [`crate::RESIDUAL_TIE`]).
    pub maps: Vec<(usize, DenseMap)>,
    /// When the triangulation's own reflection was made a dense map (none of the candidates'
    /// maps confirmed: [`crate::triangulation_dense_map`]): the id it has in `maps`, the one
    /// after the candidates'.
    pub triangulation: Option<usize>,
}

impl Chosen {
    /// The triangulation's own reflection, when it was made a dense map, as a symmetry to
    /// list beside the search's: its sample images carried to the dense samples (the nearest
    /// sample of each image's nearest vertex), measured as the search measures its own
    /// ([`diffsym_search::Symmetry::measured`] on the search's `distances`, `sampling`,
    /// `surface` and `params`).
    pub fn triangulation_symmetry(
        &self,
        distances: &DistanceMatrix,
        sampling: &Sampling,
        surface: diffsym_search::Surface<'_>,
        params: &SearchParams,
    ) -> Option<Symmetry> {
        let id = self.triangulation?;
        let (_, map) = self.maps.iter().find(|(m, _)| *m == id)?;
        let dense_map = map
            .samples
            .images
            .iter()
            .map(|p| {
                let vertex = crate::nearest_vertex(p, surface.triangles) as usize;
                sampling.nearest.get(vertex).copied().unwrap_or(0)
            })
            .collect();
        Some(Symmetry::measured(
            id, dense_map, distances, sampling, surface, params,
        ))
    }
}

/// Whether the triangulation confirms `map` ([`CONFIRMED_SNAP`]).
pub fn confirmed(map: &DenseMap) -> bool {
    map.snapped >= CONFIRMED_SNAP
}

/// Screens the candidates (id, coarse map on the samples: the search's non-identity
/// symmetries, best first) and refines the `selection.refine` nearest a functional isometry
/// into dense maps. When none of those is confirmed, the selection doubles: the screen goes
/// on to twice `selection.screen` candidates, and up to `selection.refine` more of them are
/// refined, nearest first, until one is confirmed. Why: on a glued kid (kid09) the two
/// nearest a functional isometry were wrong while three further candidates were the
/// reflection and snapped 87 % of their vertices; refining eight everywhere found them at
/// four times the cost, this finds them at most doubling it, and only where the first maps
/// leave doubt.
pub fn choose_dense_maps(
    data: MeshData<'_>,
    candidates: &[(usize, Vec<SurfacePoint>)],
    selection: Selection,
    params: &GmdsParams,
    par: Par,
) -> Result<Chosen, GmdsError> {
    let mut chosen = Chosen {
        residuals: Vec::new(),
        maps: Vec::new(),
        triangulation: None,
    };
    if selection.refine == 0 {
        return Ok(chosen);
    }
    let first = selection.screen.max(selection.refine).min(candidates.len());
    screen_into(
        &mut chosen.residuals,
        data,
        &candidates[..first],
        params,
        par,
    )?;
    let nearest: Vec<usize> = chosen.residuals.iter().map(|&(id, _)| id).collect();
    for &id in nearest.iter().take(selection.refine) {
        chosen
            .maps
            .push((id, refine_one(data, candidates, id, params, par)?));
    }
    if !chosen.maps.iter().any(|(_, map)| confirmed(map)) {
        let more = &candidates[first..(2 * first).min(candidates.len())];
        screen_into(&mut chosen.residuals, data, more, params, par)?;
        let rest: Vec<usize> = chosen
            .residuals
            .iter()
            .map(|&(id, _)| id)
            .filter(|id| chosen.maps.iter().all(|(refined, _)| refined != id))
            .collect();
        for id in rest.into_iter().take(selection.refine) {
            let map = refine_one(data, candidates, id, params, par)?;
            let done = confirmed(&map);
            chosen.maps.push((id, map));
            if done {
                break;
            }
        }
    }
    // No candidate became a confirmed map: on a mesh triangulated symmetrically, the
    // triangulation's own reflection, found without a metric map, is one more (kid12, whose
    // search found only two candidates, both front-to-back swaps). The vertices it does not
    // reach may also start from the refined map nearest a functional isometry.
    let second_start = nearest_isometry(
        chosen
            .maps
            .iter()
            .map(|(_, map)| (map.functional_residual, map.involution)),
    )
    .map(|i| &chosen.maps[i].1);
    if !chosen.maps.iter().any(|(_, map)| confirmed(map))
        && let Some(map) = triangulation_dense_map(
            data.embedding,
            data.eigenvectors,
            data.mass,
            data.positions,
            data.surface,
            data.sources,
            second_start.map(|map| map.image_vertex.as_slice()),
            par,
        )?
    {
        let id = candidates.iter().map(|(id, _)| id + 1).max().unwrap_or(1);
        tracing::debug!(
            id,
            snapped = map.snapped,
            residual = map.functional_residual,
            "the triangulation's own reflection"
        );
        chosen.triangulation = Some(id);
        chosen.maps.push((id, map));
    }
    chosen.maps.sort_by(|a, b| {
        confirmed(&b.1)
            .cmp(&confirmed(&a.1))
            .then(a.1.functional_residual.total_cmp(&b.1.functional_residual))
            .then(a.0.cmp(&b.0))
    });
    // Within the leading group, residuals too close to tell apart are decided by the
    // involution ([`nearest_isometry`]).
    let leading = chosen
        .maps
        .first()
        .map(|(_, map)| confirmed(map))
        .unwrap_or(false);
    let group = chosen
        .maps
        .iter()
        .take_while(|(_, map)| confirmed(map) == leading)
        .map(|(_, map)| (map.functional_residual, map.involution));
    if let Some(best) = nearest_isometry(group) {
        let map = chosen.maps.remove(best);
        chosen.maps.insert(0, map);
    }
    Ok(chosen)
}

/// Screens `candidates` into `residuals`, kept sorted nearest a functional isometry first.
fn screen_into(
    residuals: &mut Vec<(usize, f64)>,
    data: MeshData<'_>,
    candidates: &[(usize, Vec<SurfacePoint>)],
    params: &GmdsParams,
    par: Par,
) -> Result<(), GmdsError> {
    for (id, initial) in candidates {
        let screened = screen(
            data.embedding,
            data.eigenvectors,
            data.surface,
            data.sources,
            data.cell_area,
            initial,
            params,
            par,
        )?;
        residuals.push((*id, screened.functional_residual));
    }
    residuals.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    Ok(())
}

/// The dense map of candidate `id`.
fn refine_one(
    data: MeshData<'_>,
    candidates: &[(usize, Vec<SurfacePoint>)],
    id: usize,
    params: &GmdsParams,
    par: Par,
) -> Result<DenseMap, GmdsError> {
    let initial = candidates
        .iter()
        .find(|(c, _)| *c == id)
        .map(|(_, initial)| initial)
        .ok_or_else(|| GmdsError::BadInput(format!("no candidate {id}")))?;
    dense_map(
        data.embedding,
        data.geodesic,
        data.eigenvectors,
        data.mass,
        data.positions,
        data.surface,
        data.sources,
        initial,
        params,
        par,
    )
}
