//! Eigenpairs against analytic spectra: the unit-area sphere and the Neumann unit square.

use std::f64::consts::PI;

use diffsym_eigensolver::{EigenError, EigenParams, Eigenbasis, solve};
use diffsym_laplacian::assemble;
use diffsym_loader::procedural::{grid, icosphere};
use faer::Par;

fn solve_surface(surface: (Vec<[f64; 3]>, Vec<[u32; 3]>), count: usize) -> Eigenbasis {
    let operators = assemble(&surface.0, &surface.1).unwrap();
    let params = EigenParams {
        count,
        ..Default::default()
    };
    solve(&operators, &params, Par::rayon(2)).unwrap()
}

fn assert_accurate(basis: &Eigenbasis) {
    let worst = basis.residuals.iter().cloned().fold(0.0, f64::max);
    assert!(worst <= 1e-8, "worst residual {worst:e}");
    assert!(
        basis.orthonormality_error <= 1e-10,
        "orthonormality {:e}",
        basis.orthonormality_error
    );
    assert!(
        basis.values.windows(2).all(|w| w[0] <= w[1]),
        "eigenvalues ascend"
    );
    assert!(basis.values[0].abs() < 1e-8, "λ0 = {}", basis.values[0]);
}

#[test]
fn unit_area_sphere_has_4pi_l_l_plus_1_with_multiplicities_3_5_7() {
    let (positions, triangles) = icosphere(5);
    assert!(positions.len() >= 10_000);
    let basis = solve_surface((positions, triangles), 17);
    assert_accurate(&basis);
    let mut index = 1;
    for degree in 1..=3usize {
        let exact = 4.0 * PI * (degree * (degree + 1)) as f64;
        for _ in 0..2 * degree + 1 {
            let lambda = basis.values[index];
            assert!(
                (lambda / exact - 1.0).abs() < 0.01,
                "λ{index} = {lambda}, exact {exact}"
            );
            index += 1;
        }
    }
    // The next one starts the l = 4 group, well above l = 3.
    assert!(basis.values[index] > 4.0 * PI * 16.0);
}

#[test]
fn neumann_unit_square_has_pi_squared_m2_plus_n2() {
    let basis = solve_surface(grid(100, 100, 1.0, 1.0), 12);
    assert_accurate(&basis);
    let mut exact: Vec<f64> = (0..5)
        .flat_map(|m| (0..5).map(move |n| PI * PI * (m * m + n * n) as f64))
        .collect();
    exact.sort_by(f64::total_cmp);
    for (i, (&lambda, &e)) in basis.values.iter().zip(&exact).enumerate().skip(1) {
        assert!(
            (lambda / e - 1.0).abs() < 0.01,
            "λ{i} = {lambda}, exact {e}"
        );
    }
}

#[test]
fn rectangle_eigenvalues_scale_with_unit_area_normalisation() {
    // A 2 × 0.5 rectangle has unit area already; a 4 × 1 one is normalised to it: same spectrum.
    let small = solve_surface(grid(80, 20, 2.0, 0.5), 6);
    let large = solve_surface(grid(80, 20, 4.0, 1.0), 6);
    for (a, b) in small.values.iter().zip(&large.values).skip(1) {
        assert!((a / b - 1.0).abs() < 1e-9, "{a} vs {b}");
    }
    // Neumann 2 × 0.5: λ = π²((m/2)² + (n/0.5)²): first four are π²/4·{1, 4, 9, 16}.
    for (i, m) in (1..=4).enumerate() {
        let exact = PI * PI * (m * m) as f64 / 4.0;
        assert!((small.values[i + 1] / exact - 1.0).abs() < 0.01);
    }
}

#[test]
fn krylov_finds_every_repeated_eigenvalue_that_a_dense_solve_finds() {
    // 642 vertices is above the dense limit, so this runs the Krylov path at k = 100, through
    // sphere multiplicities up to 19: a missed copy of a repeated eigenvalue shifts the list.
    let (p, t) = icosphere(3);
    let operators = assemble(&p, &t).unwrap();
    let krylov = solve(
        &operators,
        &EigenParams {
            count: 100,
            ..Default::default()
        },
        Par::Seq,
    )
    .unwrap();
    assert!(!krylov.stats.dense);
    assert_accurate(&krylov);
    let n = operators.len();
    let l = operators.stiffness.to_dense();
    let m = &operators.mass;
    let standard = faer::Mat::from_fn(n, n, |i, j| l[(i, j)] / (m[i] * m[j]).sqrt());
    let dense = standard
        .self_adjoint_eigenvalues(faer::Side::Lower)
        .unwrap();
    for (i, (a, b)) in krylov.values.iter().zip(&dense).enumerate().skip(1) {
        assert!((a / b - 1.0).abs() < 1e-9, "λ{i}: Krylov {a}, dense {b}");
    }
    let (p, t) = icosphere(2); // 162 vertices: the dense path
    let small = assemble(&p, &t).unwrap();
    let dense = solve(
        &small,
        &EigenParams {
            count: 10,
            ..Default::default()
        },
        Par::Seq,
    )
    .unwrap();
    assert!(dense.stats.dense);
    assert_accurate(&dense);
}

#[test]
fn reruns_are_bit_identical() {
    let (p, t) = icosphere(4);
    let operators = assemble(&p, &t).unwrap();
    let params = EigenParams {
        count: 20,
        ..Default::default()
    };
    let a = solve(&operators, &params, Par::Seq).unwrap();
    let b = solve(&operators, &params, Par::Seq).unwrap();
    assert_eq!(a.values, b.values);
    assert_eq!(a.vectors, b.vectors);
}

#[test]
fn bad_requests_are_errors() {
    let (p, t) = icosphere(1);
    let operators = assemble(&p, &t).unwrap();
    let too_many = EigenParams {
        count: 1000,
        ..Default::default()
    };
    assert!(matches!(
        solve(&operators, &too_many, Par::Seq),
        Err(EigenError::BadCount { .. })
    ));
    let bad_shift = EigenParams {
        count: 5,
        shift: 1.0,
        ..Default::default()
    };
    assert!(matches!(
        solve(&operators, &bad_shift, Par::Seq),
        Err(EigenError::BadParams(_))
    ));
}
