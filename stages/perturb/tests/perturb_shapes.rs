//! Perturbations checked through the rest of the chain: the written mesh loads cleanly with the
//! topology asked for, the Laplacian builds, the vertex map is exact, and a glued contact is a
//! real short cut of the heat-method geodesics.

use std::path::Path;

use diffsym_distance::{HeatGeodesic, HeatParams};
use diffsym_loader::ground_truth::SymmetryGroundTruth;
use diffsym_loader::procedural::Surface;
use diffsym_loader::{Mesh, load_mesh};
use diffsym_perturb::{
    ContactParams, FileRequest, PerturbParams, Perturbation, RetriangulationParams, SideAxis,
    VertexOrigin, perturb, perturb_file, read_vertex_map, write_off,
};
use faer::Par;

/// A closed tube (radius 0.3, length 6, hemispherical caps) of near-equilateral triangles, bent
/// around a circle until its two caps nearly touch: 0.2 apart in space, about 6.6 apart on
/// the surface. Oriented outward.
fn horseshoe() -> Surface {
    let (radius, length, around) = (0.3, 6.0, 24usize);
    let spacing = std::f64::consts::TAU * radius / around as f64;
    let cap_rings = 4;
    // Ring profile (axial position, ring radius) from one pole to the other.
    let mut profile: Vec<(f64, f64)> = Vec::new();
    let cap = |k: usize| std::f64::consts::FRAC_PI_2 * k as f64 / cap_rings as f64;
    for k in (1..cap_rings).rev() {
        profile.push((-radius * cap(k).sin(), radius * cap(k).cos()));
    }
    let along = (length / spacing).round() as usize;
    for i in 0..=along {
        profile.push((length * i as f64 / along as f64, radius));
    }
    for k in 1..cap_rings {
        profile.push((length + radius * cap(k).sin(), radius * cap(k).cos()));
    }
    let bend = (length / 2.0 + radius) / (0.97 * std::f64::consts::PI);
    let place = |x: f64, y: f64, z: f64| {
        let angle = (x - length / 2.0) / bend;
        [(bend + y) * angle.sin(), (bend + y) * angle.cos(), z]
    };
    let mut positions = vec![place(-radius, 0.0, 0.0)];
    for &(x, rho) in &profile {
        for j in 0..around {
            let phi = std::f64::consts::TAU * j as f64 / around as f64;
            positions.push(place(x, rho * phi.cos(), rho * phi.sin()));
        }
    }
    let end_pole = positions.len() as u32;
    positions.push(place(length + radius, 0.0, 0.0));
    let ring = |i: usize, j: usize| (1 + i * around + j % around) as u32;
    let mut triangles = Vec::new();
    for j in 0..around {
        triangles.push([0, ring(0, j + 1), ring(0, j)]);
        for i in 0..profile.len() - 1 {
            let (a, b, c, d) = (
                ring(i, j),
                ring(i, j + 1),
                ring(i + 1, j + 1),
                ring(i + 1, j),
            );
            triangles.extend_from_slice(&[[a, b, c], [a, c, d]]);
        }
        let last = profile.len() - 1;
        triangles.push([ring(last, j), ring(last, j + 1), end_pole]);
    }
    (positions, triangles)
}

/// Writes the perturbed mesh as OFF and loads it back through the loader.
fn written_and_loaded(perturbation: &Perturbation, dir: &Path) -> Mesh {
    let path = dir.join("perturbed.off");
    write_off(&path, &perturbation.positions, &perturbation.triangles).unwrap();
    load_mesh(&path).unwrap()
}

/// Heat-method geodesic (unit-area units) between two vertices.
fn geodesic(positions: &[[f64; 3]], triangles: &[[u32; 3]], from: u32, to: u32) -> f64 {
    let operators = diffsym_laplacian::assemble(positions, triangles).unwrap();
    let heat = HeatGeodesic::new(
        positions,
        triangles,
        &operators,
        &HeatParams::default(),
        Par::Seq,
    )
    .unwrap();
    heat.distances(&[from])[0][to as usize]
}

/// The new index of every kept source vertex.
fn new_index_of(origin: &[VertexOrigin], source_count: usize) -> Vec<Option<u32>> {
    let mut index = vec![None; source_count];
    for (v, o) in origin.iter().enumerate() {
        if let Some(s) = o.kept() {
            index[s as usize] = Some(v as u32);
        }
    }
    index
}

/// Checks a glued mesh against its source: loads unchanged, one manifold component, χ lower by
/// 2 and the genus higher by 1 per contact, kept vertices exactly in place, and the Laplacian builds. Returns the ratio of
/// the geodesic between the first contact's rims after gluing to the one before.
fn check_glued(source: &Surface, perturbation: &Perturbation, (euler, genus): (i64, u32)) -> f64 {
    let dir = tempfile::tempdir().unwrap();
    let loaded = written_and_loaded(perturbation, dir.path());
    let r = &loaded.report;
    let contacts = perturbation.contacts.len() as i64;
    assert_eq!(r.kept.euler_characteristic, euler - 2 * contacts);
    assert_eq!(r.genus, Some(genus + contacts as u32));
    assert_eq!(r.components, 1);
    assert_eq!(r.kept.non_manifold_edges, 0);
    assert_eq!(r.kept.non_manifold_vertices, 0);
    assert!(r.kept.consistently_oriented);
    assert_eq!(
        loaded.positions.len(),
        perturbation.positions.len(),
        "nothing dropped"
    );
    assert_eq!(loaded.triangles.len(), perturbation.triangles.len());
    assert_eq!(perturbation.origin.len(), perturbation.positions.len());
    for (v, o) in perturbation.origin.iter().enumerate() {
        let s = o.kept().expect("gluing makes no vertices") as usize;
        assert_eq!(perturbation.positions[v], source.0[s], "vertex {v}");
        assert_eq!(
            loaded.positions[v], source.0[s],
            "vertex {v} after OFF round trip"
        );
    }
    diffsym_laplacian::assemble(&loaded.positions, &loaded.triangles).unwrap();
    let contact = &perturbation.contacts[0];
    let (a, b) = (contact.rims[0][0], contact.rims[1][0]);
    let before = geodesic(&source.0, &source.1, a, b);
    let index = new_index_of(&perturbation.origin, source.0.len());
    let after = geodesic(
        &loaded.positions,
        &loaded.triangles,
        index[a as usize].unwrap(),
        index[b as usize].unwrap(),
    );
    println!(
        "contact {:?}: gap {:.3}·√area, geodesic between rims {before:.3} before, {after:.3} after (ratio {:.3})",
        contact.ends,
        contact.gap,
        after / before
    );
    after / before
}

#[test]
fn a_glued_contact_on_a_horseshoe_is_a_handle_that_short_cuts_the_geodesics() {
    let shape = horseshoe();
    let params = PerturbParams {
        contacts: ContactParams {
            size: 0.04,
            ..Default::default()
        },
        seed: 1,
        ..Default::default()
    };
    let perturbation = perturb(&shape.0, &shape.1, &params, None).unwrap();
    assert_eq!(perturbation.contacts.len(), 1);
    let contact = &perturbation.contacts[0];
    assert!(contact.gap <= 0.1, "gap {}", contact.gap);
    assert_eq!(
        contact.band_triangles,
        contact.rims[0].len() + contact.rims[1].len()
    );
    let ratio = check_glued(&shape, &perturbation, (2, 0));
    // Tip to tip is ~1.7 around the shape and ~0.1 across the handle (unit-area units).
    assert!(ratio < 0.2, "geodesic ratio {ratio}");
}

#[test]
fn retriangulation_keeps_the_surface_and_changes_only_the_chosen_side() {
    let shape = horseshoe();
    let params = PerturbParams {
        contacts: ContactParams {
            count: 0,
            ..Default::default()
        },
        retriangulation: Some(RetriangulationParams {
            side: SideAxis::Coordinate(0),
            split_probability: 0.5,
        }),
        seed: 5,
    };
    let perturbation = perturb(&shape.0, &shape.1, &params, None).unwrap();
    let report = perturbation.retriangulation.clone().unwrap();
    let n = shape.0.len();
    assert_eq!(
        &perturbation.positions[..n],
        &shape.0[..],
        "old vertices unchanged"
    );
    let new_vertices = perturbation.positions.len() - n;
    assert_eq!(new_vertices, report.edges_split);
    assert!(new_vertices > 100, "{new_vertices} splits");
    // Every new vertex lies on an old edge at its nearest old vertex (so on an old triangle).
    let edges: Vec<(u32, u32)> = shape
        .1
        .iter()
        .flat_map(|t| (0..3).map(move |c| (t[c], t[(c + 1) % 3])))
        .collect();
    for (v, o) in perturbation.origin.iter().enumerate().skip(n) {
        let VertexOrigin::New { nearest } = *o else {
            panic!("vertex {v} after the old ones is not new: {o:?}");
        };
        let p = perturbation.positions[v];
        let off_surface = edges
            .iter()
            .filter(|&&(a, b)| a == nearest || b == nearest)
            .map(|&(a, b)| distance_to_segment(p, shape.0[a as usize], shape.0[b as usize]))
            .fold(f64::INFINITY, f64::min);
        assert!(
            off_surface < 1e-9,
            "vertex {v} is {off_surface:e} off the old edges"
        );
    }
    let area =
        |s: &[[f64; 3]], t: &[[u32; 3]]| -> f64 { t.iter().map(|t| triangle_area(s, t)).sum() };
    let (before, after) = (
        area(&shape.0, &shape.1),
        area(&perturbation.positions, &perturbation.triangles),
    );
    assert!(
        ((after - before) / before).abs() < 1e-9,
        "area {before} → {after}"
    );
    // Faces not wholly on the side are exactly the old ones; the side gained two per split.
    let offset = report.offset;
    let on_side = |v: u32| (v as usize) >= n || shape.0[v as usize][0] > offset;
    let mut other_before: Vec<[u32; 3]> = shape
        .1
        .iter()
        .filter(|t| !t.iter().all(|&v| on_side(v)))
        .copied()
        .collect();
    let mut other_after: Vec<[u32; 3]> = perturbation
        .triangles
        .iter()
        .filter(|t| !t.iter().all(|&v| on_side(v)))
        .copied()
        .collect();
    other_before.sort_unstable();
    other_after.sort_unstable();
    assert_eq!(other_before, other_after);
    assert_eq!(
        report.side_faces[1],
        report.side_faces[0] + 2 * new_vertices
    );
    let dir = tempfile::tempdir().unwrap();
    let loaded = written_and_loaded(&perturbation, dir.path());
    assert_eq!(loaded.report.kept.euler_characteristic, 2);
    assert_eq!(loaded.positions.len(), perturbation.positions.len());
    assert_eq!(loaded.triangles.len(), perturbation.triangles.len());
    assert_eq!(loaded.report.kept.non_manifold_edges, 0);
    assert!(loaded.report.kept.consistently_oriented);
    diffsym_laplacian::assemble(&loaded.positions, &loaded.triangles).unwrap();
}

#[test]
fn the_same_seed_gives_the_same_mesh_and_another_seed_another() {
    let shape = horseshoe();
    let params = |seed| PerturbParams {
        contacts: ContactParams {
            size: 0.04,
            ..Default::default()
        },
        retriangulation: Some(RetriangulationParams::default()),
        seed,
    };
    let run = |seed| {
        let p = perturb(&shape.0, &shape.1, &params(seed), None).unwrap();
        (p.positions, p.triangles, p.origin)
    };
    assert_eq!(run(7), run(7));
    assert_ne!(run(7).1, run(8).1);
}

fn triangle_area(positions: &[[f64; 3]], t: &[u32; 3]) -> f64 {
    let [a, b, c] = t.map(|v| positions[v as usize]);
    let (u, w) = (sub(b, a), sub(c, a));
    let n = [
        u[1] * w[2] - u[2] * w[1],
        u[2] * w[0] - u[0] * w[2],
        u[0] * w[1] - u[1] * w[0],
    ];
    0.5 * dot(n, n).sqrt()
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn distance_to_segment(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let (ab, ap) = (sub(b, a), sub(p, a));
    let t = (dot(ap, ab) / dot(ab, ab)).clamp(0.0, 1.0);
    let q = [a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]];
    dot(sub(p, q), sub(p, q)).sqrt()
}

#[test]
fn an_asymmetric_contact_on_tosca_centaur_carries_the_symmetry_over() {
    let Some(data) = diffsym_loader::shared_data_dir() else {
        println!("skipped: no shared data folder (set DIFFSYM_DATA)");
        return;
    };
    let (input, truth) = (
        data.join("tosca/centaur1.off"),
        data.join("tosca/centaur.sym"),
    );
    let dir = tempfile::tempdir().unwrap();
    let output = dir.path().join("centaur1_glued.off");
    let params = PerturbParams {
        contacts: ContactParams {
            asymmetric: true,
            min_detour: 0.5,
            ..Default::default()
        },
        seed: 3,
        ..Default::default()
    };
    let outputs = perturb_file(&FileRequest {
        input: &input,
        output: &output,
        truth: Some(&truth),
        params: &params,
    })
    .unwrap();
    assert_eq!(outputs.euler_characteristic, [2, 0]);
    let raw = diffsym_loader::read_mesh(&input).unwrap();
    let source: Surface = (raw.positions.clone(), raw.triangles.clone());
    let perturbation = &outputs.perturbation;
    // The written map is the perturbation's, in input indices.
    assert_eq!(
        read_vertex_map(&outputs.vertex_map).unwrap(),
        perturbation.origin
    );
    let ratio = check_glued(&source, perturbation, (2, 0));
    assert!(ratio < 0.3, "geodesic ratio {ratio}");
    // The contact is not its own mirror image: not both ends' partners lie near the other end.
    let input_truth = SymmetryGroundTruth::read(&truth).unwrap();
    let contact = &perturbation.contacts[0];
    let at = |v: u32| raw.positions[v as usize];
    let scale = outputs_area(&source).sqrt();
    let mirror_gap = |from: u32, to: u32| {
        let image = at(input_truth.partner[from as usize].unwrap());
        dot(sub(image, at(to)), sub(image, at(to))).sqrt() / scale
    };
    let [a, b] = contact.ends;
    let (gap_a, gap_b) = (mirror_gap(a, b), mirror_gap(b, a));
    println!(
        "gap {:.3}·√area; mirror images of the ends {gap_a:.3} and {gap_b:.3}·√area from the other end",
        contact.gap
    );
    assert!(
        gap_a.max(gap_b) > params.contacts.max_gap,
        "{gap_a} {gap_b}"
    );
    // The carried truth reads back and agrees with the input's on every vertex it covers.
    let loaded = load_mesh(&output).unwrap();
    let carried = SymmetryGroundTruth::read(outputs.truth.as_ref().unwrap())
        .unwrap()
        .on_cleaned(&loaded);
    let mut covered = 0;
    for (v, partner) in carried.iter().enumerate() {
        if let Some(w) = partner {
            let (s, t) = (
                perturbation.origin[v].kept(),
                perturbation.origin[*w as usize].kept(),
            );
            assert_eq!(input_truth.partner[s.unwrap() as usize], t, "vertex {v}");
            covered += 1;
        }
    }
    let before = input_truth.partner.iter().flatten().count();
    println!(
        "{covered} of {} vertices keep a partner ({before} before)",
        carried.len()
    );
    assert!(
        covered as f64 >= 0.99 * before as f64 - 400.0,
        "{covered} of {before}"
    );
}

fn outputs_area(surface: &Surface) -> f64 {
    surface.1.iter().map(|t| triangle_area(&surface.0, t)).sum()
}
