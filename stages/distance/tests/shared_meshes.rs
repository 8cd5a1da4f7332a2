//! Heat-method geodesics on real meshes with non-Delaunay edges (DESIGN.md §3), checked
//! against the bounds every surface geodesic obeys: never below the straight line, never
//! above the shortest edge path, and the same from either end.

use std::collections::BinaryHeap;

use diffsym_distance::{HeatGeodesic, HeatParams};
use faer::Par;

/// Shortest edge-path lengths from `source` (an upper bound of the geodesic distance).
fn dijkstra(positions: &[[f64; 3]], triangles: &[[u32; 3]], scale: f64, source: usize) -> Vec<f64> {
    let n = positions.len();
    let mut adjacency: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    for t in triangles {
        for c in 0..3 {
            let (a, b) = (t[c] as usize, t[(c + 1) % 3] as usize);
            let d = (0..3)
                .map(|k| (positions[a][k] - positions[b][k]).powi(2))
                .sum::<f64>()
                .sqrt()
                * scale;
            adjacency[a].push((b, d));
            adjacency[b].push((a, d));
        }
    }
    let mut dist = vec![f64::INFINITY; n];
    let mut heap = BinaryHeap::new();
    dist[source] = 0.0;
    heap.push((std::cmp::Reverse(ordered(0.0)), source));
    while let Some((std::cmp::Reverse(d), v)) = heap.pop() {
        let d = f64::from_bits(d);
        if d > dist[v] {
            continue;
        }
        for &(w, len) in &adjacency[v] {
            if d + len < dist[w] {
                dist[w] = d + len;
                heap.push((std::cmp::Reverse(ordered(d + len)), w));
            }
        }
    }
    dist
}

/// Non-negative floats order like their bit patterns.
fn ordered(x: f64) -> u64 {
    x.to_bits()
}

#[test]
fn heat_geodesics_on_tosca_cat0_and_kid02_respect_the_bounds() {
    let Some(data) = diffsym_loader::shared_data_dir() else {
        eprintln!("skipped: no shared data (set DIFFSYM_DATA)");
        return;
    };
    for name in ["tosca/cat0.off", "shrec16/kid02.off", "shrec16/kid01.off"] {
        let mesh = diffsym_loader::load_mesh(&data.join(name)).unwrap();
        let operators = diffsym_laplacian::assemble(&mesh.positions, &mesh.triangles).unwrap();
        let start = std::time::Instant::now();
        let raw_params = HeatParams {
            clamp_to_chord: false,
            ..HeatParams::default()
        };
        let geodesic = HeatGeodesic::new(
            &mesh.positions,
            &mesh.triangles,
            &operators,
            &HeatParams::default(),
            Par::Seq,
        )
        .unwrap();
        let raw = HeatGeodesic::new(
            &mesh.positions,
            &mesh.triangles,
            &operators,
            &raw_params,
            Par::Seq,
        )
        .unwrap();
        let prepared = start.elapsed().as_secs_f64();
        let n = mesh.positions.len();
        let mut sources: Vec<u32> = (0..8).map(|i| (i * n / 8) as u32).collect();
        if name.ends_with("kid01.off") {
            // On kid01's own operators (18 % of its edges not Delaunay) the heat from 2417 went
            // negative on 1,142 vertices and its field read 0.41 at 2100, against 0.61 back.
            sources.extend([2417, 2100]);
        }
        let start = std::time::Instant::now();
        let rows = geodesic.distances(&sources);
        let per_source = start.elapsed().as_secs_f64() / sources.len() as f64;
        let scale = 1.0 / operators.input_area.sqrt();
        let raw_rows = raw.distances(&sources);
        let (mut raw_below, mut raw_worst) = (0usize, 0.0f64);
        let (mut undercut, mut ratio_sum, mut ratio_count, mut asymmetry) =
            (0usize, 0.0, 0usize, 0.0f64);
        for (k, (&s, row)) in sources.iter().zip(&rows).enumerate() {
            let upper = dijkstra(&mesh.positions, &mesh.triangles, scale, s as usize);
            let ps = mesh.positions[s as usize];
            for v in 0..n {
                let chord = (0..3)
                    .map(|c| (ps[c] - mesh.positions[v][c]).powi(2))
                    .sum::<f64>()
                    .sqrt()
                    * scale;
                if row[v] < chord * (1.0 - 1e-3) {
                    undercut += 1;
                }
                if raw_rows[k][v] < chord * (1.0 - 1e-3) {
                    raw_below += 1;
                    raw_worst = raw_worst.max(1.0 - raw_rows[k][v] / chord);
                }
                if upper[v] > 0.05 {
                    ratio_sum += row[v] / upper[v];
                    ratio_count += 1;
                }
            }
            for (l, &t) in sources.iter().enumerate().skip(k + 1) {
                let (ab, ba) = (row[t as usize], rows[l][s as usize]);
                asymmetry = asymmetry.max((ab - ba).abs() / ab.max(ba));
            }
        }
        let mean_ratio = ratio_sum / ratio_count as f64;
        eprintln!(
            "{name}: prepared in {prepared:.2} s, {per_source:.3} s per source; below chord: {undercut} \
             (unclamped: {raw_below} of {}, by up to {:.1} %); \
             mean geodesic / edge path {mean_ratio:.3}; worst asymmetry {asymmetry:.3}",
            n * sources.len(),
            raw_worst * 100.0
        );
        // Unclamped, the heat method at t = h² dips below the chord on a few per cent of the
        // pairs (measured 7.4 % on cat0, by up to 11 %, in nearly flat regions), which the
        // clamp removes.
        assert!(
            (raw_below as f64) < 0.12 * (n * sources.len()) as f64,
            "{name}: {raw_below} unclamped distances below the chord (worst {raw_worst})"
        );
        assert_eq!(undercut, 0, "{name}: distances below the straight line");
        // Measured worst asymmetry: cat0 3.8 %, kid02 4.0 %, kid01 7.2 %.
        // Edge paths are ~10 % longer than geodesics (DESIGN.md §3); a broken solve is far off.
        assert!(
            (0.85..=1.0).contains(&mean_ratio),
            "{name}: geodesic / edge path {mean_ratio}"
        );
        assert!(
            asymmetry < 0.1,
            "{name}: d(a,b) and d(b,a) differ by {asymmetry}"
        );
        if name.ends_with("kid01.off") {
            // Measured 0.589 and 0.592 (the shortest edge path: 0.63).
            let (there, back) = (rows[8][2100], rows[9][2417]);
            eprintln!("kid01: d(2417, 2100) = {there:.4}, back {back:.4}");
            assert!(
                (there - back).abs() < 0.03 * back && (0.55..0.63).contains(&there),
                "kid01: d(2417, 2100) = {there}, d(2100, 2417) = {back}"
            );
        }
    }
}
