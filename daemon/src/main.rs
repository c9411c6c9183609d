//! `hde`: the perception daemon's command line. See `hde --help`.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Parser;
use hde_config::Config;
use hde_daemon::launch::{CONFIG_ENV, EPOCH_ENV};
use hde_daemon::stages::{self, StageExit};
use hde_daemon::supervisor::{self, RunOptions};
use hde_shm_types::Stage;

mod cli;
use cli::{Cli, Command, ConfigCommand, InstanceArgs, RunArgs, StageArgs, StatusArgs, TopArgs};

/// The config: `--config FILE`, else what the supervisor handed a child
/// (`HDE_CONFIG_TOML`), else the built-in defaults, said in the log. An
/// empty `HDE_CONFIG_TOML` is an error: the supervisor always sends the
/// whole effective config, so an empty one means something else set it.
fn load_config(common: &InstanceArgs) -> Result<Config> {
    let mut cfg = if let Some(path) = &common.config {
        Config::load(path)?
    } else if let Ok(text) = std::env::var(CONFIG_ENV) {
        if text.trim().is_empty() {
            bail!("{CONFIG_ENV} is set but empty; unset it to use the defaults, or pass --config FILE");
        }
        Config::parse(&text, "configuration from the supervisor")?
    } else {
        tracing::info!(
            "no --config given: using the built-in defaults (`hde config defaults` prints them)"
        );
        Config::default()
    };
    if let Some(p) = &common.prefix {
        cfg.instance.prefix = p.clone();
    }
    Ok(cfg)
}

/// Whether stderr is the journal stream systemd connected (`JOURNAL_STREAM`
/// is `DEVICE:INODE` of it, and still matches: a child that redirected
/// stderr elsewhere must not use the journal), per systemd.exec(5).
fn stderr_is_journal() -> bool {
    let Some(v) = std::env::var_os("JOURNAL_STREAM") else {
        return false;
    };
    let Some((dev, ino)) = v.to_str().and_then(|v| v.split_once(':')) else {
        return false;
    };
    let (Ok(dev), Ok(ino)) = (dev.parse::<u64>(), ino.parse::<u64>()) else {
        return false;
    };
    // dev_t and ino_t are not u64 on every target.
    #[allow(clippy::unnecessary_cast)]
    nix::sys::stat::fstat(std::io::stderr())
        .is_ok_and(|st| st.st_dev as u64 == dev && st.st_ino as u64 == ino)
}

/// Logs go to journald, with structured fields (`STAGE`, `SEQ`,
/// `ERROR_KIND`, …), when run by systemd; readable text on stderr otherwise.
/// Returns whether the journal is used.
fn init_logging() -> bool {
    use tracing_subscriber::prelude::*;
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_env("HDE_LOG").unwrap_or_else(|_| EnvFilter::new("info"));
    // iceoryx2 logs through its own logger; keep it to errors (IOX2_LOG_LEVEL overrides).
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    if stderr_is_journal() {
        // Without a reachable journal socket, fall back to text on stderr
        // (which systemd still stores in the journal, unstructured).
        if let Ok(layer) = tracing_journald::layer() {
            let layer = layer
                .with_field_prefix(None)
                .with_syslog_identifier("hde".to_owned());
            if tracing_subscriber::registry()
                .with(filter)
                .with(layer)
                .try_init()
                .is_ok()
            {
                return true;
            }
            return false;
        }
    }
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
    false
}

/// Why a run failed that a restart would not mend, if that is why: `hde
/// run` then exits with a status of its own (3: the source is gone, 4:
/// `/dev/shm` is too small), which the systemd unit does not restart on.
fn fatal_of(e: &anyhow::Error) -> Option<hde_daemon::launch::Fatal> {
    e.chain().find_map(|c| {
        c.downcast_ref::<hde_daemon::supervisor::SupervisorError>()
            .and_then(|s| s.fatal())
            .or_else(|| c.downcast_ref::<RunEnded>().map(|r| r.kind))
    })
}

/// The kind of a fatal error, for the journal's `ERROR_KIND` field.
fn error_kind(e: &anyhow::Error) -> &'static str {
    for cause in e.chain() {
        if cause.is::<hde_config::ConfigError>() {
            return "config";
        }
        if cause.is::<hde_model::paths::NotFound>() {
            return "not_found";
        }
        if cause.is::<hde_daemon::supervisor::SupervisorError>() {
            return "supervisor";
        }
        if cause.is::<hde_daemon::status::StatusError>() {
            return "status";
        }
        if cause.is::<hde_daemon::stages::StageError>() {
            return "stage";
        }
    }
    "other"
}

fn run(args: RunArgs) -> Result<()> {
    let mut cfg = load_config(&args.common.instance)?;
    if let Some(s) = args.source {
        cfg.source.uri = s;
    }
    if let Some(n) = args.frames {
        cfg.source.frames = n;
    }
    if let Some(f) = args.fps {
        cfg.source.fps = f;
    }
    if let Some(a) = args.actor {
        cfg.synthetic.actor = a;
    }
    if let Some(s) = args.seed {
        cfg.synthetic.seed = s;
    }
    if args.looping {
        cfg.source.looping = true;
    }
    cfg.validate("command line")?;
    // A recording that is not there fails here, before any stage starts.
    match hde_daemon::source::SourceUri::parse(&cfg.source.uri)? {
        hde_daemon::source::SourceUri::File(p)
        | hde_daemon::source::SourceUri::Images(p)
        | hde_daemon::source::SourceUri::Mcap(p) => {
            if let Err(e) = std::fs::metadata(&p) {
                return Err(RunEnded {
                    kind: hde_daemon::launch::Fatal::SourceFailed,
                    why: format!(
                        "source {}: cannot read {}: {e}",
                        cfg.source.uri,
                        p.display()
                    ),
                }
                .into());
            }
        }
        _ => {}
    }
    // Fail before starting anything if the model or runtime is missing.
    let lib =
        hde_model::paths::ort_library(args.common.ort_lib.as_deref(), &cfg.model.ort_library)?;
    let model = hde_model::paths::model(args.common.model.as_deref(), &cfg.model.path)?;
    let infer_args = vec![
        "--model".to_owned(),
        model.display().to_string(),
        "--ort-lib".to_owned(),
        lib.display().to_string(),
    ];
    let mut detect_args = Vec::new();
    if cfg.detect_enabled() {
        let detector = stages::detect::detector_path(&cfg.detect, args.common.detector.as_deref())?;
        detect_args = vec![
            "--detector".to_owned(),
            detector.display().to_string(),
            "--ort-lib".to_owned(),
            lib.display().to_string(),
        ];
    }
    if let Some(dir) = &args.annotate {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the --annotate folder {}", dir.display()))?;
    }
    if let Some(dir) = &args.record_tracks {
        std::fs::create_dir_all(dir).with_context(|| {
            format!("cannot create the --record-tracks folder {}", dir.display())
        })?;
    }
    // Before any stage starts: an existing file, a bad rate or address.
    let mcap = args
        .mcap
        .options(args.record_max_mb)
        .map_err(anyhow::Error::msg)?;
    if mcap.is_some() && args.annotate.is_some() && args.record_tracks.is_some() {
        bail!("--annotate, --record-tracks and --record/--foxglove together need more frame subscribers than the frames service has (4); drop one");
    }
    let exe = std::env::current_exe().context("cannot find the hde executable")?;
    let summary = supervisor::run(&RunOptions {
        config: cfg,
        exe,
        infer_args,
        detect_args,
        annotate: args.annotate.clone(),
        record: args
            .record_tracks
            .clone()
            .map(|dir| hde_daemon::record::RecordOptions {
                dir,
                max_bytes: args.record_max_mb.saturating_mul(1 << 20),
                actors: args.record_actors,
            }),
        mcap,
        live: !args.quiet,
    })?;
    // A reader that went away (a closed pipe) must not turn a clean stop
    // into a panic; the summary is also in the log.
    use std::io::Write as _;
    let line = serde_json::to_string(&summary)?;
    if let Err(e) = writeln!(std::io::stdout(), "{line}") {
        tracing::warn!(error = %e, summary = %line, "cannot print the summary");
    }
    if let Some(e) = summary.source_error {
        return Err(match summary.source_error_kind {
            Some(kind) => RunEnded { kind, why: e }.into(),
            None => anyhow::anyhow!("{e}"),
        });
    }
    Ok(())
}

/// A run that ended because of something a restart would not mend.
#[derive(Debug, thiserror::Error)]
#[error("{why}")]
struct RunEnded {
    kind: hde_daemon::launch::Fatal,
    why: String,
}

fn stage(args: StageArgs) -> Result<ExitCode> {
    hde_daemon::signals::block_termination();
    let cfg = load_config(&args.common.instance)?;
    let Some(stage) = Stage::from_name(&args.name) else {
        bail!(
            "unknown stage {:?}: use capture, detect, crop, infer or raycast",
            args.name
        );
    };
    let span = tracing::info_span!("stage", stage = stage.name());
    let _e = span.enter();
    let exit = match stage {
        Stage::Capture => {
            let epoch = std::env::var(EPOCH_ENV).ok().and_then(|v| v.parse().ok());
            stages::capture::run(&cfg, epoch)
        }
        Stage::Crop => stages::crop::run(&cfg),
        Stage::Infer => stages::infer::run(
            &cfg,
            args.common.model.as_deref(),
            args.common.ort_lib.as_deref(),
        ),
        Stage::Raycast => stages::raycast::run(&cfg),
        Stage::Detect => stages::detect::run(
            &cfg,
            args.common.detector.as_deref(),
            args.common.ort_lib.as_deref(),
        ),
    };
    let exit = match exit {
        Ok(exit) => exit,
        Err(
            e @ stages::StageError::SourceFailed {
                permanent: true, ..
            },
        ) => {
            tracing::error!(error_kind = "source_failed", "stage capture failed: {e}");
            return Ok(ExitCode::from(stages::SOURCE_FAILED_EXIT));
        }
        Err(stages::StageError::ShmTooSmall(e)) => {
            tracing::error!(error_kind = "shm_too_small", "{e}");
            return Ok(ExitCode::from(stages::SHM_TOO_SMALL_EXIT));
        }
        Err(e) => return Err(e).with_context(|| format!("stage {} failed", stage.name())),
    };
    match exit {
        StageExit::Signalled => tracing::info!("stopped"),
        StageExit::SourceFinished => tracing::info!("source finished"),
    }
    Ok(ExitCode::SUCCESS)
}

fn status(args: StatusArgs) -> Result<ExitCode> {
    use hde_daemon::status::{self, Monitor};
    let cfg = load_config(&args.instance)?;
    let max_age = Duration::from_millis(args.max_pose_age_ms);
    let (view, code) = match Monitor::open(&cfg, max_age) {
        Ok(mut m) => {
            if !m.collect(Duration::from_millis(args.wait_ms), true)? {
                return Ok(ExitCode::from(130));
            }
            m.sample_cpu();
            let v = m.view();
            let code = if v.healthy { 0 } else { 1 };
            (v, code)
        }
        Err(e @ status::StatusError::NotRunning { .. }) => {
            (status::not_running(&cfg.instance.prefix, &e), 2)
        }
        Err(e) => return Err(e.into()),
    };
    if args.json {
        println!("{}", serde_json::to_string(&view)?);
        if !view.healthy {
            eprintln!("hde: {}", view.problems.join("; "));
        }
    } else if view.running {
        print!("{}", status::render(&view));
    } else {
        eprintln!("hde: {}", view.problems.join("; "));
    }
    Ok(ExitCode::from(code))
}

fn top(args: TopArgs) -> Result<()> {
    use hde_daemon::status::{self, Monitor};
    use std::io::{IsTerminal, Write};
    let cfg = load_config(&args.instance)?;
    let mut m = Monitor::open(&cfg, Duration::from_millis(args.max_pose_age_ms))?;
    let tty = std::io::stdout().is_terminal();
    let mut out = std::io::stdout().lock();
    let mut shown = 0u64;
    // The first frame as soon as every stage reported once.
    let mut keep_going = m.collect(Duration::from_millis(2500), true)?;
    while keep_going {
        m.sample_cpu();
        let frame = status::render(&m.view());
        if tty {
            // Home, clear, draw: a plain redraw, no terminal library.
            write!(out, "\x1b[H\x1b[2J{frame}")?;
        } else {
            writeln!(out, "{frame}")?;
        }
        out.flush()?;
        shown += 1;
        if args.count.is_some_and(|n| shown >= n) {
            break;
        }
        keep_going = m.collect(Duration::from_secs(1), false)?;
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let journal = init_logging();
    let result = match cli.command {
        Command::Run(a) => run(a),
        Command::Stage(a) => match stage(a) {
            Ok(code) => return code,
            Err(e) => Err(e),
        },
        Command::Status(a) => match status(a) {
            Ok(code) => return code,
            Err(e) => Err(e),
        },
        Command::Top(a) => top(a),
        Command::Contract(a) => load_config(&a.instance).and_then(|cfg| {
            let v = hde_daemon::contract::json(&cfg)?;
            if a.json {
                println!("{v}");
            } else {
                print!("{}", hde_daemon::contract::render(&v));
            }
            Ok(())
        }),
        Command::Annotate(a) => {
            hde_daemon::signals::block_termination();
            load_config(&a.instance).and_then(|cfg| {
                hde_daemon::annotate::run(&cfg, &a.dir)
                    .map(|_| ())
                    .map_err(Into::into)
            })
        }
        Command::Mavlink(a) => {
            hde_daemon::signals::block_termination();
            load_config(&a.instance).and_then(|mut cfg| {
                if let Some(url) = a.url {
                    cfg.mavlink.url = url;
                    cfg.validate("--url")?;
                }
                hde_daemon::bridge::run(&cfg).map_err(Into::into)
            })
        }
        Command::Mcap(a) => {
            hde_daemon::signals::block_termination();
            load_config(&a.instance).and_then(|cfg| {
                hde_daemon::mcap::run(&cfg, &a.opts)
                    .map(|_| ())
                    .map_err(Into::into)
            })
        }
        Command::Zenoh(a) => {
            hde_daemon::signals::block_termination();
            load_config(&a.instance).and_then(|mut cfg| {
                if !a.listen.is_empty() {
                    cfg.zenoh.listen = a.listen;
                }
                if !a.connect.is_empty() {
                    cfg.zenoh.connect = a.connect;
                }
                cfg.validate("--listen/--connect")?;
                hde_daemon::zenoh_bridge::run(&cfg).map_err(Into::into)
            })
        }
        Command::Record(a) => {
            hde_daemon::signals::block_termination();
            load_config(&a.instance).and_then(|cfg| {
                let opts = hde_daemon::record::RecordOptions {
                    dir: a.dir,
                    max_bytes: a.max_mb.saturating_mul(1 << 20),
                    actors: a.actors,
                };
                hde_daemon::record::run(&cfg, &opts)
                    .map(|_| ())
                    .map_err(Into::into)
            })
        }
        Command::Config { command } => match command {
            ConfigCommand::Check { file } => Config::load(&file)
                .map(|_| println!("ok"))
                .map_err(Into::into),
            ConfigCommand::Defaults => {
                print!("{}", Config::default().to_toml());
                Ok(())
            }
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if journal {
                tracing::error!(error_kind = error_kind(&e), "hde: error: {e:#}");
            } else {
                eprintln!("hde: error: {e:#}");
            }
            fatal_of(&e).map_or(ExitCode::FAILURE, |f| ExitCode::from(f.exit_code()))
        }
    }
}
