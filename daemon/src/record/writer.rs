//! The recorder's writer thread: PNG encoding and every file-system call,
//! off the thread that holds the iceoryx2 ports.
//!
//! Each recorded crop is, in this order: `crops/<name>.png` and
//! `context/<name>.png` (each written as `<file>.part`, then renamed), its
//! `tracks.csv` row, its `index.csv` row (each one `write` on a file opened
//! for appending). A failure undoes what the crop had written (files
//! removed, `tracks.csv` cut back), so a row in `index.csv` always has its
//! files and its `tracks.csv` row, and a recorder killed at any point
//! leaves a dataset the trainer reads.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::Receiver;
use std::sync::Arc;

use hde_shm_types::CROP_SIZE;
use hde_vision::context::CONTEXT_SIZE;
use tracing::{error, warn};

use super::files::{self, INDEX_HEADER, TRACKS_HEADER};
use super::intake::Job;

/// Counters both threads update.
#[derive(Debug, Default)]
pub(crate) struct Shared {
    /// The writer stopped for good (disk full, size limit): the intake
    /// sends nothing more.
    pub stopped: AtomicBool,
    /// The recorder is stopping and took too long: queued crops are
    /// discarded (and counted) instead of written.
    pub hurry: AtomicBool,
    /// Crops whose files and rows are complete.
    pub recorded: AtomicU64,
    /// Crops not written because the recording had stopped.
    pub dropped_stopped: AtomicU64,
    /// Crops whose writing failed for another reason than a full disk.
    pub failed: AtomicU64,
    /// Bytes written this session.
    pub bytes: AtomicU64,
}

/// Why the recording stopped before the run ended.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopKind {
    /// ENOSPC or EDQUOT.
    DiskFull,
    /// `--record-max-mb` reached.
    MaxSize,
}

/// What the writer reports when it ends.
#[derive(Debug, Clone, Default)]
pub(crate) struct WriterReport {
    /// Why it stopped early, in words, with its kind.
    pub stop: Option<(StopKind, String)>,
}

/// Writing one crop failed.
#[derive(Debug, thiserror::Error)]
pub(crate) enum WriteError {
    /// File system.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// PNG encoding.
    #[error("{path}: cannot encode the PNG")]
    Encode {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: png::EncodingError,
    },
}

impl WriteError {
    /// Whether the disk (or the user's quota) is full.
    fn is_full(&self) -> bool {
        match self {
            WriteError::Io { source, .. } => {
                matches!(
                    source.raw_os_error(),
                    Some(libc::ENOSPC) | Some(libc::EDQUOT)
                )
            }
            WriteError::Encode { .. } => false,
        }
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> WriteError + '_ {
    move |source| WriteError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Encodes `pixels` (HWC RGB8, `side`²) as a PNG in memory.
pub(crate) fn encode_png(pixels: &[u8], side: usize, path: &Path) -> Result<Vec<u8>, WriteError> {
    let mut buf = Vec::with_capacity(pixels.len() / 2);
    let mut enc = png::Encoder::new(&mut buf, side as u32, side as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Fast);
    let err = |source| WriteError::Encode {
        path: path.to_owned(),
        source,
    };
    let mut w = enc.write_header().map_err(err)?;
    w.write_image_data(pixels).map_err(err)?;
    w.finish().map_err(err)?;
    Ok(buf)
}

/// The writer's files and budget.
pub(crate) struct Writer {
    dir: PathBuf,
    index: File,
    tracks: File,
    /// Lengths of the two files after the last complete crop: a failed
    /// append is cut back to them.
    index_len: u64,
    tracks_len: u64,
    max_bytes: u64,
    shared: Arc<Shared>,
    /// Failures logged in full (the rest are counted).
    logged_failures: u64,
}

impl Writer {
    /// Opens (or creates) `index.csv` and `tracks.csv` of `dir` for
    /// appending, writing their headers when new.
    pub(crate) fn open(
        dir: &Path,
        max_bytes: u64,
        shared: Arc<Shared>,
    ) -> Result<Writer, WriteError> {
        for sub in ["crops", "context"] {
            let d = dir.join(sub);
            std::fs::create_dir_all(&d).map_err(io(&d))?;
        }
        let index_path = dir.join(files::INDEX);
        let index = append(&index_path, INDEX_HEADER)?;
        let index_len = index.metadata().map_err(io(&index_path))?.len();
        let tracks_path = dir.join(files::TRACKS);
        let tracks = append(&tracks_path, TRACKS_HEADER)?;
        let tracks_len = tracks.metadata().map_err(io(&tracks_path))?.len();
        Ok(Writer {
            dir: dir.to_owned(),
            index,
            tracks,
            index_len,
            tracks_len,
            max_bytes,
            shared,
            logged_failures: 0,
        })
    }

    /// Writes every job until the intake hangs up; after a stop (full disk,
    /// size limit) or when told to hurry, the rest are counted, not written.
    pub(crate) fn run(mut self, jobs: Receiver<Job>) -> WriterReport {
        let mut report = WriterReport::default();
        for job in jobs {
            if self.shared.stopped.load(Ordering::Relaxed)
                || self.shared.hurry.load(Ordering::Relaxed)
            {
                self.shared.dropped_stopped.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            match self.write(&job) {
                Ok(true) => {
                    self.shared.recorded.fetch_add(1, Ordering::Relaxed);
                }
                Ok(false) => {
                    let text = format!(
                        "recording stopped: --record-max-mb {} reached in {} ({} crops, {:.1} MB written this session); the pipeline goes on without recording",
                        self.max_bytes >> 20,
                        self.dir.display(),
                        self.shared.recorded.load(Ordering::Relaxed),
                        self.bytes() as f64 / 1e6,
                    );
                    warn!(dir = %self.dir.display(), error_kind = "record_max_size", "{text}");
                    self.stop(&mut report, StopKind::MaxSize, text);
                }
                Err(e) if e.is_full() => {
                    let text = format!(
                        "recording stopped: the disk of {} is full ({e}) after {} crops ({:.1} MB written this session); the pipeline goes on without recording, and {} holds a readable dataset of what was written",
                        self.dir.display(),
                        self.shared.recorded.load(Ordering::Relaxed),
                        self.bytes() as f64 / 1e6,
                        self.dir.display(),
                    );
                    error!(dir = %self.dir.display(), error_kind = "record_disk_full", "{text}");
                    self.stop(&mut report, StopKind::DiskFull, text);
                }
                Err(e) => {
                    let n = self.shared.failed.fetch_add(1, Ordering::Relaxed) + 1;
                    if self.logged_failures < 5 {
                        self.logged_failures += 1;
                        warn!(seq = job.row.seq, error = %e, failed = n, error_kind = "record_write", "cannot record a crop (counted; recording goes on)");
                    }
                }
            }
        }
        report
    }

    fn stop(&mut self, report: &mut WriterReport, kind: StopKind, text: String) {
        self.shared.stopped.store(true, Ordering::Relaxed);
        self.shared.dropped_stopped.fetch_add(1, Ordering::Relaxed);
        report.stop = Some((kind, text));
    }

    fn bytes(&self) -> u64 {
        self.shared.bytes.load(Ordering::Relaxed)
    }

    /// Writes one crop; `Ok(false)` when it would exceed the size limit
    /// (nothing written).
    fn write(&mut self, job: &Job) -> Result<bool, WriteError> {
        let name = files::crop_name(job.sequence, job.frame);
        let crop_rel = format!("crops/{name}");
        let crop_path = self.dir.join(&crop_rel);
        let crop_png = encode_png(&job.crop, CROP_SIZE, &crop_path)?;
        let context = match &job.context {
            Some(px) => {
                let rel = format!("context/{name}");
                let path = self.dir.join(&rel);
                let png = encode_png(px, CONTEXT_SIZE, &path)?;
                Some((rel, path, png))
            }
            None => None,
        };
        let context_rel = context.as_ref().map_or("", |c| c.0.as_str());
        let tracks_line = files::tracks_line(&crop_rel, context_rel, job);
        let index_line = files::index_line(&crop_rel, job);
        let size = (crop_png.len()
            + context.as_ref().map_or(0, |c| c.2.len())
            + tracks_line.len()
            + index_line.len()) as u64;
        if self.bytes() + size > self.max_bytes {
            return Ok(false);
        }
        let mut written: Vec<PathBuf> = Vec::with_capacity(2);
        let result = (|| {
            atomic_write(&crop_path, &crop_png)?;
            written.push(crop_path.clone());
            if let Some((_, path, png)) = &context {
                atomic_write(path, png)?;
                written.push(path.clone());
            }
            let tracks_path = self.dir.join(files::TRACKS);
            if let Err(e) = self.tracks.write_all(tracks_line.as_bytes()) {
                // Cut a partial row off again (this frees space, even on a
                // full disk).
                let _ = self.tracks.set_len(self.tracks_len);
                return Err(io(&tracks_path)(e));
            }
            let index_path = self.dir.join(files::INDEX);
            if let Err(e) = self.index.write_all(index_line.as_bytes()) {
                let _ = self.index.set_len(self.index_len);
                let _ = self.tracks.set_len(self.tracks_len);
                return Err(io(&index_path)(e));
            }
            Ok(())
        })();
        match result {
            Ok(()) => {
                self.index_len += index_line.len() as u64;
                self.tracks_len += tracks_line.len() as u64;
                self.shared.bytes.fetch_add(size, Ordering::Relaxed);
                Ok(true)
            }
            Err(e) => {
                for p in written {
                    let _ = std::fs::remove_file(p);
                }
                Err(e)
            }
        }
    }
}

/// Opens `path` for appending; a new or empty file gets `header` first.
fn append(path: &Path, header: &str) -> Result<File, WriteError> {
    let mut f = OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(io(path))?;
    let len = f.metadata().map_err(io(path))?.len();
    if len == 0 {
        f.write_all(header.as_bytes()).map_err(io(path))?;
    } else if !ends_with_newline(path, len)? {
        // A recorder killed in the middle of a row (rare: rows are one
        // write each): end that row so that the next ones stay readable.
        f.write_all(b"\n").map_err(io(path))?;
    }
    Ok(f)
}

fn ends_with_newline(path: &Path, len: u64) -> Result<bool, WriteError> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = File::open(path).map_err(io(path))?;
    f.seek(SeekFrom::Start(len - 1)).map_err(io(path))?;
    let mut b = [0u8; 1];
    f.read_exact(&mut b).map_err(io(path))?;
    Ok(b[0] == b'\n')
}

/// Writes `path` as `<path>.part`, then renames it into place; the partial
/// file is removed when anything fails.
fn atomic_write(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    let mut part = path.as_os_str().to_owned();
    part.push(".part");
    let part = PathBuf::from(part);
    let result = File::create(&part)
        .and_then(|mut f| f.write_all(bytes))
        .and_then(|()| std::fs::rename(&part, path));
    result.map_err(|e| {
        let _ = std::fs::remove_file(&part);
        io(path)(e)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::intake::Row;
    use hde_shm_types::PixelBox;
    use hde_vision::context::CONTEXT_BYTES;

    fn job(sequence: u32, frame: u32, seq: u64) -> Job {
        Job {
            sequence,
            frame,
            crop: vec![7; CROP_SIZE * CROP_SIZE * 3],
            context: Some(vec![9; CONTEXT_BYTES]),
            row: Row {
                track_id: 4,
                seq,
                capture_ns: seq * 1000,
                class: 2,
                source_box: PixelBox {
                    x0: 1.0,
                    y0: 2.0,
                    x1: 30.0,
                    y1: 20.0,
                },
                square: (15.5, 11.0, 29.0),
                frame_size: (64, 48),
                context: None,
                foot_velocity: None,
                pose: None,
            },
        }
    }

    fn temp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("hde-writer-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn crops_are_written_whole_and_the_size_limit_writes_nothing_more() {
        let dir = temp("limit");
        std::fs::create_dir_all(&dir).unwrap();
        let shared = Arc::new(Shared::default());
        let (tx, rx) = std::sync::mpsc::sync_channel(8);
        for f in 0..4 {
            tx.send(job(3, f, 10 + f as u64)).unwrap();
        }
        drop(tx);
        // Room for about two crops (each a few hundred bytes compressed).
        let one = encode_png(&job(0, 0, 0).crop, CROP_SIZE, &dir)
            .unwrap()
            .len()
            + encode_png(&vec![9; CONTEXT_BYTES], CONTEXT_SIZE, &dir)
                .unwrap()
                .len();
        let w = Writer::open(&dir, 2 * one as u64 + 600, shared.clone()).unwrap();
        let report = w.run(rx);
        assert_eq!(report.stop.as_ref().map(|s| &s.0), Some(&StopKind::MaxSize));
        assert_eq!(shared.recorded.load(Ordering::Relaxed), 2);
        assert_eq!(shared.dropped_stopped.load(Ordering::Relaxed), 2);
        let index = std::fs::read_to_string(dir.join(files::INDEX)).unwrap();
        assert_eq!(
            index,
            "file,sequence,frame,class,theta_image\n\
             crops/s00003_f00000.png,3,0,car,\ncrops/s00003_f00001.png,3,1,car,\n"
        );
        let tracks = std::fs::read_to_string(dir.join(files::TRACKS)).unwrap();
        assert_eq!(tracks.lines().count(), 3);
        assert!(
            tracks.contains(",4,11,11000,car,1.00,2.00,30.00,20.00,"),
            "{tracks}"
        );
        let mut names: Vec<String> = std::fs::read_dir(dir.join("crops"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, ["s00003_f00000.png", "s00003_f00001.png"]);
        assert!(shared.bytes.load(Ordering::Relaxed) <= 2 * one as u64 + 600);
        // A second session appends after the first, without a second header.
        assert_eq!(files::next_sequence(&dir).unwrap(), 4);
        let shared = Arc::new(Shared::default());
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        tx.send(job(4, 0, 0)).unwrap();
        drop(tx);
        Writer::open(&dir, 1 << 20, shared).unwrap().run(rx);
        let index = std::fs::read_to_string(dir.join(files::INDEX)).unwrap();
        assert_eq!(index.matches("file,").count(), 1);
        assert!(
            index.ends_with("crops/s00004_f00000.png,4,0,car,\n"),
            "{index}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
