//! The append-only journal `OUT/journal.jsonl`: one JSON record per line, each written with a
//! single `write` and made durable (`fsync`) before the daemon acts on it.
//!
//! An `accepted` record is written before a file enters the pipeline; a `finished` record
//! with the same `seq` after its outcome is known (results already written atomically). On
//! start, [`Journal::open`] replays the file: accepted records without a finished one are
//! handed back to be processed again, so every accepted file is finished exactly once. A torn
//! last line (a kill in the middle of a write) is cut off; it was never acted upon.

use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// File name of the journal inside the output folder.
pub const JOURNAL_FILE: &str = "journal.jsonl";

/// Why the journal could not be read or appended to.
#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    /// Opening, reading, truncating, writing or syncing failed.
    #[error("journal {path}: {source}")]
    Io {
        /// The journal file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A record could not be encoded.
    #[error("journal record: {0}")]
    Encode(#[from] serde_json::Error),
}

/// Size and modification time of a file: what "unchanged" means to the daemon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Signature {
    /// Length in bytes.
    pub size: u64,
    /// Modification time, nanoseconds since the Unix epoch.
    pub mtime_ns: u64,
}

impl Signature {
    /// The signature of a file's metadata.
    pub fn of(metadata: &std::fs::Metadata) -> Self {
        let mtime_ns = metadata
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos() as u64);
        Signature {
            size: metadata.len(),
            mtime_ns,
        }
    }
}

/// A file taken in for processing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Accepted {
    /// Sequence number, unique within the journal; the matching `finished` record repeats it.
    pub seq: u64,
    /// The file, as found under the watched folder.
    pub path: PathBuf,
    /// Its mesh id (output folder name).
    pub id: String,
    /// BLAKE3 of the file's bytes when it was accepted.
    pub hash: String,
    /// Its size and mtime then.
    #[serde(flatten)]
    pub signature: Signature,
    /// BLAKE3 of the run parameters (eigenpairs, shift, ...), so a restart with other
    /// parameters processes the files again.
    pub params: String,
}

/// How an accepted file ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Outcome {
    /// Processed; `OUT/<id>/summary.json` is complete.
    Done,
    /// Its summary from an earlier run (same bytes, same parameters) was kept.
    Cached,
    /// The same bytes were already processed as mesh `of`; its summary was copied.
    Duplicate {
        /// The mesh id whose results were reused.
        of: String,
    },
    /// A stage failed.
    Failed {
        /// The stage (`source`, `load`, `laplacian`, `eigen`, `reporter`).
        stage: String,
        /// Why.
        reason: String,
    },
}

impl Outcome {
    /// True when the file has complete results.
    pub fn is_ok(&self) -> bool {
        !matches!(self, Outcome::Failed { .. })
    }
}

/// One line of the journal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Record {
    /// A file entered the queue.
    Accepted(Accepted),
    /// The accepted file `seq` finished.
    Finished {
        /// The `seq` of its accepted record.
        seq: u64,
        /// Its mesh id.
        id: String,
        /// What became of it.
        outcome: Outcome,
    },
}

/// What the journal held at start.
#[derive(Debug, Default)]
pub struct Replay {
    /// Accepted files that never finished, in order: to be processed again.
    pub pending: Vec<Accepted>,
    /// Per path, its latest finished record.
    pub finished: HashMap<PathBuf, (Accepted, Outcome)>,
    /// Finished records per outcome kind, over the whole journal.
    pub totals: HashMap<&'static str, u64>,
    /// Bytes of a torn last line that were cut off (0 when the file ended cleanly).
    pub torn_bytes: u64,
    /// Complete lines that did not parse (skipped, with a warning).
    pub unreadable_lines: u64,
}

/// The open journal, positioned for appending.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    file: File,
    next_seq: u64,
}

/// The key under which [`Replay::totals`] counts an outcome.
pub fn outcome_kind(outcome: &Outcome) -> &'static str {
    match outcome {
        Outcome::Done => "done",
        Outcome::Cached => "cached",
        Outcome::Duplicate { .. } => "duplicate",
        Outcome::Failed { .. } => "failed",
    }
}

impl Journal {
    /// Opens (or creates) the journal at `path`, cuts off a torn last line and replays it.
    pub fn open(path: &Path) -> Result<(Journal, Replay), JournalError> {
        let io = |source| JournalError::Io {
            path: path.to_owned(),
            source,
        };
        let mut file = OpenOptions::new()
            .read(true)
            .append(true)
            .create(true)
            .open(path)
            .map_err(io)?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes).map_err(io)?;
        let complete = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        let mut replay = Replay {
            torn_bytes: (bytes.len() - complete) as u64,
            ..Default::default()
        };
        if replay.torn_bytes > 0 {
            tracing::warn!(journal = %path.display(), bytes = replay.torn_bytes, "cutting off a torn last journal line");
            file.set_len(complete as u64).map_err(io)?;
            file.sync_all().map_err(io)?;
        }
        let mut open: HashMap<u64, Accepted> = HashMap::new();
        let mut order: Vec<u64> = Vec::new();
        let mut next_seq = 1;
        for line in bytes[..complete].split(|&b| b == b'\n') {
            if line.iter().all(u8::is_ascii_whitespace) {
                continue;
            }
            match serde_json::from_slice::<Record>(line) {
                Ok(Record::Accepted(accepted)) => {
                    next_seq = next_seq.max(accepted.seq + 1);
                    order.push(accepted.seq);
                    open.insert(accepted.seq, accepted);
                }
                Ok(Record::Finished { seq, outcome, .. }) => match open.remove(&seq) {
                    Some(accepted) => {
                        *replay.totals.entry(outcome_kind(&outcome)).or_default() += 1;
                        replay
                            .finished
                            .insert(accepted.path.clone(), (accepted, outcome));
                    }
                    None => {
                        tracing::warn!(seq, "journal: a finished record without its accepted one")
                    }
                },
                Err(e) => {
                    replay.unreadable_lines += 1;
                    tracing::warn!(journal = %path.display(), error = %e, "journal: skipping an unreadable line");
                }
            }
        }
        replay.pending = order.into_iter().filter_map(|s| open.remove(&s)).collect();
        Ok((
            Journal {
                path: path.to_owned(),
                file,
                next_seq,
            },
            replay,
        ))
    }

    /// The `seq` the next accepted record will get.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Appends one record as one line and syncs it to disk.
    fn append(&mut self, record: &Record) -> Result<(), JournalError> {
        let mut line = serde_json::to_vec(record)?;
        line.push(b'\n');
        let io = |source| JournalError::Io {
            path: self.path.clone(),
            source,
        };
        self.file.write_all(&line).map_err(io)?;
        self.file.sync_data().map_err(io)
    }

    /// Records that a file is accepted and returns the record (with its new `seq`).
    pub fn accept(
        &mut self,
        path: PathBuf,
        id: String,
        hash: String,
        signature: Signature,
        params: String,
    ) -> Result<Accepted, JournalError> {
        let accepted = Accepted {
            seq: self.next_seq,
            path,
            id,
            hash,
            signature,
            params,
        };
        self.append(&Record::Accepted(accepted.clone()))?;
        self.next_seq += 1;
        Ok(accepted)
    }

    /// Records that the accepted file `seq` finished.
    pub fn finish(&mut self, seq: u64, id: &str, outcome: &Outcome) -> Result<(), JournalError> {
        self.append(&Record::Finished {
            seq,
            id: id.to_owned(),
            outcome: outcome.clone(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn accept(journal: &mut Journal, name: &str) -> Accepted {
        journal
            .accept(
                name.into(),
                name.into(),
                "h".into(),
                Signature {
                    size: 1,
                    mtime_ns: 2,
                },
                "p".into(),
            )
            .unwrap()
    }

    #[test]
    fn unfinished_records_come_back_and_a_torn_line_is_cut_off() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(JOURNAL_FILE);
        {
            let (mut journal, replay) = Journal::open(&path).unwrap();
            assert!(replay.pending.is_empty());
            let a = accept(&mut journal, "a.off");
            accept(&mut journal, "b.off");
            journal.finish(a.seq, "a.off", &Outcome::Done).unwrap();
        }
        let clean_len = std::fs::metadata(&path).unwrap().len();
        std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .unwrap()
            .write_all(br#"{"event":"finished","seq":2,"id":"b.o"#)
            .unwrap();
        let (mut journal, replay) = Journal::open(&path).unwrap();
        assert_eq!(std::fs::metadata(&path).unwrap().len(), clean_len);
        assert!(replay.torn_bytes > 0);
        let pending: Vec<&str> = replay.pending.iter().map(|a| a.id.as_str()).collect();
        assert_eq!(pending, ["b.off"]);
        assert_eq!(replay.finished[Path::new("a.off")].1, Outcome::Done);
        assert_eq!(journal.next_seq(), 3);
        let c = accept(&mut journal, "c.off");
        assert_eq!(c.seq, 3);
    }
}
