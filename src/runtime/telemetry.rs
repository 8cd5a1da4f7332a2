//! Tracing set-up for the command line: `RUST_LOG`-style filtering, human or JSON lines on
//! stderr, and optionally a Chrome/Perfetto trace file of every span.

use std::fs::File;
use std::path::PathBuf;

use tracing::Dispatch;
use tracing::level_filters::LevelFilter;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{EnvFilter, Layer, Registry};

/// Filter used when neither [`TracingOptions::filter`] nor a valid `RUST_LOG` is given.
pub const DEFAULT_FILTER: &str = "warn";

/// How log lines on stderr look.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LogFormat {
    /// Human-readable lines.
    #[default]
    Human,
    /// One JSON object per line.
    Json,
}

/// What [`init_tracing`] sets up.
#[derive(Debug, Clone, Default)]
pub struct TracingOptions {
    /// Format of the stderr log.
    pub format: LogFormat,
    /// Directives like `RUST_LOG` (`diffsym=debug,warn`); `None`: `RUST_LOG`, else `warn`.
    pub filter: Option<String>,
    /// Write a Chrome trace (open in `chrome://tracing` or ui.perfetto.dev) here. It records
    /// every span and event at INFO and above, whatever the stderr filter, with their fields
    /// (`stage`, `mesh`) as arguments.
    pub chrome_trace: Option<PathBuf>,
}

/// Keeps the Chrome trace writer alive; drop it at the end of `main` to flush the file.
#[must_use = "dropping the guard ends the Chrome trace"]
pub struct TracingGuard {
    _chrome: Option<tracing_chrome::FlushGuard>,
}

impl std::fmt::Debug for TracingGuard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TracingGuard")
            .field("chrome", &self._chrome.is_some())
            .finish()
    }
}

/// Why tracing could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum TracingError {
    /// The filter directives did not parse.
    #[error("invalid log filter {filter:?}: {source}")]
    Filter {
        /// The directives given.
        filter: String,
        /// The parser's complaint.
        source: tracing_subscriber::filter::ParseError,
    },
    /// The Chrome trace file could not be created.
    #[error("cannot create trace file {path}: {source}")]
    TraceFile {
        /// The file asked for.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A global subscriber was already installed.
    #[error("a tracing subscriber is already installed: {0}")]
    AlreadySet(#[from] tracing_subscriber::util::TryInitError),
}

/// Builds the subscriber without installing it (for tests or scoped use with
/// `tracing::dispatcher::with_default`; the runtime's threads inherit it from the caller).
pub fn build_subscriber(
    options: &TracingOptions,
) -> Result<(Dispatch, TracingGuard), TracingError> {
    let (layers, guard) = layers(options)?;
    Ok((Dispatch::new(Registry::default().with(layers)), guard))
}

type BoxedLayer = Box<dyn Layer<Registry> + Send + Sync>;

fn layers(options: &TracingOptions) -> Result<(Vec<BoxedLayer>, TracingGuard), TracingError> {
    let filter = match &options.filter {
        Some(directives) => {
            EnvFilter::try_new(directives).map_err(|source| TracingError::Filter {
                filter: directives.clone(),
                source,
            })?
        }
        None => {
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(DEFAULT_FILTER))
        }
    };
    // Colour codes only where a person reads them, not in files and pipes.
    let fmt = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()));
    let mut layers: Vec<BoxedLayer> = vec![match options.format {
        LogFormat::Human => fmt.with_filter(filter).boxed(),
        LogFormat::Json => fmt.json().with_filter(filter).boxed(),
    }];
    let mut chrome_guard = None;
    if let Some(path) = &options.chrome_trace {
        let file = File::create(path).map_err(|source| TracingError::TraceFile {
            path: path.clone(),
            source,
        })?;
        let (chrome, guard) = tracing_chrome::ChromeLayerBuilder::new()
            .writer(file)
            .include_args(true)
            .build();
        layers.push(chrome.with_filter(LevelFilter::INFO).boxed());
        chrome_guard = Some(guard);
    }
    Ok((
        layers,
        TracingGuard {
            _chrome: chrome_guard,
        },
    ))
}

/// Installs the global subscriber for the CLI. Keep the guard until the end of `main`.
pub fn init_tracing(options: &TracingOptions) -> Result<TracingGuard, TracingError> {
    let (layers, guard) = layers(options)?;
    Registry::default().with(layers).try_init()?;
    Ok(guard)
}
