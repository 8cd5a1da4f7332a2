//! Edge and fan structure of a triangle mesh, built once per operation: which faces share an
//! edge, which vertices neighbour a vertex, and which vertices are interior manifold vertices
//! (the only ones a contact patch may touch).

use std::collections::HashMap;

/// Undirected edge key, smaller index first.
pub(crate) fn edge_key(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

/// Adjacency of a triangle mesh.
pub(crate) struct Connectivity {
    /// Faces incident to each undirected edge, in face order.
    pub edge_faces: HashMap<(u32, u32), Vec<u32>>,
    /// Neighbour vertices of every vertex, sorted: `neighbours[neighbour_start[v]..neighbour_start[v + 1]]`.
    neighbour_start: Vec<usize>,
    neighbours: Vec<u32>,
    /// Faces incident to every vertex: `vertex_faces[face_start[v]..face_start[v + 1]]`.
    face_start: Vec<usize>,
    vertex_faces: Vec<u32>,
    /// Vertices with one closed fan whose every edge has exactly two faces.
    pub interior_manifold: Vec<bool>,
}

impl Connectivity {
    /// Builds the adjacency of `triangles` over `vertex_count` vertices.
    pub fn build(vertex_count: usize, triangles: &[[u32; 3]]) -> Self {
        let mut edge_faces: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
        let mut incident: Vec<Vec<u32>> = vec![Vec::new(); vertex_count];
        let mut adjacent: Vec<Vec<u32>> = vec![Vec::new(); vertex_count];
        for (f, t) in triangles.iter().enumerate() {
            for c in 0..3 {
                let (a, b) = (t[c], t[(c + 1) % 3]);
                edge_faces.entry(edge_key(a, b)).or_default().push(f as u32);
                incident[a as usize].push(f as u32);
                adjacent[a as usize].push(b);
                adjacent[b as usize].push(a);
            }
        }
        let (mut neighbour_start, mut neighbours) = (vec![0], Vec::new());
        for mut list in adjacent {
            list.sort_unstable();
            list.dedup();
            neighbours.extend_from_slice(&list);
            neighbour_start.push(neighbours.len());
        }
        let (mut face_start, mut vertex_faces) = (vec![0], Vec::new());
        for list in &incident {
            vertex_faces.extend_from_slice(list);
            face_start.push(vertex_faces.len());
        }
        let mut connectivity = Self {
            edge_faces,
            neighbour_start,
            neighbours,
            face_start,
            vertex_faces,
            interior_manifold: Vec::new(),
        };
        connectivity.interior_manifold = (0..vertex_count as u32)
            .map(|v| connectivity.has_one_closed_fan(v, triangles))
            .collect();
        connectivity
    }

    /// Sorted neighbour vertices of `v`.
    pub fn neighbours(&self, v: u32) -> &[u32] {
        &self.neighbours[self.neighbour_start[v as usize]..self.neighbour_start[v as usize + 1]]
    }

    /// Faces incident to `v`, in face order.
    pub fn faces_of(&self, v: u32) -> &[u32] {
        &self.vertex_faces[self.face_start[v as usize]..self.face_start[v as usize + 1]]
    }

    /// The face across edge (a, b) from face `f`, when the edge has exactly two faces.
    pub fn across(&self, f: u32, a: u32, b: u32) -> Option<u32> {
        match self.edge_faces.get(&edge_key(a, b))?.as_slice() {
            [x, y] if *x == f => Some(*y),
            [x, y] if *y == f => Some(*x),
            _ => None,
        }
    }

    /// True when every edge at `v` has two faces and walking across them from one face of
    /// `v` reaches all of its faces (one fan, no boundary, no bow-tie).
    fn has_one_closed_fan(&self, v: u32, triangles: &[[u32; 3]]) -> bool {
        let faces = self.faces_of(v);
        let Some(&first) = faces.first() else {
            return false;
        };
        let edges_have_two_faces = self.neighbours(v).iter().all(|&w| {
            self.edge_faces
                .get(&edge_key(v, w))
                .is_some_and(|f| f.len() == 2)
        });
        if !edges_have_two_faces {
            return false;
        }
        // Walk across the edges at v, always leaving a face by the edge it was not entered
        // by, so inconsistently oriented neighbours are walked correctly too.
        let t = triangles[first as usize];
        let corner = t.iter().position(|&x| x == v).unwrap_or(0);
        let (mut current, mut entered_over, mut visited) = (first, t[(corner + 2) % 3], 1usize);
        loop {
            let t = triangles[current as usize];
            let Some(&leave_over) = t.iter().find(|&&x| x != v && x != entered_over) else {
                return false;
            };
            match self.across(current, v, leave_over) {
                Some(next) if next == first => return visited == faces.len(),
                Some(next) if visited < faces.len() => {
                    current = next;
                    entered_over = leave_over;
                    visited += 1;
                }
                _ => return false,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffsym_loader::procedural::{grid, icosphere};

    #[test]
    fn every_sphere_vertex_is_interior_and_grid_borders_are_not() {
        let (positions, triangles) = icosphere(1);
        let c = Connectivity::build(positions.len(), &triangles);
        assert!(c.interior_manifold.iter().all(|&i| i));
        assert_eq!(c.edge_faces.len(), 3 * triangles.len() / 2);
        let (positions, triangles) = grid(3, 3, 1.0, 1.0);
        let c = Connectivity::build(positions.len(), &triangles);
        let interior = c.interior_manifold.iter().filter(|&&i| i).count();
        assert_eq!(interior, 4, "a 3×3-cell grid has 2×2 interior vertices");
    }
}
