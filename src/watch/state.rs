//! What the daemon knows about its files, for `/status` and `/metrics`: counts over the
//! whole journal, the files queued or in flight, the latest failure per file, per-stage
//! latency histograms of the meshes finished by this process, and the runtime's live
//! per-stage metrics.

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};
use std::time::Instant;

use serde::Serialize;

use super::journal::{Accepted, Outcome, Replay, outcome_kind};
use crate::runtime::{RunMetrics, RunReport};

/// Upper bounds (seconds) of the latency histogram buckets; `+Inf` is implied.
pub const LATENCY_BUCKETS: [f64; 15] = [
    0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0,
];

/// A cumulative latency histogram in the Prometheus sense.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Histogram {
    /// Observations per bucket of [`LATENCY_BUCKETS`] (not cumulative), then the overflow.
    pub counts: [u64; LATENCY_BUCKETS.len() + 1],
    /// Sum of the observed seconds.
    pub sum: f64,
    /// Observations.
    pub count: u64,
}

impl Histogram {
    /// Adds one observation.
    pub fn observe(&mut self, seconds: f64) {
        let bucket = LATENCY_BUCKETS
            .iter()
            .position(|&le| seconds <= le)
            .unwrap_or(LATENCY_BUCKETS.len());
        self.counts[bucket] += 1;
        self.sum += seconds;
        self.count += 1;
    }
}

/// One failed file, as `/status` lists it.
#[derive(Debug, Clone, Serialize)]
pub struct FailedFile {
    /// The file.
    pub path: PathBuf,
    /// Its mesh id.
    pub id: String,
    /// The stage that failed.
    pub stage: String,
    /// Why.
    pub reason: String,
}

#[derive(Debug, Default)]
struct Inner {
    /// Accepted and not finished, by mesh id.
    pending: HashMap<String, Accepted>,
    /// Finished records per outcome kind, journal history included.
    totals: BTreeMap<&'static str, u64>,
    /// Accepted records, journal history included.
    accepted: u64,
    /// Meshes whose eigenbasis came from the eigenbasis cache (this process).
    eigen_cache_hits: u64,
    /// The latest failure of each file that has not succeeded since.
    failures: BTreeMap<PathBuf, FailedFile>,
    /// Per-stage latency of meshes finished by this process.
    latency: BTreeMap<String, Histogram>,
}

/// The daemon's shared state.
#[derive(Debug)]
pub struct WatchState {
    inner: Mutex<Inner>,
    metrics: OnceLock<Arc<RunMetrics>>,
    started: Instant,
}

/// The body of `/status`.
#[derive(Debug, Serialize)]
pub struct Status {
    /// Seconds since the daemon started.
    pub uptime_s: f64,
    /// Accepted files waiting for the pipeline.
    pub queued: usize,
    /// Accepted files inside the pipeline.
    pub in_flight: usize,
    /// Files accepted, over the whole journal.
    pub accepted: u64,
    /// Files processed.
    pub done: u64,
    /// Files whose results from an earlier run were kept (resume cache hits).
    pub cached: u64,
    /// Files whose bytes had already been processed under another name.
    pub duplicates: u64,
    /// Files that failed.
    pub failed: u64,
    /// Meshes whose eigenbasis the eigenbasis cache served (this process).
    pub eigen_cache_hits: u64,
    /// The latest failure of every file that has not succeeded since.
    pub failures: Vec<FailedFile>,
    /// The runtime's per-stage metrics of this process.
    pub pipeline: Option<RunReport>,
}

fn lock(m: &Mutex<Inner>) -> MutexGuard<'_, Inner> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl WatchState {
    /// The state after replaying the journal.
    pub fn new(replay: &Replay) -> Self {
        let mut inner = Inner::default();
        for (kind, n) in &replay.totals {
            *inner.totals.entry(kind).or_default() += n;
        }
        inner.accepted = replay.totals.values().sum::<u64>() + replay.pending.len() as u64;
        for (accepted, outcome) in replay.finished.values() {
            if let Outcome::Failed { stage, reason } = outcome {
                inner.failures.insert(
                    accepted.path.clone(),
                    FailedFile {
                        path: accepted.path.clone(),
                        id: accepted.id.clone(),
                        stage: stage.clone(),
                        reason: reason.clone(),
                    },
                );
            }
        }
        WatchState {
            inner: Mutex::new(inner),
            metrics: OnceLock::new(),
            started: Instant::now(),
        }
    }

    /// Hands over the pipeline's live metrics.
    pub fn set_metrics(&self, metrics: Arc<RunMetrics>) {
        let _ = self.metrics.set(metrics);
    }

    /// True when a file with mesh id `id` is queued or in flight.
    pub fn is_pending(&self, id: &str) -> bool {
        lock(&self.inner).pending.contains_key(id)
    }

    /// Records a file as accepted. `counted`: false for one re-queued from the journal.
    pub fn add_pending(&self, accepted: Accepted, counted: bool) {
        let mut inner = lock(&self.inner);
        if counted {
            inner.accepted += 1;
        }
        inner.pending.insert(accepted.id.clone(), accepted);
    }

    /// Takes the pending record of mesh `id` off the books.
    pub fn take_pending(&self, id: &str) -> Option<Accepted> {
        lock(&self.inner).pending.remove(id)
    }

    /// Counts a finished file, with the per-stage seconds of its mesh when it has any.
    pub fn finish(
        &self,
        accepted: &Accepted,
        outcome: &Outcome,
        timings: Option<&BTreeMap<String, f64>>,
        eigen_cache_hit: bool,
    ) {
        let mut inner = lock(&self.inner);
        *inner.totals.entry(outcome_kind(outcome)).or_default() += 1;
        inner.eigen_cache_hits += u64::from(eigen_cache_hit);
        match outcome {
            Outcome::Failed { stage, reason } => {
                inner.failures.insert(
                    accepted.path.clone(),
                    FailedFile {
                        path: accepted.path.clone(),
                        id: accepted.id.clone(),
                        stage: stage.clone(),
                        reason: reason.clone(),
                    },
                );
            }
            _ => {
                inner.failures.remove(&accepted.path);
            }
        }
        for (stage, seconds) in timings.into_iter().flatten() {
            inner
                .latency
                .entry(stage.clone())
                .or_default()
                .observe(*seconds);
        }
    }

    /// The `/status` body.
    pub fn status(&self) -> Status {
        let pipeline = self.metrics.get().map(|m| m.snapshot());
        let alive = self.metrics.get().map_or(0, |m| m.alive());
        let inner = lock(&self.inner);
        let pending = inner.pending.len();
        let total = |k: &str| inner.totals.get(k).copied().unwrap_or(0);
        Status {
            uptime_s: self.started.elapsed().as_secs_f64(),
            queued: pending.saturating_sub(alive),
            in_flight: alive.min(pending),
            accepted: inner.accepted,
            done: total("done"),
            cached: total("cached"),
            duplicates: total("duplicate"),
            failed: total("failed"),
            eigen_cache_hits: inner.eigen_cache_hits,
            failures: inner.failures.values().cloned().collect(),
            pipeline,
        }
    }

    /// The `/metrics` body in the Prometheus text exposition format (version 0.0.4).
    pub fn prometheus(&self) -> String {
        let status = self.status();
        let latency = lock(&self.inner).latency.clone();
        let mut out = String::new();
        let _ = writeln!(
            out,
            "# HELP diffsym_watch_files_total Files finished, by outcome (journal history included).\n# TYPE diffsym_watch_files_total counter"
        );
        for (outcome, n) in [
            ("done", status.done),
            ("cached", status.cached),
            ("duplicate", status.duplicates),
            ("failed", status.failed),
        ] {
            let _ = writeln!(
                out,
                "diffsym_watch_files_total{{outcome=\"{outcome}\"}} {n}"
            );
        }
        let gauges = [
            (
                "diffsym_watch_accepted_total",
                "counter",
                "Files accepted (journal history included).",
                status.accepted as f64,
            ),
            (
                "diffsym_watch_queued",
                "gauge",
                "Accepted files waiting for the pipeline.",
                status.queued as f64,
            ),
            (
                "diffsym_watch_in_flight",
                "gauge",
                "Accepted files inside the pipeline.",
                status.in_flight as f64,
            ),
            (
                "diffsym_watch_eigen_cache_hits_total",
                "counter",
                "Meshes whose eigenbasis the cache served.",
                status.eigen_cache_hits as f64,
            ),
            (
                "diffsym_watch_uptime_seconds",
                "gauge",
                "Seconds since the daemon started.",
                status.uptime_s,
            ),
        ];
        for (name, kind, help, value) in gauges {
            let _ = writeln!(
                out,
                "# HELP {name} {help}\n# TYPE {name} {kind}\n{name} {value}"
            );
        }
        if let Some(report) = &status.pipeline {
            let rows: Vec<_> = report.stages.iter().collect();
            let mut counter =
                |name: &str,
                 kind: &str,
                 help: &str,
                 value: &dyn Fn(&crate::runtime::StageReport) -> String| {
                    let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} {kind}");
                    for row in &rows {
                        let _ = writeln!(out, "{name}{{stage=\"{}\"}} {}", row.name, value(row));
                    }
                };
            counter(
                "diffsym_stage_items_in_total",
                "counter",
                "Items received per stage.",
                &|r| r.items_in.to_string(),
            );
            counter(
                "diffsym_stage_items_ok_total",
                "counter",
                "Items a stage passed on healthy.",
                &|r| r.items_out.to_string(),
            );
            counter(
                "diffsym_stage_items_failed_total",
                "counter",
                "Items a stage failed.",
                &|r| r.items_failed.to_string(),
            );
            counter(
                "diffsym_stage_items_skipped_total",
                "counter",
                "Failed items a stage passed through untouched.",
                &|r| r.items_skipped.to_string(),
            );
            counter(
                "diffsym_stage_busy_seconds_total",
                "counter",
                "Seconds spent in the stage function.",
                &|r| r.busy_s.to_string(),
            );
            counter(
                "diffsym_stage_starved_seconds_total",
                "counter",
                "Seconds waiting for input.",
                &|r| r.starved_s.to_string(),
            );
            counter(
                "diffsym_stage_blocked_seconds_total",
                "counter",
                "Seconds waiting to hand on.",
                &|r| r.blocked_s.to_string(),
            );
            counter(
                "diffsym_stage_in_flight",
                "gauge",
                "Items inside the stage function now.",
                &|r| r.in_flight.to_string(),
            );
        }
        let name = "diffsym_stage_latency_seconds";
        let _ = writeln!(
            out,
            "# HELP {name} Seconds per mesh in each stage (meshes finished by this process).\n# TYPE {name} histogram"
        );
        for (stage, histogram) in &latency {
            let mut cumulative = 0;
            for (le, n) in LATENCY_BUCKETS.iter().zip(&histogram.counts) {
                cumulative += n;
                let _ = writeln!(
                    out,
                    "{name}_bucket{{stage=\"{stage}\",le=\"{le}\"}} {cumulative}"
                );
            }
            let _ = writeln!(
                out,
                "{name}_bucket{{stage=\"{stage}\",le=\"+Inf\"}} {}",
                histogram.count
            );
            let _ = writeln!(out, "{name}_sum{{stage=\"{stage}\"}} {}", histogram.sum);
            let _ = writeln!(out, "{name}_count{{stage=\"{stage}\"}} {}", histogram.count);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_buckets_are_cumulative_in_the_exposition() {
        let state = WatchState::new(&Replay::default());
        let accepted = Accepted {
            seq: 1,
            path: "a.off".into(),
            id: "a.off".into(),
            hash: String::new(),
            signature: super::super::journal::Signature {
                size: 0,
                mtime_ns: 0,
            },
            params: String::new(),
        };
        for seconds in [0.002, 0.02, 7.0] {
            let timings = BTreeMap::from([("eigen".to_owned(), seconds)]);
            state.finish(&accepted, &Outcome::Done, Some(&timings), false);
        }
        let text = state.prometheus();
        assert!(
            text.contains("diffsym_stage_latency_seconds_bucket{stage=\"eigen\",le=\"0.0025\"} 1")
        );
        assert!(
            text.contains("diffsym_stage_latency_seconds_bucket{stage=\"eigen\",le=\"0.025\"} 2")
        );
        assert!(
            text.contains("diffsym_stage_latency_seconds_bucket{stage=\"eigen\",le=\"+Inf\"} 3")
        );
        assert!(text.contains("diffsym_stage_latency_seconds_count{stage=\"eigen\"} 3"));
        assert!(text.contains("diffsym_watch_files_total{outcome=\"done\"} 3"));
    }
}
