//! Eigensolver stage: the k smallest eigenpairs of the generalised problem L φ = λ A φ
//! (paper eq. 19), A-orthonormal and ascending, with their residuals.
//!
//! Method: shift-invert on the symmetric standard form C = A^{1/2} (L − σA)^{-1} A^{1/2}
//! (A is diagonal, so A^{1/2} is free), whose largest eigenvalues μ = 1/(λ − σ) are the wanted
//! ones, with a block Krylov-Schur iteration (thick-restarted block Lanczos) and full
//! re-orthogonalisation. The factorisation is faer's supernodal sparse Cholesky with AMD
//! ordering, done once; each Krylov step applies it to a block of vectors at once, so both
//! the triangular solves and the orthogonalisation run as matrix-matrix products. Blocks
//! also find repeated eigenvalues (sphere multiplicities) that a single vector cannot.
//!
//! Every result is checked against the original problem, not the transformed one: the
//! residual of each pair and the A-orthonormality of the basis are measured explicitly, and a
//! result that misses the bounds is an error, never a silent partial answer.

use std::time::Instant;

use diffsym_laplacian::{Operators, SparseMatrix};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::linalg::matmul::matmul;
use faer::reborrow::{IntoConst, Reborrow, ReborrowMut};
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::linalg::matmul::sparse_dense_matmul;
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
            Pairs::from_standard_form(operators, &sqrt_mass, y, par),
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

/// A sparse Cholesky factor LLᵀ of a symmetric positive definite matrix (faer's supernodal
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
    loop {
        // Expand the basis block by block until the next block would not fit.
        while size + b <= max_basis {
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
                projected[(r, size - b + c)] = h[(r, c)];
                projected[(size - b + c, r)] = h[(r, c)];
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
            let pairs = Pairs::from_standard_form(operators, sqrt_mass, y, par);
            stats.check_seconds += check.elapsed().as_secs_f64();
            let worst = pairs.residuals.iter().cloned().fold(0.0, f64::max);
            if worst <= params.max_residual || tolerance < params.tolerance * 1e-3 {
                return Ok((pairs, stats));
            }
            tolerance *= 1e-2;
            tracing::debug!(worst, tolerance, "tightening Ritz tolerance");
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
        let mut kept = Mat::<f64>::zeros(n, keep);
        matmul(
            kept.as_mut(),
            Accum::Replace,
            basis.as_ref().subcols(0, size),
            ritz.as_ref().subcols(0, keep),
            1.0,
            par,
        );
        basis.as_mut().subcols_mut(0, keep).copy_from(&kept);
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

/// Removes from `block` its components in the span of `basis` and returns the coefficients
/// basisᵀ · block of the input. The first pass runs over the columns from `local_start` on,
/// the ones the Krylov recurrence couples the block to; the second over the whole basis
/// restores orthogonality to machine precision ("twice is enough", at half the cost of two
/// full passes on a long basis).
fn project_out(
    basis: MatRef<'_, f64>,
    mut block: MatMut<'_, f64>,
    local_start: usize,
    par: Par,
) -> Mat<f64> {
    let size = basis.ncols();
    let local = basis.subcols(local_start, size - local_start);
    let mut local_coefficients = Mat::<f64>::zeros(local.ncols(), block.ncols());
    matmul(
        local_coefficients.as_mut(),
        Accum::Replace,
        local.transpose(),
        block.rb(),
        1.0,
        par,
    );
    matmul(
        block.rb_mut(),
        Accum::Add,
        local,
        local_coefficients.as_ref(),
        -1.0,
        par,
    );
    let mut total = Mat::<f64>::zeros(size, block.ncols());
    matmul(
        total.as_mut(),
        Accum::Replace,
        basis.transpose(),
        block.rb(),
        1.0,
        par,
    );
    // After the local pass, the block's components along the rest of the basis are rounding
    // residue, mostly below 1e-14 of its norm (measured: a handful of ~200 columns above).
    // Subtract only the columns above that level: the pass reads those columns of the basis
    // instead of all of it, which halves the memory traffic of a long basis.
    let norms: Vec<f64> = (0..block.ncols())
        .map(|c| block.rb().col(c).norm_l2())
        .collect();
    let significant: Vec<usize> = (0..size)
        .filter(|&j| (0..block.ncols()).any(|c| total[(j, c)].abs() > RESIDUE * norms[c]))
        .collect();
    if significant.len() * 4 > size {
        matmul(block.rb_mut(), Accum::Add, basis, total.as_ref(), -1.0, par);
    } else {
        for j in 0..size {
            if significant.binary_search(&j).is_err() {
                for c in 0..block.ncols() {
                    total[(j, c)] = 0.0;
                }
            }
        }
        for &j in &significant {
            for c in 0..block.ncols() {
                let (coefficient, q) = (total[(j, c)], basis.col(j));
                let mut w = block.rb_mut().col_mut(c);
                w -= faer::Scale(coefficient) * q;
            }
        }
    }
    let mut tail = total.as_mut().subrows_mut(local_start, size - local_start);
    tail += &local_coefficients;
    total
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
    /// and ‖Lφ − λAφ‖₂ / (‖L‖₁ + |λ|‖A‖₁), sharing one product Lφ.
    fn from_standard_form(
        operators: &Operators,
        sqrt_mass: &[f64],
        mut y: Mat<f64>,
        par: Par,
    ) -> Self {
        let (n, k) = (y.nrows(), y.ncols());
        for j in 0..k {
            for (x, s) in y.col_mut(j).iter_mut().zip(sqrt_mass) {
                *x /= s;
            }
        }
        let phi = y;
        let mut lphi = Mat::<f64>::zeros(n, k);
        sparse_dense_matmul(
            lphi.as_mut(),
            Accum::Replace,
            operators.stiffness.as_ref(),
            phi.as_ref(),
            1.0,
            par,
        );
        let stiffness_norm = one_norm(&operators.stiffness);
        let mass_norm = operators.mass.iter().cloned().fold(0.0, f64::max);
        let mut values = Vec::with_capacity(k);
        let mut residuals = Vec::with_capacity(k);
        for j in 0..k {
            let (p, lp) = (phi.col(j), lphi.col(j));
            let (mut num, mut den) = (0.0, 0.0);
            for i in 0..n {
                num += p[i] * lp[i];
                den += p[i] * p[i] * operators.mass[i];
            }
            let lambda = num / den;
            let r: f64 = (0..n)
                .map(|i| (lp[i] - lambda * operators.mass[i] * p[i]).powi(2))
                .sum();
            values.push(lambda);
            residuals.push(r.sqrt() / (stiffness_norm + lambda.abs() * mass_norm));
        }
        let order = ascending_order(&values);
        let mut vectors = Mat::<f64>::zeros(n, k);
        for (j, &from) in order.iter().enumerate() {
            vectors.col_mut(j).copy_from(phi.col(from));
        }
        Self {
            values: order.iter().map(|&j| values[j]).collect(),
            residuals: order.iter().map(|&j| residuals[j]).collect(),
            vectors,
        }
    }
}

/// ‖ΦᵀAΦ − I‖_max.
fn orthonormality_error(sqrt_mass: &[f64], vectors: MatRef<'_, f64>, par: Par) -> f64 {
    let weighted = Mat::from_fn(vectors.nrows(), vectors.ncols(), |i, j| {
        vectors[(i, j)] * sqrt_mass[i]
    });
    let k = vectors.ncols();
    let mut gram = Mat::<f64>::zeros(k, k);
    matmul(
        gram.as_mut(),
        Accum::Replace,
        weighted.transpose(),
        weighted.as_ref(),
        1.0,
        par,
    );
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
        let mut best = 0;
        for i in 0..vectors.nrows() {
            if vectors[(i, j)].abs() > vectors[(best, j)].abs() {
                best = i;
            }
        }
        if vectors[(best, j)] < 0.0 {
            let mut col = vectors.rb_mut().col_mut(j);
            col *= faer::Scale(-1.0);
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
