//! The eigenbasis cache: one Arrow IPC file per (cleaned mesh, eigensolver parameters), so a
//! rerun skips the eigensolve.
//!
//! File `<cache>/<key>.arrow`, key = BLAKE3 of the format version, the cleaned mesh
//! (positions and triangles, little-endian) and every parameter that changes the result.
//! Columns: `vertex` (UInt32, the input file's index of each cleaned vertex), `mass`
//! (Float64, the lumped area of A), then `phi_000` … (Float64, one per eigenvector,
//! A-orthonormal). Schema metadata: `diffsym.format`, `diffsym.key`, `diffsym.parameters`
//! (JSON), `diffsym.eigenvalues`, `diffsym.residuals` (JSON arrays),
//! `diffsym.orthonormality_error`, `diffsym.checksum` (BLAKE3 of every column's values).
//! Files are written to a temporary name and renamed into place, so readers (other
//! processes included) see a whole file or none; a file that fails any check is reported,
//! deleted and recomputed.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use arrow_array::{Array, ArrayRef, Float64Array, RecordBatch, UInt32Array};
use arrow_ipc::reader::FileReader;
use arrow_ipc::writer::FileWriter;
use arrow_schema::{DataType, Field, Schema};
use diffsym_eigensolver::{EigenParams, Eigenbasis, SolveStats};
use diffsym_loader::Mesh;
use faer::Mat;

/// Version of the cache layout; part of every key, so a new layout never reads an old file.
pub const CACHE_FORMAT: &str = "diffsym-eigenbasis-v1";

/// Names of the operator construction; part of the key.
const OPERATOR_SCHEME: &str = "cotangent/mixed-voronoi/unit-area";

/// What a lookup found.
#[derive(Debug)]
pub enum Lookup {
    /// A valid cached basis.
    Hit(Box<Eigenbasis>),
    /// No file for this key.
    Miss,
    /// A file existed but failed validation; it was deleted.
    Corrupt(String),
}

/// Why the cache could not store a basis.
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    /// File-system failure, with the path.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// Arrow could not encode the basis.
    #[error("{path}: {source}")]
    Arrow {
        path: PathBuf,
        source: arrow_schema::ArrowError,
    },
}

/// A folder of cached eigenbases.
#[derive(Debug, Clone)]
pub struct EigenbasisCache {
    dir: PathBuf,
}

/// The content key of one (mesh, parameters) pair.
pub fn cache_key(mesh: &Mesh, params: &EigenParams) -> String {
    let mut hasher = blake3::Hasher::new();
    hasher.update(CACHE_FORMAT.as_bytes());
    hasher.update(OPERATOR_SCHEME.as_bytes());
    hasher.update(parameters_json(params).as_bytes());
    hasher.update(&(mesh.positions.len() as u64).to_le_bytes());
    for p in &mesh.positions {
        for c in p {
            hasher.update(&c.to_le_bytes());
        }
    }
    hasher.update(&(mesh.triangles.len() as u64).to_le_bytes());
    for t in &mesh.triangles {
        for v in t {
            hasher.update(&v.to_le_bytes());
        }
    }
    hasher.finalize().to_hex().to_string()
}

/// The parameters that change the result, as the JSON stored in the file.
fn parameters_json(params: &EigenParams) -> String {
    serde_json::json!({
        "count": params.count,
        "shift": params.shift,
        "tolerance": params.tolerance,
        "block_size": params.block_size,
        "max_residual": params.max_residual,
        "max_orthonormality_error": params.max_orthonormality_error,
        "seed": params.seed,
        "operators": OPERATOR_SCHEME,
    })
    .to_string()
}

impl EigenbasisCache {
    /// A cache in `dir` (created on first store).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// The file a key is stored in.
    pub fn path(&self, key: &str) -> PathBuf {
        self.dir.join(format!("{key}.arrow"))
    }

    /// Reads the basis for `key`, checking it against the mesh it must describe; a file that
    /// fails any check is deleted and reported as `Corrupt`.
    pub fn load(&self, key: &str, mesh: &Mesh) -> Lookup {
        let path = self.path(key);
        if !path.exists() {
            return Lookup::Miss;
        }
        match read_basis(&path, key, mesh) {
            Ok(basis) => Lookup::Hit(Box::new(basis)),
            Err(reason) => {
                tracing::warn!(path = %path.display(), %reason, "discarding invalid cache file");
                if let Err(e) = std::fs::remove_file(&path) {
                    tracing::warn!(path = %path.display(), error = %e, "could not delete invalid cache file");
                }
                Lookup::Corrupt(reason)
            }
        }
    }

    /// Writes the basis for `key` with the mass it was computed with, atomically (temporary
    /// file, fsync, rename).
    pub fn store(
        &self,
        key: &str,
        mesh: &Mesh,
        mass: &[f64],
        params: &EigenParams,
        basis: &Eigenbasis,
    ) -> Result<PathBuf, CacheError> {
        let path = self.path(key);
        let io = |source| CacheError::Io {
            path: path.clone(),
            source,
        };
        std::fs::create_dir_all(&self.dir).map_err(io)?;
        let batch = encode(key, mesh, mass, params, basis).map_err(|source| CacheError::Arrow {
            path: path.clone(),
            source,
        })?;
        write_arrow_file(&path, &batch).map_err(io)?;
        Ok(path)
    }
}

/// Writes one record batch as an Arrow IPC file, atomically.
pub fn write_arrow_file(path: &Path, batch: &RecordBatch) -> std::io::Result<()> {
    write_atomically(path, |file| {
        let mut writer = FileWriter::try_new(BufWriter::new(file), &batch.schema())
            .map_err(std::io::Error::other)?;
        writer.write(batch).map_err(std::io::Error::other)?;
        writer.finish().map_err(std::io::Error::other)?;
        writer.into_inner().map_err(std::io::Error::other)?.flush()
    })
}

/// Writes a file through `fill` under a unique temporary name beside `path`, syncs it and
/// renames it into place, so no reader ever sees it half-written.
pub fn write_atomically(
    path: &Path,
    fill: impl FnOnce(&File) -> std::io::Result<()>,
) -> std::io::Result<()> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("output");
    let temporary = path.with_file_name(format!(
        ".{name}.{}-{}.tmp",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let result = File::create(&temporary).and_then(|file| {
        fill(&file)?;
        file.sync_all()
    });
    match result.and_then(|()| std::fs::rename(&temporary, path)) {
        Ok(()) => Ok(()),
        Err(e) => {
            let _ = std::fs::remove_file(&temporary);
            Err(e)
        }
    }
}

fn checksum(columns: &[&[f64]], vertex: &[u32]) -> String {
    let mut hasher = blake3::Hasher::new();
    for v in vertex {
        hasher.update(&v.to_le_bytes());
    }
    for column in columns {
        for x in *column {
            hasher.update(&x.to_le_bytes());
        }
    }
    hasher.finalize().to_hex().to_string()
}

fn encode(
    key: &str,
    mesh: &Mesh,
    mass: &[f64],
    params: &EigenParams,
    basis: &Eigenbasis,
) -> Result<RecordBatch, arrow_schema::ArrowError> {
    let n = basis.vectors.nrows();
    let k = basis.vectors.ncols();
    let vectors: Vec<Vec<f64>> = (0..k)
        .map(|j| basis.vectors.col(j).iter().copied().collect())
        .collect();
    let mut all: Vec<&[f64]> = vec![mass];
    all.extend(vectors.iter().map(|v| v.as_slice()));
    all.push(&basis.values);
    all.push(&basis.residuals);
    let metadata = HashMap::from([
        ("diffsym.format".to_string(), CACHE_FORMAT.to_string()),
        ("diffsym.key".to_string(), key.to_string()),
        ("diffsym.parameters".to_string(), parameters_json(params)),
        ("diffsym.vertices".to_string(), n.to_string()),
        (
            "diffsym.eigenvalues".to_string(),
            serde_json::to_string(&basis.values).unwrap_or_default(),
        ),
        (
            "diffsym.residuals".to_string(),
            serde_json::to_string(&basis.residuals).unwrap_or_default(),
        ),
        (
            "diffsym.orthonormality_error".to_string(),
            format!("{:e}", basis.orthonormality_error),
        ),
        (
            "diffsym.checksum".to_string(),
            checksum(&all, &mesh.vertex_to_input),
        ),
    ]);
    let mut fields = vec![
        Field::new("vertex", DataType::UInt32, false),
        Field::new("mass", DataType::Float64, false),
    ];
    fields.extend((0..k).map(|j| Field::new(format!("phi_{j:03}"), DataType::Float64, false)));
    let schema = Arc::new(Schema::new_with_metadata(fields, metadata));
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(UInt32Array::from(mesh.vertex_to_input.clone())),
        Arc::new(Float64Array::from(mass.to_vec())),
    ];
    columns.extend(
        vectors
            .into_iter()
            .map(|v| Arc::new(Float64Array::from(v)) as ArrayRef),
    );
    RecordBatch::try_new(schema, columns)
}

fn read_basis(path: &Path, key: &str, mesh: &Mesh) -> Result<Eigenbasis, String> {
    let file = File::open(path).map_err(|e| e.to_string())?;
    let reader = FileReader::try_new(BufReader::new(file), None)
        .map_err(|e| format!("not an Arrow IPC file: {e}"))?;
    let schema = reader.schema();
    let meta = schema.metadata();
    let get = |name: &str| {
        meta.get(name)
            .ok_or_else(|| format!("metadata {name} missing"))
    };
    if get("diffsym.format")? != CACHE_FORMAT {
        return Err(format!(
            "format {} is not {CACHE_FORMAT}",
            get("diffsym.format")?
        ));
    }
    if get("diffsym.key")? != key {
        return Err("key in the file does not match its name".into());
    }
    let values: Vec<f64> =
        serde_json::from_str(get("diffsym.eigenvalues")?).map_err(|e| e.to_string())?;
    let residuals: Vec<f64> =
        serde_json::from_str(get("diffsym.residuals")?).map_err(|e| e.to_string())?;
    let orthonormality_error: f64 = get("diffsym.orthonormality_error")?
        .parse()
        .map_err(|e: std::num::ParseFloatError| e.to_string())?;
    let batches: Vec<RecordBatch> = reader
        .collect::<Result<_, _>>()
        .map_err(|e| format!("truncated or corrupt: {e}"))?;
    let [batch] = batches.as_slice() else {
        return Err(format!(
            "expected one record batch, found {}",
            batches.len()
        ));
    };
    let n = mesh.positions.len();
    let k = values.len();
    if batch.num_rows() != n || batch.num_columns() != k + 2 || residuals.len() != k {
        return Err(format!(
            "shape {}×{} does not match {n} vertices and {k} eigenpairs",
            batch.num_rows(),
            batch.num_columns()
        ));
    }
    let vertex = batch
        .column(0)
        .as_any()
        .downcast_ref::<UInt32Array>()
        .ok_or("column vertex is not UInt32")?;
    if vertex.null_count() > 0 || vertex.values().as_ref() != mesh.vertex_to_input.as_slice() {
        return Err("vertex column does not match the mesh".into());
    }
    let float_column = |j: usize| -> Result<&[f64], String> {
        let column = batch
            .column(j)
            .as_any()
            .downcast_ref::<Float64Array>()
            .ok_or("column is not Float64")?;
        if column.null_count() > 0 {
            return Err("null values".into());
        }
        Ok(column.values().as_ref())
    };
    let mut all: Vec<&[f64]> = (1..k + 2).map(float_column).collect::<Result<_, _>>()?;
    all.push(&values);
    all.push(&residuals);
    if checksum(&all, &mesh.vertex_to_input) != *get("diffsym.checksum")? {
        return Err("checksum mismatch: the file's values were altered".into());
    }
    let vectors = Mat::from_fn(n, k, |i, j| all[j + 1][i]);
    Ok(Eigenbasis {
        values,
        vectors,
        residuals,
        orthonormality_error,
        stats: SolveStats::default(),
    })
}
