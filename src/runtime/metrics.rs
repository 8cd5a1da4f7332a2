//! Metrics: live atomic counters per stage ([`RunMetrics`]), the cheap [`Progress`] view for a
//! progress bar, and the serialisable [`RunReport`] with its text table.
//!
//! Every number is recorded by the channel wrappers and worker loops of the runtime, never
//! by the stage functions.

use std::fmt;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::envelope::Failure;

/// Latency samples kept per stage: all of them up to this many items, then a uniform random
/// reservoir of this size (Algorithm R). Count, mean and max stay exact.
pub const LATENCY_RESERVOIR: usize = 4096;

/// Where a row of the report sits in the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StageKind {
    /// The thread pulling the source iterator.
    Source,
    /// A worker pool between source and sink.
    Stage,
    /// The consumer on the calling thread.
    Sink,
}

impl StageKind {
    fn label(self) -> &'static str {
        match self {
            StageKind::Source => "source",
            StageKind::Stage => "stage",
            StageKind::Sink => "sink",
        }
    }
}

/// Latency samples of one stage: exact count/sum/max plus a bounded reservoir.
#[derive(Debug)]
struct Reservoir {
    count: u64,
    sum_ns: u64,
    max_ns: u64,
    samples: Vec<u64>,
    rng: u64,
}

impl Reservoir {
    fn new(seed: u64) -> Self {
        Reservoir {
            count: 0,
            sum_ns: 0,
            max_ns: 0,
            samples: Vec::new(),
            rng: seed ^ 0x9E37_79B9_7F4A_7C15,
        }
    }

    /// splitmix64: enough randomness for reservoir replacement, no dependency.
    fn next_random(&mut self) -> u64 {
        self.rng = self.rng.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn record(&mut self, ns: u64) {
        self.count += 1;
        self.sum_ns = self.sum_ns.saturating_add(ns);
        self.max_ns = self.max_ns.max(ns);
        if self.samples.len() < LATENCY_RESERVOIR {
            self.samples.push(ns);
        } else {
            let j = self.next_random() % self.count;
            if let Ok(j) = usize::try_from(j)
                && j < LATENCY_RESERVOIR
            {
                self.samples[j] = ns;
            }
        }
    }

    fn stats(&self) -> LatencyStats {
        let mut sorted = self.samples.clone();
        sorted.sort_unstable();
        let secs = |ns: u64| ns as f64 * 1e-9;
        LatencyStats {
            count: self.count,
            sampled: sorted.len() as u64,
            mean_s: if self.count == 0 {
                0.0
            } else {
                secs(self.sum_ns) / self.count as f64
            },
            p50_s: percentile(&sorted, 50.0).map_or(0.0, secs),
            p95_s: percentile(&sorted, 95.0).map_or(0.0, secs),
            max_s: secs(self.max_ns),
        }
    }
}

/// Nearest-rank percentile of ascending `sorted` samples: the smallest sample with at least
/// `p` percent of the samples at or below it. `None` for no samples.
pub fn percentile(sorted: &[u64], p: f64) -> Option<u64> {
    if sorted.is_empty() {
        return None;
    }
    let n = sorted.len();
    let rank = ((p / 100.0) * n as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, n) - 1])
}

fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // Nothing panics while these locks are held; recover the data if it ever did.
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Live counters of one row (source, stage or sink), updated by its threads.
#[derive(Debug)]
pub struct StageMetrics {
    name: String,
    kind: StageKind,
    requested_workers: usize,
    workers: usize,
    capacity: Option<usize>,
    items_in: AtomicU64,
    items_out: AtomicU64,
    items_failed: AtomicU64,
    items_skipped: AtomicU64,
    items_lost: AtomicU64,
    in_flight: AtomicUsize,
    queued: AtomicI64,
    busy_ns: AtomicU64,
    starved_ns: AtomicU64,
    blocked_ns: AtomicU64,
    depth_sum: AtomicU64,
    depth_samples: AtomicU64,
    latency: Mutex<Reservoir>,
}

impl StageMetrics {
    pub(crate) fn new(
        index: usize,
        name: String,
        kind: StageKind,
        requested_workers: usize,
        workers: usize,
        capacity: Option<usize>,
    ) -> Self {
        StageMetrics {
            name,
            kind,
            requested_workers,
            workers,
            capacity,
            items_in: AtomicU64::new(0),
            items_out: AtomicU64::new(0),
            items_failed: AtomicU64::new(0),
            items_skipped: AtomicU64::new(0),
            items_lost: AtomicU64::new(0),
            in_flight: AtomicUsize::new(0),
            queued: AtomicI64::new(0),
            busy_ns: AtomicU64::new(0),
            starved_ns: AtomicU64::new(0),
            blocked_ns: AtomicU64::new(0),
            depth_sum: AtomicU64::new(0),
            depth_samples: AtomicU64::new(0),
            latency: Mutex::new(Reservoir::new(index as u64)),
        }
    }

    /// The row's name (stage name, sink name, or `"source"`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Worker threads the row runs with (after the `jobs` budget).
    pub fn workers(&self) -> usize {
        self.workers
    }

    /// Items inside the stage function right now (the stage's occupancy).
    pub fn in_flight(&self) -> usize {
        self.in_flight.load(Ordering::Relaxed)
    }

    /// Items waiting in the input channel right now (approximate while items move).
    pub fn queued(&self) -> usize {
        usize::try_from(self.queued.load(Ordering::Relaxed).max(0)).unwrap_or(0)
    }

    /// Items that entered the row so far.
    pub fn items_in(&self) -> u64 {
        self.items_in.load(Ordering::Relaxed)
    }

    pub(crate) fn add_in(&self) {
        self.items_in.fetch_add(1, Ordering::Relaxed);
    }
    pub(crate) fn add_out(&self) {
        self.items_out.fetch_add(1, Ordering::Relaxed);
    }
    pub(crate) fn add_failed(&self) {
        self.items_failed.fetch_add(1, Ordering::Relaxed);
    }
    pub(crate) fn add_skipped(&self) {
        self.items_skipped.fetch_add(1, Ordering::Relaxed);
    }
    pub(crate) fn add_lost(&self) {
        self.items_lost.fetch_add(1, Ordering::Relaxed);
    }
    pub(crate) fn enter(&self) {
        self.in_flight.fetch_add(1, Ordering::Relaxed);
    }
    pub(crate) fn leave(&self) {
        self.in_flight.fetch_sub(1, Ordering::Relaxed);
    }
    pub(crate) fn queue_push(&self) {
        self.queued.fetch_add(1, Ordering::Relaxed);
    }
    pub(crate) fn queue_pop(&self) {
        self.queued.fetch_sub(1, Ordering::Relaxed);
    }
    /// Time inside the stage function for one item: busy time and a latency sample.
    pub(crate) fn record_busy(&self, d: Duration) {
        let ns = nanos(d);
        self.busy_ns.fetch_add(ns, Ordering::Relaxed);
        lock(&self.latency).record(ns);
    }
    pub(crate) fn record_starved(&self, d: Duration) {
        self.starved_ns.fetch_add(nanos(d), Ordering::Relaxed);
    }
    pub(crate) fn record_blocked(&self, d: Duration) {
        self.blocked_ns.fetch_add(nanos(d), Ordering::Relaxed);
    }
    pub(crate) fn record_depth(&self, depth: usize) {
        self.depth_sum.fetch_add(depth as u64, Ordering::Relaxed);
        self.depth_samples.fetch_add(1, Ordering::Relaxed);
    }

    fn report(&self, wall_s: f64) -> StageReport {
        let secs = |a: &AtomicU64| a.load(Ordering::Relaxed) as f64 * 1e-9;
        let busy_s = secs(&self.busy_ns);
        let capacity_s = wall_s * self.workers as f64;
        let samples = self.depth_samples.load(Ordering::Relaxed);
        StageReport {
            name: self.name.clone(),
            kind: self.kind,
            requested_workers: self.requested_workers,
            workers: self.workers,
            capacity: self.capacity,
            items_in: self.items_in.load(Ordering::Relaxed),
            items_out: self.items_out.load(Ordering::Relaxed),
            items_failed: self.items_failed.load(Ordering::Relaxed),
            items_skipped: self.items_skipped.load(Ordering::Relaxed),
            items_lost: self.items_lost.load(Ordering::Relaxed),
            in_flight: self.in_flight(),
            busy_s,
            starved_s: secs(&self.starved_ns),
            blocked_s: secs(&self.blocked_ns),
            utilisation: if capacity_s > 0.0 {
                busy_s / capacity_s
            } else {
                0.0
            },
            latency: lock(&self.latency).stats(),
            mean_queue_depth: (self.capacity.is_some() && samples > 0)
                .then(|| self.depth_sum.load(Ordering::Relaxed) as f64 / samples as f64),
        }
    }
}

/// Live metrics of a run, shared (`Arc`) between its threads and any observer such as a
/// progress bar; read them with [`progress`](Self::progress) or [`snapshot`](Self::snapshot).
#[derive(Debug)]
pub struct RunMetrics {
    stages: Vec<StageMetrics>,
    expected_items: Option<u64>,
    started: OnceLock<Instant>,
    finished: OnceLock<Instant>,
    emitted: AtomicU64,
    done: AtomicU64,
    failed: AtomicU64,
    alive: AtomicUsize,
    max_alive: AtomicUsize,
    cancelled: AtomicBool,
    source_error: Mutex<Option<String>>,
    failures: Mutex<Vec<FailureRecord>>,
}

impl RunMetrics {
    pub(crate) fn new(stages: Vec<StageMetrics>, expected_items: Option<u64>) -> Self {
        RunMetrics {
            stages,
            expected_items,
            started: OnceLock::new(),
            finished: OnceLock::new(),
            emitted: AtomicU64::new(0),
            done: AtomicU64::new(0),
            failed: AtomicU64::new(0),
            alive: AtomicUsize::new(0),
            max_alive: AtomicUsize::new(0),
            cancelled: AtomicBool::new(false),
            source_error: Mutex::new(None),
            failures: Mutex::new(Vec::new()),
        }
    }

    /// Rows in pipeline order: source, the stages, sink.
    pub fn stages(&self) -> &[StageMetrics] {
        &self.stages
    }

    /// Items emitted by the source so far.
    pub fn emitted(&self) -> u64 {
        self.emitted.load(Ordering::Relaxed)
    }

    /// Items the sink has finished with so far.
    pub fn done(&self) -> u64 {
        self.done.load(Ordering::Relaxed)
    }

    /// Items between emission by the source and the end of the sink call, right now.
    pub fn alive(&self) -> usize {
        self.alive.load(Ordering::Relaxed)
    }

    /// The most items that were ever alive at once (measured at each emission).
    pub fn max_alive(&self) -> usize {
        self.max_alive.load(Ordering::Relaxed)
    }

    pub(crate) fn stage(&self, index: usize) -> &StageMetrics {
        &self.stages[index]
    }

    pub(crate) fn start(&self) {
        let _ = self.started.set(Instant::now());
    }

    pub(crate) fn finish(&self) {
        let _ = self.finished.set(Instant::now());
    }

    pub(crate) fn emit(&self) {
        self.emitted.fetch_add(1, Ordering::Relaxed);
        let now = self.alive.fetch_add(1, Ordering::SeqCst) + 1;
        self.max_alive.fetch_max(now, Ordering::SeqCst);
    }

    /// The sink has finished with one item (`failed`: it arrived as a failure or the sink
    /// panicked on it).
    pub(crate) fn item_done(&self, failed: bool) {
        if failed {
            self.failed.fetch_add(1, Ordering::Relaxed);
        }
        self.done.fetch_add(1, Ordering::Relaxed);
        self.alive.fetch_sub(1, Ordering::SeqCst);
    }

    /// An item could not be handed on (its receiver was gone); it will never reach the sink.
    pub(crate) fn item_lost(&self, stage: &StageMetrics) {
        stage.add_lost();
        self.alive.fetch_sub(1, Ordering::SeqCst);
    }

    pub(crate) fn set_cancelled(&self) {
        self.cancelled.store(true, Ordering::Relaxed);
    }

    pub(crate) fn set_source_error(&self, message: String) {
        *lock(&self.source_error) = Some(message);
    }

    pub(crate) fn record_failure(&self, record: FailureRecord) {
        lock(&self.failures).push(record);
    }

    fn wall(&self) -> Duration {
        match (self.started.get(), self.finished.get()) {
            (Some(s), Some(f)) => f.duration_since(*s),
            (Some(s), None) => s.elapsed(),
            _ => Duration::ZERO,
        }
    }

    /// What a progress bar needs, cheaply: done/total and per-stage occupancy.
    pub fn progress(&self) -> Progress {
        Progress {
            total: self.expected_items,
            emitted: self.emitted(),
            done: self.done(),
            failed: self.failed.load(Ordering::Relaxed),
            alive: self.alive(),
            elapsed_s: self.wall().as_secs_f64(),
            stages: self
                .stages
                .iter()
                .map(|s| StageProgress {
                    name: s.name.clone(),
                    workers: s.workers,
                    in_flight: s.in_flight(),
                    queued: s.queued(),
                    items_in: s.items_in(),
                })
                .collect(),
        }
    }

    /// The full report as of now (final once the run has ended); failures sorted by id.
    pub fn snapshot(&self) -> RunReport {
        let wall_s = self.wall().as_secs_f64();
        let stages: Vec<StageReport> = self.stages.iter().map(|s| s.report(wall_s)).collect();
        let bottleneck = stages
            .iter()
            .filter(|s| s.busy_s > 0.0)
            .max_by(|a, b| a.utilisation.total_cmp(&b.utilisation))
            .map(|s| s.name.clone());
        let mut failures = lock(&self.failures).clone();
        failures.sort_by_key(|f| f.id);
        let items = self.emitted();
        let done = self.done();
        let failed = self.failed.load(Ordering::Relaxed);
        RunReport {
            wall_s,
            items,
            done,
            succeeded: done.saturating_sub(failed),
            failed,
            lost: stages.iter().map(|s| s.items_lost).sum(),
            items_per_s: if wall_s > 0.0 {
                done as f64 / wall_s
            } else {
                0.0
            },
            max_alive: self.max_alive(),
            cancelled: self.cancelled.load(Ordering::Relaxed),
            source_error: lock(&self.source_error).clone(),
            bottleneck,
            stages,
            failures,
        }
    }
}

/// A progress bar's view of a running pipeline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Items the source will emit, if known (config or exact `size_hint`).
    pub total: Option<u64>,
    /// Items emitted by the source so far.
    pub emitted: u64,
    /// Items the sink has finished with.
    pub done: u64,
    /// Of `done`, the failed ones.
    pub failed: u64,
    /// Items between source and sink right now.
    pub alive: usize,
    /// Seconds since the run started.
    pub elapsed_s: f64,
    /// One entry per row, in pipeline order.
    pub stages: Vec<StageProgress>,
}

/// Occupancy of one row right now.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageProgress {
    /// Row name.
    pub name: String,
    /// Worker threads.
    pub workers: usize,
    /// Items inside the stage function now (at most `workers`).
    pub in_flight: usize,
    /// Items waiting in the input channel now (approximate).
    pub queued: usize,
    /// Items that entered so far.
    pub items_in: u64,
}

/// Exact count/mean/max and reservoir percentiles of the seconds spent in a stage function.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatencyStats {
    /// Items measured.
    pub count: u64,
    /// Samples the percentiles come from (`min(count, LATENCY_RESERVOIR)`).
    pub sampled: u64,
    /// Mean seconds (exact).
    pub mean_s: f64,
    /// Median seconds (nearest rank over the samples).
    pub p50_s: f64,
    /// 95th percentile seconds (nearest rank over the samples).
    pub p95_s: f64,
    /// Longest seconds (exact).
    pub max_s: f64,
}

/// One row of the report: what a source, stage or sink did during the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageReport {
    /// Row name.
    pub name: String,
    /// Source, stage or sink.
    pub kind: StageKind,
    /// Workers asked for in the spec.
    pub requested_workers: usize,
    /// Workers run (after the `jobs` budget).
    pub workers: usize,
    /// Input-channel capacity (`None` for the source).
    pub capacity: Option<usize>,
    /// Items received (for the source: emitted).
    pub items_in: u64,
    /// Items the function handled successfully and passed on.
    pub items_out: u64,
    /// Items whose function returned an error or panicked here.
    pub items_failed: u64,
    /// Failed items forwarded without calling the function.
    pub items_skipped: u64,
    /// Items dropped because the next channel's receiver was gone (should be 0).
    pub items_lost: u64,
    /// Items inside the function when the report was taken (0 at the end).
    pub in_flight: usize,
    /// Seconds inside the function, summed over workers.
    pub busy_s: f64,
    /// Seconds workers waited on their input channel, summed over workers.
    pub starved_s: f64,
    /// Seconds workers waited to hand output to a full next channel, summed over workers.
    pub blocked_s: f64,
    /// `busy_s / (wall_s × workers)`: near 1 for the bottleneck.
    pub utilisation: f64,
    /// Per-item seconds inside the function.
    pub latency: LatencyStats,
    /// Mean items waiting in the input channel when a worker asked for the next one.
    pub mean_queue_depth: Option<f64>,
}

/// One failed item as the report lists it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FailureRecord {
    /// The item's sequence number.
    pub id: u64,
    /// The item's name.
    pub name: String,
    /// The item's source path.
    pub path: PathBuf,
    /// Which stage failed and why.
    pub failure: Failure,
}

/// Everything a run measured; `Serialize` for `--metrics FILE`, `Display` for the text table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    /// Seconds from start to the sink's last item.
    pub wall_s: f64,
    /// Items emitted by the source.
    pub items: u64,
    /// Items the sink finished with (equals `items` unless some were lost).
    pub done: u64,
    /// Of `done`, those that arrived healthy and did not panic the sink.
    pub succeeded: u64,
    /// Of `done`, those that failed in a stage or panicked the sink.
    pub failed: u64,
    /// Items dropped on the way (a worker could not hand them on); 0 in a healthy run.
    pub lost: u64,
    /// `done / wall_s`.
    pub items_per_s: f64,
    /// Most items alive between source and sink at once.
    pub max_alive: usize,
    /// Whether the cancel flag stopped the source early.
    pub cancelled: bool,
    /// Set when the source iterator panicked (the run then ended early).
    pub source_error: Option<String>,
    /// Name of the row with the highest utilisation.
    pub bottleneck: Option<String>,
    /// Rows in pipeline order: source, stages, sink.
    pub stages: Vec<StageReport>,
    /// Failed items, by id.
    pub failures: Vec<FailureRecord>,
}

impl RunReport {
    /// The row called `name`.
    pub fn stage(&self, name: &str) -> Option<&StageReport> {
        self.stages.iter().find(|s| s.name == name)
    }

    /// The aligned table, one row per stage in pipeline order, the bottleneck marked `*`.
    pub fn table(&self) -> String {
        let rows = self.table_rows();
        let columns = rows[0].len();
        let widths: Vec<usize> = (0..columns)
            .map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0))
            .collect();
        let mut out = String::new();
        for row in &rows {
            let mut line = String::new();
            for (c, cell) in row.iter().enumerate() {
                if c > 0 {
                    line.push_str("  ");
                }
                let pad = widths[c] - cell.chars().count();
                if c < 2 {
                    line.push_str(cell);
                    line.push_str(&" ".repeat(pad));
                } else {
                    line.push_str(&" ".repeat(pad));
                    line.push_str(cell);
                }
            }
            out.push_str(line.trim_end());
            out.push('\n');
        }
        out
    }

    /// The cells of [`table`](Self::table): a header row, then one row per stage (the
    /// bottleneck's name marked `*`).
    pub fn table_rows(&self) -> Vec<Vec<String>> {
        let header = [
            "stage",
            "kind",
            "workers",
            "cap",
            "in",
            "ok",
            "failed",
            "skipped",
            "busy s",
            "starved s",
            "blocked s",
            "util",
            "p50 ms",
            "p95 ms",
            "max ms",
            "depth",
        ];
        let ms = |s: f64| format!("{:.3}", s * 1e3);
        let mut rows: Vec<Vec<String>> = vec![header.iter().map(|h| h.to_string()).collect()];
        for s in &self.stages {
            let mark = if self.bottleneck.as_deref() == Some(s.name.as_str()) {
                "*"
            } else {
                ""
            };
            rows.push(vec![
                format!("{}{mark}", s.name),
                s.kind.label().to_string(),
                if s.workers == s.requested_workers {
                    s.workers.to_string()
                } else {
                    format!("{}/{}", s.workers, s.requested_workers)
                },
                s.capacity.map_or("-".into(), |c| c.to_string()),
                s.items_in.to_string(),
                s.items_out.to_string(),
                s.items_failed.to_string(),
                s.items_skipped.to_string(),
                format!("{:.3}", s.busy_s),
                format!("{:.3}", s.starved_s),
                format!("{:.3}", s.blocked_s),
                format!("{:.0}%", s.utilisation * 100.0),
                ms(s.latency.p50_s),
                ms(s.latency.p95_s),
                ms(s.latency.max_s),
                s.mean_queue_depth.map_or("-".into(), |d| format!("{d:.2}")),
            ]);
        }
        rows
    }
}

impl fmt::Display for RunReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} items ({} ok, {} failed) in {:.2} s, {:.1} items/s; at most {} alive",
            self.items, self.succeeded, self.failed, self.wall_s, self.items_per_s, self.max_alive
        )?;
        if self.cancelled {
            f.write_str("; cancelled")?;
        }
        if self.lost > 0 {
            write!(f, "; {} LOST", self.lost)?;
        }
        writeln!(f)?;
        if let Some(e) = &self.source_error {
            writeln!(f, "source stopped: {e}")?;
        }
        f.write_str(&self.table())?;
        if let Some(b) = &self.bottleneck {
            writeln!(f, "* bottleneck (highest utilisation): {b}")?;
        }
        const SHOWN: usize = 10;
        for r in self.failures.iter().take(SHOWN) {
            writeln!(f, "failed #{} {}: {}", r.id, r.name, r.failure)?;
        }
        if self.failures.len() > SHOWN {
            writeln!(f, "… and {} more failures", self.failures.len() - SHOWN)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_on_known_samples() {
        let v: Vec<u64> = (1..=100).collect();
        assert_eq!(percentile(&v, 50.0), Some(50));
        assert_eq!(percentile(&v, 95.0), Some(95));
        assert_eq!(percentile(&v, 100.0), Some(100));
        assert_eq!(percentile(&v, 0.0), Some(1));
        assert_eq!(percentile(&[7], 95.0), Some(7));
        assert_eq!(percentile(&[1, 2, 3, 4], 50.0), Some(2));
        assert_eq!(percentile(&[], 50.0), None);
    }

    #[test]
    fn reservoir_exact_below_capacity_and_bounded_above() {
        let mut r = Reservoir::new(1);
        for ns in (1..=10).rev() {
            r.record(ns * 1_000_000);
        }
        let s = r.stats();
        assert_eq!((s.count, s.sampled), (10, 10));
        assert!((s.p50_s - 0.005).abs() < 1e-12);
        assert!((s.p95_s - 0.010).abs() < 1e-12);
        assert!((s.mean_s - 0.0055).abs() < 1e-12);
        assert!((s.max_s - 0.010).abs() < 1e-12);

        let mut r = Reservoir::new(2);
        let n = 3 * LATENCY_RESERVOIR as u64;
        for ns in 0..n {
            r.record(ns);
        }
        let s = r.stats();
        assert_eq!(s.count, n);
        assert_eq!(s.sampled, LATENCY_RESERVOIR as u64);
        assert!((s.max_s - (n - 1) as f64 * 1e-9).abs() < 1e-15);
        // A uniform sample of 0..n has its median near n/2 (± a few percent).
        let median = s.p50_s * 1e9;
        assert!(
            (median / n as f64 - 0.5).abs() < 0.05,
            "median {median} of 0..{n}"
        );
    }

    fn metrics_with(names: &[(&str, StageKind)]) -> RunMetrics {
        let stages = names
            .iter()
            .enumerate()
            .map(|(i, (n, k))| {
                let cap = (*k != StageKind::Source).then_some(2);
                StageMetrics::new(i, n.to_string(), *k, 1, 1, cap)
            })
            .collect();
        RunMetrics::new(stages, None)
    }

    #[test]
    fn report_rows_keep_pipeline_order_and_mark_bottleneck() {
        let m = metrics_with(&[
            ("source", StageKind::Source),
            ("zeta", StageKind::Stage),
            ("alpha", StageKind::Stage),
            ("mid", StageKind::Stage),
            ("reporter", StageKind::Sink),
        ]);
        m.start();
        m.stage(2).record_busy(Duration::from_millis(30));
        m.stage(1).record_busy(Duration::from_millis(10));
        std::thread::sleep(Duration::from_millis(40));
        m.finish();
        let r = m.snapshot();
        let names: Vec<&str> = r.stages.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["source", "zeta", "alpha", "mid", "reporter"]);
        assert_eq!(r.bottleneck.as_deref(), Some("alpha"));
        let table = r.table();
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 6);
        assert!(lines[0].starts_with("stage"));
        assert!(lines[1].starts_with("source "));
        assert!(lines[2].starts_with("zeta "));
        assert!(lines[3].starts_with("alpha* "));
        assert!(lines[5].starts_with("reporter "));
        // Aligned: the "kind" column starts at the same offset on every line.
        let at: Vec<usize> = lines[1..]
            .iter()
            .map(|l| {
                l.find(" source")
                    .or(l.find(" stage"))
                    .or(l.find(" sink"))
                    .unwrap_or(0)
            })
            .collect();
        assert!(at.windows(2).all(|w| w[0] == w[1]), "{table}");
        let alpha = r.stage("alpha").map(|s| s.utilisation).unwrap_or(0.0);
        assert!(alpha > 0.0 && alpha <= 0.75, "alpha utilisation {alpha}");
    }

    #[test]
    fn alive_gauge_tracks_maximum() {
        let m = metrics_with(&[("source", StageKind::Source), ("sink", StageKind::Sink)]);
        m.emit();
        m.emit();
        m.emit();
        m.item_done(false);
        m.item_done(true);
        m.emit();
        assert_eq!((m.alive(), m.max_alive()), (2, 3));
        assert_eq!((m.emitted(), m.done()), (4, 2));
        let r = m.snapshot();
        assert_eq!((r.succeeded, r.failed), (1, 1));
    }
}
