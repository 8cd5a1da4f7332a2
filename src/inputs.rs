//! Finding the meshes of a run: files, folders walked recursively, or a list on stdin, each
//! given a stable, file-name-safe mesh id.

use std::collections::HashSet;
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// Extensions of the mesh files a folder walk picks up (case-insensitive).
pub const MESH_EXTENSIONS: [&str; 3] = ["ply", "obj", "off"];

/// One mesh to process: its id (the output folder name) and where it is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MeshInput {
    /// The input path relative to its input root, made file-name safe (DESIGN §4).
    pub id: String,
    /// The file.
    pub path: PathBuf,
}

/// Why an input could not be listed.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// The path does not exist or cannot be read.
    #[error("{path}: {source}")]
    Unreadable {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A folder walk failed part-way.
    #[error("{0}")]
    Walk(#[from] walkdir::Error),
}

/// Lists the meshes named by `inputs` lazily, in order of discovery: a file is itself (id:
/// its file name), a folder is every mesh file below it in file-name order (id: the path
/// relative to the folder), `-` is one path per line of stdin. Ids that would repeat get a
/// `~2`, `~3`, … suffix, so no two meshes share an output folder.
pub fn discover(
    inputs: Vec<PathBuf>,
) -> impl Iterator<Item = Result<MeshInput, InputError>> + Send {
    let mut seen = HashSet::new();
    inputs
        .into_iter()
        .flat_map(
            |input| -> Box<dyn Iterator<Item = Result<MeshInput, InputError>> + Send> {
                if input.as_os_str() == "-" {
                    Box::new(
                        std::io::BufReader::new(std::io::stdin())
                            .lines()
                            .filter_map(|line| match line {
                                Ok(line) if line.trim().is_empty() => None,
                                Ok(line) => {
                                    let path = PathBuf::from(line.trim());
                                    Some(Ok(MeshInput {
                                        id: file_name_id(&path),
                                        path,
                                    }))
                                }
                                Err(source) => Some(Err(InputError::Unreadable {
                                    path: "-".into(),
                                    source,
                                })),
                            }),
                    )
                } else if input.is_dir() {
                    let root = input.clone();
                    Box::new(
                        walkdir::WalkDir::new(&input)
                            .follow_links(true)
                            .sort_by_file_name()
                            .into_iter()
                            .filter_map(move |entry| match entry {
                                Ok(e) if e.file_type().is_file() && is_mesh_file(e.path()) => {
                                    let relative = e.path().strip_prefix(&root).unwrap_or(e.path());
                                    Some(Ok(MeshInput {
                                        id: mesh_id(relative),
                                        path: e.path().to_owned(),
                                    }))
                                }
                                Ok(_) => None,
                                Err(e) => Some(Err(InputError::Walk(e))),
                            }),
                    )
                } else {
                    Box::new(std::iter::once(match std::fs::metadata(&input) {
                        Ok(_) => Ok(MeshInput {
                            id: file_name_id(&input),
                            path: input,
                        }),
                        Err(source) => Err(InputError::Unreadable {
                            path: input,
                            source,
                        }),
                    }))
                }
            },
        )
        .map(move |found| {
            found.map(|mut mesh| {
                let base = mesh.id.clone();
                let mut copy = 1;
                while !seen.insert(mesh.id.clone()) {
                    copy += 1;
                    mesh.id = format!("{base}~{copy}");
                }
                mesh
            })
        })
}

/// True for files with a mesh extension.
pub fn is_mesh_file(path: &Path) -> bool {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .is_some_and(|e| MESH_EXTENSIONS.contains(&e.as_str()))
}

fn file_name_id(path: &Path) -> String {
    mesh_id(Path::new(path.file_name().unwrap_or(path.as_os_str())))
}

/// A relative path as one file-name-safe id: components joined by `__`, characters other
/// than ASCII letters, digits, `.`, `-` and `_` replaced by `_`.
pub fn mesh_id(relative: &Path) -> String {
    let parts: Vec<String> = relative
        .components()
        .filter_map(|c| match c {
            std::path::Component::Normal(part) => Some(
                part.to_string_lossy()
                    .chars()
                    .map(|ch| {
                        if ch.is_ascii_alphanumeric() || "._-".contains(ch) {
                            ch
                        } else {
                            '_'
                        }
                    })
                    .collect(),
            ),
            _ => None,
        })
        .collect();
    let id = parts.join("__");
    if id.is_empty() || id.starts_with('.') {
        format!("_{id}")
    } else {
        id
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_relative_paths_made_safe() {
        assert_eq!(mesh_id(Path::new("tosca/cat0.off")), "tosca__cat0.off");
        assert_eq!(mesh_id(Path::new("a b/é.ply")), "a_b___.ply");
        assert_eq!(mesh_id(Path::new(".hidden.off")), "_.hidden.off");
    }

    #[test]
    fn folders_walk_in_name_order_and_repeated_ids_are_suffixed() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("sub")).unwrap();
        for name in ["b.off", "a.PLY", "notes.txt", "sub/c.obj"] {
            std::fs::write(dir.path().join(name), "").unwrap();
        }
        let found: Vec<MeshInput> = discover(vec![dir.path().to_owned(), dir.path().join("b.off")])
            .map(Result::unwrap)
            .collect();
        let ids: Vec<&str> = found.iter().map(|m| m.id.as_str()).collect();
        assert_eq!(ids, ["a.PLY", "b.off", "sub__c.obj", "b.off~2"]);
    }

    #[test]
    fn a_missing_input_is_an_error_naming_it() {
        let err = discover(vec!["/no/such/mesh.off".into()])
            .next()
            .unwrap()
            .unwrap_err();
        assert!(err.to_string().contains("/no/such/mesh.off"));
    }
}
