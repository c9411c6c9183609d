//! Where the recorder's messages go: the MCAP file (bounded by size, a
//! full disk stops it with one line) and the Foxglove WebSocket server
//! (each viewer's queue bounded by the server, oldest dropped).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use tracing::{error, info, warn};

use super::channels::{ChannelSpec, Msg};

/// Room kept for what `finish` writes after the last message (message
/// and chunk indexes, statistics, footer).
const SUMMARY_RESERVE: u64 = 128 << 10;
/// Uncompressed chunk size: what the writer holds before it compresses
/// and writes.
const CHUNK: u64 = 1 << 20;
/// Messages a viewer's queue holds before the oldest go (the server's
/// own bound).
const VIEWER_BACKLOG: usize = 256;

/// Why a recording stopped before the run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopKind {
    /// The file system is full.
    DiskFull,
    /// `--record-max-mb` was reached.
    SizeLimit,
    /// Another write error.
    WriteFailed,
}

/// A file that counts what reached it.
struct Counted {
    inner: BufWriter<File>,
    bytes: Arc<AtomicU64>,
}

impl Write for Counted {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl Seek for Counted {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(pos)
    }
}

/// The MCAP file.
pub struct FileSink {
    path: PathBuf,
    writer: Option<mcap::Writer<Counted>>,
    channels: Vec<u16>,
    max_bytes: u64,
    /// Bytes in the file so far.
    pub bytes: Arc<AtomicU64>,
    /// Messages written per channel.
    pub written: Vec<u64>,
    /// Why it stopped, and the line said.
    pub stop: Option<(StopKind, String)>,
}

/// Creates `path`, refusing an existing file.
pub fn create_new(path: &Path) -> std::io::Result<File> {
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)
}

impl FileSink {
    /// Creates the file (never over an existing one) with every channel.
    pub fn create(
        path: &Path,
        max_bytes: u64,
        specs: &[ChannelSpec],
    ) -> Result<FileSink, mcap::McapError> {
        let bytes = Arc::new(AtomicU64::new(0));
        let file = Counted {
            inner: BufWriter::with_capacity(256 << 10, create_new(path)?),
            bytes: bytes.clone(),
        };
        let mut w = mcap::WriteOptions::new()
            .profile("")
            .library(concat!("hde ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .chunk_size(Some(CHUNK))
            .create(file)?;
        let mut channels = Vec::with_capacity(specs.len());
        for s in specs {
            let schema = w.add_schema(&s.schema_name, &s.schema_encoding, &s.schema)?;
            channels.push(w.add_channel(
                schema,
                s.topic.name(),
                s.message_encoding,
                &BTreeMap::new(),
            )?);
        }
        Ok(FileSink {
            path: path.to_owned(),
            writer: Some(w),
            channels,
            max_bytes,
            bytes,
            written: vec![0; specs.len()],
            stop: None,
        })
    }

    /// Whether it still records.
    pub fn active(&self) -> bool {
        self.writer.is_some()
    }

    /// Writes one message, or stops the recording (said once) when the
    /// size limit would be passed or the disk is full.
    pub fn write(&mut self, m: &Msg) {
        let Some(w) = self.writer.as_mut() else {
            return;
        };
        let have = self.bytes.load(Ordering::Relaxed);
        if have + CHUNK + m.data.len() as u64 + SUMMARY_RESERVE > self.max_bytes {
            let line = format!(
                "recording stopped: {} reached the --record-max-mb limit of {} MB; the pipeline goes on",
                self.path.display(),
                self.max_bytes >> 20
            );
            warn!("{line}");
            self.stop = Some((StopKind::SizeLimit, line));
            self.finish();
            return;
        }
        let i = m.topic.index();
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[i],
            sequence: m.seq as u32,
            log_time: m.time_ns,
            publish_time: m.time_ns,
        };
        match w.write_to_known_channel(&header, &m.data) {
            Ok(()) => self.written[i] += 1,
            Err(e) => self.failed(&e),
        }
    }

    fn failed(&mut self, e: &mcap::McapError) {
        let full = matches!(e, mcap::McapError::Io(io) if io.raw_os_error() == Some(libc::ENOSPC));
        let (kind, line) = if full {
            (
                StopKind::DiskFull,
                format!(
                    "recording stopped: the disk of {} is full; the pipeline goes on",
                    self.path.display()
                ),
            )
        } else {
            (
                StopKind::WriteFailed,
                format!(
                    "recording stopped: cannot write {}: {e}; the pipeline goes on",
                    self.path.display()
                ),
            )
        };
        error!(error_kind = "record_write", "{line}");
        self.stop = Some((kind, line));
        // Whatever reached the disk stays; nothing more is written (the
        // writer's last attempt at its summary fails the same way).
        drop(self.writer.take());
    }

    /// Writes the summary and footer; the file is complete.
    pub fn finish(&mut self) {
        if let Some(mut w) = self.writer.take() {
            match w.finish() {
                Ok(_) => {
                    info!(path = %self.path.display(), bytes = self.bytes.load(Ordering::Relaxed), "recording closed")
                }
                Err(e) => {
                    self.failed(&e);
                }
            }
        }
    }
}

/// Parses `--foxglove ADDR`: a loopback address unless `any` was asked.
pub fn viewer_address(addr: &str, any: bool) -> Result<SocketAddr, String> {
    let a: SocketAddr = addr
        .parse()
        .map_err(|e| format!("--foxglove {addr:?}: {e} (use HOST:PORT, e.g. 127.0.0.1:8765)"))?;
    if !a.ip().is_loopback() && !any {
        return Err(format!(
            "--foxglove {addr}: not a loopback address; anyone who reaches it sees the camera. \
             Add --foxglove-any-address to serve it there anyway, or use 127.0.0.1"
        ));
    }
    Ok(a)
}

/// The Foxglove WebSocket server and its channels.
pub struct LiveSink {
    _ctx: Arc<Context>,
    server: Option<foxglove::WebSocketServerHandle>,
    channels: Vec<Arc<RawChannel>>,
    /// Messages handed to the server per channel.
    pub sent: Vec<u64>,
}

impl LiveSink {
    /// Starts the server on `addr` (its own runtime threads).
    pub fn start(
        addr: SocketAddr,
        specs: &[ChannelSpec],
    ) -> Result<LiveSink, foxglove::FoxgloveError> {
        let ctx = Context::new();
        let mut channels = Vec::with_capacity(specs.len());
        for s in specs {
            channels.push(
                ChannelBuilder::new(s.topic.name())
                    .context(&ctx)
                    .message_encoding(s.message_encoding)
                    .schema(Schema::new(
                        s.schema_name.clone(),
                        s.schema_encoding.clone(),
                        s.schema.clone(),
                    ))
                    .build_raw()?,
            );
        }
        let server = WebSocketServer::new()
            .name("hde")
            .context(&ctx)
            .bind(addr.ip().to_string(), addr.port())
            .message_backlog_size(VIEWER_BACKLOG)
            .start_blocking()?;
        info!(address = %addr, port = server.port(), "Foxglove live view serving (ws://{}:{})", addr.ip(), server.port());
        Ok(LiveSink {
            _ctx: ctx,
            server: Some(server),
            sent: vec![0; channels.len()],
            channels,
        })
    }

    /// Whether a viewer subscribed to the topic's channel.
    pub fn wanted(&self, i: usize) -> bool {
        self.channels.get(i).is_some_and(|c| c.has_sinks())
    }

    /// Hands a message to the server (never waits on a viewer).
    pub fn send(&mut self, m: &Msg) {
        let i = m.topic.index();
        if let Some(c) = self.channels.get(i) {
            if c.has_sinks() {
                c.log_with_meta(&m.data, PartialMetadata::with_log_time(m.time_ns));
                self.sent[i] += 1;
            }
        }
    }

    /// Stops the server.
    pub fn stop(&mut self) {
        if let Some(s) = self.server.take() {
            let _ = s.stop();
        }
    }
}
