//! `diffsym watch`: an ingest daemon over a folder that loses nothing.
//!
//! A tokio runtime waits on what is I/O: file-system events (notify, recursive), a periodic
//! rescan (events can be missed or coalesced), signals and the HTTP endpoints. Files that are
//! stable (size and mtime unchanged for the settle window, see [`settle`]) are hashed,
//! recorded as accepted in the [`journal`] and handed over a channel to the same stage
//! pipeline as `diffsym run` ([`crate::pipeline::run_stream`]), whose CPU stages keep their own
//! threads. Each outcome is journaled as finished; after a crash the accepted-but-unfinished
//! files are processed again at start, and since outputs are written atomically and keyed
//! by content, each accepted file finishes exactly once.
//!
//! Identical content: a file whose (path, bytes, parameters) were already finished is not
//! taken again (a `touch` changes nothing); a file whose bytes were already processed under
//! another name gets a copy of that summary (its own `id` and `mesh`) and is journaled as a
//! duplicate instead of being solved again.
//!
//! # Layout
//! - `journal.rs`: the append-only, fsync'd `OUT/journal.jsonl` and its replay.
//! - `settle.rs`: when a file counts as completely written.
//! - `state.rs`: counts, failures, latency histograms; the `/status` and `/metrics` bodies.
//! - `http.rs`: the axum router.

pub mod http;
pub mod journal;
pub mod settle;
pub mod state;

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crossbeam_channel::Sender;

use crate::cache::write_atomically;
use crate::inputs::{MeshInput, is_mesh_file, mesh_id};
use crate::pipeline::{
    MeshOutcome, MeshStatus, MeshSummary, RunOptions, parameters_json, resume_key, run_stream,
};
use crate::spectrum::CacheOutcome;
use journal::{Accepted, JOURNAL_FILE, Journal, JournalError, Outcome, Signature};
use settle::Settle;
use state::WatchState;

/// Everything the daemon needs.
#[derive(Debug, Clone)]
pub struct WatchOptions {
    /// The folder to watch (recursively).
    pub dir: PathBuf,
    /// The pipeline's options (`out`, eigen parameters, cache, workers); `inputs` and
    /// `cancel` are ignored, the daemon sets its own.
    pub run: RunOptions,
    /// HTTP address of `/healthz`, `/status`, `/metrics`.
    pub listen: SocketAddr,
    /// A file is read once its size and mtime have not changed for this long.
    pub settle: Duration,
    /// Period of the full rescan that complements file-system events.
    pub rescan: Duration,
}

/// Why the daemon could not start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum WatchError {
    /// A folder or file could not be read or created.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The journal could not be opened.
    #[error(transparent)]
    Journal(#[from] JournalError),
    /// The file-system watcher failed to start.
    #[error("watching {dir}: {source}")]
    Notify {
        /// The watched folder.
        dir: PathBuf,
        /// notify's error.
        source: notify::Error,
    },
    /// The HTTP address could not be bound.
    #[error("listening on {addr}: {source}")]
    Listen {
        /// The address.
        addr: SocketAddr,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The pipeline thread panicked or failed.
    #[error("pipeline: {0}")]
    Pipeline(String),
}

/// State shared by the intake (tokio), the pipeline's threads and the HTTP handlers.
struct Daemon {
    dir: PathBuf,
    out: PathBuf,
    parameters: serde_json::Value,
    params_digest: String,
    journal: Mutex<Journal>,
    state: Arc<WatchState>,
    /// Per path, the signature and content hash last accepted with these parameters.
    known: Mutex<HashMap<PathBuf, (Signature, String)>>,
    /// Content hash → a mesh id with complete results for it.
    done_by_hash: Mutex<HashMap<String, String>>,
    /// The pipeline's input; taken (dropped) at shutdown.
    sender: Mutex<Option<Sender<MeshInput>>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// What the intake did with a stable file.
enum Intake {
    /// Nothing to do (unchanged, gone, or handled).
    Skip,
    /// Try again later (a version of it is still in flight, or it changed while read).
    Defer,
}

impl Daemon {
    /// Journals and counts a finished mesh (called on the pipeline's threads).
    fn finish(&self, outcome: MeshOutcome) {
        let Some(accepted) = self.state.take_pending(&outcome.id) else {
            tracing::warn!(id = %outcome.id, "a mesh finished that was never accepted");
            return;
        };
        let journal_outcome = match &outcome.status {
            MeshStatus::Done => Outcome::Done,
            MeshStatus::Cached => Outcome::Cached,
            MeshStatus::Failed { stage, reason } => Outcome::Failed {
                stage: stage.clone(),
                reason: reason.clone(),
            },
        };
        let cache_hit = outcome
            .summary
            .as_ref()
            .is_some_and(|s| matches!(s.eigenbasis.cache, CacheOutcome::Hit));
        let timings = match outcome.status {
            MeshStatus::Done => outcome.summary.as_ref().map(|s| &s.timings),
            _ => None,
        };
        self.record_finished(&accepted, journal_outcome, timings, cache_hit);
    }

    fn record_finished(
        &self,
        accepted: &Accepted,
        outcome: Outcome,
        timings: Option<&std::collections::BTreeMap<String, f64>>,
        cache_hit: bool,
    ) {
        if let Err(e) = lock(&self.journal).finish(accepted.seq, &accepted.id, &outcome) {
            tracing::error!(error = %e, path = %accepted.path.display(), "could not journal a finished mesh: it will be processed again at the next start");
        }
        match &outcome {
            Outcome::Failed { stage, reason } => {
                tracing::warn!(path = %accepted.path.display(), id = %accepted.id, stage = %stage, reason = %reason, "mesh failed")
            }
            ok => {
                lock(&self.done_by_hash).insert(accepted.hash.clone(), accepted.id.clone());
                tracing::info!(path = %accepted.path.display(), id = %accepted.id, outcome = journal::outcome_kind(ok), "mesh finished");
            }
        }
        self.state.finish(accepted, &outcome, timings, cache_hit);
    }

    /// True for files the daemon should look at: mesh extension, not hidden, not in OUT.
    fn is_candidate(&self, path: &Path) -> bool {
        is_mesh_file(path)
            && !path.starts_with(&self.out)
            && !path
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with('.'))
    }

    /// Every candidate file below `root` whose signature differs from the one last accepted.
    fn scan(&self, root: &Path) -> Vec<PathBuf> {
        let known = lock(&self.known);
        walkdir::WalkDir::new(root)
            .follow_links(true)
            .into_iter()
            .filter_map(Result::ok)
            .filter(|e| e.file_type().is_file() && self.is_candidate(e.path()))
            .filter(|e| {
                let signature = e.metadata().ok().map(|m| Signature::of(&m));
                known.get(e.path()).map(|k| k.0) != signature
            })
            .map(|e| e.into_path())
            .collect()
    }

    /// Takes in a stable file: hash, journal, and send to the pipeline (or copy the results
    /// of the same bytes under another name).
    fn intake(&self, path: PathBuf, signature: Signature) -> Intake {
        if lock(&self.known).get(&path).map(|k| k.0) == Some(signature) {
            return Intake::Skip;
        }
        let id = mesh_id(path.strip_prefix(&self.dir).unwrap_or(&path));
        if self.state.is_pending(&id) {
            return Intake::Defer;
        }
        let Ok(bytes) = std::fs::read(&path) else {
            return Intake::Skip;
        };
        match std::fs::metadata(&path) {
            Ok(m) if Signature::of(&m) == signature => {}
            Ok(_) => return Intake::Defer,
            Err(_) => return Intake::Skip,
        }
        let hash = blake3::hash(&bytes).to_hex().to_string();
        {
            let mut known = lock(&self.known);
            if let Some(k) = known.get_mut(&path).filter(|k| k.1 == hash) {
                k.0 = signature;
                return Intake::Skip;
            }
        }
        let accepted = match lock(&self.journal).accept(
            path.clone(),
            id.clone(),
            hash.clone(),
            signature,
            self.params_digest.clone(),
        ) {
            Ok(accepted) => accepted,
            Err(e) => {
                tracing::error!(error = %e, path = %path.display(), "could not journal a file: not accepted");
                return Intake::Defer;
            }
        };
        tracing::info!(path = %path.display(), id = %id, seq = accepted.seq, "accepted");
        lock(&self.known).insert(path.clone(), (signature, hash.clone()));
        self.state.add_pending(accepted.clone(), true);
        if let Some(of) = self.copy_duplicate(&accepted, &bytes) {
            self.state.take_pending(&id);
            self.record_finished(&accepted, Outcome::Duplicate { of }, None, false);
            return Intake::Skip;
        }
        self.send(MeshInput { id, path });
        Intake::Skip
    }

    /// When the same bytes already have complete results under another id, writes a copy of
    /// that summary for this file and returns the other id.
    fn copy_duplicate(&self, accepted: &Accepted, bytes: &[u8]) -> Option<String> {
        let of = lock(&self.done_by_hash).get(&accepted.hash).cloned()?;
        if of == accepted.id {
            return None;
        }
        let source = self.out.join(&of).join("summary.json");
        let mut summary: MeshSummary =
            serde_json::from_slice(&std::fs::read(&source).ok()?).ok()?;
        if summary.key != resume_key(bytes, &self.parameters) {
            return None;
        }
        summary.id = accepted.id.clone();
        summary.mesh = accepted.path.clone();
        let target = self.out.join(&accepted.id).join("summary.json");
        std::fs::create_dir_all(target.parent()?).ok()?;
        write_atomically(&target, |f| {
            serde_json::to_writer_pretty(std::io::BufWriter::new(f), &summary)
                .map_err(std::io::Error::other)
        })
        .ok()?;
        Some(of)
    }

    /// Hands a mesh to the pipeline; after shutdown began it stays journaled for next time.
    fn send(&self, input: MeshInput) {
        if let Some(sender) = lock(&self.sender).as_ref() {
            let _ = sender.send(input);
        }
    }
}

/// Runs the daemon until SIGTERM or Ctrl-C, then drains the meshes in flight and returns.
pub fn watch(options: WatchOptions) -> Result<(), WatchError> {
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| WatchError::Io { path, source }
    };
    let dir = options.dir.canonicalize().map_err(io(&options.dir))?;
    std::fs::create_dir_all(&options.run.out).map_err(io(&options.run.out))?;
    let out = options
        .run
        .out
        .canonicalize()
        .map_err(io(&options.run.out))?;
    let (journal, replay) = Journal::open(&out.join(JOURNAL_FILE))?;
    let parameters = parameters_json(&options.run);
    let params_digest = blake3::hash(parameters.to_string().as_bytes())
        .to_hex()
        .to_string();
    let mut known = HashMap::new();
    let mut done_by_hash = HashMap::new();
    for (accepted, outcome) in replay.finished.values() {
        if accepted.params == params_digest {
            known.insert(
                accepted.path.clone(),
                (accepted.signature, accepted.hash.clone()),
            );
            if outcome.is_ok() {
                done_by_hash.insert(accepted.hash.clone(), accepted.id.clone());
            }
        }
    }
    tracing::info!(
        finished = replay.finished.len(),
        requeued = replay.pending.len(),
        "journal replayed"
    );
    let (sender, receiver) = crossbeam_channel::unbounded();
    let daemon = Arc::new(Daemon {
        dir: dir.clone(),
        out: out.clone(),
        parameters,
        params_digest,
        journal: Mutex::new(journal),
        state: Arc::new(WatchState::new(&replay)),
        known: Mutex::new(known),
        done_by_hash: Mutex::new(done_by_hash),
        sender: Mutex::new(Some(sender)),
    });
    requeue(&daemon, replay.pending);

    let cancel = Arc::new(AtomicBool::new(false));
    let run_options = RunOptions {
        inputs: Vec::new(),
        out,
        cancel: Some(Arc::clone(&cancel)),
        force: false,
        ..options.run.clone()
    };
    let pipeline = {
        let daemon = Arc::clone(&daemon);
        let dispatch = tracing::dispatcher::get_default(Clone::clone);
        std::thread::Builder::new()
            .name("pipeline".into())
            .spawn(move || {
                tracing::dispatcher::with_default(&dispatch, || {
                    run_stream(
                        &run_options,
                        receiver.into_iter(),
                        |outcome| daemon.finish(outcome),
                        |outcome| daemon.finish(outcome),
                        |metrics| daemon.state.set_metrics(metrics),
                    )
                })
            })
            .map_err(io(&dir))?
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(io(&dir))?;
    let served = runtime.block_on(serve(Arc::clone(&daemon), &options));
    tracing::info!("shutting down: finishing the meshes in flight");
    cancel.store(true, Ordering::SeqCst);
    lock(&daemon.sender).take();
    let report = pipeline
        .join()
        .map_err(|p| WatchError::Pipeline(crate::runtime::panic_message(&*p)))?
        .map_err(|e| WatchError::Pipeline(e.to_string()))?;
    let status = daemon.state.status();
    tracing::info!(
        processed = report.done,
        done = status.done,
        failed = status.failed,
        left_queued = status.queued,
        "stopped"
    );
    served
}

/// Puts the journal's unfinished files back in the queue; of several for one mesh id, the
/// earlier ones are finished as superseded.
fn requeue(daemon: &Daemon, pending: Vec<Accepted>) {
    let mut latest: HashMap<String, u64> = HashMap::new();
    for accepted in &pending {
        latest.insert(accepted.id.clone(), accepted.seq);
    }
    for accepted in pending {
        if latest.get(&accepted.id) != Some(&accepted.seq) {
            let reason = "superseded by a later version of the file".to_owned();
            let outcome = Outcome::Failed {
                stage: "source".into(),
                reason,
            };
            daemon.record_finished(&accepted, outcome, None, false);
            continue;
        }
        tracing::info!(path = %accepted.path.display(), seq = accepted.seq, "re-queued from the journal");
        if accepted.params == daemon.params_digest {
            lock(&daemon.known).insert(
                accepted.path.clone(),
                (accepted.signature, accepted.hash.clone()),
            );
        }
        let input = MeshInput {
            id: accepted.id.clone(),
            path: accepted.path.clone(),
        };
        daemon.state.add_pending(accepted, false);
        daemon.send(input);
    }
}

/// The intake loop and the HTTP server, until a shutdown signal.
async fn serve(daemon: Arc<Daemon>, options: &WatchOptions) -> Result<(), WatchError> {
    let listener = tokio::net::TcpListener::bind(options.listen)
        .await
        .map_err(|source| WatchError::Listen {
            addr: options.listen,
            source,
        })?;
    let addr = listener.local_addr().unwrap_or(options.listen);
    let (stop_http, http_stopped) = tokio::sync::oneshot::channel::<()>();
    let app = http::router(Arc::clone(&daemon.state));
    let http = tokio::spawn(async move {
        axum::serve(listener, app)
            .with_graceful_shutdown(async {
                let _ = http_stopped.await;
            })
            .await
    });
    tracing::info!(%addr, dir = %daemon.dir.display(), "watching; endpoints /healthz /status /metrics");

    let (events_tx, mut events) = tokio::sync::mpsc::unbounded_channel::<PathBuf>();
    let mut watcher = notify::recommended_watcher(move |event: notify::Result<notify::Event>| {
        match event {
            // Opening or reading a file (ours included) is no change.
            Ok(event)
                if event.kind.is_access()
                    && !matches!(
                        event.kind,
                        notify::EventKind::Access(notify::event::AccessKind::Close(
                            notify::event::AccessMode::Write
                        ))
                    ) => {}
            Ok(event) => {
                for path in event.paths {
                    let _ = events_tx.send(path);
                }
            }
            Err(e) => tracing::warn!(error = %e, "file-system watcher"),
        }
    })
    .map_err(|source| WatchError::Notify {
        dir: daemon.dir.clone(),
        source,
    })?;
    notify::Watcher::watch(&mut watcher, &daemon.dir, notify::RecursiveMode::Recursive).map_err(
        |source| WatchError::Notify {
            dir: daemon.dir.clone(),
            source,
        },
    )?;

    let mut settle = Settle::new(options.settle);
    let poll_every =
        (options.settle / 4).clamp(Duration::from_millis(20), Duration::from_millis(250));
    let mut poll = tokio::time::interval(poll_every);
    let mut rescan = tokio::time::interval(options.rescan.max(Duration::from_millis(100)));
    let shutdown = shutdown_signal();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            () = &mut shutdown => break,
            Some(path) = events.recv() => {
                if path.is_dir() {
                    let (d, root) = (Arc::clone(&daemon), path);
                    for found in blocking(move || d.scan(&root)).await {
                        settle.observe(found, Instant::now());
                    }
                } else if daemon.is_candidate(&path) {
                    settle.observe(path, Instant::now());
                }
            }
            _ = rescan.tick() => {
                let d = Arc::clone(&daemon);
                let root = daemon.dir.clone();
                for found in blocking(move || d.scan(&root)).await {
                    if !settle.contains(&found) {
                        settle.observe(found, Instant::now());
                    }
                }
            }
            _ = poll.tick(), if !settle.is_empty() => {
                let stable = settle.poll(Instant::now(), |p| {
                    std::fs::metadata(p).ok().filter(|m| m.is_file()).map(|m| Signature::of(&m))
                });
                for (path, signature) in stable {
                    let d = Arc::clone(&daemon);
                    let retry = path.clone();
                    if let Intake::Defer = blocking(move || d.intake(path, signature)).await {
                        settle.observe(retry, Instant::now());
                    }
                }
            }
        }
    }
    drop(watcher);
    tracing::info!(
        waiting = settle.len(),
        "shutdown signal: no new files are accepted"
    );
    let _ = stop_http.send(());
    match http.await {
        Ok(Ok(())) => Ok(()),
        Ok(Err(source)) => Err(WatchError::Listen { addr, source }),
        Err(e) => Err(WatchError::Pipeline(format!("HTTP task: {e}"))),
    }
}

/// Runs blocking file work off the async threads.
async fn blocking<T: Send + 'static>(work: impl FnOnce() -> T + Send + 'static) -> T {
    match tokio::task::spawn_blocking(work).await {
        Ok(value) => value,
        Err(e) => std::panic::resume_unwind(e.into_panic()),
    }
}

/// Resolves on SIGTERM or Ctrl-C (SIGINT).
async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = term.recv() => {}
                    _ = tokio::signal::ctrl_c() => {}
                }
            }
            Err(e) => {
                tracing::warn!(error = %e, "no SIGTERM handler");
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
