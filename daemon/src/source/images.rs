//! `images:<dir>`: the images of a folder in name order, at `source.fps`.
//!
//! PNG, JPEG, PPM and BMP files are read (other files are ignored); one that
//! cannot be decoded is logged, counted in [`FrameSource::skipped`] and
//! skipped, and the run goes on. Images may differ in size.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use tracing::warn;

use super::{FrameSource, Next, OpenError, RawFrame, SourceOptions};

const EXTENSIONS: [&str; 5] = ["png", "jpg", "jpeg", "ppm", "bmp"];

/// A folder of images played as a camera.
pub struct ImageSource {
    files: Vec<PathBuf>,
    next: usize,
    looping: bool,
    period: Duration,
    realtime: bool,
    due: Option<Instant>,
    current: Option<image::RgbImage>,
    skipped: u64,
}

impl ImageSource {
    /// Lists `dir`; fails when it cannot be read or holds no image.
    pub fn open(dir: &Path, opts: &SourceOptions) -> Result<ImageSource, OpenError> {
        let rd = std::fs::read_dir(dir).map_err(|e| OpenError::Missing {
            uri: opts.uri.clone(),
            path: dir.to_owned(),
            reason: e.to_string(),
        })?;
        let mut files: Vec<PathBuf> = rd
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.extension()
                    .and_then(|e| e.to_str())
                    .is_some_and(|e| EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
            })
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(OpenError::NoImages {
                uri: opts.uri.clone(),
                path: dir.to_owned(),
            });
        }
        Ok(ImageSource {
            files,
            next: 0,
            looping: opts.looping,
            period: Duration::from_secs_f64(1.0 / opts.fps),
            realtime: opts.realtime,
            due: None,
            current: None,
            skipped: 0,
        })
    }

    /// The files it plays, in order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
}

impl FrameSource for ImageSource {
    fn next_frame(&mut self, timeout: Duration) -> Result<Next<'_>, OpenError> {
        self.current = None;
        if self.realtime {
            let now = Instant::now();
            let due = *self.due.get_or_insert(now);
            if due > now {
                let wait = due - now;
                if wait > timeout {
                    std::thread::sleep(timeout);
                    return Ok(Next::Pending);
                }
                std::thread::sleep(wait);
            }
            self.due = Some(due.max(now.checked_sub(self.period).unwrap_or(now)) + self.period);
        }
        // At most one pass over the list per call: a folder of undecodable
        // files ends instead of spinning.
        for _ in 0..self.files.len() {
            if self.next == self.files.len() {
                if !self.looping || self.skipped as usize >= self.files.len() {
                    return Ok(Next::End);
                }
                self.next = 0;
            }
            let path = &self.files[self.next];
            self.next += 1;
            match image::open(path) {
                Ok(img) => {
                    let img = self.current.insert(img.into_rgb8());
                    let (width, height) = img.dimensions();
                    return Ok(Next::Frame(RawFrame {
                        width,
                        height,
                        stride: 3 * width as usize,
                        data: img.as_raw(),
                        recorded: None,
                    }));
                }
                Err(e) => {
                    self.skipped += 1;
                    warn!(file = %path.display(), error = %e, error_kind = "bad_image", "skipping an image that cannot be decoded");
                }
            }
        }
        Ok(Next::End)
    }

    fn skipped(&self) -> u64 {
        self.skipped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(looping: bool) -> SourceOptions {
        SourceOptions {
            uri: "images:test".into(),
            fps: 1000.0,
            looping,
            realtime: false,
        }
    }

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("hde-images-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn plays_images_in_name_order_skipping_broken_ones() {
        let d = temp_dir("order");
        for (name, w, v) in [("b.png", 8, 20u8), ("a.png", 4, 10), ("c.png", 6, 30)] {
            image::RgbImage::from_pixel(w, 2, image::Rgb([v, v, v]))
                .save(d.join(name))
                .unwrap();
        }
        std::fs::write(d.join("b2.jpg"), b"not a jpeg").unwrap();
        std::fs::write(d.join("notes.txt"), b"ignored").unwrap();
        let mut s = ImageSource::open(&d, &opts(false)).unwrap();
        assert_eq!(s.files().len(), 4);
        let mut got = Vec::new();
        loop {
            match s.next_frame(Duration::from_secs(1)).unwrap() {
                Next::Frame(f) => {
                    f.check().unwrap();
                    got.push((f.width, f.data[0]));
                }
                Next::Pending => {}
                Next::End => break,
            }
        }
        assert_eq!(got, vec![(4, 10), (8, 20), (6, 30)]);
        assert_eq!(s.skipped(), 1);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn loops_when_asked() {
        let d = temp_dir("loop");
        image::RgbImage::new(2, 2).save(d.join("only.png")).unwrap();
        let mut s = ImageSource::open(&d, &opts(true)).unwrap();
        for _ in 0..5 {
            assert!(matches!(
                s.next_frame(Duration::from_secs(1)).unwrap(),
                Next::Frame(_)
            ));
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn missing_and_empty_folders_are_errors_naming_them() {
        let e = ImageSource::open(Path::new("no/such/dir"), &opts(false))
            .err()
            .unwrap();
        assert!(matches!(e, OpenError::Missing { .. }) && e.to_string().contains("no/such/dir"));
        let d = temp_dir("empty");
        let e = ImageSource::open(&d, &opts(false)).err().unwrap();
        assert!(matches!(e, OpenError::NoImages { .. }), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
