//! Eigensolver stage: the k smallest eigenpairs of the generalised problem L φ = λ A φ
//! (paper eq. 19), A-orthonormal and ascending, with their residuals.
//!
//! Method: shift-invert on the symmetric standard form C = A^{1/2} (L − σA)^{-1} A^{1/2}
//! (A is diagonal, so A^{1/2} is free), whose largest eigenvalues μ = 1/(λ − σ) are the wanted
//! ones, with a block Krylov-Schur iteration (thick-restarted block Lanczos) and full
//! re-orthogonalisation. The factorisation is faer's sparse Cholesky with AMD ordering (faer
//! picks simplicial or supernodal by its own heuristic: simplicial on the TOSCA meshes, where
//! forcing supernodal made the solves 3× slower), done once; each Krylov step applies it to a block of vectors at once, so both
//! the triangular solves and the orthogonalisation run as matrix-matrix products. Blocks
//! also find repeated eigenvalues (sphere multiplicities) that a single vector cannot.
//!
//! Every result is checked against the original problem, not the transformed one: the
//! residual of each pair and the A-orthonormality of the basis are measured explicitly, and a
//! result that misses the bounds is an error, never a silent partial answer.

use std::ops::Range;
use std::time::Instant;

use diffsym_laplacian::{Operators, SparseMatrix};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::linalg::matmul::matmul;
use faer::reborrow::{IntoConst, Reborrow, ReborrowMut};
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::{Accum, Conj, Mat, MatMut, MatRef, Par, Side};

/// Parameters of the eigensolve; `Default` gives the project's standard settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EigenParams {
    /// Number of eigenpairs wanted, counting the constant one (λ₀ = 0).
    pub count: usize,
    /// Shift σ of the factorised matrix L − σA (scipy's `sigma`); must lie below λ₀ = 0.
    pub shift: f64,
    /// Convergence threshold on the Ritz residual of C relative to the Ritz value.
    pub tolerance: f64,
    /// Vectors per Krylov block; 0 picks from `count`: 4 up to 128 pairs, 8 above (measured:
    /// wider blocks cost more solves, narrower ones more passes over a long basis).
    pub block_size: usize,
    /// Most restarts before the solve is declared non-convergent.
    pub max_restarts: usize,
    /// Largest accepted residual ‖Lφ − λAφ‖ / (‖L‖₁ + |λ|‖A‖₁) per pair.
    pub max_residual: f64,
    /// Largest accepted ‖ΦᵀAΦ − I‖_max.
    pub max_orthonormality_error: f64,
    /// Seed of the start block, so reruns give the same basis.
    pub seed: u64,
}

impl Default for EigenParams {
    fn default() -> Self {
        Self {
            count: 100,
            shift: -0.01,
            tolerance: 1e-10,
            block_size: 0,
            max_restarts: 200,
            max_residual: 1e-8,
            max_orthonormality_error: 1e-10,
            seed: 0x5eed_d1ff_5e00,
        }
    }
}

/// The k smallest Laplace-Beltrami eigenpairs of a mesh (eq. 2, 19) and how well they solve it.
#[derive(Debug, Clone)]
pub struct Eigenbasis {
    /// Eigenvalues λ₀ ≤ λ₁ ≤ …, dimensionless (unit-area mesh).
    pub values: Vec<f64>,
    /// Eigenvectors as columns (n × k), A-orthonormal: ΦᵀAΦ = I. Each column's sign is fixed:
    /// its entry of largest magnitude (first such index) is positive.
    pub vectors: Mat<f64>,
    /// Per pair: ‖Lφ − λAφ‖₂ / (‖L‖₁ + |λ|‖A‖₁), with φ A-normalised.
    pub residuals: Vec<f64>,
    /// ‖ΦᵀAΦ − I‖_max.
    pub orthonormality_error: f64,
    /// How the solve went.
    pub stats: SolveStats,
}

/// Counters and timings of one eigensolve.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolveStats {
    /// Krylov-Schur restarts (0 for the dense path).
    pub restarts: usize,
    /// Block applications of C (each solves `block_size` systems).
    pub block_steps: usize,
    /// Individual right-hand sides solved with the Cholesky factor.
    pub solves: usize,
    /// Nonzeros of the Cholesky factor (0 for the dense path).
    pub factor_nonzeros: usize,
    /// Seconds spent in the symbolic and numeric factorisation.
    pub factor_seconds: f64,
    /// Seconds applying C (the triangular solves).
    pub apply_seconds: f64,
    /// Seconds orthogonalising new blocks against the basis.
    pub orthogonalization_seconds: f64,
    /// Seconds in Rayleigh-Ritz and thick restarts.
    pub restart_seconds: f64,
    /// Seconds measuring residuals and orthonormality on the original problem.
    pub check_seconds: f64,
    /// Seconds spent in the whole solve, factorisation and checks included.
    pub seconds: f64,
    /// True when the problem was small enough to solve densely.
    pub dense: bool,
}

/// Why an eigensolve failed.
#[derive(Debug, thiserror::Error)]
pub enum EigenError {
    /// More eigenpairs than the mesh has vertices, or none.
    #[error("asked for {count} eigenpairs of a mesh with {vertices} vertices")]
    BadCount { count: usize, vertices: usize },
    /// The parameters contradict each other.
    #[error("invalid eigensolver parameters: {0}")]
    BadParams(String),
    /// L − σA could not be factorised (σ not below the spectrum, or a broken operator).
    #[error("Cholesky factorisation of L - ({shift})A failed: {reason}")]
    Factorization { shift: f64, reason: String },
    /// A dense symmetric eigensolve (small mesh, or the projected problem) failed.
    #[error("dense symmetric eigensolve failed: {0}")]
    DenseFailed(String),
    /// The iteration hit its restart cap.
    #[error("eigensolver did not converge: {converged} of {count} pairs after {restarts} restarts")]
    NotConverged {
        converged: usize,
        count: usize,
        restarts: usize,
    },
    /// The converged pairs fail the accuracy checks on the original problem.
    #[error(
        "eigenpairs fail the accuracy check: worst residual {worst_residual:.3e} (limit {max_residual:.1e}), \
         orthonormality error {orthonormality_error:.3e} (limit {max_orthonormality_error:.1e})"
    )]
    Inaccurate {
        worst_residual: f64,
        max_residual: f64,
        orthonormality_error: f64,
        max_orthonormality_error: f64,
    },
}

/// Relative size below which a component left after local orthogonalisation is rounding
/// residue that need not be subtracted (see `project_out`).
const RESIDUE: f64 = 1e-14;

/// Insignificant columns between two significant ones that are subtracted anyway, so that
/// one run covers both (see `project_out`).
const RUN_GAP: usize = 4;

/// Problems up to this many vertices are solved densely.
const DENSE_LIMIT: usize = 600;

/// Computes the `params.count` smallest eigenpairs of L φ = λ A φ (eq. 19).
pub fn solve(
    operators: &Operators,
    params: &EigenParams,
    par: Par,
) -> Result<Eigenbasis, EigenError> {
    let start = Instant::now();
    let n = operators.len();
    if params.count == 0 || params.count > n {
        return Err(EigenError::BadCount {
            count: params.count,
            vertices: n,
        });
    }
    if !(params.shift < 0.0 && params.shift.is_finite()) {
        return Err(EigenError::BadParams(format!(
            "shift {} must be negative: L is singular at 0",
            params.shift
        )));
    }
    if params.tolerance.is_nan() || params.tolerance <= 0.0 {
        return Err(EigenError::BadParams("tolerance must be positive".into()));
    }
    let sqrt_mass: Vec<f64> = operators.mass.iter().map(|m| m.sqrt()).collect();
    let dense = n <= DENSE_LIMIT.max(2 * params.count + 16) && n <= 4000;
    let (pairs, mut stats) = if dense {
        let y = dense_standard_form(operators, &sqrt_mass, params.count)?;
        (
            Pairs::from_standard_form(operators, &sqrt_mass, y),
            SolveStats {
                dense: true,
                ..Default::default()
            },
        )
    } else {
        krylov_schur(operators, &sqrt_mass, params, par)?
    };
    let Pairs {
        values,
        mut vectors,
        residuals,
    } = pairs;
    fix_signs(vectors.as_mut());
    let timer = Instant::now();
    let orthonormality_error = orthonormality_error(&sqrt_mass, vectors.as_ref(), par);
    stats.check_seconds += timer.elapsed().as_secs_f64();
    let worst_residual = residuals.iter().cloned().fold(0.0, f64::max);
    stats.seconds = start.elapsed().as_secs_f64();
    tracing::debug!(
        vertices = n,
        count = params.count,
        restarts = stats.restarts,
        solves = stats.solves,
        worst_residual,
        orthonormality_error,
        seconds = stats.seconds,
        "eigensolve finished"
    );
    if !(worst_residual <= params.max_residual
        && orthonormality_error <= params.max_orthonormality_error)
    {
        return Err(EigenError::Inaccurate {
            worst_residual,
            max_residual: params.max_residual,
            orthonormality_error,
            max_orthonormality_error: params.max_orthonormality_error,
        });
    }
    Ok(Eigenbasis {
        values,
        vectors,
        residuals,
        orthonormality_error,
        stats,
    })
}

/// Eigenvectors of A^{-1/2} L A^{-1/2} for small meshes, as y = A^{1/2} φ (n × count).
fn dense_standard_form(
    operators: &Operators,
    sqrt_mass: &[f64],
    count: usize,
) -> Result<Mat<f64>, EigenError> {
    let n = operators.len();
    let l = operators.stiffness.to_dense();
    let m = Mat::from_fn(n, n, |i, j| l[(i, j)] / (sqrt_mass[i] * sqrt_mass[j]));
    let eig = m.self_adjoint_eigen(Side::Lower).map_err(dense_failure)?;
    let u = eig.U();
    Ok(Mat::from_fn(n, count, |i, j| u[(i, j)]))
}

/// A dense symmetric eigensolve that did not converge (only non-finite input does that).
fn dense_failure(e: faer::linalg::evd::EvdError) -> EigenError {
    EigenError::DenseFailed(format!("{e:?}"))
}

/// A sparse Cholesky factor LLᵀ of a symmetric positive definite matrix (faer's sparse
/// factorisation after AMD ordering), solved against blocks of right-hand sides. The
/// eigensolver's shift-invert and the heat-method geodesics both factor once and solve often.
#[derive(Debug)]
pub struct CholeskyFactor {
    symbolic: SymbolicCholesky<usize>,
    values: Vec<f64>,
}

/// Why a matrix could not be factored (not positive definite, or out of memory).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct CholeskyError(String);

impl CholeskyFactor {
    /// Factors `matrix` (both triangles stored; the lower one is read).
    pub fn new(matrix: &SparseMatrix, par: Par) -> Result<Self, CholeskyError> {
        let fail = |e: &dyn std::fmt::Debug| CholeskyError(format!("{e:?}"));
        let symbolic = factorize_symbolic_cholesky(
            matrix.symbolic(),
            Side::Lower,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams::default(),
        )
        .map_err(|e| fail(&e))?;
        let mut values = vec![0.0; symbolic.len_val()];
        let mut buffer = MemBuffer::try_new(
            symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
        )
        .map_err(|e| fail(&e))?;
        symbolic
            .factorize_numeric_llt::<f64>(
                &mut values,
                matrix.as_ref(),
                Side::Lower,
                LltRegularization::default(),
                par,
                MemStack::new(&mut buffer),
                Default::default(),
            )
            .map_err(|e| fail(&e))?;
        Ok(Self { symbolic, values })
    }

    /// Nonzeros of the factor.
    pub fn nonzeros(&self) -> usize {
        self.values.len()
    }

    /// rhs ← A⁻¹ rhs, for any number of columns. Sequential on purpose: faer's parallel
    /// supernodal solve spends far more in task hand-offs than it saves on narrow blocks
    /// (measured 12× slower on a 10k-vertex mesh).
    pub fn solve_in_place(&self, rhs: MatMut<'_, f64>) {
        let mut scratch = MemBuffer::new(
            self.symbolic
                .solve_in_place_scratch::<f64>(rhs.ncols(), Par::Seq),
        );
        faer::sparse::linalg::cholesky::LltRef::new(&self.symbolic, &self.values)
            .solve_in_place_with_conj(Conj::No, rhs, Par::Seq, MemStack::new(&mut scratch));
    }
}

/// The shift-inverted operator C = A^{1/2} (L − σA)^{-1} A^{1/2}, applied to blocks.
struct ShiftInvert<'a> {
    factor: CholeskyFactor,
    sqrt_mass: &'a [f64],
}

impl<'a> ShiftInvert<'a> {
    fn new(
        operators: &Operators,
        sqrt_mass: &'a [f64],
        shift: f64,
        par: Par,
    ) -> Result<Self, EigenError> {
        let shifted = shifted_matrix(&operators.stiffness, &operators.mass, shift);
        let factor = CholeskyFactor::new(&shifted, par).map_err(|e| EigenError::Factorization {
            shift,
            reason: e.to_string(),
        })?;
        Ok(Self { factor, sqrt_mass })
    }

    /// block ← C · block.
    fn apply(&mut self, mut block: MatMut<'_, f64>) {
        let n = block.nrows();
        for j in 0..block.ncols() {
            for i in 0..n {
                block[(i, j)] *= self.sqrt_mass[i];
            }
        }
        self.factor.solve_in_place(block.rb_mut());
        for j in 0..block.ncols() {
            for i in 0..n {
                block[(i, j)] *= self.sqrt_mass[i];
            }
        }
    }
}

/// L − σA with the same sparsity pattern as L (every diagonal entry of L is stored).
fn shifted_matrix(stiffness: &SparseMatrix, mass: &[f64], shift: f64) -> SparseMatrix {
    let mut shifted = stiffness.clone();
    let (symbolic, values) = shifted.parts_mut();
    for (j, m) in mass.iter().enumerate() {
        let range = symbolic.col_range(j);
        let rows = &symbolic.row_idx()[range.clone()];
        if let Ok(pos) = rows.binary_search(&j) {
            values[range.start + pos] -= shift * m;
        }
    }
    shifted
}

/// Block Krylov-Schur on C; returns the wanted pairs once they solve the original problem.
fn krylov_schur(
    operators: &Operators,
    sqrt_mass: &[f64],
    params: &EigenParams,
    par: Par,
) -> Result<(Pairs, SolveStats), EigenError> {
    let n = operators.len();
    let k = params.count;
    let b = match params.block_size {
        0 if k <= 128 => 4,
        0 => 8,
        b => b,
    }
    .min(n / 4)
    .max(1);
    let factor_start = Instant::now();
    let mut op = ShiftInvert::new(operators, sqrt_mass, params.shift, par)?;
    let mut stats = SolveStats {
        factor_seconds: factor_start.elapsed().as_secs_f64(),
        factor_nonzeros: op.factor.nonzeros(),
        ..Default::default()
    };
    // Basis size: about twice the wanted count, as ARPACK's default, and room for blocks.
    let max_basis = (2 * k + 2 * b).max(k + 4 * b).min(n);
    let keep = (k + (max_basis - k) / 2).min(max_basis - b).max(k);
    let mut basis = Mat::<f64>::zeros(n, max_basis);
    let mut projected = Mat::<f64>::zeros(max_basis, max_basis);
    let mut rng = SplitMix64(params.seed);
    // `next`: the orthonormal block to append; `coupling` (b × size): C V = V H + next · coupling.
    let mut next = Mat::from_fn(n, b, |_, _| rng.uniform());
    orthonormalize_block(basis.as_ref().subcols(0, 0), next.as_mut(), &mut rng, par);
    let mut coupling = Mat::<f64>::zeros(b, 0);
    let mut size = 0;
    let mut work = Mat::<f64>::zeros(n, b);
    let mut tolerance = params.tolerance;
    let mut local_start = 0;
    // Block step after which to test convergence before the basis is full (see below).
    let mut next_check = usize::MAX;
    loop {
        // Expand the basis block by block until the next block would not fit, or a
        // convergence test is due.
        while size + b <= max_basis && stats.block_steps < next_check {
            basis.as_mut().subcols_mut(size, b).copy_from(&next);
            // The new block couples to the previous block, or to everything kept at a restart.
            for (r, c) in (0..b).flat_map(|r| (0..size).map(move |c| (r, c))) {
                projected[(size + r, c)] = coupling[(r, c)];
                projected[(c, size + r)] = coupling[(r, c)];
            }
            size += b;
            work.copy_from(&next);
            let timer = Instant::now();
            op.apply(work.as_mut());
            stats.apply_seconds += timer.elapsed().as_secs_f64();
            stats.block_steps += 1;
            stats.solves += b;
            let timer = Instant::now();
            let h = project_out(
                basis.as_ref().subcols(0, size),
                work.as_mut(),
                local_start,
                par,
            );
            local_start = size - b;
            for (r, c) in (0..size).flat_map(|r| (0..b).map(move |c| (r, c))) {
                projected[(r, size - b + c)] = h[(c, r)];
                projected[(size - b + c, r)] = h[(c, r)];
            }
            let r = orthonormalize_block(
                basis.as_ref().subcols(0, size),
                work.as_mut(),
                &mut rng,
                par,
            );
            next.copy_from(&work);
            stats.orthogonalization_seconds += timer.elapsed().as_secs_f64();
            coupling = Mat::zeros(b, size);
            coupling.as_mut().subcols_mut(size - b, b).copy_from(&r);
        }
        // Rayleigh-Ritz on the projected matrix.
        let timer = Instant::now();
        let h = Mat::from_fn(size, size, |i, j| {
            0.5 * (projected[(i, j)] + projected[(j, i)])
        });
        let eig = h.self_adjoint_eigen(Side::Lower).map_err(dense_failure)?;
        let theta: Vec<f64> = (0..size)
            .map(|i| eig.S().column_vector()[size - 1 - i])
            .collect();
        let ritz = Mat::from_fn(size, size, |i, j| eig.U()[(i, size - 1 - j)]);
        let mut ritz_residual = Mat::<f64>::zeros(b, size);
        matmul(
            ritz_residual.as_mut(),
            Accum::Replace,
            coupling.as_ref(),
            ritz.as_ref(),
            1.0,
            Par::Seq,
        );
        let converged = (0..k)
            .take_while(|&j| ritz_residual.col(j).norm_l2() <= tolerance * theta[j].abs())
            .count();
        if converged == k {
            let mut y = Mat::<f64>::zeros(n, k);
            matmul(
                y.as_mut(),
                Accum::Replace,
                basis.as_ref().subcols(0, size),
                ritz.as_ref().subcols(0, k),
                1.0,
                par,
            );
            // The Ritz residual bounds C's residual, not the original problem's: measure that,
            // and tighten the tolerance (up to 1000×) if it is not yet small enough.
            let check = Instant::now();
            let pairs = Pairs::from_standard_form(operators, sqrt_mass, y);
            stats.check_seconds += check.elapsed().as_secs_f64();
            let worst = pairs.residuals.iter().cloned().fold(0.0, f64::max);
            if worst <= params.max_residual || tolerance < params.tolerance * 1e-3 {
                return Ok((pairs, stats));
            }
            tolerance *= 1e-2;
            tracing::debug!(worst, tolerance, "tightening Ritz tolerance");
        }
        // Near the end, pairs converge about one per block step (measured on TOSCA meshes,
        // b = 4), so waiting for the basis to fill can cost most of a cycle: cat0 has all
        // 100 pairs one block after its third restart and went on for 12 more. Test again
        // once the missing pairs could have converged at twice that rate, but not more often
        // than every size²/n steps: a test is a dense eigensolve, ~5e-10·size³ s, and a step
        // costs ~1e-9·n·size s in its passes over the basis, so this keeps the tests below
        // about half of the stepping time (david1, k = 100: every step; k = 300: every 8th).
        // The schedule depends on sizes only, so reruns stay bit-identical.
        let check_interval = (2 * (k - converged) / b)
            .max((size * size).div_ceil(n))
            .max(1);
        next_check = stats.block_steps + check_interval;
        if size + b <= max_basis {
            stats.restart_seconds += timer.elapsed().as_secs_f64();
            continue;
        }
        if stats.restarts >= params.max_restarts {
            return Err(EigenError::NotConverged {
                converged,
                count: k,
                restarts: stats.restarts,
            });
        }
        // Thick restart: keep the `keep` leading Ritz vectors.
        stats.restarts += 1;
        rotate_in_place(
            basis.as_mut().subcols_mut(0, size),
            ritz.as_ref().subcols(0, keep),
            par,
        );
        projected.fill(0.0);
        for (j, &t) in theta.iter().enumerate().take(keep) {
            projected[(j, j)] = t;
        }
        coupling = Mat::from_fn(b, keep, |r, c| ritz_residual[(r, c)]);
        size = keep;
        local_start = 0;
        stats.restart_seconds += timer.elapsed().as_secs_f64();
        tracing::trace!(restart = stats.restarts, converged, "Krylov-Schur restart");
    }
}

/// Rows of the basis rotated at a time by `rotate_in_place` (at k = 100, the band of the basis
/// and its rotated copy, 512 × 208 and 512 × 154 doubles, fit the second-level cache).
const ROTATION_BAND: usize = 512;

/// basis[:, :m] ← basis · rotation for a rotation of m ≤ basis.ncols() columns, in place. Each
/// row of the result depends only on the same row of the input, so a band of rows at a time
/// goes through a small buffer: no second n × m matrix, and the band's product runs from
/// cache (measured on 52,565 × 208 → 154: 76 ms, against 89 ms for one product into a
/// separate matrix and its copy back).
fn rotate_in_place(mut basis: MatMut<'_, f64>, rotation: MatRef<'_, f64>, par: Par) {
    let (n, m) = (basis.nrows(), rotation.ncols());
    let mut band = Mat::<f64>::zeros(ROTATION_BAND.min(n), m);
    let mut start = 0;
    while start < n {
        let rows = ROTATION_BAND.min(n - start);
        let mut band = band.as_mut().subrows_mut(0, rows);
        matmul(
            band.rb_mut(),
            Accum::Replace,
            basis.rb().subrows(start, rows),
            rotation,
            1.0,
            par,
        );
        basis
            .rb_mut()
            .subrows_mut(start, rows)
            .subcols_mut(0, m)
            .copy_from(&band);
        start += rows;
    }
}

/// Removes from `block` its components in the span of `basis` and returns the coefficients
/// blockᵀ · basis of the input (b × size). The first pass runs over the columns from
/// `local_start` on, the ones the Krylov recurrence couples the block to; the second over the
/// whole basis restores orthogonality to machine precision ("twice is enough", at half the
/// cost of two full passes on a long basis).
///
/// Coefficients are formed as blockᵀ · basis rather than basisᵀ · block: the product then
/// streams the column-major basis as it lies, where the other orientation repacks all of it
/// on every call (measured on 52,565 × 200: 5.7 ms against 11.9 ms, the pass being bound by
/// memory bandwidth).
fn project_out(
    basis: MatRef<'_, f64>,
    mut block: MatMut<'_, f64>,
    local_start: usize,
    par: Par,
) -> Mat<f64> {
    let size = basis.ncols();
    let width = block.ncols();
    let local = basis.subcols(local_start, size - local_start);
    let mut local_coefficients = Mat::<f64>::zeros(width, local.ncols());
    matmul(
        local_coefficients.as_mut(),
        Accum::Replace,
        block.rb().transpose(),
        local,
        1.0,
        par,
    );
    matmul(
        block.rb_mut(),
        Accum::Add,
        local,
        local_coefficients.transpose(),
        -1.0,
        par,
    );
    let mut total = Mat::<f64>::zeros(width, size);
    matmul(
        total.as_mut(),
        Accum::Replace,
        block.rb().transpose(),
        basis,
        1.0,
        par,
    );
    // After the local pass, the block's components along the rest of the basis are rounding
    // residue, and about half of the columns lie below 1e-14 of its norm: subtract only the
    // runs of columns above that level, so that the pass reads those columns of the basis
    // instead of all of it. Coefficients left out are zeroed, so the returned ones say
    // exactly what was subtracted.
    let norms: Vec<f64> = (0..width).map(|c| block.rb().col(c).norm_l2()).collect();
    let significant = |j: usize| (0..width).any(|c| total[(c, j)].abs() > RESIDUE * norms[c]);
    let mut runs: Vec<Range<usize>> = Vec::new();
    for j in (0..size).filter(|&j| significant(j)) {
        match runs.last_mut() {
            Some(run) if j <= run.end + RUN_GAP => run.end = j + 1,
            _ => runs.push(j..j + 1),
        }
    }
    let mut covered = 0;
    for run in &runs {
        total
            .as_mut()
            .subcols_mut(covered, run.start - covered)
            .fill(0.0);
        covered = run.end;
    }
    total
        .as_mut()
        .subcols_mut(covered, size - covered)
        .fill(0.0);
    subtract_runs(basis, total.as_ref(), &runs, block.rb_mut(), par);
    let mut tail = total.as_mut().subcols_mut(local_start, size - local_start);
    tail += &local_coefficients;
    total
}

/// Rows of the basis that `subtract_runs` updates at a time.
const SUBTRACT_BAND: usize = 2048;

/// Most columns of a run that `subtract_runs` takes per product.
const SUBTRACT_COLUMNS: usize = 8;

/// block ← block − basis[:, run] · coefficients[:, run]ᵀ over every run. On one thread the
/// update goes by bands of rows, so the band of `block` stays in cache across all runs, and
/// by groups of a few columns, which the product streams better than dozens at once
/// (measured on david1: 0.20 s against 0.26 s per solve for whole-height products per run).
/// With more threads each run is one product that faer splits.
fn subtract_runs(
    basis: MatRef<'_, f64>,
    coefficients: MatRef<'_, f64>,
    runs: &[Range<usize>],
    mut block: MatMut<'_, f64>,
    par: Par,
) {
    if !matches!(par, Par::Seq) {
        for run in runs {
            matmul(
                block.rb_mut(),
                Accum::Add,
                basis.subcols(run.start, run.len()),
                coefficients.subcols(run.start, run.len()).transpose(),
                -1.0,
                par,
            );
        }
        return;
    }
    let n = basis.nrows();
    for first_row in (0..n).step_by(SUBTRACT_BAND) {
        let rows = SUBTRACT_BAND.min(n - first_row);
        let band = basis.subrows(first_row, rows);
        let groups = runs.iter().flat_map(|run| {
            let end = run.end;
            run.clone()
                .step_by(SUBTRACT_COLUMNS)
                .map(move |start| start..(start + SUBTRACT_COLUMNS).min(end))
        });
        for group in groups {
            matmul(
                block.rb_mut().subrows_mut(first_row, rows),
                Accum::Add,
                band.subcols(group.start, group.len()),
                coefficients.subcols(group.start, group.len()).transpose(),
                -1.0,
                Par::Seq,
            );
        }
    }
}

/// Orthonormalises `block` against `basis` and within itself (QR by repeated Gram-Schmidt),
/// returning R (block_in = Q R). A column that vanishes (the Krylov space is exhausted in that
/// direction) is replaced by a fresh random direction with a zero row in R.
fn orthonormalize_block(
    basis: MatRef<'_, f64>,
    mut block: MatMut<'_, f64>,
    rng: &mut SplitMix64,
    par: Par,
) -> Mat<f64> {
    let b = block.ncols();
    let mut r = Mat::<f64>::zeros(b, b);
    for j in 0..b {
        let original_norm = block.rb().col(j).norm_l2();
        for _ in 0..2 {
            for i in 0..j {
                let c = block.rb().col(i).transpose() * block.rb().col(j);
                r[(i, j)] += c;
                let (qi, mut qj) = two_columns(block.rb_mut(), i, j);
                qj -= faer::Scale(c) * qi;
            }
        }
        let norm = block.rb().col(j).norm_l2();
        if norm > 1e-10 * original_norm.max(f64::MIN_POSITIVE) && norm > 0.0 {
            r[(j, j)] = norm;
            let mut col = block.rb_mut().col_mut(j);
            col *= faer::Scale(1.0 / norm);
        } else {
            for i in 0..block.nrows() {
                block[(i, j)] = rng.uniform();
            }
            for i in 0..j {
                r[(i, j)] = 0.0;
            }
            project_out(basis, block.rb_mut().subcols_mut(j, 1), 0, par);
            for _ in 0..2 {
                for i in 0..j {
                    let c = block.rb().col(i).transpose() * block.rb().col(j);
                    let (qi, mut qj) = two_columns(block.rb_mut(), i, j);
                    qj -= faer::Scale(c) * qi;
                }
            }
            let norm = block.rb().col(j).norm_l2();
            let mut col = block.rb_mut().col_mut(j);
            col *= faer::Scale(1.0 / norm);
        }
    }
    r
}

/// Column `i` (read) and column `j` (write) of one matrix, i < j.
fn two_columns<'a>(
    block: MatMut<'a, f64>,
    i: usize,
    j: usize,
) -> (faer::ColRef<'a, f64>, faer::ColMut<'a, f64>) {
    let (left, right) = block.split_at_col_mut(j);
    (left.into_const().col(i), right.col_mut(0))
}

/// Eigenpairs of the original problem with their residuals, in ascending order.
struct Pairs {
    values: Vec<f64>,
    vectors: Mat<f64>,
    residuals: Vec<f64>,
}

impl Pairs {
    /// From standard-form vectors y = A^{1/2} φ: φ, λ by the Rayleigh quotient φᵀLφ / φᵀAφ,
    /// and ‖Lφ − λAφ‖₂ / (‖L‖₁ + |λ|‖A‖₁), sharing one product Lφ per pair.
    fn from_standard_form(operators: &Operators, sqrt_mass: &[f64], mut y: Mat<f64>) -> Self {
        let (n, k) = (y.nrows(), y.ncols());
        for j in 0..k {
            for (x, s) in column_slice_mut(y.col_mut(j)).iter_mut().zip(sqrt_mass) {
                *x /= s;
            }
        }
        let stiffness_norm = one_norm(&operators.stiffness);
        let mass_norm = operators.mass.iter().cloned().fold(0.0, f64::max);
        let mut values = Vec::with_capacity(k);
        let mut residuals = Vec::with_capacity(k);
        let mut products = vec![[0.0; RESIDUAL_LANES]; n];
        for first in (0..k).step_by(RESIDUAL_LANES) {
            let lanes = RESIDUAL_LANES.min(k - first);
            let phi = y.as_ref().subcols(first, lanes);
            let quotients = stiffness_products(operators, phi, &mut products);
            for (lane, (numerator, denominator)) in quotients.into_iter().take(lanes).enumerate() {
                let lambda = numerator / denominator;
                let p = column_slice(phi.col(lane));
                let r: f64 = products
                    .iter()
                    .zip(p)
                    .zip(&operators.mass)
                    .map(|((lp, p), m)| (lp[lane] - lambda * m * p).powi(2))
                    .sum();
                values.push(lambda);
                residuals.push(r.sqrt() / (stiffness_norm + lambda.abs() * mass_norm));
            }
        }
        let order = ascending_order(&values);
        let vectors = if order.iter().enumerate().all(|(j, &from)| j == from) {
            y
        } else {
            let mut sorted = Mat::<f64>::zeros(n, k);
            for (j, &from) in order.iter().enumerate() {
                sorted.col_mut(j).copy_from(y.col(from));
            }
            sorted
        };
        Self {
            values: order.iter().map(|&j| values[j]).collect(),
            residuals: order.iter().map(|&j| residuals[j]).collect(),
            vectors,
        }
    }
}

/// Pairs whose residuals `Pairs::from_standard_form` measures in one sweep over L.
const RESIDUAL_LANES: usize = 4;

/// products[i][lane] ← (L φ_lane)_i for up to `RESIDUAL_LANES` columns φ, and per column the
/// Rayleigh quotient's numerator φᵀLφ and denominator φᵀAφ. L is symmetric, so its column i
/// is its row i: each entry of the product is one sparse dot product, written once, and each
/// entry of L is read once for all the columns.
fn stiffness_products(
    operators: &Operators,
    phi: MatRef<'_, f64>,
    products: &mut [[f64; RESIDUAL_LANES]],
) -> [(f64, f64); RESIDUAL_LANES] {
    let stiffness = operators.stiffness.as_ref();
    let (symbolic, stiffness_values) = (stiffness.symbolic(), stiffness.val());
    let row_indices = symbolic.row_idx();
    // A partial group repeats its first column in the missing lanes, which keeps the inner
    // loop at a fixed width; those lanes' results are not read.
    let columns: [&[f64]; RESIDUAL_LANES] = std::array::from_fn(|lane| {
        column_slice(phi.col(if lane < phi.ncols() { lane } else { 0 }))
    });
    let mut quotients = [(0.0, 0.0); RESIDUAL_LANES];
    for (row, (product, &mass)) in products.iter_mut().zip(&operators.mass).enumerate() {
        let range = symbolic.col_range(row);
        let mut sums = [0.0; RESIDUAL_LANES];
        for (&i, &v) in row_indices[range.clone()]
            .iter()
            .zip(&stiffness_values[range])
        {
            for (sum, column) in sums.iter_mut().zip(&columns) {
                *sum += v * column[i];
            }
        }
        *product = sums;
        for ((quotient, column), sum) in quotients.iter_mut().zip(&columns).zip(sums) {
            let p = column[row];
            quotient.0 += p * sum;
            quotient.1 += p * p * mass;
        }
    }
    quotients
}

/// A column of a column-major matrix as a slice.
fn column_slice(column: faer::ColRef<'_, f64>) -> &[f64] {
    column
        .try_as_col_major()
        .expect("columns of an owned matrix are contiguous")
        .as_slice()
}

/// A column of an owned (column-major) matrix as a slice.
fn column_slice_mut(column: faer::ColMut<'_, f64>) -> &mut [f64] {
    column
        .try_as_col_major_mut()
        .expect("columns of an owned matrix are contiguous")
        .as_slice_mut()
}

/// Rows of Φ weighted at a time by `orthonormality_error`.
const GRAM_BAND: usize = 1024;

/// ‖ΦᵀAΦ − I‖_max, accumulating the Gram matrix over bands of rows of A^{1/2}Φ so that the
/// weighted copy never exists whole.
fn orthonormality_error(sqrt_mass: &[f64], vectors: MatRef<'_, f64>, par: Par) -> f64 {
    let (n, k) = (vectors.nrows(), vectors.ncols());
    let mut gram = Mat::<f64>::zeros(k, k);
    let mut band = Mat::<f64>::zeros(GRAM_BAND.min(n), k);
    let mut start = 0;
    while start < n {
        let rows = GRAM_BAND.min(n - start);
        let mut weighted = band.as_mut().subrows_mut(0, rows);
        for j in 0..k {
            let source = vectors.col(j).subrows(start, rows);
            for (i, w) in weighted.rb_mut().col_mut(j).iter_mut().enumerate() {
                *w = source[i] * sqrt_mass[start + i];
            }
        }
        matmul(
            gram.as_mut(),
            Accum::Add,
            weighted.rb().transpose(),
            weighted.rb(),
            1.0,
            par,
        );
        start += rows;
    }
    let mut worst: f64 = 0.0;
    for i in 0..k {
        for j in 0..k {
            let target = if i == j { 1.0 } else { 0.0 };
            worst = worst.max((gram[(i, j)] - target).abs());
        }
    }
    worst
}

/// Largest column sum of absolute values.
fn one_norm(matrix: &SparseMatrix) -> f64 {
    let m = matrix.as_ref();
    (0..m.ncols())
        .map(|j| m.val_of_col(j).iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

fn ascending_order(values: &[f64]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    order
}

/// Makes each column's entry of largest magnitude (the first, on exact ties) positive.
fn fix_signs(mut vectors: MatMut<'_, f64>) {
    for j in 0..vectors.ncols() {
        let mut column = vectors.rb_mut().col_mut(j);
        let (mut best, mut largest) = (0.0, -1.0);
        for &v in column.rb().iter() {
            if v.abs() > largest {
                (best, largest) = (v, v.abs());
            }
        }
        if best < 0.0 {
            column *= faer::Scale(-1.0);
        }
    }
}

/// A small deterministic generator for start vectors (SplitMix64).
struct SplitMix64(u64);

impl SplitMix64 {
    /// Uniform in [-1, 1).
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffsym_laplacian::assemble;
    use diffsym_loader::procedural::icosphere;
    use faer::sparse::linalg::matmul::sparse_dense_matmul;

    fn random(rows: usize, cols: usize, seed: u64) -> Mat<f64> {
        let mut rng = SplitMix64(seed);
        Mat::from_fn(rows, cols, |_, _| rng.uniform())
    }

    fn max_difference(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
        let mut worst: f64 = 0.0;
        for j in 0..a.ncols() {
            for i in 0..a.nrows() {
                worst = worst.max((a[(i, j)] - b[(i, j)]).abs());
            }
        }
        worst
    }

    /// An n × m matrix with orthonormal columns.
    fn orthonormal(n: usize, m: usize, seed: u64) -> Mat<f64> {
        let mut q = random(n, m, seed);
        let mut rng = SplitMix64(seed + 1);
        orthonormalize_block(
            Mat::<f64>::zeros(n, 0).as_ref(),
            q.as_mut(),
            &mut rng,
            Par::Seq,
        );
        q
    }

    #[test]
    fn rotation_in_place_matches_a_product_into_a_separate_matrix() {
        // Two full bands and a partial one; the rotation keeps fewer columns than it reads.
        let n = 2 * ROTATION_BAND + 37;
        let basis = random(n, 13, 1);
        let rotation = random(13, 9, 2);
        let mut expected = Mat::<f64>::zeros(n, 9);
        matmul(
            expected.as_mut(),
            Accum::Replace,
            basis.as_ref(),
            rotation.as_ref(),
            1.0,
            Par::Seq,
        );
        for par in [Par::Seq, Par::rayon(2)] {
            let mut rotated = basis.clone();
            rotate_in_place(rotated.as_mut(), rotation.as_ref(), par);
            let kept = rotated.as_ref().subcols(0, 9);
            assert!(max_difference(kept, expected.as_ref()) < 1e-13);
            assert_eq!(rotated.as_ref().subcols(9, 4), basis.as_ref().subcols(9, 4));
        }
    }

    #[test]
    fn subtracting_runs_by_bands_matches_whole_products() {
        let n = 2 * SUBTRACT_BAND + 11;
        let basis = random(n, 30, 3);
        let coefficients = random(4, 30, 4);
        let block = random(n, 4, 5);
        // A run longer than one group of columns, a short one and one at the very end.
        let runs = [0..3, 5..20, 29..30];
        let mut expected = block.clone();
        for run in &runs {
            for j in run.clone() {
                for c in 0..4 {
                    let mut w = expected.col_mut(c);
                    w -= faer::Scale(coefficients[(c, j)]) * basis.col(j);
                }
            }
        }
        for par in [Par::Seq, Par::rayon(2)] {
            let mut updated = block.clone();
            subtract_runs(
                basis.as_ref(),
                coefficients.as_ref(),
                &runs,
                updated.as_mut(),
                par,
            );
            assert!(max_difference(updated.as_ref(), expected.as_ref()) < 1e-13);
        }
    }

    #[test]
    fn projection_leaves_the_block_orthogonal_and_returns_what_it_removed() {
        let (n, size, width) = (3000, 40, 4);
        let basis = orthonormal(n, size, 6);
        // A block mostly inside the span of the basis, as a Krylov step's is.
        let inside = random(size, width, 7);
        let mut block = random(n, width, 8);
        matmul(
            block.as_mut(),
            Accum::Add,
            basis.as_ref(),
            inside.as_ref(),
            1e3,
            Par::Seq,
        );
        let original = block.clone();
        let coefficients = project_out(basis.as_ref(), block.as_mut(), size - 2 * width, Par::Seq);
        let mut overlap = Mat::<f64>::zeros(width, size);
        matmul(
            overlap.as_mut(),
            Accum::Replace,
            block.transpose(),
            basis.as_ref(),
            1.0,
            Par::Seq,
        );
        for c in 0..width {
            let norm = block.col(c).norm_l2();
            let worst = (0..size).map(|j| overlap[(c, j)].abs()).fold(0.0, f64::max);
            assert!(worst <= 1e-13 * norm, "column {c}: {worst:e} of {norm:e}");
        }
        // original = block + basis · coefficientsᵀ.
        let mut rebuilt = block.clone();
        matmul(
            rebuilt.as_mut(),
            Accum::Add,
            basis.as_ref(),
            coefficients.transpose(),
            1.0,
            Par::Seq,
        );
        assert!(max_difference(rebuilt.as_ref(), original.as_ref()) < 1e-9);
    }

    #[test]
    fn residuals_match_a_direct_sparse_product() {
        let (p, t) = icosphere(3);
        let operators = assemble(&p, &t).unwrap();
        let n = operators.len();
        let sqrt_mass: Vec<f64> = operators.mass.iter().map(|m| m.sqrt()).collect();
        // Six columns: one full group of lanes and a partial one.
        let y = orthonormal(n, 6, 9);
        let pairs = Pairs::from_standard_form(&operators, &sqrt_mass, y.clone());
        let phi = Mat::from_fn(n, 6, |i, j| y[(i, j)] / sqrt_mass[i]);
        let mut lphi = Mat::<f64>::zeros(n, 6);
        sparse_dense_matmul(
            lphi.as_mut(),
            Accum::Replace,
            operators.stiffness.as_ref(),
            phi.as_ref(),
            1.0,
            Par::Seq,
        );
        let stiffness_norm = one_norm(&operators.stiffness);
        let mass_norm = operators.mass.iter().cloned().fold(0.0, f64::max);
        let mut expected: Vec<(f64, f64)> = (0..6)
            .map(|j| {
                let m = &operators.mass;
                let num: f64 = (0..n).map(|i| phi[(i, j)] * lphi[(i, j)]).sum();
                let den: f64 = (0..n).map(|i| phi[(i, j)] * phi[(i, j)] * m[i]).sum();
                let lambda = num / den;
                let r: f64 = (0..n)
                    .map(|i| (lphi[(i, j)] - lambda * m[i] * phi[(i, j)]).powi(2))
                    .sum();
                (
                    lambda,
                    r.sqrt() / (stiffness_norm + lambda.abs() * mass_norm),
                )
            })
            .collect();
        expected.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (j, &(lambda, residual)) in expected.iter().enumerate() {
            assert!((pairs.values[j] / lambda - 1.0).abs() < 1e-12);
            assert!((pairs.residuals[j] / residual - 1.0).abs() < 1e-9);
        }
        assert!(pairs.values.windows(2).all(|w| w[0] <= w[1]));
    }

    #[test]
    fn orthonormality_error_by_bands_matches_a_direct_gram_matrix() {
        let n = 2 * GRAM_BAND + 5;
        let mut rng = SplitMix64(10);
        let sqrt_mass: Vec<f64> = (0..n).map(|_| 1.5 + rng.uniform()).collect();
        let vectors = random(n, 7, 11);
        let weighted = Mat::from_fn(n, 7, |i, j| vectors[(i, j)] * sqrt_mass[i]);
        let mut gram = Mat::<f64>::zeros(7, 7);
        matmul(
            gram.as_mut(),
            Accum::Replace,
            weighted.transpose(),
            weighted.as_ref(),
            1.0,
            Par::Seq,
        );
        let expected = (0..7)
            .flat_map(|i| (0..7).map(move |j| (i, j)))
            .map(|(i, j)| (gram[(i, j)] - if i == j { 1.0 } else { 0.0 }).abs())
            .fold(0.0, f64::max);
        let measured = orthonormality_error(&sqrt_mass, vectors.as_ref(), Par::Seq);
        assert!((measured / expected - 1.0).abs() < 1e-12);
    }
}
