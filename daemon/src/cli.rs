//! The `hde` command line: every subcommand's arguments (clap); `main.rs`
//! dispatches them.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

/// Actor heading and ground pose from camera frames, for a filming drone's
/// motion planner. Stages run as separate processes over iceoryx2 shared
/// memory; `hde run` supervises them.
#[derive(Parser)]
#[command(name = "hde", version, about, long_about = None)]
pub(crate) struct Cli {
    #[command(subcommand)]
    pub(crate) command: Command,
}

#[derive(Subcommand)]
pub(crate) enum Command {
    /// Run the whole pipeline under a supervisor (default: synthetic scene,
    /// bundled model) until Ctrl-C, or until --frames frames were captured.
    Run(RunArgs),
    /// Run one stage process (for systemd units or debugging).
    Stage(StageArgs),
    /// Health and statistics of a running pipeline, once. Exit status: 0
    /// healthy, 1 running but unhealthy (the problems are listed), 2 not
    /// running.
    Status(StatusArgs),
    /// Live view of a running pipeline, redrawn every second: per stage
    /// fps, latency, drops, restarts, CPU and memory, and the pose age.
    /// Ctrl-C quits.
    Top(TopArgs),
    /// Write annotated frames of a running pipeline into a folder (what
    /// `hde run --annotate DIR` starts beside the stages).
    #[command(hide = true)]
    Annotate(AnnotateArgs),
    /// Record the tracked actors of a running pipeline as training data
    /// (what `hde run --record-tracks DIR` starts beside the stages).
    #[command(hide = true)]
    Record(RecordArgs),
    /// Record a running pipeline as MCAP and/or serve it to Foxglove (what
    /// `hde run --record FILE` / `--foxglove ADDR` starts beside the stages).
    #[command(hide = true)]
    Mcap(McapCmdArgs),
    /// Bridge the flight controller to `camera_pose`: MAVLink attitude,
    /// position and gimbal attitude from `[mavlink] url`, clock-aligned by
    /// TIMESYNC, with the mount and `[camera]`'s intrinsics. `hde run`
    /// starts it when `[camera] pose = "mavlink"`; run it yourself beside
    /// a pipeline whose camera.pose is "external".
    Mavlink(MavlinkArgs),
    /// Publish the actor's pose as a ROS 2 topic on Zenoh
    /// (geometry_msgs/msg/PoseWithCovarianceStamped on rmw_zenoh's key, with
    /// its liveliness tokens), at most `[zenoh] max_rate_hz`. `hde run`
    /// starts it when `[zenoh] enabled`; run it yourself beside a pipeline.
    Zenoh(ZenohArgs),
    /// The wire contract for programs in other languages: every service's
    /// name, payload type, attribute and queue sizes, and every payload's
    /// size, alignment and field offsets (docs/consumers.md).
    Contract(ContractArgs),
    /// Configuration tools.
    Config {
        #[command(subcommand)]
        command: ConfigCommand,
    },
}

#[derive(Subcommand)]
pub(crate) enum ConfigCommand {
    /// Validate a config file; print the error naming the key, or "ok".
    Check {
        /// The TOML file.
        file: PathBuf,
    },
    /// Print the effective default configuration as TOML.
    Defaults,
}

#[derive(Args, Clone)]
pub(crate) struct InstanceArgs {
    /// TOML config file (defaults are used for missing keys).
    #[arg(long, short, env = "HDE_CONFIG")]
    pub(crate) config: Option<PathBuf>,
    /// Instance prefix of every service name (several cameras side by side).
    #[arg(long)]
    pub(crate) prefix: Option<String>,
}

#[derive(Args, Clone)]
pub(crate) struct Common {
    #[command(flatten)]
    pub(crate) instance: InstanceArgs,
    /// The ONNX heading model (overrides HDE_MODEL and model.path).
    #[arg(long)]
    pub(crate) model: Option<PathBuf>,
    /// libonnxruntime.so (overrides HDE_ORT_LIB and model.ort_library).
    #[arg(long)]
    pub(crate) ort_lib: Option<PathBuf>,
    /// The SSD person / vehicle detector (overrides HDE_DETECTOR and
    /// detect.model).
    #[arg(long)]
    pub(crate) detector: Option<PathBuf>,
}

#[derive(Args)]
pub(crate) struct RunArgs {
    #[command(flatten)]
    pub(crate) common: Common,
    /// Frame source: synthetic, file:PATH, gst:PIPELINE, images:DIR or
    /// mcap:FILE (e.g. `gst:v4l2src device=/dev/video0`; hde appends the RGB
    /// caps and the appsink; mcap: replays a `--record` recording).
    #[arg(long)]
    pub(crate) source: Option<String>,
    /// file: / images: start again at the end instead of stopping.
    #[arg(long = "loop")]
    pub(crate) looping: bool,
    /// Write annotated frames (boxes, track ids, heading arrows, the
    /// actor's path on the ground) as PNG files into this folder.
    #[arg(long, value_name = "DIR")]
    pub(crate) annotate: Option<PathBuf>,
    /// Record every tracked actor into this folder as training data: per
    /// track a sequence of the exact crops infer gets (crops/*.png), the
    /// pose teacher's context crops (context/*.png), an unlabelled
    /// index.csv for hde-train and tracks.csv (time, box, image motion,
    /// ground pose). A later run into the same folder adds sequences.
    #[arg(long, value_name = "DIR")]
    pub(crate) record_tracks: Option<PathBuf>,
    /// Stop recording (--record-tracks or --record; not the run) once
    /// this many MB were written.
    #[arg(long, value_name = "MB", default_value_t = hde_daemon::record::DEFAULT_MAX_MB)]
    pub(crate) record_max_mb: u64,
    /// Whose crops to record: the chosen actor's (the crops infer gets,
    /// with their poses) or every detected actor's (a sequence per person
    /// of a busy scene, cut by the crop stage's kernel).
    #[arg(long, value_enum, requires = "record_tracks", default_value_t)]
    pub(crate) record_actors: hde_daemon::record::RecordActors,
    #[command(flatten)]
    pub(crate) mcap: hde_daemon::mcap::McapArgs,
    /// Stop after this many captured frames and print the summary JSON.
    #[arg(long)]
    pub(crate) frames: Option<u64>,
    /// Frame rate of sources without their own (synthetic, images).
    #[arg(long)]
    pub(crate) fps: Option<f64>,
    /// Synthetic scene: actor to film (person or car).
    #[arg(long)]
    pub(crate) actor: Option<hde_config::SyntheticActor>,
    /// Synthetic scene: seed.
    #[arg(long)]
    pub(crate) seed: Option<u64>,
    /// No live line.
    #[arg(long)]
    pub(crate) quiet: bool,
}

#[derive(Args)]
pub(crate) struct StatusArgs {
    #[command(flatten)]
    pub(crate) instance: InstanceArgs,
    /// Print one JSON object (stages with pid, state, fps, latency,
    /// counters, CPU and memory; pose age; problems) instead of a table.
    #[arg(long)]
    pub(crate) json: bool,
    /// A newest pose older than this makes the pipeline unhealthy.
    #[arg(long, default_value_t = 1000, value_name = "MS")]
    pub(crate) max_pose_age_ms: u64,
    /// How long to wait for two reports of every stage (they report once
    /// a second).
    #[arg(long, default_value_t = 3000, value_name = "MS")]
    pub(crate) wait_ms: u64,
}

#[derive(Args)]
pub(crate) struct TopArgs {
    #[command(flatten)]
    pub(crate) instance: InstanceArgs,
    /// Quit after this many refreshes (default: until Ctrl-C).
    #[arg(long, short = 'n')]
    pub(crate) count: Option<u64>,
    /// A newest pose older than this is shown as a problem.
    #[arg(long, default_value_t = 1000, value_name = "MS")]
    pub(crate) max_pose_age_ms: u64,
}

#[derive(Args)]
pub(crate) struct ContractArgs {
    #[command(flatten)]
    pub(crate) instance: InstanceArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub(crate) json: bool,
}

#[derive(Args)]
pub(crate) struct AnnotateArgs {
    /// Folder for `frame-<seq>.png`.
    pub(crate) dir: PathBuf,
    #[command(flatten)]
    pub(crate) instance: InstanceArgs,
}

#[derive(Args)]
pub(crate) struct ZenohArgs {
    /// Endpoints to listen on, replacing `[zenoh] listen` (e.g. tcp/127.0.0.1:7450).
    #[arg(long)]
    pub(crate) listen: Vec<String>,
    /// Endpoints to connect to, replacing `[zenoh] connect` (e.g. tcp/192.0.2.1:7447).
    #[arg(long)]
    pub(crate) connect: Vec<String>,
    #[command(flatten)]
    pub(crate) instance: InstanceArgs,
}

#[derive(Args)]
pub(crate) struct MavlinkArgs {
    /// The link, overriding `[mavlink] url` (e.g. udpin:0.0.0.0:14550).
    #[arg(long)]
    pub(crate) url: Option<String>,
    #[command(flatten)]
    pub(crate) instance: InstanceArgs,
}

#[derive(Args)]
pub(crate) struct RecordArgs {
    /// The recording folder (created if missing).
    pub(crate) dir: PathBuf,
    /// Stop recording once this many MB were written this session.
    #[arg(long, value_name = "MB", default_value_t = hde_daemon::record::DEFAULT_MAX_MB)]
    pub(crate) max_mb: u64,
    /// Whose crops (see `hde run --record-actors`).
    #[arg(long, value_enum, default_value_t)]
    pub(crate) actors: hde_daemon::record::RecordActors,
    #[command(flatten)]
    pub(crate) instance: InstanceArgs,
}

#[derive(Args)]
pub(crate) struct McapCmdArgs {
    #[command(flatten)]
    pub(crate) opts: hde_daemon::mcap::McapOptions,
    #[command(flatten)]
    pub(crate) instance: InstanceArgs,
}

#[derive(Args)]
pub(crate) struct StageArgs {
    /// capture, detect, crop, infer or raycast.
    pub(crate) name: String,
    #[command(flatten)]
    pub(crate) common: Common,
}
