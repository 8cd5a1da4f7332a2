//! Topological noise with a vertex map, so that ground truth carries over to the perturbed mesh.
