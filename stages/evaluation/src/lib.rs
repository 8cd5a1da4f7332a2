//! Scoring symmetry maps against ground truth (DESIGN.md §5): d_C (eq. 23), the Princeton error curve, the Kim et al. correspondence rate.
