//! The typed builder ([`Pipeline`] → [`Flow`] → [`Run`]) and the thread loops of the source,
//! the stage workers and the sink.
//!
//! Each builder step wraps the previous one in a launcher closure; [`Run::wait`] calls the
//! outermost launcher inside `std::thread::scope`, which spawns the source thread and every
//! worker, then runs the sink loop on the calling thread. Stage functions and the source may
//! therefore borrow from the caller (lifetime `'a`).

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::{self, Scope};
use std::time::Instant;

use crossbeam_channel::{Sender, bounded};
use tracing::Dispatch;

use super::channel::{Inbox, Outbox};
use super::envelope::{Envelope, Failure, StageError, panic_message};
use super::metrics::{FailureRecord, RunMetrics, RunReport, StageKind, StageMetrics};
use super::spec::{RuntimeConfig, SinkSpec, StageSpec, plan_workers};

/// What every launcher needs from the run.
struct Ctx {
    metrics: Arc<RunMetrics>,
    cancel: Option<Arc<AtomicBool>>,
    dispatch: Dispatch,
}

/// Spawns the pipeline up to some row, whose output goes into the given sender.
type Launch<'a, T> = Box<dyn for<'s> FnOnce(&'s Scope<'s, 'a>, &Ctx, Sender<Envelope<T>>) + 'a>;

/// Spawns the whole pipeline and runs the sink on the calling thread.
type Body<'a> = Box<dyn for<'s> FnOnce(&'s Scope<'s, 'a>, &Ctx) + 'a>;

/// A row as declared, before the thread budget is applied.
struct RowSpec {
    name: String,
    kind: StageKind,
    workers: usize,
    capacity: Option<usize>,
}

/// Start of a pipeline: holds the run's configuration until a source is attached.
#[derive(Debug, Clone, Default)]
pub struct Pipeline {
    config: RuntimeConfig,
}

impl Pipeline {
    /// A pipeline with these settings.
    pub fn new(config: RuntimeConfig) -> Self {
        Pipeline { config }
    }

    /// Attaches the source: any iterator of envelopes, pulled lazily on its own thread (as
    /// fast as the first stage's channel accepts). Ids are assigned on emission.
    pub fn source<'a, T, I>(self, items: I) -> Flow<'a, T>
    where
        T: Send + 'a,
        I: IntoIterator<Item = Envelope<T>>,
        I::IntoIter: Send + 'a,
    {
        let iter = items.into_iter();
        let expected = self
            .config
            .expected_items
            .or_else(|| match iter.size_hint() {
                (lo, Some(hi)) if lo == hi => Some(lo as u64),
                _ => None,
            });
        let launch: Launch<'a, T> = Box::new(move |scope, ctx, tx| {
            let metrics = Arc::clone(&ctx.metrics);
            let cancel = ctx.cancel.clone();
            let dispatch = ctx.dispatch.clone();
            let spawned =
                thread::Builder::new()
                    .name("source".into())
                    .spawn_scoped(scope, move || {
                        tracing::dispatcher::with_default(&dispatch, || {
                            source_loop(iter, &metrics, cancel.as_deref(), tx);
                        });
                    });
            if let Err(e) = spawned {
                tracing::error!(error = %e, "could not spawn the source thread");
                ctx.metrics
                    .set_source_error(format!("could not spawn the source thread: {e}"));
            }
        });
        Flow {
            config: self.config,
            expected,
            rows: vec![RowSpec {
                name: "source".into(),
                kind: StageKind::Source,
                workers: 1,
                capacity: None,
            }],
            launch,
        }
    }
}

/// A pipeline whose last row outputs `Envelope<T>`: add stages, then a sink.
pub struct Flow<'a, T> {
    config: RuntimeConfig,
    expected: Option<u64>,
    rows: Vec<RowSpec>,
    launch: Launch<'a, T>,
}

impl<'a, T: Send + 'a> Flow<'a, T> {
    /// Appends a stage: `spec.workers` threads share its input channel (capacity
    /// `spec.capacity`) and each runs `f` on one healthy item at a time. An `Err` or a panic
    /// from `f` turns the item into a failure that skips the later stages; items that arrive
    /// failed are forwarded without calling `f`.
    pub fn stage<U, F>(mut self, spec: impl Into<StageSpec>, f: F) -> Flow<'a, U>
    where
        U: Send + 'a,
        F: Fn(T) -> Result<U, StageError> + Send + Sync + 'a,
    {
        let spec = spec.into();
        let index = self.rows.len();
        self.rows.push(RowSpec {
            name: spec.name,
            kind: StageKind::Stage,
            workers: spec.workers.max(1),
            capacity: Some(spec.capacity),
        });
        let capacity = spec.capacity;
        let prev = self.launch;
        let f = Arc::new(f);
        let launch: Launch<'a, U> = Box::new(move |scope, ctx, out| {
            let (tx, rx) = bounded::<Envelope<T>>(capacity);
            prev(scope, ctx, tx);
            let me = ctx.metrics.stage(index);
            let mut spawned = 0;
            for w in 0..me.workers() {
                let metrics = Arc::clone(&ctx.metrics);
                let dispatch = ctx.dispatch.clone();
                let (rx, out, f) = (rx.clone(), out.clone(), Arc::clone(&f));
                let result = thread::Builder::new()
                    .name(format!("{}-{w}", me.name()))
                    .spawn_scoped(scope, move || {
                        tracing::dispatcher::with_default(&dispatch, || {
                            let me = metrics.stage(index);
                            let inbox = Inbox::new(rx, me);
                            let outbox = Outbox::new(out, me, metrics.stage(index + 1));
                            worker_loop(&*f, &metrics, me, &inbox, &outbox);
                        });
                    });
                match result {
                    Ok(_) => spawned += 1,
                    Err(e) => {
                        tracing::error!(stage = %me.name(), error = %e, "could not spawn a worker")
                    }
                }
            }
            if spawned == 0 {
                tracing::error!(stage = %me.name(), "no worker could be spawned; items will be lost");
            }
            // The workers hold their own clones: dropping these lets the channels close
            // when the last worker (or the upstream) is done.
            drop((rx, out));
        });
        Flow {
            config: self.config,
            expected: self.expected,
            rows: self.rows,
            launch,
        }
    }

    /// Ends the pipeline with a sink, run on the thread that calls [`Run::wait`]. It receives
    /// every emitted item exactly once, healthy or failed; a panic in it is caught and counted
    /// as that item's failure.
    pub fn sink<F>(mut self, spec: impl Into<SinkSpec>, mut f: F) -> Run<'a>
    where
        F: FnMut(Envelope<T>) + 'a,
    {
        let spec = spec.into();
        let index = self.rows.len();
        self.rows.push(RowSpec {
            name: spec.name,
            kind: StageKind::Sink,
            workers: 1,
            capacity: Some(spec.capacity),
        });
        let requested: Vec<usize> = self
            .rows
            .iter()
            .filter(|r| r.kind == StageKind::Stage)
            .map(|r| r.workers)
            .collect();
        let mut plan = plan_workers(&requested, self.config.jobs).into_iter();
        let stages = self
            .rows
            .into_iter()
            .enumerate()
            .map(|(i, r)| {
                let workers = match r.kind {
                    StageKind::Stage => plan.next().unwrap_or(r.workers),
                    _ => 1,
                };
                if workers < r.workers {
                    tracing::info!(stage = %r.name, requested = r.workers, workers, "worker count reduced to fit jobs");
                }
                StageMetrics::new(i, r.name, r.kind, r.workers, workers, r.capacity)
            })
            .collect();
        let metrics = Arc::new(RunMetrics::new(stages, self.expected));
        let capacity = spec.capacity;
        let prev = self.launch;
        let body: Body<'a> = Box::new(move |scope, ctx| {
            let (tx, rx) = bounded::<Envelope<T>>(capacity);
            prev(scope, ctx, tx);
            let me = ctx.metrics.stage(index);
            sink_loop(&mut f, &ctx.metrics, me, &Inbox::new(rx, me));
        });
        Run {
            metrics,
            cancel: self.config.cancel,
            body,
        }
    }
}

/// A fully built pipeline; nothing runs until [`wait`](Self::wait).
pub struct Run<'a> {
    metrics: Arc<RunMetrics>,
    cancel: Option<Arc<AtomicBool>>,
    body: Body<'a>,
}

impl Run<'_> {
    /// The live metrics, to watch from another thread while `wait` runs.
    pub fn metrics(&self) -> Arc<RunMetrics> {
        Arc::clone(&self.metrics)
    }

    /// Runs the pipeline to the end (source exhausted or cancelled, everything drained) and
    /// returns the final report. Worker threads inherit the caller's tracing dispatcher.
    pub fn wait(self) -> RunReport {
        let ctx = Ctx {
            metrics: Arc::clone(&self.metrics),
            cancel: self.cancel,
            dispatch: tracing::dispatcher::get_default(Dispatch::clone),
        };
        let body = self.body;
        self.metrics.start();
        thread::scope(|scope| body(scope, &ctx));
        self.metrics.finish();
        self.metrics.snapshot()
    }
}

/// Pulls the source until it ends, panics or the cancel flag is seen; emits with ids.
fn source_loop<T, I: Iterator<Item = Envelope<T>>>(
    mut iter: I,
    metrics: &RunMetrics,
    cancel: Option<&AtomicBool>,
    tx: Sender<Envelope<T>>,
) {
    let me = metrics.stage(0);
    let outbox = Outbox::new(tx, me, metrics.stage(1));
    let mut seq = 0_u64;
    loop {
        if cancel.is_some_and(|c| c.load(Ordering::SeqCst)) {
            tracing::info!(emitted = seq, "cancelled: the source stops");
            metrics.set_cancelled();
            break;
        }
        let t0 = Instant::now();
        let next = {
            let _span = tracing::info_span!("source").entered();
            catch_unwind(AssertUnwindSafe(|| iter.next()))
        };
        let mut item = match next {
            Ok(Some(item)) => item,
            Ok(None) => break,
            Err(payload) => {
                let message = format!("panic: {}", panic_message(payload.as_ref()));
                tracing::error!(reason = %message, "the source panicked; no further items");
                metrics.set_source_error(message);
                break;
            }
        };
        me.record_busy(t0.elapsed());
        item.id = seq;
        seq += 1;
        me.add_in();
        metrics.emit();
        if outbox.send(item).is_err() {
            tracing::error!("the first stage is gone; the source stops");
            metrics.item_lost(me);
            break;
        }
        me.add_out();
    }
}

/// One worker of a stage: receive, run `f` on healthy items, forward everything.
fn worker_loop<T, U, F>(
    f: &F,
    metrics: &RunMetrics,
    me: &StageMetrics,
    inbox: &Inbox<'_, T>,
    outbox: &Outbox<'_, U>,
) where
    F: Fn(T) -> Result<U, StageError>,
{
    while let Some(item) = inbox.recv() {
        let Envelope {
            id,
            name,
            path,
            params,
            mut timings,
            payload,
        } = item;
        let payload = match payload {
            Err(failure) => {
                me.add_skipped();
                Err(failure)
            }
            Ok(value) => {
                let span = tracing::info_span!("stage", stage = %me.name(), mesh = %name);
                let _entered = span.enter();
                me.enter();
                let t0 = Instant::now();
                let result = catch_unwind(AssertUnwindSafe(|| f(value)));
                let elapsed = t0.elapsed();
                me.leave();
                me.record_busy(elapsed);
                timings.push((me.name().to_owned(), elapsed.as_secs_f64()));
                let message = match result {
                    Ok(Ok(output)) => Ok(output),
                    Ok(Err(e)) => Err(e.message().to_owned()),
                    Err(p) => Err(format!("panic: {}", panic_message(p.as_ref()))),
                };
                match message {
                    Ok(output) => {
                        me.add_out();
                        Ok(output)
                    }
                    Err(message) => {
                        me.add_failed();
                        tracing::warn!(id, reason = %message, "item failed");
                        Err(Failure {
                            stage: me.name().to_owned(),
                            message,
                        })
                    }
                }
            }
        };
        let out = Envelope {
            id,
            name,
            path,
            params,
            timings,
            payload,
        };
        if outbox.send(out).is_err() {
            // Only when every worker of the next row is gone (none could be spawned):
            // account for this item and drain the rest so the upstream never blocks.
            tracing::error!(stage = %me.name(), "the next stage is gone; dropping items");
            metrics.item_lost(me);
            while inbox.recv().is_some() {
                metrics.item_lost(me);
            }
            return;
        }
    }
}

/// The sink on the calling thread: record failures, call `f` (catching panics), count done.
fn sink_loop<T, F: FnMut(Envelope<T>)>(
    f: &mut F,
    metrics: &RunMetrics,
    me: &StageMetrics,
    inbox: &Inbox<'_, T>,
) {
    while let Some(item) = inbox.recv() {
        let mut failed = false;
        if let Err(failure) = &item.payload {
            failed = true;
            metrics.record_failure(FailureRecord {
                id: item.id,
                name: item.name.clone(),
                path: item.path.clone(),
                failure: failure.clone(),
            });
        }
        let (id, name, path) = (item.id, item.name.clone(), item.path.clone());
        let span = tracing::info_span!("stage", stage = %me.name(), mesh = %name);
        let _entered = span.enter();
        me.enter();
        let t0 = Instant::now();
        let result = catch_unwind(AssertUnwindSafe(|| f(item)));
        me.leave();
        me.record_busy(t0.elapsed());
        match result {
            Ok(()) => me.add_out(),
            Err(p) => {
                me.add_failed();
                failed = true;
                let message = format!("panic: {}", panic_message(p.as_ref()));
                tracing::warn!(id, reason = %message, "sink failed on item");
                metrics.record_failure(FailureRecord {
                    id,
                    name,
                    path,
                    failure: Failure {
                        stage: me.name().to_owned(),
                        message,
                    },
                });
            }
        }
        metrics.item_done(failed);
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::AtomicUsize;

    use super::*;

    fn items(n: usize) -> impl Iterator<Item = Envelope<usize>> + Send {
        (0..n).map(|i| Envelope::new(format!("m{i}"), format!("/in/m{i}"), i))
    }

    #[test]
    fn failure_skips_later_stages() {
        let later_calls = AtomicUsize::new(0);
        let later_saw_seven = AtomicUsize::new(0);
        let mut seen = Vec::new();
        let report = Pipeline::new(RuntimeConfig::default())
            .source(items(20))
            .stage(StageSpec::new("first").workers(2), |x: usize| {
                if x == 7 {
                    Err(StageError::msg("seven is unlucky"))
                } else if x == 11 {
                    panic!("eleven")
                } else {
                    Ok(x * 10)
                }
            })
            .stage("second", |y: usize| {
                later_calls.fetch_add(1, Ordering::SeqCst);
                if y == 70 || y == 110 {
                    later_saw_seven.fetch_add(1, Ordering::SeqCst);
                }
                Ok(y + 1)
            })
            .sink("sink", |e: Envelope<usize>| seen.push(e))
            .wait();
        assert_eq!(later_calls.load(Ordering::SeqCst), 18);
        assert_eq!(later_saw_seven.load(Ordering::SeqCst), 0);
        assert_eq!(seen.len(), 20);
        seen.sort_by_key(|e| e.id);
        let seven = &seen[7];
        assert_eq!(
            seven.payload,
            Err(Failure {
                stage: "first".into(),
                message: "seven is unlucky".into()
            })
        );
        assert!(seven.timing("first").is_some() && seven.timing("second").is_none());
        assert_eq!(
            seen[11].payload.as_ref().map_err(|f| f.message.as_str()),
            Err("panic: eleven")
        );
        assert_eq!(seen[3].payload, Ok(31));
        assert!(seen[3].timing("second").is_some());
        let second = report
            .stage("second")
            .map(|s| (s.items_in, s.items_out, s.items_skipped));
        assert_eq!(second, Some((20, 18, 2)));
        let first = report.stage("first").map(|s| (s.items_out, s.items_failed));
        assert_eq!(first, Some((18, 2)));
        assert_eq!((report.succeeded, report.failed), (18, 2));
        let ids: Vec<u64> = report.failures.iter().map(|f| f.id).collect();
        assert_eq!(ids, [7, 11]);
    }

    #[test]
    fn ids_are_emission_order_and_total_from_size_hint() {
        let run = Pipeline::new(RuntimeConfig::default())
            .source(items(5).collect::<Vec<_>>())
            .sink("sink", |_e: Envelope<usize>| {});
        assert_eq!(run.metrics().progress().total, Some(5));
        let mut ids = Vec::new();
        let report = Pipeline::new(RuntimeConfig::default())
            .source(items(5).map(|mut e| {
                e.id = 99;
                e
            }))
            .sink("sink", |e: Envelope<usize>| ids.push((e.id, e.payload)))
            .wait();
        assert_eq!(ids, (0..5).map(|i| (i as u64, Ok(i))).collect::<Vec<_>>());
        assert_eq!(report.items, 5);
        drop(run);
    }

    #[test]
    fn jobs_budget_reduces_workers() {
        let run = Pipeline::new(RuntimeConfig {
            jobs: Some(4),
            ..RuntimeConfig::default()
        })
        .source(items(3))
        .stage(StageSpec::new("a"), Ok)
        .stage(StageSpec::new("b").workers(4), Ok)
        .stage(StageSpec::new("c").workers(2), Ok)
        .sink("sink", |_e: Envelope<usize>| {});
        let workers: Vec<usize> = run.metrics().stages().iter().map(|s| s.workers()).collect();
        assert_eq!(workers, [1, 1, 2, 1, 1]);
        let report = run.wait();
        assert_eq!(report.done, 3);
        assert_eq!(report.stage("b").map(|s| s.requested_workers), Some(4));
    }

    #[test]
    fn sink_panic_is_a_failure_and_source_panic_ends_the_run() {
        let report = Pipeline::new(RuntimeConfig::default())
            .source((0..6_usize).map(|i| {
                assert!(i < 4, "source broke at {i}");
                Envelope::new(i.to_string(), "", i)
            }))
            .sink("reporter", |e: Envelope<usize>| {
                if e.payload == Ok(2) {
                    panic!("cannot write report")
                }
            })
            .wait();
        assert_eq!((report.items, report.done, report.failed), (4, 4, 1));
        assert_eq!(report.failures.len(), 1);
        assert_eq!(report.failures[0].failure.stage, "reporter");
        assert_eq!(
            report.failures[0].failure.message,
            "panic: cannot write report"
        );
        let source_error = report.source_error.unwrap_or_default();
        assert!(source_error.contains("source broke at 4"), "{source_error}");
    }
}
