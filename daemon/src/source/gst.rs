//! `gst:` and `file:` sources: a GStreamer pipeline ending in an appsink
//! that delivers RGB8.
//!
//! hde appends `videoconvert ! video/x-raw,format=RGB ! appsink` to the
//! user's pipeline, so one string covers V4L2 (`v4l2src`), RTSP
//! (`rtspsrc … ! decodebin`), files and the Jetson camera
//! (`nvarguscamerasrc ! nvvidconv`). A `file:` source is
//! `filesrc ! decodebin` with the location set as a property (no quoting).
//! The frame's size is read from each sample's caps, so a resolution change
//! mid-stream is seen on the frame it happens.

use std::path::Path;
use std::time::Duration;

use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_app as gst_app;
use gstreamer_video as gst_video;
use tracing::{info, warn};

use super::{FrameSource, Next, OpenError, RawFrame, SourceOptions};

const SINK: &str = "hde_sink";
const FILESRC: &str = "hde_src";
/// How often a wait for a frame looks at the bus for errors.
const BUS_POLL: Duration = Duration::from_millis(20);
/// What hde appends to every pipeline.
const TAIL: &str = "videoconvert ! video/x-raw,format=RGB ! appsink name=hde_sink";

/// A running GStreamer pipeline with an RGB appsink.
pub struct GstSource {
    uri: String,
    pipeline: gst::Pipeline,
    sink: gst_app::AppSink,
    bus: gst::Bus,
    looping: bool,
    /// The buffer lent by the last `next_frame`.
    current: Option<gst::MappedBuffer<gst::buffer::Readable>>,
    size: Option<(u32, u32)>,
    frames: u64,
    /// Presentation time of the last frame, ns.
    last_pts: Option<u64>,
    /// Frames missing from the stream (gaps in the presentation times: a
    /// corrupt stretch of a file the decoder skipped, or frames a camera
    /// dropped).
    missing: u64,
}

impl GstSource {
    /// `file:PATH`: the file through `decodebin`.
    pub fn file(path: &Path, opts: &SourceOptions) -> Result<GstSource, OpenError> {
        // A clear message for the common mistake, before GStreamer's own.
        std::fs::File::open(path).map_err(|e| OpenError::Missing {
            uri: opts.uri.clone(),
            path: path.to_owned(),
            reason: e.to_string(),
        })?;
        let desc = format!("filesrc name={FILESRC} ! decodebin ! {TAIL}");
        let s = GstSource::launch(&desc, opts)?;
        if let Some(src) = s.pipeline.by_name(FILESRC) {
            src.set_property("location", path.display().to_string());
        }
        s.play()
    }

    /// `gst:PIPELINE`: the user's pipeline, RGB caps and appsink appended.
    /// A live source (a camera) drops stale frames in the appsink, which
    /// keeps at most two: the newest frame matters. A recorded one is
    /// read without loss.
    pub fn pipeline(pipeline: &str, opts: &SourceOptions) -> Result<GstSource, OpenError> {
        let desc = format!("{pipeline} ! {TAIL}");
        GstSource::launch(&desc, opts)?.play()
    }

    fn launch(desc: &str, opts: &SourceOptions) -> Result<GstSource, OpenError> {
        gst::init().map_err(|e| OpenError::Init(e.to_string()))?;
        let bad = |reason: String| OpenError::Pipeline {
            uri: opts.uri.clone(),
            pipeline: desc.to_owned(),
            reason,
        };
        let element = gst::parse::launch(desc).map_err(|e| bad(e.to_string()))?;
        let pipeline = element
            .downcast::<gst::Pipeline>()
            .map_err(|_| bad("not a pipeline".into()))?;
        let sink = pipeline
            .by_name(SINK)
            .and_then(|e| e.downcast::<gst_app::AppSink>().ok())
            .ok_or_else(|| bad("the appsink hde appends is missing".into()))?;
        let bus = pipeline
            .bus()
            .ok_or_else(|| bad("the pipeline has no bus".into()))?;
        sink.set_max_buffers(2);
        sink.set_property("sync", opts.realtime);
        Ok(GstSource {
            uri: opts.uri.clone(),
            pipeline,
            sink,
            bus,
            looping: opts.looping,
            current: None,
            size: None,
            frames: 0,
            last_pts: None,
            missing: 0,
        })
    }

    fn play(self) -> Result<GstSource, OpenError> {
        match self.pipeline.set_state(gst::State::Playing) {
            Ok(gst::StateChangeSuccess::NoPreroll) => {
                info!(source = %self.uri, "live source: the newest frame wins when the pipeline lags");
                self.sink.set_drop(true);
                Ok(self)
            }
            Ok(_) => Ok(self),
            // The reason is on the bus.
            Err(_) => Err(self.bus_error().unwrap_or_else(|| OpenError::Stream {
                uri: self.uri.clone(),
                reason: "the pipeline cannot start".into(),
                debug: None,
            })),
        }
    }

    /// The first error message on the bus, if any (warnings are logged).
    fn bus_error(&self) -> Option<OpenError> {
        while let Some(msg) = self
            .bus
            .pop_filtered(&[gst::MessageType::Error, gst::MessageType::Warning])
        {
            match msg.view() {
                gst::MessageView::Error(e) => {
                    return Some(OpenError::Stream {
                        uri: self.uri.clone(),
                        reason: e.error().to_string(),
                        debug: e.debug().map(|d| d.to_string()),
                    })
                }
                gst::MessageView::Warning(w) => {
                    warn!(source = %self.uri, warning = %w.error(), error_kind = "source_warning", "GStreamer warning");
                }
                _ => {}
            }
        }
        None
    }

    fn rewind(&mut self) -> Result<(), OpenError> {
        info!(source = %self.uri, frames = self.frames, "end of stream; looping");
        self.last_pts = None;
        self.pipeline
            .seek_simple(
                gst::SeekFlags::FLUSH | gst::SeekFlags::KEY_UNIT,
                gst::ClockTime::ZERO,
            )
            .map_err(|e| OpenError::Stream {
                uri: self.uri.clone(),
                reason: format!("cannot seek back to the start for --loop: {e}"),
                debug: None,
            })
    }
}

impl GstSource {
    /// Counts frames missing before a buffer from its presentation time.
    fn note_gap(
        &mut self,
        pts: Option<gst::ClockTime>,
        duration: Option<gst::ClockTime>,
        info: &gst_video::VideoInfo,
    ) {
        let Some(pts) = pts.map(gst::ClockTime::nseconds) else {
            return;
        };
        let fps = info.fps();
        let period = duration
            .map(gst::ClockTime::nseconds)
            .filter(|&d| d > 0)
            .or_else(|| {
                (fps.numer() > 0 && fps.denom() > 0)
                    .then(|| 1_000_000_000 * fps.denom() as u64 / fps.numer() as u64)
            });
        if let (Some(last), Some(period)) = (self.last_pts, period) {
            let gap = pts.saturating_sub(last);
            // Half a frame of slack for rounded timestamps.
            if gap > period + period / 2 {
                let lost = (gap + period / 2) / period - 1;
                self.missing += lost;
                warn!(source = %self.uri, lost, after_frame = self.frames, total_missing = self.missing, error_kind = "frames_missing", "frames missing from the stream (corrupt or dropped by the source)");
            }
        }
        self.last_pts = Some(pts);
    }
}

impl FrameSource for GstSource {
    fn skipped(&self) -> u64 {
        self.missing
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Next<'_>, OpenError> {
        self.current = None;
        if let Some(e) = self.bus_error() {
            return Err(e);
        }
        // An error does not wake a waiting appsink: wait in short slices
        // and look at the bus between them.
        let deadline = std::time::Instant::now() + timeout;
        let sample = loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            let slice = left.min(BUS_POLL);
            if let Some(sample) = self
                .sink
                .try_pull_sample(gst::ClockTime::from_nseconds(slice.as_nanos() as u64))
            {
                break sample;
            }
            if let Some(e) = self.bus_error() {
                return Err(e);
            }
            if self.sink.is_eos() {
                if self.looping && self.frames > 0 {
                    self.rewind()?;
                    return Ok(Next::Pending);
                }
                return Ok(Next::End);
            }
            if left.is_zero() {
                return Ok(Next::Pending);
            }
        };
        let uri = self.uri.clone();
        let bad = |reason: String| OpenError::BadFrame {
            uri: uri.clone(),
            reason,
        };
        let caps = sample
            .caps()
            .ok_or_else(|| bad("sample without caps".into()))?;
        let info = gst_video::VideoInfo::from_caps(caps).map_err(|e| bad(e.to_string()))?;
        let (w, h) = (info.width(), info.height());
        let stride =
            usize::try_from(info.stride()[0]).map_err(|_| bad("negative stride".into()))?;
        if self.size != Some((w, h)) {
            match self.size {
                None => info!(source = %self.uri, width = w, height = h, "first frame"),
                Some((w0, h0)) => {
                    warn!(source = %self.uri, from = %format!("{w0}x{h0}"), to = %format!("{w}x{h}"), error_kind = "frame_size_changed", "frame size changed mid-stream")
                }
            }
            self.size = Some((w, h));
        }
        let buffer = sample
            .buffer_owned()
            .ok_or_else(|| bad("sample without buffer".into()))?;
        self.note_gap(buffer.pts(), buffer.duration(), &info);
        let mapped = buffer
            .into_mapped_buffer_readable()
            .map_err(|_| bad("buffer cannot be mapped".into()))?;
        self.frames += 1;
        let data: &[u8] = self.current.insert(mapped).as_slice();
        let frame = RawFrame {
            width: w,
            height: h,
            stride,
            data,
            recorded: None,
        };
        frame.check().map_err(|reason| OpenError::BadFrame {
            uri: self.uri.clone(),
            reason,
        })?;
        Ok(Next::Frame(frame))
    }
}

impl Drop for GstSource {
    fn drop(&mut self) {
        self.current = None;
        let _ = self.pipeline.set_state(gst::State::Null);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(uri: &str) -> SourceOptions {
        SourceOptions {
            uri: uri.into(),
            fps: 30.0,
            looping: false,
            realtime: false,
        }
    }

    fn frames(src: &mut GstSource, max: usize) -> Vec<(u32, u32, u8)> {
        let mut out = Vec::new();
        while out.len() < max {
            match src.next_frame(Duration::from_secs(10)).unwrap() {
                Next::Frame(f) => out.push((f.width, f.height, f.data[0])),
                Next::Pending => continue,
                Next::End => break,
            }
        }
        out
    }

    #[test]
    fn a_test_pattern_pipeline_delivers_rgb_frames_then_ends() {
        let desc = "videotestsrc num-buffers=5 pattern=white ! video/x-raw,width=64,height=48";
        let mut src = GstSource::pipeline(desc, &opts("gst:test")).unwrap();
        let got = frames(&mut src, 10);
        assert_eq!(got, vec![(64, 48, 255); 5]);
        assert!(matches!(
            src.next_frame(Duration::from_secs(1)).unwrap(),
            Next::End
        ));
    }

    #[test]
    fn a_caps_change_mid_stream_is_seen_on_the_frame_it_happens() {
        // Two test sources one after the other through a concat: 3 frames
        // of 32x24, then 3 of 64x48; hde's tail follows the concat.
        let desc = "videotestsrc num-buffers=3 ! video/x-raw,width=32,height=24,framerate=30/1 ! c. \
            videotestsrc num-buffers=3 ! video/x-raw,width=64,height=48,framerate=30/1 ! concat name=c";
        let mut src = GstSource::pipeline(desc, &opts("gst:concat")).unwrap();
        let sizes: Vec<(u32, u32)> = frames(&mut src, 10).iter().map(|f| (f.0, f.1)).collect();
        assert_eq!(sizes.len(), 6, "{sizes:?}");
        assert_eq!(&sizes[..3], &[(32, 24); 3]);
        assert_eq!(&sizes[3..], &[(64, 48); 3]);
    }

    #[test]
    fn a_bad_pipeline_string_names_the_pipeline_and_the_reason() {
        let e = GstSource::pipeline("nosuchelement42 ! fakesink", &opts("gst:x"))
            .err()
            .unwrap();
        let msg = e.to_string();
        assert!(matches!(e, OpenError::Pipeline { .. }), "{msg}");
        assert!(msg.contains("nosuchelement42"), "{msg}");
        assert!(e.is_permanent());
    }

    #[test]
    fn a_missing_file_is_an_error_naming_it() {
        let e = GstSource::file(
            Path::new("no/such/clip.avi"),
            &opts("file:no/such/clip.avi"),
        )
        .err()
        .unwrap();
        assert!(matches!(e, OpenError::Missing { .. }));
        assert!(e.to_string().contains("no/such/clip.avi"), "{e}");
    }

    #[test]
    fn a_file_that_is_not_a_video_is_a_stream_error() {
        let dir = std::env::temp_dir().join(format!("hde-gst-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("not-a-video.avi");
        std::fs::write(&path, b"this is text, not a video".repeat(100)).unwrap();
        let r = GstSource::file(&path, &opts("file:not-a-video.avi")).and_then(|mut s| {
            s.next_frame(Duration::from_secs(10))
                .map(|n| matches!(n, Next::Frame(_)))
        });
        let _ = std::fs::remove_dir_all(&dir);
        let e = r.expect_err("no frame from a text file");
        assert!(matches!(e, OpenError::Stream { .. }), "{e}");
    }
}
