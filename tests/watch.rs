//! `diffsym watch` as users run it: the built binary on a temp folder, files dropped while it
//! runs (some written slowly), killed with SIGKILL and restarted, stopped with SIGTERM; the
//! journal, the outputs and the HTTP endpoints checked from outside.

use std::collections::HashMap;
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// GET over plain HTTP/1.1 to 127.0.0.1: (status code, body).
fn get(port: u16, path: &str) -> Option<(u16, String)> {
    let mut stream = TcpStream::connect(("127.0.0.1", port)).ok()?;
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .ok()?;
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"
    )
    .ok()?;
    let mut response = String::new();
    stream.read_to_string(&mut response).ok()?;
    let (head, body) = response.split_once("\r\n\r\n")?;
    let code = head.split_whitespace().nth(1)?.parse().ok()?;
    Some((code, body.to_owned()))
}

fn status(port: u16) -> Value {
    let (code, body) = get(port, "/status").expect("/status answers");
    assert_eq!(code, 200);
    serde_json::from_str(&body).expect("/status is JSON")
}

struct Daemon {
    child: Child,
    port: u16,
}

impl Daemon {
    fn start(dir: &Path, out: &Path, k: usize) -> Daemon {
        let port = free_port();
        let child = Command::new(env!("CARGO_BIN_EXE_diffsym"))
            .args(["watch"])
            .arg(dir)
            .arg("--out")
            .arg(out)
            .args(["--listen", &format!("127.0.0.1:{port}")])
            .args(["-k", &k.to_string(), "--no-cache", "--refine", "0"])
            .args(["--settle-ms", "400", "--rescan-ms", "1000"])
            .env("RUST_LOG", "error")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("diffsym watch starts");
        let daemon = Daemon { child, port };
        let deadline = Instant::now() + Duration::from_secs(20);
        while get(port, "/healthz").is_none() {
            assert!(
                Instant::now() < deadline,
                "the daemon never answered /healthz"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        daemon
    }

    fn kill9(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }

    /// SIGTERM, then the exit status.
    fn terminate(mut self) -> std::process::ExitStatus {
        let pid = self.child.id().to_string();
        assert!(
            Command::new("kill")
                .args(["-TERM", &pid])
                .status()
                .unwrap()
                .success()
        );
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            assert!(Instant::now() < deadline, "SIGTERM did not stop the daemon");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn rss_kib(&self) -> u64 {
        let text = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).unwrap();
        text.lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.split_whitespace().next()?.parse().ok())
            .unwrap()
    }
}

/// Per file path: the seqs of its accepted records and the outcomes of its finished ones.
type JournalByPath = HashMap<String, (Vec<u64>, Vec<Value>)>;

/// The journal's records per path: (accepted seqs, finished outcomes), and unfinished seqs.
fn journal(out: &Path) -> (JournalByPath, Vec<u64>) {
    let text = std::fs::read_to_string(out.join("journal.jsonl")).unwrap_or_default();
    let mut by_path = JournalByPath::new();
    let mut path_of: HashMap<u64, String> = HashMap::new();
    for line in text.lines() {
        let Ok(record) = serde_json::from_str::<Value>(line) else {
            continue;
        };
        let seq = record["seq"].as_u64().unwrap();
        match record["event"].as_str().unwrap() {
            "accepted" => {
                let path = record["path"].as_str().unwrap().to_owned();
                path_of.insert(seq, path.clone());
                by_path.entry(path).or_default().0.push(seq);
            }
            _ => {
                let path = path_of
                    .remove(&seq)
                    .expect("finished after its accepted record");
                by_path
                    .entry(path)
                    .or_default()
                    .1
                    .push(record["outcome"].clone());
            }
        }
    }
    (by_path, path_of.into_keys().collect())
}

fn wait_until(what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + limit;
    while !done() {
        assert!(Instant::now() < deadline, "timed out waiting until {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn file_name(path: &str) -> String {
    Path::new(path)
        .file_name()
        .unwrap()
        .to_string_lossy()
        .into_owned()
}

fn write_off(path: &Path, positions: &[[f64; 3]], triangles: &[[u32; 3]]) {
    let mut text = format!("OFF\n{} {} 0\n", positions.len(), triangles.len());
    for p in positions {
        text += &format!("{} {} {}\n", p[0], p[1], p[2]);
    }
    for t in triangles {
        text += &format!("3 {} {} {}\n", t[0], t[1], t[2]);
    }
    std::fs::write(path, text).unwrap();
}

#[test]
fn a_kill_9_and_restart_finish_every_file_exactly_once_and_sigterm_drains() {
    let Some(data) = diffsym_loader::shared_data_dir() else {
        println!("skipped: no shared data ($DIFFSYM_DATA)");
        return;
    };
    let camel: Vec<PathBuf> = (1..=10)
        .map(|i| data.join(format!("camel/camel-gallop-{i:02}.off")))
        .filter(|p| p.exists())
        .collect();
    if camel.len() < 5 {
        println!("skipped: fewer than 5 camel meshes in {}", data.display());
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let (dir, out) = (tmp.path().join("in"), tmp.path().join("out"));
    std::fs::create_dir_all(dir.join("sub")).unwrap();
    let bytes: Vec<Vec<u8>> = camel.iter().map(|p| std::fs::read(p).unwrap()).collect();
    let variant = |i: usize| {
        let mut b = bytes[i % bytes.len()].clone();
        b.extend_from_slice(format!("# variant {i}\n").as_bytes());
        b
    };
    let mut good: Vec<String> = Vec::new();
    let mut bad: Vec<String> = Vec::new();
    // Present before the start: found by the first scan.
    for i in 0..6 {
        std::fs::write(dir.join(format!("good-{i:02}.off")), variant(i)).unwrap();
        good.push(format!("good-{i:02}.off"));
    }
    std::fs::write(dir.join("empty.off"), b"").unwrap();
    bad.push("empty.off".into());
    let daemon = Daemon::start(&dir, &out, 20);
    // Dropped while it runs: events.
    for i in 6..18 {
        let name = format!("good-{i:02}.off");
        let path = if i % 3 == 0 {
            dir.join("sub").join(&name)
        } else {
            dir.join(&name)
        };
        std::fs::write(path, variant(i)).unwrap();
        good.push(name);
    }
    for i in 0..3 {
        let b = &bytes[i];
        std::fs::write(dir.join(format!("truncated-{i}.off")), &b[..b.len() / 3]).unwrap();
        bad.push(format!("truncated-{i}.off"));
        let noise: Vec<u8> = (0..4000u32)
            .map(|j| (j.wrapping_mul(2_654_435_761).wrapping_add(i as u32 * 97) >> 13) as u8)
            .collect();
        let ext = ["ply", "obj", "off"][i];
        std::fs::write(dir.join(format!("noise-{i}.{ext}")), noise).unwrap();
        bad.push(format!("noise-{i}.{ext}"));
    }
    std::fs::write(dir.join("empty.ply"), b"").unwrap();
    bad.push("empty.ply".into());
    // Odd but loadable files: they end with results or a recorded error, once.
    let mut odd: Vec<String> = Vec::new();
    for name in ["cat_partial.off", "horse_partial_hole.off"] {
        let source = data.join("bad").join(name);
        if source.exists() {
            std::fs::copy(&source, dir.join(name)).unwrap();
            odd.push(name.into());
        }
    }
    // Written slowly, in chunks with pauses shorter than the settle window.
    let slow: Vec<(PathBuf, Vec<u8>)> = (18..21)
        .map(|i| (dir.join(format!("slow-{i}.off")), variant(i)))
        .collect();
    good.extend(slow.iter().map(|(p, _)| file_name(&p.to_string_lossy())));
    let writer = std::thread::spawn(move || {
        for (path, bytes) in slow {
            let mut file = std::fs::File::create(&path).unwrap();
            for chunk in bytes.chunks(bytes.len() / 8 + 1) {
                file.write_all(chunk).unwrap();
                file.flush().unwrap();
                std::thread::sleep(Duration::from_millis(120));
            }
        }
    });
    let total = good.len() + bad.len() + odd.len();
    assert!(total >= 30, "{total} files");

    // Kill -9 part-way.
    wait_until("5 meshes are done", Duration::from_secs(60), || {
        status(daemon.port)["done"].as_u64().unwrap() >= 5
    });
    daemon.kill9();
    writer.join().unwrap();
    let (before, _) = journal(&out);
    let finished_before = before.values().filter(|v| !v.1.is_empty()).count();
    assert!(
        finished_before < total,
        "the kill came too late to test anything"
    );

    // Restart: the unfinished ones are re-queued, the rest found by the scan.
    let daemon = Daemon::start(&dir, &out, 20);
    wait_until("every file is finished", Duration::from_secs(120), || {
        let (by_path, unfinished) = journal(&out);
        unfinished.is_empty() && by_path.values().filter(|v| !v.1.is_empty()).count() >= total
    });
    // Same bytes under another name: results copied, not recomputed.
    std::fs::write(dir.join("copy-of-good-01.off"), variant(1)).unwrap();
    wait_until("the copy is finished", Duration::from_secs(30), || {
        journal(&out)
            .0
            .keys()
            .any(|p| p.ends_with("copy-of-good-01.off"))
            && journal(&out).1.is_empty()
    });

    let (by_path, unfinished) = journal(&out);
    assert!(unfinished.is_empty());
    let by_name: JournalByPath = by_path
        .into_iter()
        .map(|(p, v)| (file_name(&p), v))
        .collect();
    assert_eq!(by_name.len(), total + 1, "{:?}", by_name.keys());
    for (name, (accepted, finished)) in &by_name {
        assert_eq!(accepted.len(), 1, "{name} accepted {accepted:?}");
        assert_eq!(finished.len(), 1, "{name} finished {finished:?}");
    }
    for name in &good {
        let outcome = &by_name[name].1[0];
        assert!(
            ["done", "cached"].contains(&outcome["status"].as_str().unwrap()),
            "{name}: {outcome}"
        );
    }
    let copy = &by_name["copy-of-good-01.off"].1[0];
    assert_eq!(copy["status"], "duplicate", "{copy}");
    for name in good.iter().chain(["copy-of-good-01.off".to_owned()].iter()) {
        let id = if out.join(name).exists() {
            name.clone()
        } else {
            format!("sub__{name}")
        };
        let summary: Value =
            serde_json::from_slice(&std::fs::read(out.join(&id).join("summary.json")).unwrap())
                .unwrap_or_else(|e| panic!("{id}: {e}"));
        assert_eq!(summary["eigenvalues"].as_array().unwrap().len(), 20, "{id}");
        assert_eq!(summary["id"], id.as_str());
    }
    let status = status(daemon.port);
    let listed: Vec<String> = status["failures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| file_name(f["path"].as_str().unwrap()))
        .collect();
    for name in &bad {
        let outcome = &by_name[name].1[0];
        assert_eq!(outcome["status"], "failed", "{name}: {outcome}");
        assert!(!outcome["reason"].as_str().unwrap().is_empty());
        assert!(
            listed.contains(name),
            "{name} missing from /status failures"
        );
    }
    for name in &odd {
        assert_eq!(by_name[name].1.len(), 1, "{name}");
    }
    assert!(status["failed"].as_u64().unwrap() >= bad.len() as u64);
    assert_eq!(status["queued"], 0);
    assert_eq!(status["in_flight"], 0);
    assert!(status["pipeline"]["stages"].as_array().unwrap().len() >= 4);

    assert_eq!(get(daemon.port, "/healthz"), Some((200, "ok".into())));
    let (code, metrics) = get(daemon.port, "/metrics").unwrap();
    assert_eq!(code, 200);
    for needle in [
        "# TYPE diffsym_stage_latency_seconds histogram",
        "diffsym_stage_latency_seconds_bucket{stage=\"eigen\",le=\"+Inf\"}",
        "diffsym_stage_latency_seconds_sum{stage=\"eigen\"}",
        "diffsym_stage_latency_seconds_count{stage=\"eigen\"}",
        "diffsym_stage_items_in_total{stage=\"load\"}",
        "diffsym_watch_files_total{outcome=\"failed\"}",
    ] {
        assert!(
            metrics.contains(needle),
            "/metrics lacks {needle}:\n{metrics}"
        );
    }
    let exit = daemon.terminate();
    assert!(exit.success(), "SIGTERM exit: {exit:?}");
    let leftovers: Vec<_> = walkdir::WalkDir::new(&out)
        .into_iter()
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "half-written files: {leftovers:?}");
}

/// Seconds the soak's 400 meshes may take: a bound against a stall, not a benchmark.
/// Measured: 40 s before the search's sign-flip seeds, 59 s with them on a quiet 2-core
/// machine, 65 s beside another job, 120 s beside two (a release build and a table-1 run).
const SOAK_STALL_SECONDS: u64 = 300;

#[test]
fn a_soak_of_hundreds_of_tiny_meshes_keeps_memory_flat() {
    let tmp = tempfile::tempdir().unwrap();
    let (dir, out) = (tmp.path().join("in"), tmp.path().join("out"));
    std::fs::create_dir_all(&dir).unwrap();
    let (positions, triangles) = diffsym_loader::procedural::icosphere(2);
    let drop_meshes = |range: std::ops::Range<usize>| {
        for i in range {
            let stretch = 1.0 + 0.002 * i as f64;
            let moved: Vec<[f64; 3]> = positions
                .iter()
                .map(|p| [p[0] * stretch, p[1], p[2] / stretch])
                .collect();
            let staging = dir.join(format!(".tiny-{i:04}.off"));
            write_off(&staging, &moved, &triangles);
            std::fs::rename(&staging, dir.join(format!("tiny-{i:04}.off"))).unwrap();
        }
    };
    let finished = |out: &Path| {
        let (by_path, unfinished) = journal(out);
        (
            by_path.values().filter(|v| !v.1.is_empty()).count(),
            unfinished.len(),
        )
    };
    let start = Instant::now();
    let daemon = Daemon::start(&dir, &out, 10);
    drop_meshes(0..100);
    wait_until(
        "the first 100 are finished",
        Duration::from_secs(SOAK_STALL_SECONDS),
        || finished(&out) == (100, 0),
    );
    let rss_start = daemon.rss_kib();
    drop_meshes(100..400);
    wait_until(
        "all 400 are finished",
        Duration::from_secs(SOAK_STALL_SECONDS),
        || finished(&out) == (400, 0),
    );
    let rss_end = daemon.rss_kib();
    let seconds = start.elapsed().as_secs_f64();
    println!(
        "soak: 400 meshes in {seconds:.1} s; RSS after 100: {rss_start} KiB, after 400: {rss_end} KiB"
    );
    let status = status(daemon.port);
    assert_eq!(
        status["done"].as_u64().unwrap() + status["failed"].as_u64().unwrap(),
        400,
        "{status}"
    );
    assert!(
        rss_end <= rss_start + 16 * 1024,
        "RSS grew from {rss_start} to {rss_end} KiB over 300 meshes"
    );
    assert!(
        seconds <= SOAK_STALL_SECONDS as f64,
        "soak took {seconds:.1} s"
    );
    assert!(daemon.terminate().success());
}
