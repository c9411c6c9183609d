//! What the file systems behind `/dev/shm` and iceoryx2's root path can
//! hold, and the verdict on a [`Need`]: one line naming what is needed,
//! what is free and the fixes.

use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use hde_config::Config;
use hde_shm_types::open;
use tracing::{info, warn};

use super::Need;

/// Where POSIX shared memory (`shm_open`, iceoryx2's segments) lives on
/// Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// Frame sizes offered as "would fit", largest first.
const COMMON_SIZES: [(u32, u32); 8] = [
    (3840, 2160),
    (2560, 1440),
    (1920, 1080),
    (1280, 720),
    (960, 540),
    (640, 480),
    (320, 240),
    (160, 120),
];

/// Sizes are suggested in steps of this (MiB).
const SUGGEST_STEP_MIB: u64 = 64;

const MIB: f64 = (1u64 << 20) as f64;

/// `bytes` in MiB with one decimal, as every message writes it.
pub fn mib(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / MIB)
}

/// The free space of a file system could not be read.
#[derive(Debug, thiserror::Error)]
#[error("cannot read the free space of {}", dir.display())]
pub struct SpaceError {
    /// The folder.
    pub dir: PathBuf,
    /// statvfs's error.
    #[source]
    pub source: nix::Error,
}

/// One file system as a check sees it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Space {
    /// The folder (the nearest one that exists).
    pub dir: PathBuf,
    /// Bytes free for an unprivileged writer.
    pub free: u64,
    /// Its size.
    pub total: u64,
    /// Bytes the domain's existing files in it will still take: a segment
    /// gets its pages when they are first written, so what is free now is
    /// partly promised to segments already created.
    pub pending: u64,
    /// Its device, so that two folders on one file system are judged
    /// together.
    pub device: u64,
}

impl Space {
    /// Reads the file system of `dir` (or of its nearest existing parent)
    /// and the unwritten part of the files in it whose name starts with
    /// `file_prefix` (none when it is empty).
    pub fn read(dir: &Path, file_prefix: &str) -> Result<Space, SpaceError> {
        let dir = dir
            .ancestors()
            .find(|d| d.is_dir())
            .unwrap_or(Path::new("/"))
            .to_path_buf();
        let err = |source| SpaceError {
            dir: dir.clone(),
            source,
        };
        let st = nix::sys::statvfs::statvfs(&dir).map_err(err)?;
        let device = nix::sys::stat::stat(&dir).map_err(err)?.st_dev;
        // fsblkcnt_t, c_ulong and dev_t are not u64 on every target.
        #[allow(clippy::unnecessary_cast)]
        let (free, total, device) = {
            let frag = st.fragment_size() as u64;
            (
                st.blocks_available() as u64 * frag,
                st.blocks() as u64 * frag,
                device as u64,
            )
        };
        let pending = if file_prefix.is_empty() {
            0
        } else {
            pending_bytes(&dir, file_prefix)
        };
        Ok(Space {
            dir,
            free,
            total,
            pending,
            device,
        })
    }
}

/// The bytes of `dir`'s files named `file_prefix…` not yet backed by pages.
fn pending_bytes(dir: &Path, file_prefix: &str) -> u64 {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return 0;
    };
    rd.flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(file_prefix))
        .filter_map(|e| e.metadata().ok())
        .filter(|m| m.is_file())
        .map(|m| m.len().saturating_sub(m.blocks() * 512))
        .sum()
}

/// Which folder is too small.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Place {
    /// `/dev/shm`: the segments.
    Shm,
    /// iceoryx2's root path: node and service files.
    Root,
}

/// A need that does not fit: what the one-line refusal says.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}", self.line())]
pub struct TooSmall {
    /// Which folder.
    pub place: Place,
    /// The folder.
    pub dir: PathBuf,
    /// Who needs it.
    pub what: String,
    /// Bytes needed (with what existing segments will still take).
    pub need: u64,
    /// Of which the existing segments' unwritten part.
    pub pending: u64,
    /// Bytes free.
    pub free: u64,
    /// The file system's size.
    pub total: u64,
    /// The largest common frame size that would fit, if frames are the
    /// question and one does.
    pub fits: Option<(u32, u32)>,
    /// The size to give the file system, MiB.
    pub suggest_mib: u64,
}

impl TooSmall {
    /// The refusal, one line.
    pub fn line(&self) -> String {
        let dir = self.dir.display();
        let pending = if self.pending > 0 {
            format!(
                " (with {} that segments already created will still take)",
                mib(self.pending)
            )
        } else {
            String::new()
        };
        let head = format!(
            "{dir} is too small: {} needs {}{pending}, and {dir} has {} free (of {})",
            self.what,
            mib(self.need),
            mib(self.free),
            mib(self.total)
        );
        let s = self.suggest_mib;
        match self.place {
            Place::Shm => {
                let fits = self
                    .fits
                    .map(|(w, h)| format!(" ({w}x{h} would fit)"))
                    .unwrap_or_default();
                format!(
                    "{head}; use a smaller resolution{fits}, or give {dir} at least {s} MiB \
                     (a container: `docker run --shm-size={s}m`; a board: \
                     `mount -o remount,size={s}m {dir}`)"
                )
            }
            Place::Root => format!(
                "{head}; iceoryx2 keeps its node and service files there: give it at least \
                 {s} MiB of space, or free some"
            ),
        }
    }
}

/// `used + need` rounded up to the next [`SUGGEST_STEP_MIB`], in MiB.
pub(crate) fn suggest(used: u64, need: u64) -> u64 {
    let mib = (used + need).div_ceil(1 << 20);
    mib.div_ceil(SUGGEST_STEP_MIB).max(1) * SUGGEST_STEP_MIB
}

/// Whether `need` fits in `shm` (and iceoryx2's root path `root`, which may
/// be the same file system): the pure verdict.
pub fn judge(need: &Need, shm: &Space, root: Option<&Space>) -> Result<(), TooSmall> {
    let same = root.is_some_and(|r| r.device == shm.device);
    let root_part = if same { need.root } else { 0 };
    let wanted = need.bytes() + root_part + shm.pending;
    if wanted > shm.free {
        let fits = need.frames.and_then(|f| {
            let room = shm
                .free
                .saturating_sub(shm.pending + need.others + root_part);
            COMMON_SIZES
                .into_iter()
                .filter(|&(w, h)| {
                    u64::from(w) * u64::from(h) < u64::from(f.size.0) * u64::from(f.size.1)
                })
                .find(|&(w, h)| f.bytes_for(w as usize * h as usize * 3) <= room)
        });
        return Err(TooSmall {
            place: Place::Shm,
            dir: shm.dir.clone(),
            what: need.what.clone(),
            need: wanted,
            pending: shm.pending,
            free: shm.free,
            total: shm.total,
            fits,
            suggest_mib: suggest(shm.total.saturating_sub(shm.free), wanted),
        });
    }
    match root {
        Some(r) if !same && need.root > r.free => Err(TooSmall {
            place: Place::Root,
            dir: r.dir.clone(),
            what: need.what.clone(),
            need: need.root,
            pending: 0,
            free: r.free,
            total: r.total,
            fits: None,
            suggest_mib: suggest(r.total.saturating_sub(r.free), need.root),
        }),
        _ => Ok(()),
    }
}

/// Checks `need` against `/dev/shm` and the iceoryx2 root path of `cfg`'s
/// domain, logging the budget. A file system whose size cannot be read is
/// a warning, not a refusal (iceoryx2 will say what is wrong with it).
pub fn enforce(need: &Need, cfg: &Config) -> Result<(), TooSmall> {
    let iox = match open::iceoryx2_config(&cfg.instance.iceoryx2_prefix) {
        Ok(c) => c,
        Err(e) => {
            warn!(error = %e, error_kind = "shm_budget", "shared-memory budget not checked");
            return Ok(());
        }
    };
    let prefix = iox.global.prefix.to_string();
    let root_dir = PathBuf::from(iox.global.root_path().to_string());
    let shm = match Space::read(Path::new(SHM_DIR), &prefix) {
        Ok(s) => s,
        Err(e) => {
            warn!(error = %e, error_kind = "shm_budget", "shared-memory budget not checked");
            return Ok(());
        }
    };
    let root = Space::read(&root_dir, "")
        .inspect_err(
            |e| warn!(error = %e, error_kind = "shm_budget", "iceoryx2's root path not checked"),
        )
        .ok();
    judge(need, &shm, root.as_ref())?;
    info!(
        need = %mib(need.bytes() + shm.pending),
        free = %mib(shm.free),
        total = %mib(shm.total),
        "shared memory: room in {} for {}",
        shm.dir.display(),
        need.what
    );
    Ok(())
}
