//! The cleaning report: what the input was, what cleaning dropped, and the topology of the
//! cleaned input and of the component kept. `diffsym inspect FILE` prints its
//! [`Display`](std::fmt::Display) form; `--json` its serde form.

use std::fmt;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::MeshFormat;

/// How many input faces had a given number of vertices.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FaceSizeCount {
    /// Vertices per face.
    pub vertices: usize,
    /// Faces with that many vertices.
    pub faces: usize,
}

/// Statistics of the input exactly as read: all input triangles (polygons fan-triangulated
/// from their first vertex, strips decoded), before anything is dropped. These are the
/// definitions under which the shared data README's statistics block is reproduced.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputStatistics {
    /// Vertices referenced by at least one input triangle.
    pub referenced_vertices: usize,
    /// Vertices referenced by no input triangle (README `isolated_verts`).
    pub isolated_vertices: usize,
    /// Distinct undirected edges {a, b}, a != b, over all input triangles.
    pub edges: usize,
    /// Input triangles, duplicates and degenerate ones included.
    pub triangles: usize,
    /// `referenced_vertices - edges + triangles` (README `euler`): isolated vertices are
    /// not counted, duplicate triangles are.
    pub euler_characteristic: i64,
    /// Edges with exactly one incident triangle (README `boundary_edges`).
    pub boundary_edges: usize,
    /// Edges with more than two incident triangles, duplicates counted
    /// (README `nonmanifold_edges`).
    pub non_manifold_edges: usize,
    /// Triangles whose unordered vertex triple equals an earlier triangle's
    /// (README `duplicate_tris`).
    pub duplicate_triangles: usize,
    /// Connected components of the input triangles, by shared vertices
    /// (README `components`).
    pub components: usize,
}

/// Topology of a triangle mesh (here: of the component kept).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Topology {
    /// Vertices (all referenced).
    pub vertices: usize,
    /// Distinct undirected edges.
    pub edges: usize,
    /// Triangles.
    pub triangles: usize,
    /// V - E + F.
    pub euler_characteristic: i64,
    /// Edges with exactly one incident triangle.
    pub boundary_edges: usize,
    /// Independent cycles of boundary edges (the boundary graph's cycle rank
    /// `E_b - V_b + C_b`): the number of holes of a manifold mesh; a boundary that passes
    /// twice through a non-manifold vertex counts as two loops.
    pub boundary_loops: usize,
    /// Edges with more than two incident triangles.
    pub non_manifold_edges: usize,
    /// Vertices whose incident triangles form more than one fan (edge-connected group
    /// around the vertex), e.g. the shared corner of a bow-tie.
    pub non_manifold_vertices: usize,
    /// Every edge shared by exactly two triangles is traversed in opposite directions.
    pub consistently_oriented: bool,
    /// Whether the triangles can be oriented consistently; `None` when an edge has more
    /// than two triangles (orientability is then undefined).
    pub orientable: Option<bool>,
}

/// Size of one connected component of the cleaned input.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ComponentSize {
    /// Vertices in the component.
    pub vertices: usize,
    /// Triangles in the component.
    pub triangles: usize,
}

/// What was left out because only the largest component is analysed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DroppedComponents {
    /// Components dropped.
    pub components: usize,
    /// Their vertices, in total.
    pub vertices: usize,
    /// Their triangles, in total.
    pub triangles: usize,
}

/// Euler characteristics at the three stages.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EulerCharacteristic {
    /// Of the input as read ([`InputStatistics::euler_characteristic`]).
    pub input: i64,
    /// Of the whole cleaned input, all components.
    pub cleaned: i64,
    /// Of the component kept.
    pub kept: i64,
}

/// What the cleaning pass found in the input and what it did about it.
///
/// Unless a field says otherwise, "faces dropped" count triangles (after triangulation);
/// `non_manifold_*`, `boundary_*` and `components` describe the cleaned input (after
/// dropping degenerate and duplicate triangles and unreferenced vertices, all components);
/// [`kept`](Self::kept) describes the component returned.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct CleaningReport {
    /// The file read.
    pub source: PathBuf,
    /// Its format (PLY with its encoding).
    pub format: MeshFormat,
    /// Vertices in the file.
    pub input_vertices: usize,
    /// Faces in the file: polygons, or non-degenerate triangles of PLY strips.
    pub input_faces: usize,
    /// Triangles after fan triangulation of the input faces.
    pub input_triangles: usize,
    /// Histogram of input face sizes, by increasing size.
    pub face_sizes: Vec<FaceSizeCount>,
    /// Strip triangles with a repeated index, skipped while decoding PLY strips (they
    /// join strips; they are not counted as faces).
    pub strip_degenerate_triangles_skipped: usize,
    /// Statistics of the input as read, under the definitions of the shared data README.
    pub input: InputStatistics,
    /// Triangles dropped as degenerate: `repeated_index_faces_dropped +
    /// zero_area_faces_dropped`.
    pub degenerate_faces_dropped: usize,
    /// Triangles with a repeated vertex index.
    pub repeated_index_faces_dropped: usize,
    /// Triangles with distinct indices but zero area (|cross| <= [`crate::ZERO_AREA_RELATIVE`]
    /// × sum of squared edge lengths).
    pub zero_area_faces_dropped: usize,
    /// Non-degenerate triangles dropped because an earlier one has the same unordered
    /// vertex triple (whatever the orientation); the first is kept.
    pub duplicate_faces_dropped: usize,
    /// Vertices referenced by no triangle left after the drops above (the input's isolated
    /// vertices plus any whose every triangle was dropped).
    pub unreferenced_vertices_dropped: usize,
    /// Edges of the cleaned input with more than two triangles.
    pub non_manifold_edges: usize,
    /// Vertices of the cleaned input with more than one fan of triangles.
    pub non_manifold_vertices: usize,
    /// Edges of the cleaned input with one triangle.
    pub boundary_edges: usize,
    /// Boundary loops of the cleaned input (see [`Topology::boundary_loops`]).
    pub boundary_loops: usize,
    /// Connected components of the cleaned input (by shared vertices).
    pub components: usize,
    /// Size of each component, largest first (the order used to pick the one kept).
    pub component_sizes: Vec<ComponentSize>,
    /// Euler characteristic of the input, of the cleaned input, and of the kept component.
    pub euler_characteristic: EulerCharacteristic,
    /// Genus of the kept component, `(2 - χ - boundary_loops) / 2`, when it is defined:
    /// the component is manifold (no non-manifold edge or vertex) and orientable.
    pub genus: Option<u32>,
    /// Components left out because only the largest is analysed.
    pub dropped_components: DroppedComponents,
    /// Topology of the component kept (the returned mesh).
    pub kept: Topology,
    /// Vertices of the returned mesh.
    pub vertices: usize,
    /// Triangles of the returned mesh.
    pub triangles: usize,
}

impl fmt::Display for CleaningReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{} ({})", self.source.display(), self.format)?;
        let sizes: Vec<String> = self
            .face_sizes
            .iter()
            .map(|s| format!("{}-gon×{}", s.vertices, s.faces))
            .collect();
        write!(
            f,
            "input:    {} vertices, {} faces [{}] -> {} triangles",
            self.input_vertices,
            self.input_faces,
            sizes.join(" "),
            self.input_triangles
        )?;
        if self.strip_degenerate_triangles_skipped > 0 {
            write!(
                f,
                " ({} degenerate strip triangles skipped)",
                self.strip_degenerate_triangles_skipped
            )?;
        }
        writeln!(f)?;
        let i = &self.input;
        writeln!(
            f,
            "          euler {}, {} boundary edges, {} non-manifold edges, {} duplicate \
             triangles, {} isolated vertices, {} components",
            i.euler_characteristic,
            i.boundary_edges,
            i.non_manifold_edges,
            i.duplicate_triangles,
            i.isolated_vertices,
            i.components
        )?;
        writeln!(
            f,
            "dropped:  {} degenerate triangles ({} repeated index, {} zero area), {} \
             duplicate triangles, {} unreferenced vertices",
            self.degenerate_faces_dropped,
            self.repeated_index_faces_dropped,
            self.zero_area_faces_dropped,
            self.duplicate_faces_dropped,
            self.unreferenced_vertices_dropped
        )?;
        writeln!(
            f,
            "cleaned:  euler {}, {} boundary edges in {} loops, {} non-manifold edges, {} \
             non-manifold vertices, {} components",
            self.euler_characteristic.cleaned,
            self.boundary_edges,
            self.boundary_loops,
            self.non_manifold_edges,
            self.non_manifold_vertices,
            self.components
        )?;
        if self.components > 1 {
            let shown: Vec<String> = self
                .component_sizes
                .iter()
                .take(10)
                .map(|c| format!("{}v/{}t", c.vertices, c.triangles))
                .collect();
            let more = if self.components > 10 { " …" } else { "" };
            writeln!(f, "          component sizes: {}{more}", shown.join(", "))?;
            writeln!(
                f,
                "          kept the largest; dropped {} components ({} vertices, {} triangles)",
                self.dropped_components.components,
                self.dropped_components.vertices,
                self.dropped_components.triangles
            )?;
        }
        let k = &self.kept;
        let genus = match self.genus {
            Some(g) => g.to_string(),
            None => "undefined".into(),
        };
        let orientation = match (k.orientable, k.consistently_oriented) {
            (_, true) => "consistently oriented",
            (Some(true), false) => "orientable, not consistently oriented",
            (Some(false), _) => "non-orientable",
            (None, false) => "not consistently oriented",
        };
        write!(
            f,
            "kept:     {} vertices, {} edges, {} triangles, euler {}, genus {}, {} boundary \
             loops ({} edges), {} non-manifold edges, {} non-manifold vertices, {}",
            k.vertices,
            k.edges,
            k.triangles,
            k.euler_characteristic,
            genus,
            k.boundary_loops,
            k.boundary_edges,
            k.non_manifold_edges,
            k.non_manifold_vertices,
            orientation
        )
    }
}
