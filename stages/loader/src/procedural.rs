//! Meshes the project builds itself: analytic test domains (sphere, flat grid) and the demo
//! figure. They need no files, so the demo and the analytic-spectrum tests run anywhere.

/// Vertex positions and triangles of a generated shape, oriented outward (counter-clockwise
/// seen from outside), with no duplicate vertices.
pub type Surface = (Vec<[f64; 3]>, Vec<[u32; 3]>);

/// A unit-radius icosphere: the icosahedron with every triangle split in four `subdivisions`
/// times and the vertices pushed to the sphere. Vertex count 10·4^s + 2 (s = 5: 10,242).
pub fn icosphere(subdivisions: u32) -> Surface {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut positions: Vec<[f64; 3]> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .into_iter()
    .map(normalized)
    .collect();
    let mut triangles: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut midpoints = std::collections::HashMap::new();
        let mut midpoint = |a: u32, b: u32, positions: &mut Vec<[f64; 3]>| -> u32 {
            *midpoints.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let (p, q) = (positions[a as usize], positions[b as usize]);
                positions.push(normalized([p[0] + q[0], p[1] + q[1], p[2] + q[2]]));
                (positions.len() - 1) as u32
            })
        };
        let mut finer = Vec::with_capacity(triangles.len() * 4);
        for &[a, b, c] in &triangles {
            let ab = midpoint(a, b, &mut positions);
            let bc = midpoint(b, c, &mut positions);
            let ca = midpoint(c, a, &mut positions);
            finer.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        triangles = finer;
    }
    (positions, triangles)
}

/// A flat `width × height` rectangle in the z = 0 plane, split into `nx × ny` cells of two
/// triangles each, with alternating diagonals so the mesh has no preferred direction.
pub fn grid(nx: usize, ny: usize, width: f64, height: f64) -> Surface {
    let index = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
    let positions = (0..=ny)
        .flat_map(|j| {
            (0..=nx).map(move |i| {
                [
                    width * i as f64 / nx as f64,
                    height * j as f64 / ny as f64,
                    0.0,
                ]
            })
        })
        .collect();
    let mut triangles = Vec::with_capacity(2 * nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            let (a, b, c, d) = (
                index(i, j),
                index(i + 1, j),
                index(i + 1, j + 1),
                index(i, j + 1),
            );
            if (i + j) % 2 == 0 {
                triangles.extend_from_slice(&[[a, b, c], [a, c, d]]);
            } else {
                triangles.extend_from_slice(&[[a, b, d], [b, c, d]]);
            }
        }
    }
    (positions, triangles)
}

/// The demo figure: an icosphere (`subdivisions` as in [`icosphere`]) inflated by smooth bumps
/// into a head, a tail, two arms and two legs, mirror-symmetric under x → −x. Returns the
/// surface and, for every vertex, the index of its mirror image (the ground-truth reflection).
pub fn demo_figure(subdivisions: u32) -> (Surface, Vec<u32>) {
    let (sphere, triangles) = icosphere(subdivisions);
    // Bump directions and heights; every off-plane bump has its mirror twin.
    let bumps: [([f64; 3], f64, f64); 6] = [
        ([0.0, 1.0, 0.15], 0.9, 0.35),    // head
        ([0.0, -0.6, -1.0], 0.6, 0.30),   // tail
        ([0.9, 0.35, 0.2], 1.3, 0.30),    // right arm
        ([-0.9, 0.35, 0.2], 1.3, 0.30),   // left arm
        ([0.45, -1.0, 0.25], 1.1, 0.32),  // right leg
        ([-0.45, -1.0, 0.25], 1.1, 0.32), // left leg
    ];
    let radius = |u: [f64; 3]| {
        1.0 + bumps
            .iter()
            .map(|&(c, height, width)| {
                let c = normalized(c);
                let d2 = (u[0] - c[0]).powi(2) + (u[1] - c[1]).powi(2) + (u[2] - c[2]).powi(2);
                height * (-d2 / (width * width)).exp()
            })
            .sum::<f64>()
    };
    let positions: Vec<[f64; 3]> = sphere
        .iter()
        .map(|&u| {
            let r = radius(u);
            // A mild squash front to back, so the figure is not round.
            [r * u[0], r * u[1], 0.7 * r * u[2]]
        })
        .collect();
    let mut by_position: std::collections::HashMap<[i64; 3], u32> =
        std::collections::HashMap::new();
    let key = |p: [f64; 3]| p.map(|c| (c * 1e9).round() as i64);
    for (i, &u) in sphere.iter().enumerate() {
        by_position.insert(key(u), i as u32);
    }
    let mirror = sphere
        .iter()
        .enumerate()
        .map(|(i, &u)| {
            by_position
                .get(&key([-u[0], u[1], u[2]]))
                .copied()
                .unwrap_or(i as u32)
        })
        .collect();
    ((positions, triangles), mirror)
}

fn normalized(p: [f64; 3]) -> [f64; 3] {
    let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    [p[0] / n, p[1] / n, p[2] / n]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn icosphere_counts_follow_subdivision() {
        for s in 0..4 {
            let (p, t) = icosphere(s);
            assert_eq!(p.len(), 10 * 4usize.pow(s) + 2);
            assert_eq!(t.len(), 20 * 4usize.pow(s));
            assert!(p.iter().all(|q| (normalized(*q)[0] - q[0]).abs() < 1e-15));
        }
    }

    #[test]
    fn demo_figure_mirror_is_an_involution_that_maps_x_to_minus_x() {
        let ((p, _), mirror) = demo_figure(3);
        for (i, &m) in mirror.iter().enumerate() {
            let (a, b) = (p[i], p[m as usize]);
            assert_eq!(mirror[m as usize] as usize, i);
            assert!(
                (a[0] + b[0]).abs() < 1e-12
                    && (a[1] - b[1]).abs() < 1e-12
                    && (a[2] - b[2]).abs() < 1e-12
            );
        }
        assert!(
            mirror
                .iter()
                .enumerate()
                .filter(|&(i, &m)| i != m as usize)
                .count()
                > p.len() * 9 / 10
        );
    }

    #[test]
    fn grid_counts() {
        let (p, t) = grid(4, 3, 2.0, 1.0);
        assert_eq!(p.len(), 20);
        assert_eq!(t.len(), 24);
        assert_eq!(p[19], [2.0, 1.0, 0.0]);
    }
}
