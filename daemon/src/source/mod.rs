//! Capture sources (`--source`): where frames come from.
//!
//! Every real source implements [`FrameSource`]: `next_frame` waits up to a
//! timeout and lends the decoder's buffer as a [`RawFrame`] (RGB8 rows with
//! a stride), which the capture stage copies once into the loaned
//! shared-memory sample. The synthetic scene renders straight into the
//! sample and is driven by the capture stage itself.
//!
//! * `gst:<pipeline>` — any GStreamer pipeline; hde appends
//!   `videoconvert ! video/x-raw,format=RGB ! appsink` ([`gst::GstSource`]);
//! * `file:<path>` — a video file through `decodebin` (same type);
//! * `images:<dir>` — the images of a folder in name order
//!   ([`images::ImageSource`]);
//! * `mcap:<file>` — a recording of `hde run --record` ([`mcap::McapSource`]),
//!   with its camera poses and box sets ([`Recorded`]);
//! * `synthetic` — the built-in aerial scene with ground truth.
//!
//! The string is parsed with the config ([`SourceUri`], in `hde-config`).

pub mod gst;
pub mod images;
pub mod mcap;

use std::path::PathBuf;
use std::time::Duration;

pub use hde_config::source::{SourceError, SourceUri};

/// A source that cannot be opened or failed while running.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The file or folder does not exist or cannot be read.
    #[error("source {uri}: cannot read {path}: {reason}")]
    Missing {
        /// The `--source` string.
        uri: String,
        /// The path.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A folder without a single image.
    #[error("source {uri}: no .png, .jpg, .jpeg, .ppm or .bmp files in {path}")]
    NoImages {
        /// The `--source` string.
        uri: String,
        /// The folder.
        path: PathBuf,
    },
    /// GStreamer could not be initialised.
    #[error("GStreamer cannot be initialised: {0}")]
    Init(String),
    /// The pipeline string does not parse or misses elements.
    #[error("source {uri}: bad GStreamer pipeline {pipeline:?}: {reason}")]
    Pipeline {
        /// The `--source` string.
        uri: String,
        /// The full pipeline hde built.
        pipeline: String,
        /// GStreamer's message.
        reason: String,
    },
    /// The pipeline reported an error (before or after the first frame).
    #[error("source {uri}: {reason}{}", debug.as_deref().map(|d| format!(" ({d})")).unwrap_or_default())]
    Stream {
        /// The `--source` string.
        uri: String,
        /// GStreamer's error message.
        reason: String,
        /// GStreamer's debug detail (element and cause).
        debug: Option<String>,
    },
    /// The decoder delivered something that is not a usable RGB frame.
    #[error("source {uri}: unusable frame: {reason}")]
    BadFrame {
        /// The `--source` string.
        uri: String,
        /// What was wrong.
        reason: String,
    },
}

impl OpenError {
    /// Whether retrying (restarting the capture) can help: a live
    /// pipeline's stream error may be a camera that comes back; a missing
    /// file, a bad pipeline string or a corrupt file will not.
    pub fn is_permanent(&self) -> bool {
        !matches!(self, OpenError::Stream { .. } | OpenError::BadFrame { .. })
    }
}

/// How a real source is opened.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceOptions {
    /// The `--source` string (for messages).
    pub uri: String,
    /// Frame rate of sources without their own (images).
    pub fps: f64,
    /// At end of stream, start again from the first frame.
    pub looping: bool,
    /// Deliver recorded frames at their own rate (a file plays like a
    /// camera); `false`: as fast as they are taken.
    pub realtime: bool,
}

/// One decoded frame, lent by the source until the next call.
#[derive(Debug, Clone, Copy)]
pub struct RawFrame<'a> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Bytes from one row to the next (≥ 3 × width).
    pub stride: usize,
    /// RGB8 rows; at least `stride × (height − 1) + 3 × width` bytes.
    pub data: &'a [u8],
    /// What a recording holds about the frame (`mcap:` only).
    pub recorded: Option<&'a Recorded>,
}

/// What a recording (`mcap:`) holds about one frame besides its pixels.
#[derive(Debug, Clone, Copy, Default)]
pub struct Recorded {
    /// Time since the recording's first frame, ns.
    pub offset_ns: u64,
    /// Its capture time on this run's clock at the recorded spacing (at its
    /// own pace); `None`: the instant it is received (as fast as possible).
    pub capture_ns: Option<u64>,
    /// The recorded camera pose (its `meta` is the new frame's).
    pub camera: Option<hde_shm_types::CameraPose>,
    /// The recorded box set (its `meta` is the new frame's).
    pub detections: Option<hde_shm_types::Detections>,
}

impl RawFrame<'_> {
    /// Checks that the rows fit the buffer.
    pub fn check(&self) -> Result<(), String> {
        let row = 3 * self.width as usize;
        if self.width == 0 || self.height == 0 {
            return Err(format!("empty frame {}x{}", self.width, self.height));
        }
        if self.stride < row {
            return Err(format!(
                "stride {} is shorter than a row of {} bytes",
                self.stride, row
            ));
        }
        let need = self.stride * (self.height as usize - 1) + row;
        if self.data.len() < need {
            return Err(format!(
                "{} bytes for a {}x{} frame with stride {} (needs {need})",
                self.data.len(),
                self.width,
                self.height,
                self.stride
            ));
        }
        Ok(())
    }
}

/// What one wait for a frame gave.
#[derive(Debug)]
pub enum Next<'a> {
    /// A frame.
    Frame(RawFrame<'a>),
    /// Nothing within the timeout (a live source between frames, or one
    /// that stalls).
    Pending,
    /// End of stream (never with `looping`).
    End,
}

/// A source of RGB frames.
pub trait FrameSource {
    /// Waits up to `timeout` for the next frame.
    fn next_frame(&mut self, timeout: Duration) -> Result<Next<'_>, OpenError>;
    /// Frames skipped because they could not be decoded (counted, logged,
    /// the run goes on).
    fn skipped(&self) -> u64 {
        0
    }
}

/// Opens a real source (`file:`, `gst:`, `images:` or `mcap:`); `None` for
/// `synthetic`.
pub fn open(
    uri: &SourceUri,
    opts: &SourceOptions,
) -> Option<Result<Box<dyn FrameSource>, OpenError>> {
    Some(match uri {
        SourceUri::Synthetic => return None,
        SourceUri::File(path) => {
            gst::GstSource::file(path, opts).map(|s| Box::new(s) as Box<dyn FrameSource>)
        }
        SourceUri::Gst(pipeline) => {
            gst::GstSource::pipeline(pipeline, opts).map(|s| Box::new(s) as Box<dyn FrameSource>)
        }
        SourceUri::Images(dir) => {
            images::ImageSource::open(dir, opts).map(|s| Box::new(s) as Box<dyn FrameSource>)
        }
        SourceUri::Mcap(file) => {
            mcap::McapSource::open(file, opts).map(|s| Box::new(s) as Box<dyn FrameSource>)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_frames_are_checked_against_their_buffer() {
        let data = [0u8; 10 * 4 * 3];
        let f = |w, h, stride, len| RawFrame {
            width: w,
            height: h,
            stride,
            data: &data[..len],
            recorded: None,
        };
        assert!(f(10, 4, 30, 120).check().is_ok());
        assert!(f(10, 4, 32, 120).check().is_err()); // 3 × 32 + 30 > 120
        assert!(f(10, 4, 29, 120).check().unwrap_err().contains("stride"));
        assert!(f(0, 4, 30, 120).check().is_err());
        assert!(f(10, 4, 30, 100).check().unwrap_err().contains("needs 120"));
    }
}
