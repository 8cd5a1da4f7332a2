//! The reporter stage: local asymmetry (eq. 8), reflection planes (fig. 4), symmetry space (sec. 3.3) and the outputs a person looks at.
