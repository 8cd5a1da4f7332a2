//! Load errors. Every variant names the file and where in it the problem is, so a user can
//! open the file at that spot; none of them is ever a panic.

use std::fmt;
use std::path::{Path, PathBuf};

/// Where in a file (or in an in-memory [`crate::RawMesh`]) a problem was found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    /// A 1-based line of a text file (OFF, OBJ, or a PLY header).
    Line(usize),
    /// A PLY element: its name and 0-based index within that element, with the 1-based line
    /// (ASCII PLY) or the byte offset where reading stopped (binary PLY) when known.
    Element {
        /// Element name from the header, e.g. `vertex`, `face`, `tristrips` (boxed to keep
        /// [`LoadError`] small).
        name: Box<str>,
        /// 0-based index of the element entry.
        index: usize,
        /// 1-based line, for ASCII PLY.
        line: Option<usize>,
        /// Byte offset from the start of the file, for binary PLY.
        byte_offset: Option<usize>,
    },
    /// A triangle of an in-memory raw mesh handed to [`crate::clean`].
    Triangle {
        /// 0-based triangle index.
        triangle: usize,
        /// 0-based input face it came from.
        face: u32,
    },
    /// A vertex of an in-memory raw mesh handed to [`crate::clean`].
    Vertex(usize),
    /// The file as a whole (no finer position applies).
    File,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Line(line) => write!(f, "line {line}"),
            Location::Element {
                name,
                index,
                line,
                byte_offset,
            } => {
                write!(f, "element '{name}' #{index}")?;
                if let Some(line) = line {
                    write!(f, " (line {line})")?;
                }
                if let Some(offset) = byte_offset {
                    write!(f, " (byte {offset})")?;
                }
                Ok(())
            }
            Location::Triangle { triangle, face } => {
                write!(f, "triangle {triangle} (input face {face})")
            }
            Location::Vertex(v) => write!(f, "vertex {v}"),
            Location::File => f.write_str("file"),
        }
    }
}

/// What ended too early in [`LoadError::UnexpectedEof`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EndOf {
    /// The file ended before the data its header promised.
    File,
    /// A line (an OFF/OBJ/ASCII PLY record) has fewer values than it needs.
    Line,
}

impl fmt::Display for EndOf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            EndOf::File => "file",
            EndOf::Line => "line",
        })
    }
}

/// Why a mesh could not be loaded. Each variant names the file (`path`) and, where it
/// applies, the position in it (`at`).
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The extension is not `.ply`, `.obj` or `.off` (case-insensitive).
    #[error("{}: unknown mesh extension {extension:?} (expected .ply, .obj or .off)", path.display())]
    UnknownExtension {
        /// The file.
        path: PathBuf,
        /// The extension found (empty when there is none).
        extension: String,
    },
    /// The header (PLY header, OFF signature and counts) is not valid.
    #[error("{}: {at}: malformed header: {message}", path.display())]
    MalformedHeader {
        /// The file.
        path: PathBuf,
        /// Where.
        at: Location,
        /// What is wrong.
        message: String,
    },
    /// The file ended (or a line ended) before the data the header promised.
    #[error("{}: {at}: unexpected end of {what}: expected {expected}", path.display())]
    UnexpectedEof {
        /// The file.
        path: PathBuf,
        /// Where the missing data should have been.
        at: Location,
        /// Whether the file or only the line ended early.
        what: EndOf,
        /// What was expected there.
        expected: String,
    },
    /// A token that should be a number is not one.
    #[error("{}: {at}: unparsable number {token:?}", path.display())]
    UnparsableNumber {
        /// The file.
        path: PathBuf,
        /// Where.
        at: Location,
        /// The offending token (shortened to 40 characters).
        token: String,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("{}: {at}: vertex {vertex} has a non-finite coordinate", path.display())]
    NonFiniteCoordinate {
        /// The file.
        path: PathBuf,
        /// Where.
        at: Location,
        /// 0-based input vertex index.
        vertex: usize,
    },
    /// A face refers to a vertex that does not exist.
    #[error(
        "{}: {at}: face {face} refers to vertex {index}, but there are {vertex_count} vertices \
         (0-based after resolving the format's numbering)",
        path.display()
    )]
    IndexOutOfRange {
        /// The file.
        path: PathBuf,
        /// Where.
        at: Location,
        /// 0-based input face index.
        face: usize,
        /// The index as resolved to 0-based (it may be negative).
        index: i64,
        /// Number of vertices available.
        vertex_count: usize,
    },
    /// A face with fewer than 3 vertices.
    #[error("{}: {at}: face {face} has {vertices} vertices (at least 3 needed)", path.display())]
    FaceTooSmall {
        /// The file.
        path: PathBuf,
        /// Where.
        at: Location,
        /// 0-based input face index.
        face: usize,
        /// How many vertices it has.
        vertices: usize,
    },
    /// A header count that the file is too small to hold: refused before allocating.
    #[error(
        "{}: {at}: header claims {count} {element} but only {bytes} bytes follow",
        path.display()
    )]
    CountExceedsFile {
        /// The file.
        path: PathBuf,
        /// Where the count is.
        at: Location,
        /// What is counted (`vertices`, `faces`, a PLY element name).
        element: String,
        /// The claimed count.
        count: u64,
        /// Bytes left in the file after the header.
        bytes: usize,
    },
    /// Other structural problems (a PLY property of an unusable type, a list of a negative
    /// length, more vertices than 32-bit indices can address, ...).
    #[error("{}: {at}: {message}", path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Where.
        at: Location,
        /// What is wrong.
        message: String,
    },
    /// Nothing is left to analyse (no faces, or every face degenerate).
    #[error("{}: empty mesh: {reason}", path.display())]
    EmptyMesh {
        /// The file.
        path: PathBuf,
        /// Why it is empty.
        reason: String,
    },
}

impl LoadError {
    /// The file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            LoadError::Io { path, .. }
            | LoadError::UnknownExtension { path, .. }
            | LoadError::MalformedHeader { path, .. }
            | LoadError::UnexpectedEof { path, .. }
            | LoadError::UnparsableNumber { path, .. }
            | LoadError::NonFiniteCoordinate { path, .. }
            | LoadError::IndexOutOfRange { path, .. }
            | LoadError::FaceTooSmall { path, .. }
            | LoadError::CountExceedsFile { path, .. }
            | LoadError::Malformed { path, .. }
            | LoadError::EmptyMesh { path, .. } => path,
        }
    }

    /// Where in the file, for the variants that have a position.
    pub fn location(&self) -> Option<&Location> {
        match self {
            LoadError::MalformedHeader { at, .. }
            | LoadError::UnexpectedEof { at, .. }
            | LoadError::UnparsableNumber { at, .. }
            | LoadError::NonFiniteCoordinate { at, .. }
            | LoadError::IndexOutOfRange { at, .. }
            | LoadError::FaceTooSmall { at, .. }
            | LoadError::CountExceedsFile { at, .. }
            | LoadError::Malformed { at, .. } => Some(at),
            LoadError::Io { .. }
            | LoadError::UnknownExtension { .. }
            | LoadError::EmptyMesh { .. } => None,
        }
    }

    /// The 1-based line of the error, for text positions (including ASCII PLY elements).
    pub fn line(&self) -> Option<usize> {
        match self.location()? {
            Location::Line(line) => Some(*line),
            Location::Element { line, .. } => *line,
            _ => None,
        }
    }
}

/// Shortens a token for an error message: lossy UTF-8, at most 40 characters.
pub(crate) fn token_text(token: &[u8]) -> String {
    let s = String::from_utf8_lossy(token);
    if s.chars().count() > 40 {
        let mut t: String = s.chars().take(40).collect();
        t.push('…');
        t
    } else {
        s.into_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Clippy's `result_large_err` fires at 128 bytes, in this crate and in every caller
    /// that returns `Result<_, LoadError>`: keep the error below it.
    #[test]
    fn error_stays_small() {
        assert!(size_of::<LoadError>() < 128, "{}", size_of::<LoadError>());
    }
}
