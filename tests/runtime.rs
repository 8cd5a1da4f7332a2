//! The streaming runtime end to end: backpressure, failures, fan-out, cancellation, the
//! report's JSON and table, and the Chrome trace of stage spans.

use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, PoisonError, RwLock, RwLockReadGuard};
use std::time::{Duration, Instant};

use diffsym::runtime::{
    Envelope, LogFormat, Pipeline, RunReport, RuntimeConfig, SinkSpec, StageError, StageKind,
    StageSpec, TracingOptions, build_subscriber,
};

/// Tracing decides once per call site whether anyone listens, and a call site first reached
/// on one thread while another thread creates a subscriber can miss it (a race in
/// tracing-core that only multi-subscriber processes such as this test binary meet). The
/// trace test therefore runs alone (write lock); every other test takes a read lock.
static TRACING: RwLock<()> = RwLock::new(());

fn shared() -> RwLockReadGuard<'static, ()> {
    TRACING.read().unwrap_or_else(PoisonError::into_inner)
}

fn items(n: usize) -> impl Iterator<Item = Envelope<usize>> + Send {
    (0..n).map(|i| Envelope::new(format!("mesh{i:03}"), format!("/shapes/mesh{i:03}.ply"), i))
}

/// Most items that can be alive between source and sink, for these capacities (every edge,
/// the sink's included) and worker counts.
///
/// An item counts as alive from the moment the source emits it until the sink returns from
/// it, and at any instant it is in exactly one of these places:
/// - the source's hand: emitted, waiting to enter the first channel: at most 1;
/// - a channel: at most its capacity each;
/// - a stage worker: each worker takes a new item only after handing the last one on, so it
///   holds at most 1 (inside the function or blocked on a full channel);
/// - the sink: 1, inside the sink function.
///
/// The gauge's maximum is read at emission, the moment the source's hand is full.
fn alive_bound(capacities: &[usize], workers: &[usize]) -> usize {
    1 + capacities.iter().sum::<usize>() + workers.iter().sum::<usize>() + 1
}

#[test]
fn backpressure_bounds_items_alive_and_throttles_the_source() {
    let _shared = shared();
    const N: usize = 200;
    const PROBE: usize = 150;
    // Three stages with input capacity 2 and 1, 2, 1 workers, then the sink (capacity 2).
    let capacities = [2, 2, 2, 2];
    let workers = [1, 2, 1];
    let bound = alive_bound(&capacities, &workers);
    assert_eq!(bound, 14);

    let handled = Arc::new(AtomicUsize::new(0));
    let handled_at_probe = Arc::new(AtomicUsize::new(usize::MAX));
    let source = {
        let (handled, at_probe) = (Arc::clone(&handled), Arc::clone(&handled_at_probe));
        // Lazy: item k is made on the source thread just before it is emitted.
        items(N).inspect(move |e| {
            if e.payload == Ok(PROBE) {
                at_probe.store(handled.load(Ordering::SeqCst), Ordering::SeqCst);
            }
        })
    };
    let mut seen = Vec::new();
    let report = Pipeline::new(RuntimeConfig::default())
        .source(source)
        .stage(StageSpec::new("a").workers(1).capacity(2), |x: usize| {
            Ok::<_, StageError>(x)
        })
        .stage(StageSpec::new("b").workers(2).capacity(2), |x: usize| Ok(x))
        .stage(StageSpec::new("c").workers(1).capacity(2), |x: usize| Ok(x))
        .sink(
            SinkSpec::new("reporter").capacity(2),
            |e: Envelope<usize>| {
                std::thread::sleep(Duration::from_millis(2));
                seen.push((e.id, e.name, e.payload));
                handled.fetch_add(1, Ordering::SeqCst);
            },
        )
        .wait();

    println!("{report}");
    // Every item exactly once, intact.
    assert_eq!(seen.len(), N);
    seen.sort_by_key(|s| s.0);
    for (i, (id, name, payload)) in seen.iter().enumerate() {
        assert_eq!(*id, i as u64);
        assert_eq!(name, &format!("mesh{i:03}"));
        assert_eq!(payload, &Ok(i));
    }
    assert_eq!(
        (report.items, report.done, report.succeeded),
        (200, 200, 200)
    );

    // Never more alive than the pipeline can hold, and the slow sink did fill it.
    assert!(
        report.max_alive <= bound,
        "max alive {} > bound {bound}",
        report.max_alive
    );
    assert!(
        report.max_alive + 1 >= bound,
        "max alive {} never reached the bound {bound}: was the pipeline full?",
        report.max_alive
    );

    // When item PROBE was made, PROBE items had been emitted and (the source's hand being
    // empty) at most bound - 1 of them were still alive, so the sink had finished the rest.
    // Without backpressure the source would be done long before the slow sink got far.
    let at_probe = handled_at_probe.load(Ordering::SeqCst);
    assert!(
        at_probe >= PROBE - (bound - 1) && at_probe <= PROBE,
        "sink had handled {at_probe} items when the source made item {PROBE}"
    );

    // The source spent most of the run blocked; the sink is the bottleneck.
    let source = &report.stages[0];
    assert_eq!(source.kind, StageKind::Source);
    assert!(
        source.blocked_s > 0.5 * report.wall_s,
        "source blocked {:.3} s of {:.3} s",
        source.blocked_s,
        report.wall_s
    );
    assert_eq!(report.bottleneck.as_deref(), Some("reporter"));
    let sink = report.stage("reporter").map_or(0.0, |s| s.utilisation);
    assert!(sink > 0.8, "sink utilisation {sink}");
}

/// Keeps the panic hook from printing the panics this file provokes on purpose (their
/// messages contain "on purpose"); every other panic is reported as usual.
fn quiet_expected_panics() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let message = diffsym::runtime::panic_message(info.payload());
            if !message.contains("on purpose") {
                default(info);
            }
        }));
    });
}

#[test]
fn errors_and_panics_become_failures_and_the_run_goes_on() {
    let _shared = shared();
    const N: usize = 50;
    let fails = |i: usize| i % 7 == 3;
    let panics = |i: usize| i % 11 == 5 && !fails(i);
    let expected: Vec<u64> = (0..N)
        .filter(|&i| fails(i) || panics(i))
        .map(|i| i as u64)
        .collect();
    quiet_expected_panics();
    let finish_calls = AtomicUsize::new(0);
    let mut seen = Vec::new();
    let report = Pipeline::new(RuntimeConfig::default())
        .source(items(N))
        .stage("prepare", |i: usize| Ok::<_, StageError>(i as f64))
        .stage(StageSpec::new("solve").workers(2), |x: f64| {
            let i = x as usize;
            if fails(i) {
                return Err(StageError::msg(format!("diverged on item {i}")));
            }
            if panics(i) {
                panic!("solver blew up on item {i} (on purpose)");
            }
            Ok(x.sqrt())
        })
        .stage("finish", |x: f64| {
            finish_calls.fetch_add(1, Ordering::SeqCst);
            Ok(format!("{x:.3}"))
        })
        .sink("reporter", |e: Envelope<String>| seen.push(e))
        .wait();

    assert_eq!(seen.len(), N);
    seen.sort_by_key(|e| e.id);
    for (i, e) in seen.iter().enumerate() {
        assert_eq!(e.id, i as u64);
        match &e.payload {
            Ok(s) => {
                assert!(!fails(i) && !panics(i));
                assert_eq!(s, &format!("{:.3}", (i as f64).sqrt()));
                let stages: Vec<&str> = e.timings.iter().map(|t| t.0.as_str()).collect();
                assert_eq!(stages, ["prepare", "solve", "finish"]);
            }
            Err(f) => {
                assert_eq!(f.stage, "solve");
                if fails(i) {
                    assert_eq!(f.message, format!("diverged on item {i}"));
                } else {
                    assert!(panics(i));
                    assert_eq!(
                        f.message,
                        format!("panic: solver blew up on item {i} (on purpose)")
                    );
                }
                assert!(e.timing("finish").is_none());
            }
        }
    }
    let n_failed = expected.len();
    assert_eq!(n_failed, 11);
    assert_eq!(finish_calls.load(Ordering::SeqCst), N - n_failed);
    assert_eq!(report.failed, n_failed as u64);
    assert_eq!(report.succeeded, (N - n_failed) as u64);
    let listed: Vec<u64> = report.failures.iter().map(|f| f.id).collect();
    assert_eq!(listed, expected);
    assert!(report.failures.iter().all(|f| f.failure.stage == "solve"));
    assert!(
        report.failures[0].name.starts_with("mesh")
            && report.failures[0].path.to_string_lossy().ends_with(".ply")
    );
    let row = |name: &str| {
        report
            .stage(name)
            .map(|s| (s.items_in, s.items_out, s.items_failed, s.items_skipped))
    };
    assert_eq!(row("solve"), Some((50, 39, 11, 0)));
    assert_eq!(row("finish"), Some((50, 39, 0, 11)));
    let text = report.to_string();
    println!("{text}");
    assert!(text.contains("diverged on item 3"), "{text}");
}

/// 40 items through one stage that sleeps 10 ms, with the largest occupancy of that stage a
/// watcher saw in the live progress while the run went.
fn sleeping_run(workers: usize) -> (RunReport, usize) {
    let run = Pipeline::new(RuntimeConfig::default())
        .source(items(40))
        .stage(StageSpec::new("sleep").workers(workers), |x: usize| {
            std::thread::sleep(Duration::from_millis(10));
            Ok::<_, StageError>(x)
        })
        .sink("reporter", |_e: Envelope<usize>| {});
    let live = run.metrics();
    let finished = AtomicBool::new(false);
    std::thread::scope(|s| {
        let watcher = s.spawn(|| {
            let mut most = 0;
            while !finished.load(Ordering::SeqCst) {
                let p = live.progress();
                assert_eq!(p.total, Some(40));
                assert!(p.done <= p.emitted && p.alive as u64 <= p.emitted);
                most = most.max(p.stages[1].in_flight);
                std::thread::sleep(Duration::from_millis(1));
            }
            most
        });
        let report = run.wait();
        finished.store(true, Ordering::SeqCst);
        let most = watcher
            .join()
            .unwrap_or_else(|e| std::panic::resume_unwind(e));
        (report, most)
    })
}

#[test]
fn fan_out_speeds_up_a_sleeping_stage() {
    let _shared = shared();
    let (one, one_busiest) = sleeping_run(1);
    let (four, four_busiest) = sleeping_run(4);
    // Occupancy seen live: one item at a time, then up to four.
    assert_eq!(one_busiest, 1);
    assert!(
        (3..=4).contains(&four_busiest),
        "{four_busiest} in flight at most"
    );
    println!("{one}\n{four}");
    assert_eq!((one.done, four.done), (40, 40));
    assert!(one.wall_s >= 0.4, "1 worker: {:.3} s", one.wall_s);
    assert!(
        four.wall_s < 0.5 * one.wall_s,
        "4 workers {:.3} s vs 1 worker {:.3} s",
        four.wall_s,
        one.wall_s
    );
    let stage = four
        .stage("sleep")
        .map(|s| (s.workers, s.utilisation, s.busy_s));
    let (workers, utilisation, busy) = stage.unwrap_or_default();
    assert_eq!(workers, 4);
    assert!(busy >= 0.4, "busy {busy:.3} s");
    assert!(
        utilisation > 0.8 && utilisation <= 1.0,
        "utilisation {utilisation}"
    );
    assert_eq!(four.bottleneck.as_deref(), Some("sleep"));
    let latency = four.stage("sleep").map(|s| s.latency.clone());
    let latency = latency.unwrap_or_else(|| panic!("no sleep row"));
    assert_eq!(latency.count, 40);
    assert!(
        latency.p50_s >= 0.010 && latency.p50_s < 0.05,
        "{latency:?}"
    );
    assert!(latency.max_s >= latency.p95_s && latency.p95_s >= latency.p50_s);
}

#[test]
fn cancel_stops_the_source_and_drains_what_was_emitted() {
    let _shared = shared();
    let cancel = Arc::new(AtomicBool::new(false));
    let config = RuntimeConfig {
        cancel: Some(Arc::clone(&cancel)),
        ..RuntimeConfig::default()
    };
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut ids = Vec::new();
        // An endless source: only the cancel flag can end this run.
        let endless = (0_usize..).map(|i| Envelope::new(format!("m{i}"), "", i));
        let report = Pipeline::new(config)
            .source(endless)
            .stage("a", |x: usize| Ok::<_, StageError>(x))
            .stage("b", |x: usize| Ok::<_, StageError>(x))
            .sink("reporter", |e: Envelope<usize>| {
                ids.push(e.id);
                if ids.len() == 10 {
                    cancel.store(true, Ordering::SeqCst);
                }
                std::thread::sleep(Duration::from_millis(1));
            })
            .wait();
        let _ = done_tx.send((report, ids));
    });
    let (report, mut ids) = done_rx
        .recv_timeout(Duration::from_secs(10))
        .unwrap_or_else(|_| panic!("the cancelled run did not end"));
    assert!(report.cancelled);
    // When the flag went up, at most `bound` items were alive and 9 were done; the source
    // may have been past its check for one more.
    let bound = alive_bound(&[2, 2, 2], &[1, 1]);
    let emitted = report.items as usize;
    assert!(
        (10..=10 + bound).contains(&emitted),
        "emitted {emitted} (bound {bound})"
    );
    ids.sort_unstable();
    assert_eq!(ids, (0..emitted as u64).collect::<Vec<_>>());
    assert_eq!(report.done as usize, emitted);
    assert_eq!(report.lost, 0);
}

#[test]
fn report_round_trips_through_json_and_tables_every_stage() {
    let _shared = shared();
    let run = Pipeline::new(RuntimeConfig {
        jobs: Some(3),
        ..RuntimeConfig::default()
    })
    .source(items(12))
    .stage(StageSpec::new("load").workers(2), |x: usize| {
        Ok::<_, StageError>(x)
    })
    .stage(StageSpec::new("transform").workers(3), |x: usize| {
        if x == 4 {
            Err(StageError::msg("bad item"))
        } else {
            Ok(x * 2)
        }
    })
    .stage("check", |x: usize| Ok(x + 1))
    .sink("reporter", |_e: Envelope<usize>| {});
    let live = run.metrics();
    assert_eq!(
        live.progress().total,
        Some(12),
        "a Map over a Range has an exact size hint"
    );
    let report = run.wait();
    let progress = live.progress();
    assert_eq!((progress.done, progress.failed, progress.alive), (12, 1, 0));
    assert!(progress.stages.iter().all(|s| s.in_flight == 0));

    let json = serde_json::to_string_pretty(&report).unwrap_or_default();
    let back: RunReport = serde_json::from_str(&json).unwrap_or_else(|e| panic!("{e}: {json}"));
    assert_eq!(back, report);
    let value: serde_json::Value = serde_json::from_str(&json).unwrap_or_default();
    let names: Vec<&str> = value["stages"]
        .as_array()
        .map(|a| a.iter().filter_map(|s| s["name"].as_str()).collect())
        .unwrap_or_default();
    assert_eq!(names, ["source", "load", "transform", "check", "reporter"]);
    let kinds: Vec<&str> = value["stages"]
        .as_array()
        .map(|a| a.iter().filter_map(|s| s["kind"].as_str()).collect())
        .unwrap_or_default();
    assert_eq!(kinds, ["source", "stage", "stage", "stage", "sink"]);
    assert_eq!(value["failures"][0]["failure"]["stage"], "transform");
    // jobs = 3 over requests 2 + 3 + 1 leaves 1 + 1 + 1.
    let workers: Vec<u64> = value["stages"]
        .as_array()
        .map(|a| a.iter().filter_map(|s| s["workers"].as_u64()).collect())
        .unwrap_or_default();
    assert_eq!(workers, [1, 1, 1, 1, 1]);

    let table = report.table();
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 1 + 5);
    for (line, name) in lines[1..].iter().zip(&names) {
        assert!(line.starts_with(name), "{line:?} should start with {name}");
    }
    let text = report.to_string();
    assert!(text.contains("12 items (11 ok, 1 failed)"), "{text}");
}

#[test]
fn chrome_trace_has_a_span_per_stage_and_item() {
    let _alone = TRACING.write().unwrap_or_else(PoisonError::into_inner);
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("tempdir: {e}"));
    let path = dir.path().join("trace.json");
    let options = TracingOptions {
        format: LogFormat::Json,
        filter: Some("error".into()),
        chrome_trace: Some(path.clone()),
    };
    let (dispatch, guard) = build_subscriber(&options).unwrap_or_else(|e| panic!("{e}"));
    let started = Instant::now();
    tracing::dispatcher::with_default(&dispatch, || {
        Pipeline::new(RuntimeConfig::default())
            .source(items(3))
            .stage(StageSpec::new("load").workers(2), |x: usize| {
                if x == 1 {
                    Err(StageError::msg("unreadable"))
                } else {
                    Ok(x)
                }
            })
            .sink("reporter", |_e: Envelope<usize>| {})
            .wait()
    });
    drop(guard);
    assert!(started.elapsed() < Duration::from_secs(5));
    let text = std::fs::read_to_string(&path).unwrap_or_default();
    let events: Vec<serde_json::Value> = serde_json::from_str(&text).unwrap_or_default();
    let spans: HashSet<(String, String)> = events
        .iter()
        .filter(|e| e["name"] == "stage" && e["ph"] == "B")
        .map(|e| {
            let arg = |k: &str| e["args"][k].as_str().unwrap_or("?").to_owned();
            (arg("stage"), arg("mesh"))
        })
        .collect();
    for i in 0..3 {
        let mesh = format!("mesh{i:03}");
        assert!(
            spans.contains(&("reporter".into(), mesh.clone())),
            "{spans:?}"
        );
        assert!(spans.contains(&("load".into(), mesh)), "{spans:?}");
    }
    let warned = events
        .iter()
        .any(|e| e["args"]["reason"] == "unreadable" && e["args"]["message"] == "item failed");
    assert!(warned, "no failure warning in the trace: {text}");
}
