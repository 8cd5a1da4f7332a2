//! The `diffsym` command line.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use std::io::IsTerminal;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use diffsym::cache::{EigenbasisCache, write_atomically};
use diffsym::pipeline::{
    MeshOutcome, MeshStatus, ReportOptions, RunOptions, StageWorkers, write_run_table,
};
use diffsym::runtime::{DEFAULT_CAPACITY, TracingOptions, init_tracing};
use diffsym::spectrum::{Spectrum, compute_spectrum};
use diffsym_eigensolver::EigenParams;
use diffsym_loader::{Mesh, load_mesh, procedural};
use faer::Par;

/// Intrinsic symmetries of non-rigid shapes under the diffusion metric.
#[derive(Parser)]
#[command(name = "diffsym", version, about)]
struct Cli {
    /// Log format on stderr (filter with RUST_LOG, e.g. RUST_LOG=diffsym=debug).
    #[arg(long, value_enum, default_value_t = LogFormat::Human, global = true)]
    log_format: LogFormat,
    /// Write a Chrome/Perfetto trace of every stage span to FILE (open in ui.perfetto.dev).
    #[arg(long, value_name = "FILE", global = true)]
    trace_chrome: Option<PathBuf>,
    /// Threads inside one mesh's numerics (`eigen`, `demo`). Default 1: on a quiet 2-core
    /// machine two threads gained under 10 %, on a shared one they lost up to 7× to spinning
    /// workers. `run` gets its parallelism from several meshes at once instead.
    #[arg(long, global = true, default_value_t = 1)]
    threads: usize,
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum LogFormat {
    Human,
    Json,
}

#[derive(Subcommand)]
enum Command {
    /// Load meshes and print what cleaning found (topology, components, dropped elements).
    Inspect {
        /// Mesh files (.ply, .obj, .off).
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Print the reports as JSON (one array).
        #[arg(long)]
        json: bool,
    },
    /// Compute the k smallest Laplace-Beltrami eigenpairs of a mesh and print them with residuals.
    Eigen {
        /// Mesh file.
        file: PathBuf,
        #[command(flatten)]
        eigen: EigenOptions,
        /// Also write L and A as Matrix Market files (`<stem>.L.mtx`, `<stem>.A.mtx`) here.
        #[arg(long, value_name = "DIR")]
        export_operators: Option<PathBuf>,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Stream meshes (files, folders walked recursively, or `-` for paths on stdin) through
    /// the pipeline, writing OUT/<mesh-id>/summary.json and OUT/run.arrow.
    Run {
        /// Mesh files, folders, or `-`.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        eigen: EigenOptions,
        #[command(flatten)]
        coarse: CoarseOptions,
        #[command(flatten)]
        report: ReportFlags,
        /// Recompute meshes whose outputs already exist for the same content and parameters.
        #[arg(long)]
        force: bool,
        /// Worker threads per stage, e.g. `--workers eigen=2,load=1` (stages: load,
        /// laplacian, eigen; default: 1 each, eigen one per core).
        #[arg(long, value_name = "STAGE=N,...")]
        workers: Option<String>,
        /// Input-channel capacity of every stage.
        #[arg(long, default_value_t = DEFAULT_CAPACITY)]
        queue: usize,
        /// Cap on worker threads in total.
        #[arg(long)]
        jobs: Option<usize>,
        /// Also write the per-stage metrics as JSON to FILE.
        #[arg(long, value_name = "FILE")]
        metrics: Option<PathBuf>,
    },
    /// Watch a folder (recursively) and stream every new or changed mesh through the run
    /// pipeline into OUT, journaled in OUT/journal.jsonl; HTTP /healthz, /status, /metrics.
    Watch {
        /// The folder to watch.
        dir: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// HTTP address of the endpoints (loopback by default).
        #[arg(long, default_value = "127.0.0.1:9187")]
        listen: std::net::SocketAddr,
        #[command(flatten)]
        eigen: EigenOptions,
        #[command(flatten)]
        coarse: CoarseOptions,
        #[command(flatten)]
        report: ReportFlags,
        /// A file is read once its size and mtime are unchanged for this many milliseconds.
        #[arg(long, default_value_t = 1000)]
        settle_ms: u64,
        /// Milliseconds between full rescans of DIR (a complement to file-system events).
        #[arg(long, default_value_t = 30_000)]
        rescan_ms: u64,
        /// Worker threads per stage, as for `run`.
        #[arg(long, value_name = "STAGE=N,...")]
        workers: Option<String>,
        /// Cap on worker threads in total.
        #[arg(long)]
        jobs: Option<usize>,
    },
    /// Score symmetry maps against ground truth: d_C (eq. 23), the Princeton error curve
    /// (eval.csv, curves.csv), the correspondence rate; per mesh and aggregated.
    Eval(diffsym::evaluate::EvalArgs),
    /// Add topological noise (glued contacts, one-sided re-triangulation) to a mesh and write
    /// it as OFF with a vertex map, so ground truth carries over: OUT, OUT_map.txt,
    /// OUT_sym.txt (with --truth), OUT_perturb.json.
    Perturb(PerturbOptions),
    /// Run every stage on the built-in demo figure (a shape with a known reflection).
    Demo {
        /// Where to write the demo mesh and its summary.
        #[arg(long, default_value = "diffsym-demo")]
        out: PathBuf,
        #[command(flatten)]
        eigen: EigenOptions,
    },
}

#[derive(clap::Args)]
struct EigenOptions {
    /// Number of eigenpairs, counting the constant one.
    #[arg(short = 'k', long = "eigenpairs", default_value_t = 100)]
    k: usize,
    /// Shift σ of the factorised matrix L − σA (negative).
    #[arg(long, default_value_t = EigenParams::default().shift, allow_hyphen_values = true)]
    shift: f64,
    /// Eigenbasis cache folder (default: $DIFFSYM_CACHE, else the user cache dir).
    #[arg(long, value_name = "DIR")]
    cache: Option<PathBuf>,
    /// Do not read or write the eigenbasis cache.
    #[arg(long)]
    no_cache: bool,
}

#[derive(clap::Args)]
struct CoarseOptions {
    /// Metric of the symmetry search and of GMDS on the samples: diffusion distance (eq. 4) or
    /// surface geodesics (heat method).
    #[arg(long, value_enum, default_value_t = Metric::Diffusion)]
    metric: Metric,
    /// Diffusion times t (unit-area mesh), comma-separated; several are combined.
    #[arg(long = "t", value_delimiter = ',', value_name = "T,...")]
    times: Vec<f64>,
    /// How many of the best non-identity symmetries GMDS refines into dense maps; 0: the
    /// coarse symmetries only (no dense maps, pictures or symmetry space).
    #[arg(long, default_value_t = diffsym::pipeline::DEFAULT_REFINE)]
    refine: usize,
    /// How many of the best non-identity symmetries GMDS screens (its coarse level and the
    /// functional residual) to choose the ones it refines; at least `--refine` are. When the
    /// triangulation confirms none of the refined maps, twice as many are screened and up to
    /// `--refine` more refined.
    #[arg(long, default_value_t = diffsym::pipeline::DEFAULT_SCREEN)]
    screen: usize,
    /// Stress of GMDS (eq. 22): l2 (the paper's experiments) or linf (by reweighting).
    #[arg(long, default_value = "l2", value_parser = parse_norm)]
    gmds_norm: diffsym_gmds::StressNorm,
}

fn parse_norm(text: &str) -> Result<diffsym_gmds::StressNorm, String> {
    text.parse()
}

#[derive(clap::Args)]
struct ReportFlags {
    /// ε of the symmetry space (sec. 3.3), relative to the representatives' diameter;
    /// several, comma-separated, make the sweep of fig. 6 (one panel of symmetry-space.png
    /// each, at exactly that ε). Default: one space at 0.3, doubled until 150 maps fit.
    #[arg(long = "space-epsilon", value_delimiter = ',', value_name = "EPS,...", value_parser = parse_epsilon)]
    space_epsilons: Vec<f64>,
    /// The shared data folder whose ground truth (found by each mesh's name, as `eval` finds
    /// it) the reflection planes are measured against (default: $DIFFSYM_DATA, else
    /// ../shared/data above the working directory; none found: no angles).
    #[arg(long, value_name = "DIR")]
    data: Option<PathBuf>,
}

fn parse_epsilon(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(e) if e.is_finite() && e > 0.0 => Ok(e),
        _ => Err(format!("{text:?} is not a positive number")),
    }
}

impl ReportFlags {
    fn options(&self) -> ReportOptions {
        let options = ReportOptions {
            data: diffsym::evaluate::data_folder(self.data.clone()),
            ..Default::default()
        };
        if self.space_epsilons.is_empty() {
            options
        } else {
            options.with_space_epsilons(&self.space_epsilons)
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum Metric {
    Diffusion,
    Geodesic,
}

impl CoarseOptions {
    fn gmds(&self) -> diffsym_gmds::GmdsParams {
        diffsym_gmds::GmdsParams {
            norm: self.gmds_norm,
            ..Default::default()
        }
    }

    fn params(&self) -> diffsym_search::coarse::CoarseParams {
        let mut params = diffsym_search::coarse::CoarseParams {
            metric: match self.metric {
                Metric::Diffusion => diffsym_distance::MetricKind::Diffusion,
                Metric::Geodesic => diffsym_distance::MetricKind::Geodesic,
            },
            ..Default::default()
        };
        if !self.times.is_empty() {
            params.diffusion.times = self.times.clone();
        }
        params
    }
}

impl EigenOptions {
    fn params(&self) -> EigenParams {
        EigenParams {
            count: self.k,
            shift: self.shift,
            ..Default::default()
        }
    }

    fn cache(&self) -> Option<EigenbasisCache> {
        if self.no_cache {
            return None;
        }
        self.cache
            .clone()
            .or_else(default_cache_dir)
            .map(EigenbasisCache::new)
    }
}

/// `$DIFFSYM_CACHE`, else `$XDG_CACHE_HOME/diffsym`, else `$HOME/.cache/diffsym`.
fn default_cache_dir() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("DIFFSYM_CACHE") {
        return Some(dir.into());
    }
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    Some(base.join("diffsym"))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let tracing = TracingOptions {
        format: match cli.log_format {
            LogFormat::Human => diffsym::runtime::LogFormat::Human,
            LogFormat::Json => diffsym::runtime::LogFormat::Json,
        },
        filter: None,
        chrome_trace: cli.trace_chrome.clone(),
    };
    let _tracing_guard = match init_tracing(&tracing) {
        Ok(guard) => guard,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let threads = cli.threads;
    let par = if threads > 1 {
        Par::rayon(threads)
    } else {
        Par::Seq
    };
    let result = match cli.command {
        Command::Inspect { files, json } => inspect(&files, json),
        Command::Eigen {
            file,
            eigen,
            export_operators,
            json,
        } => eigen_command(&file, &eigen, export_operators.as_deref(), json, par),
        Command::Run {
            inputs,
            out,
            eigen,
            coarse,
            report,
            force,
            workers,
            queue,
            jobs,
            metrics,
        } => run_command(
            inputs,
            out,
            (&eigen, &coarse, &report),
            force,
            workers.as_deref(),
            queue,
            jobs,
            metrics.as_deref(),
        ),
        Command::Demo { out, eigen } => demo(&out, &eigen, par),
        Command::Perturb(options) => perturb_command(&options),
        Command::Eval(args) => eval_command(&args, par),
        Command::Watch {
            dir,
            out,
            listen,
            eigen,
            coarse,
            report,
            settle_ms,
            rescan_ms,
            workers,
            jobs,
        } => parse_workers(workers.as_deref()).and_then(|workers| {
            let run = RunOptions {
                inputs: Vec::new(),
                out,
                eigen: eigen.params(),
                coarse: coarse.params(),
                gmds: coarse.gmds(),
                refine: coarse.refine,
                screen: coarse.screen,
                cache: eigen.cache(),
                force: false,
                workers,
                queue: DEFAULT_CAPACITY,
                jobs,
                cancel: None,
                report: report.options(),
            };
            diffsym::watch::watch(diffsym::watch::WatchOptions {
                dir,
                run,
                listen,
                settle: std::time::Duration::from_millis(settle_ms),
                rescan: std::time::Duration::from_millis(rescan_ms),
            })?;
            Ok(ExitCode::SUCCESS)
        }),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// `diffsym eval`: the table (or JSON) on stdout; failure when any mesh failed.
fn eval_command(args: &diffsym::evaluate::EvalArgs, par: Par) -> Result<ExitCode> {
    let report = diffsym::evaluate::run_eval(args, par)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", diffsym::evaluate::render_table(&report));
    }
    Ok(if report.failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn inspect(files: &[PathBuf], json: bool) -> Result<ExitCode> {
    let mut reports = Vec::new();
    let mut failed = 0;
    for file in files {
        match load_mesh(file) {
            Ok(mesh) => {
                if json {
                    reports.push(serde_json::to_value(&mesh.report)?);
                } else {
                    println!("{}", mesh.report);
                }
            }
            Err(e) => {
                failed += 1;
                if json {
                    reports.push(serde_json::json!({ "source": file, "error": e.to_string() }));
                } else {
                    eprintln!("error: {e}");
                }
            }
        }
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&reports)?);
    }
    Ok(if failed > 0 {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

fn eigen_command(
    file: &Path,
    options: &EigenOptions,
    export_operators: Option<&Path>,
    json: bool,
    par: Par,
) -> Result<ExitCode> {
    let mesh = load_mesh(file)?;
    let spectrum = compute_spectrum(&mesh, &options.params(), options.cache().as_ref(), par)
        .with_context(|| format!("{}", file.display()))?;
    if let Some(dir) = export_operators {
        let stem = file
            .file_stem()
            .map_or("mesh".into(), |s| s.to_string_lossy().into_owned());
        export(&spectrum, dir, &stem)?;
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&spectrum_json(&mesh, &spectrum))?
        );
    } else {
        print_spectrum(&mesh, &spectrum);
    }
    Ok(ExitCode::SUCCESS)
}

fn export(spectrum: &Spectrum, dir: &Path, stem: &str) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let ops = &spectrum.operators;
    let stiffness = dir.join(format!("{stem}.L.mtx"));
    write_atomically(&stiffness, |f| {
        ops.write_stiffness_matrix_market(&mut std::io::BufWriter::new(f))
    })
    .with_context(|| format!("writing {}", stiffness.display()))?;
    let mass = dir.join(format!("{stem}.A.mtx"));
    write_atomically(&mass, |f| {
        ops.write_mass_matrix_market(&mut std::io::BufWriter::new(f))
    })
    .with_context(|| format!("writing {}", mass.display()))?;
    Ok(())
}

fn spectrum_json(mesh: &Mesh, spectrum: &Spectrum) -> serde_json::Value {
    let basis = &spectrum.basis;
    serde_json::json!({
        "mesh": mesh.report.source,
        "vertices": mesh.positions.len(),
        "triangles": mesh.triangles.len(),
        "eigenvalues": basis.values,
        "residuals": basis.residuals,
        "orthonormality_error": basis.orthonormality_error,
        "cache": spectrum.cache,
        "laplacian_seconds": spectrum.laplacian_seconds,
        "eigen_seconds": spectrum.eigen_seconds,
        "solver": basis.stats,
        "negative_weight_edges": spectrum.operators.negative_weight_edges,
    })
}

fn print_spectrum(mesh: &Mesh, spectrum: &Spectrum) {
    let basis = &spectrum.basis;
    println!(
        "{}: {} vertices, {} triangles (cleaned), {} eigenpairs",
        mesh.report.source.display(),
        mesh.positions.len(),
        mesh.triangles.len(),
        basis.values.len()
    );
    println!("{:>5}  {:>22}  {:>10}", "i", "eigenvalue", "residual");
    for (i, (value, residual)) in basis.values.iter().zip(&basis.residuals).enumerate() {
        println!("{i:>5}  {value:>22.15e}  {residual:>10.2e}");
    }
    let worst = basis.residuals.iter().cloned().fold(0.0, f64::max);
    println!(
        "worst residual {worst:.2e}, orthonormality error {:.2e}, cache {:?}",
        basis.orthonormality_error, spectrum.cache
    );
    let s = &basis.stats;
    println!(
        "laplacian {:.3} s, eigensolve {:.3} s (factor {:.3} s, {} solves, {} restarts)",
        spectrum.laplacian_seconds, spectrum.eigen_seconds, s.factor_seconds, s.solves, s.restarts
    );
}

/// Parses `eigen=2,load=1` over the defaults.
fn parse_workers(text: Option<&str>) -> Result<StageWorkers> {
    let mut workers = StageWorkers::default();
    for part in text
        .unwrap_or("")
        .split(',')
        .filter(|p| !p.trim().is_empty())
    {
        let (stage, count) = part
            .split_once('=')
            .with_context(|| format!("--workers: {part:?} is not STAGE=N"))?;
        let count: usize = count
            .trim()
            .parse()
            .with_context(|| format!("--workers: {count:?} is not a number"))?;
        let slot = match stage.trim() {
            "load" => &mut workers.load,
            "laplacian" => &mut workers.laplacian,
            "eigen" => &mut workers.eigen,
            other => anyhow::bail!("--workers: unknown stage {other:?} (load, laplacian, eigen)"),
        };
        *slot = count.max(1);
    }
    Ok(workers)
}

/// Ctrl-C once: stop taking meshes and let the ones in flight finish; twice: abort.
fn install_interrupt_handler() -> Arc<AtomicBool> {
    let cancel = Arc::new(AtomicBool::new(false));
    let presses = AtomicUsize::new(0);
    let flag = Arc::clone(&cancel);
    let installed = ctrlc::set_handler(move || {
        if presses.fetch_add(1, Ordering::SeqCst) == 0 {
            eprintln!("\ninterrupted: finishing the meshes in flight (Ctrl-C again to abort)");
            flag.store(true, Ordering::SeqCst);
        } else {
            eprintln!("\naborted");
            std::process::exit(130);
        }
    });
    if let Err(e) = installed {
        tracing::warn!(error = %e, "no Ctrl-C handler: an interrupt stops the run at once");
    }
    cancel
}

#[allow(clippy::too_many_arguments)]
fn run_command(
    inputs: Vec<PathBuf>,
    out: PathBuf,
    (eigen, coarse, report): (&EigenOptions, &CoarseOptions, &ReportFlags),
    force: bool,
    workers: Option<&str>,
    queue: usize,
    jobs: Option<usize>,
    metrics: Option<&Path>,
) -> Result<ExitCode> {
    let options = RunOptions {
        inputs,
        out,
        eigen: eigen.params(),
        coarse: coarse.params(),
        gmds: coarse.gmds(),
        refine: coarse.refine,
        screen: coarse.screen,
        cache: eigen.cache(),
        force,
        workers: parse_workers(workers)?,
        queue,
        jobs,
        cancel: Some(install_interrupt_handler()),
        report: report.options(),
    };
    let terminal = std::io::stderr().is_terminal();
    let bar = indicatif::ProgressBar::hidden();
    if terminal {
        bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} meshes  {msg}  eta {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
    }
    let stop_ticker = AtomicBool::new(false);
    let result = std::thread::scope(|scope| {
        let result = diffsym::pipeline::run(
            &options,
            |outcome| {
                let line = describe(outcome);
                if terminal {
                    bar.inc(1);
                    if matches!(outcome.status, MeshStatus::Failed { .. }) {
                        bar.println(line);
                    }
                } else {
                    println!("{line}");
                }
            },
            |progress| {
                if !terminal {
                    return;
                }
                let (bar, stop) = (&bar, &stop_ticker);
                scope.spawn(move || {
                    while !stop.load(Ordering::Relaxed) {
                        let p = progress();
                        bar.set_length(p.total.unwrap_or(p.emitted).max(p.done));
                        bar.set_position(p.done);
                        let occupancy: Vec<String> = p
                            .stages
                            .iter()
                            .filter(|s| s.in_flight + s.queued > 0)
                            .map(|s| {
                                format!("{} {}/{}+{}", s.name, s.in_flight, s.workers, s.queued)
                            })
                            .collect();
                        bar.set_message(occupancy.join("  "));
                        std::thread::sleep(std::time::Duration::from_millis(200));
                    }
                });
            },
        );
        stop_ticker.store(true, Ordering::Relaxed);
        result
    })?;
    bar.finish_and_clear();
    let table = write_run_table(&options.out, &result.meshes)?;
    let page = diffsym::pipeline::write_run_report(&options.out, &result.meshes, &result.report)?;
    println!("{}", result.report.table());
    if let Some(path) = metrics {
        write_atomically(path, |f| {
            serde_json::to_writer_pretty(std::io::BufWriter::new(f), &result.report)
                .map_err(std::io::Error::other)
        })
        .with_context(|| format!("writing {}", path.display()))?;
    }
    let (mut done, mut cached) = (0, 0);
    for mesh in &result.meshes {
        match mesh.status {
            MeshStatus::Done => done += 1,
            MeshStatus::Cached => cached += 1,
            MeshStatus::Failed { .. } => {}
        }
    }
    let failures: Vec<&MeshOutcome> = result.failures().collect();
    println!(
        "{} meshes: {done} done, {cached} cached (unchanged since an earlier run), {} failed; table {}, report {}",
        result.meshes.len(),
        failures.len(),
        table.display(),
        page.display()
    );
    if !failures.is_empty() {
        eprintln!("failed meshes:");
        for failure in &failures {
            eprintln!("  {}", describe(failure));
        }
    }
    if result.report.cancelled {
        eprintln!(
            "interrupted: the meshes not started were left for the next run (same command resumes)"
        );
        return Ok(ExitCode::from(130));
    }
    Ok(if failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// One line about a finished mesh.
fn describe(outcome: &MeshOutcome) -> String {
    let source = outcome.source.display();
    match (&outcome.status, &outcome.summary) {
        (MeshStatus::Failed { stage, reason }, _) => format!("failed {source} [{stage}]: {reason}"),
        (MeshStatus::Cached, _) => format!("cached {source}"),
        (MeshStatus::Done, Some(summary)) => {
            let seconds: f64 = summary.timings.values().sum();
            format!(
                "done   {source}: {} vertices, {:.2} s",
                summary.report.vertices, seconds
            )
        }
        (MeshStatus::Done, None) => format!("done   {source}"),
    }
}

fn demo(out: &Path, options: &EigenOptions, par: Par) -> Result<ExitCode> {
    let ((positions, triangles), mirror) = procedural::demo_figure(5);
    let input = out.join("input");
    std::fs::create_dir_all(&input).with_context(|| format!("creating {}", input.display()))?;
    let source = input.join("demo-figure.off");
    write_atomically(&source, |f| write_off(f, &positions, &triangles))
        .with_context(|| format!("writing {}", source.display()))?;
    // Every stage, as `diffsym run` runs them.
    let run = RunOptions {
        inputs: vec![source.clone()],
        out: out.to_owned(),
        eigen: options.params(),
        coarse: Default::default(),
        gmds: Default::default(),
        refine: diffsym::pipeline::DEFAULT_REFINE,
        screen: diffsym::pipeline::DEFAULT_SCREEN,
        cache: options.cache(),
        force: true,
        workers: StageWorkers::default(),
        queue: DEFAULT_CAPACITY,
        jobs: None,
        cancel: None,
        report: ReportOptions::default(),
    };
    let result = diffsym::pipeline::run(&run, |_| {}, |_| {})?;
    write_run_table(out, &result.meshes)?;
    let page = diffsym::pipeline::write_run_report(out, &result.meshes, &result.report)?;
    println!("{}", result.report.table());
    let outcome = result
        .meshes
        .first()
        .context("the demo figure did not reach the reporter")?;
    let Some(summary) = &outcome.summary else {
        anyhow::bail!("the demo figure failed: {}", describe(outcome));
    };
    // The checks only a shape with a known mirror allows.
    let mesh = load_mesh(&source)?;
    let spectrum = compute_spectrum(&mesh, &options.params(), options.cache().as_ref(), par)?;
    print_spectrum(&mesh, &spectrum);
    // The known reflection must map every eigenfunction to ± itself (simple eigenvalues).
    let phi = &spectrum.basis.vectors;
    let worst_parity = (1..phi.ncols().min(20))
        .map(|j| {
            let even: f64 = (0..phi.nrows())
                .map(|i| (phi[(i, j)] - phi[(mirror[i] as usize, j)]).abs())
                .fold(0.0, f64::max);
            let odd: f64 = (0..phi.nrows())
                .map(|i| (phi[(i, j)] + phi[(mirror[i] as usize, j)]).abs())
                .fold(0.0, f64::max);
            even.min(odd) / phi.col(j).norm_max()
        })
        .fold(0.0, f64::max);
    println!(
        "known reflection: eigenfunctions 1-19 are even or odd under it to {worst_parity:.1e} (relative)"
    );
    let scale = spectrum.operators.input_area.sqrt();
    let distance = |p: [f64; 3], q: [f64; 3]| {
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    let mut symmetries = Vec::new();
    for symmetry in &summary.symmetries {
        // Mean distance of the coarse images from the true mirror images, over √area.
        let coarse_error = symmetry
            .pairs
            .iter()
            .map(|&[v, image]| {
                distance(
                    mesh.positions[image as usize],
                    mesh.positions[mirror[v as usize] as usize],
                ) / scale
            })
            .sum::<f64>()
            / symmetry.pairs.len().max(1) as f64;
        println!(
            "symmetry {}: {:<10} distortion {:.4}  coarse images {:.3}·√area from the true mirror images{}",
            symmetry.id,
            symmetry.kind,
            symmetry.distortion,
            coarse_error,
            symmetry.gmds.as_ref().map_or(String::new(), |g| format!(
                "; GMDS stress {:.2e} -> {:.2e}, involution {:.3}",
                g.stress_before, g.stress_after, g.involution
            ))
        );
        symmetries.push(serde_json::json!({
            "id": symmetry.id,
            "kind": symmetry.kind,
            "coarse_mirror_error": coarse_error,
        }));
    }
    // The dense map of the best non-identity symmetry, read back from best.corr: each
    // vertex's image against its true mirror image.
    let corr = out.join(&outcome.id).join("best.corr");
    let text =
        std::fs::read_to_string(&corr).with_context(|| format!("reading {}", corr.display()))?;
    let mut total = 0.0;
    for (v, line) in text.lines().enumerate() {
        let fields: Vec<f64> = line
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()
            .with_context(|| format!("{}:{}", corr.display(), v + 1))?;
        let [face, u, w1, w2] = fields[..] else {
            anyhow::bail!("{}:{}: expected 4 fields", corr.display(), v + 1);
        };
        let t = mesh.triangles[face as usize - 1];
        let weights = [u, w1, w2];
        let image: [f64; 3] = std::array::from_fn(|k| {
            (0..3)
                .map(|c| weights[c] * mesh.positions[t[c] as usize][k])
                .sum()
        });
        total += distance(image, mesh.positions[mirror[v] as usize]) / scale;
    }
    let dense_error = total / mesh.positions.len().max(1) as f64;
    println!(
        "best dense map (best.corr): every vertex's image {dense_error:.4}·√area from its true mirror image on average"
    );
    let check = out.join("demo.json");
    let json = serde_json::json!({
        "mesh": source,
        "reflection_parity_error": worst_parity,
        "dense_mirror_error": dense_error,
        "symmetries": symmetries,
        "cache": summary.eigenbasis.cache,
    });
    write_atomically(&check, |f| {
        serde_json::to_writer_pretty(std::io::BufWriter::new(f), &json)
            .map_err(std::io::Error::other)
    })
    .with_context(|| format!("writing {}", check.display()))?;
    println!(
        "wrote {}, {}/, {} and {}",
        source.display(),
        out.join(&outcome.id).display(),
        check.display(),
        page.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn write_off(
    file: &std::fs::File,
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
) -> std::io::Result<()> {
    use std::io::Write;
    let mut w = std::io::BufWriter::new(file);
    writeln!(w, "OFF\n{} {} 0", positions.len(), triangles.len())?;
    for p in positions {
        writeln!(w, "{:e} {:e} {:e}", p[0], p[1], p[2])?;
    }
    for t in triangles {
        writeln!(w, "3 {} {} {}", t[0], t[1], t[2])?;
    }
    w.flush()
}

#[derive(clap::Args)]
struct PerturbOptions {
    /// The mesh to perturb (.ply, .obj, .off; cleaned like every input).
    input: PathBuf,
    /// The perturbed mesh, `.off`; the map, truth and report are written beside it.
    #[arg(long)]
    out: PathBuf,
    /// Contacts to glue: each removes a patch at both ends and joins them by a handle.
    #[arg(long, default_value_t = diffsym_perturb::ContactParams::default().count)]
    contacts: usize,
    /// Radius of the patch removed at each end of a contact, in units of √area.
    #[arg(long, default_value_t = diffsym_perturb::ContactParams::default().size)]
    contact_size: f64,
    /// Largest distance in space between a contact's ends, in units of √area.
    #[arg(long, default_value_t = diffsym_perturb::ContactParams::default().max_gap)]
    max_gap: f64,
    /// Smallest edge-graph distance between a contact's ends, in units of √area.
    #[arg(long, default_value_t = diffsym_perturb::ContactParams::default().min_detour)]
    min_detour: f64,
    /// Skip contacts that are their own mirror image or another's (needs --truth).
    #[arg(long, requires = "truth")]
    asymmetric: bool,
    /// Also re-triangulate one side of the shape (edge splits and in-plane flips).
    #[arg(long)]
    retriangulate: bool,
    /// The side's axis: x, y, z, pca1 (largest variance) to pca3, or mirror (the direction
    /// the --truth symmetry moves points along). Default: mirror with --truth, else pca1.
    #[arg(long, requires = "retriangulate")]
    side: Option<diffsym_perturb::SideAxis>,
    /// Probability that an edge on the side is split.
    #[arg(long, default_value_t = diffsym_perturb::RetriangulationParams::default().split_probability)]
    split_probability: f64,
    /// Seed of every random choice: the same seed gives the same bytes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Symmetry ground truth of the input (TOSCA .sym, SHREC'16 _sym.txt) to carry over.
    #[arg(long, value_name = "FILE")]
    truth: Option<PathBuf>,
}

/// `diffsym perturb`: writes the perturbed mesh and its companions, prints what was done.
fn perturb_command(options: &PerturbOptions) -> Result<ExitCode> {
    let default_side = if options.truth.is_some() {
        diffsym_perturb::SideAxis::Mirror
    } else {
        diffsym_perturb::SideAxis::Principal(0)
    };
    let params = diffsym_perturb::PerturbParams {
        contacts: diffsym_perturb::ContactParams {
            count: options.contacts,
            size: options.contact_size,
            max_gap: options.max_gap,
            min_detour: options.min_detour,
            asymmetric: options.asymmetric,
            ..Default::default()
        },
        retriangulation: options
            .retriangulate
            .then(|| diffsym_perturb::RetriangulationParams {
                side: options.side.unwrap_or(default_side),
                split_probability: options.split_probability,
            }),
        seed: options.seed,
    };
    let outputs = diffsym_perturb::perturb_file(&diffsym_perturb::FileRequest {
        input: &options.input,
        output: &options.out,
        truth: options.truth.as_deref(),
        params: &params,
    })?;
    let p = &outputs.perturbation;
    println!(
        "{}: {} vertices, {} triangles, euler {} -> {}, {} contacts",
        outputs.mesh.display(),
        p.positions.len(),
        p.triangles.len(),
        outputs.euler_characteristic[0],
        outputs.euler_characteristic[1],
        p.contacts.len()
    );
    for contact in &p.contacts {
        println!(
            "  contact {} - {} (input vertices): gap {:.3}·√area, {} + {} faces removed",
            contact.ends[0],
            contact.ends[1],
            contact.gap,
            contact.removed_faces[0],
            contact.removed_faces[1]
        );
    }
    if let Some(r) = &p.retriangulation {
        println!(
            "  re-triangulated: {} edges split, {} -> {} faces on the side",
            r.edges_split, r.side_faces[0], r.side_faces[1]
        );
    }
    let mut written = vec![outputs.vertex_map.display().to_string()];
    written.extend(outputs.truth.iter().map(|t| t.display().to_string()));
    written.push(outputs.report.display().to_string());
    println!("  wrote {}", written.join(", "));
    Ok(ExitCode::SUCCESS)
}
