//! `hde`: the perception daemon's command line. See `hde --help`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use hde_daemon::config::Config;
use hde_daemon::stages::{self, StageExit};
use hde_daemon::supervisor::{self, RunOptions, CONFIG_ENV, EPOCH_ENV};
use hde_shm_types::Stage;

/// Actor heading and ground pose from camera frames, for a filming drone's
/// motion planner. Stages run as separate processes over iceoryx2 shared
/// memory; `hde run` supervises them.
#[derive(Parser)]
#[command(name = "hde", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the whole pipeline under a supervisor (default: synthetic scene,
    /// bundled model) until Ctrl-C, or until --frames frames were captured.
    Run(RunArgs),
    /// Run one stage process (for systemd units or debugging).
    Stage(StageArgs),
    /// Configuration tools.
    Config {
        #[command(subcommand)]
        command: ConfigCommand,
    },
}

#[derive(Subcommand)]
enum ConfigCommand {
    /// Validate a config file; print the error naming the key, or "ok".
    Check {
        /// The TOML file.
        file: PathBuf,
    },
    /// Print the effective default configuration as TOML.
    Defaults,
}

#[derive(Args, Clone)]
struct Common {
    /// TOML config file (defaults are used for missing keys).
    #[arg(long, short, env = "HDE_CONFIG")]
    config: Option<PathBuf>,
    /// Instance prefix of every service name (several cameras side by side).
    #[arg(long)]
    prefix: Option<String>,
    /// The ONNX heading model (overrides HDE_MODEL and model.path).
    #[arg(long)]
    model: Option<PathBuf>,
    /// libonnxruntime.so (overrides HDE_ORT_LIB and model.ort_library).
    #[arg(long)]
    ort_lib: Option<PathBuf>,
}

#[derive(Args)]
struct RunArgs {
    #[command(flatten)]
    common: Common,
    /// Frame source: synthetic, file:PATH, gst:PIPELINE or images:DIR.
    #[arg(long)]
    source: Option<String>,
    /// Stop after this many captured frames and print the summary JSON.
    #[arg(long)]
    frames: Option<u64>,
    /// Frame rate of sources without their own (synthetic, images).
    #[arg(long)]
    fps: Option<f64>,
    /// Synthetic scene: actor to film (person or car).
    #[arg(long)]
    actor: Option<String>,
    /// Synthetic scene: seed.
    #[arg(long)]
    seed: Option<u64>,
    /// No live line.
    #[arg(long)]
    quiet: bool,
}

#[derive(Args)]
struct StageArgs {
    /// capture, crop, infer or raycast.
    name: String,
    #[command(flatten)]
    common: Common,
}

fn load_config(common: &Common) -> Result<Config> {
    let mut cfg = if let Some(path) = &common.config {
        Config::load(path)?
    } else if let Ok(text) = std::env::var(CONFIG_ENV) {
        Config::parse(&text, "configuration from the supervisor")?
    } else {
        Config::default()
    };
    if let Some(p) = &common.prefix {
        cfg.instance.prefix = p.clone();
    }
    Ok(cfg)
}

fn init_logging() {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_env("HDE_LOG").unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
    // iceoryx2 logs through its own logger; keep it to errors (IOX2_LOG_LEVEL overrides).
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}

fn run(args: RunArgs) -> Result<()> {
    let mut cfg = load_config(&args.common)?;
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
    cfg.validate("command line")?;
    hde_daemon::source::SourceUri::parse(&cfg.source.uri)?.ensure_supported()?;
    // Fail before starting anything if the model or runtime is missing.
    let lib =
        hde_daemon::paths::ort_library(args.common.ort_lib.as_deref(), &cfg.model.ort_library)?;
    let model = hde_daemon::paths::model(args.common.model.as_deref(), &cfg.model.path)?;
    let infer_args = vec![
        "--model".to_owned(),
        model.display().to_string(),
        "--ort-lib".to_owned(),
        lib.display().to_string(),
    ];
    let exe = std::env::current_exe().context("cannot find the hde executable")?;
    let summary = supervisor::run(&RunOptions {
        config: cfg,
        exe,
        infer_args,
        live: !args.quiet,
    })?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}

fn stage(args: StageArgs) -> Result<()> {
    stages::block_termination();
    let cfg = load_config(&args.common)?;
    let Some(stage) = Stage::from_name(&args.name) else {
        bail!(
            "unknown stage {:?}: use capture, crop, infer or raycast",
            args.name
        );
    };
    let span = tracing::info_span!("stage", name = stage.name());
    let _e = span.enter();
    let exit = match stage {
        Stage::Capture => {
            let epoch = std::env::var(EPOCH_ENV).ok().and_then(|v| v.parse().ok());
            stages::capture::run(&cfg, epoch)
        }
        Stage::Crop => stages::crop::run(&cfg),
        Stage::Infer => stages::infer::run(&cfg, args.common.model.as_deref(), args.common.ort_lib.as_deref()),
        Stage::Raycast => stages::raycast::run(&cfg),
        Stage::Detect => bail!("stage detect is not yet supported in this release; publish boxes on <prefix>/detections instead"),
    }
    .with_context(|| format!("stage {} failed", stage.name()))?;
    match exit {
        StageExit::Signalled => tracing::info!("stopped"),
        StageExit::SourceFinished => tracing::info!("source finished"),
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging();
    let result = match cli.command {
        Command::Run(a) => run(a),
        Command::Stage(a) => stage(a),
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
            eprintln!("hde: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
