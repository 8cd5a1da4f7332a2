//! The generic streaming runtime: a source, typed stages and a sink, each stage an
//! independent worker pool, joined by bounded channels so that large collections flow with
//! backpressure. It knows items, stages, failures and metrics, never what the items are.
//!
//! ```
//! use diffsym::runtime::{Envelope, Pipeline, RuntimeConfig, StageError, StageSpec};
//!
//! let items = (0..10_u32).map(|i| Envelope::new(format!("item{i}"), "", i));
//! let mut total = 0;
//! let report = Pipeline::new(RuntimeConfig::default())
//!     .source(items)
//!     .stage(StageSpec::new("double").workers(2), |x: u32| Ok::<_, StageError>(2 * x))
//!     .stage("describe", |x: u32| Ok(x.to_string()))
//!     .sink("reporter", |e: Envelope<String>| {
//!         if let Ok(s) = e.payload {
//!             total += s.parse::<u32>().unwrap_or(0);
//!         }
//!     })
//!     .wait();
//! assert_eq!(total, 90);
//! assert_eq!(report.done, 10);
//! // The text table names every row, the bottleneck marked with `*`.
//! assert!(report.to_string().contains("describe"));
//! ```
//!
//! Guarantees: every item the source emits reaches the sink exactly once, healthy or as a
//! [`Failure`] (a stage's `Err` or a caught panic, which skips the later stages). At most
//! `1 + Σ capacities + Σ workers + 1` items are alive at once (source hand-off, channels,
//! one per worker, one in the sink). Setting the cancel flag stops the source; what was
//! emitted still drains to the sink.
//!
//! # Layout
//! - `envelope.rs`: [`Envelope`], [`Failure`], [`StageError`], panic-message extraction.
//! - `spec.rs`: [`RuntimeConfig`], [`StageSpec`], [`SinkSpec`], the `jobs` budget
//!   ([`plan_workers`]).
//! - `channel.rs`: the wrappers around each bounded edge that time receives and sends.
//! - `pipeline.rs`: the typed builder ([`Pipeline`] → [`Flow`] → [`Run`]) and the loops of
//!   the source thread, the stage workers and the sink.
//! - `metrics.rs`: live [`RunMetrics`] and [`Progress`], the final [`RunReport`] and its table.
//! - `telemetry.rs`: [`init_tracing`] for the CLI (filter, human/JSON, Chrome trace).

#![warn(missing_docs)]

mod channel;
mod envelope;
mod metrics;
mod pipeline;
mod spec;
mod telemetry;

pub use envelope::{Envelope, Failure, StageError, panic_message};
pub use metrics::{
    FailureRecord, LATENCY_RESERVOIR, LatencyStats, Progress, RunMetrics, RunReport, StageKind,
    StageMetrics, StageProgress, StageReport, percentile,
};
pub use pipeline::{Flow, Pipeline, Run};
pub use spec::{DEFAULT_CAPACITY, RuntimeConfig, SinkSpec, StageSpec, plan_workers};
pub use telemetry::{
    DEFAULT_FILTER, LogFormat, TracingError, TracingGuard, TracingOptions, build_subscriber,
    init_tracing,
};
