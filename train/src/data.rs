//! Datasets: crops with (optional) heading labels, grouped in temporally
//! continuous sequences; generated from synthetic scenes or read from disk.
//!
//! # On-disk format
//!
//! A dataset is a folder with `index.csv` and `crops/`:
//!
//! ```text
//! file,sequence,frame,class,theta_image
//! crops/s00000_f00000.png,0,0,person,1.5708
//! crops/s00000_f00001.png,0,1,person,
//! ```
//!
//! Each crop is a 192×192 RGB PNG, already square-padded and resized by
//! hde's crop kernel (or any tool following the model contract's crop
//! geometry). `sequence` groups temporally continuous frames; `frame` orders
//! them (consecutive integers = consecutive samples). `theta_image` is the
//! heading in radians by the convention of `docs/architecture.md` ("Angles"), or empty when the frame is
//! unlabeled. `class` is `person`, `car` or `unknown`. Bring your own footage
//! by writing the same layout.

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

use hde_scene::{ActorKind, Look, Scene, SceneConfig};
use hde_shm_types::{PixelBox, CROP_SIZE};
use hde_vision::crop::{crop_to_vec, BoxLimits, FrameView};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub use crate::augment::{motion_blur, push_tensor, Augment};

/// Bytes of one stored crop (HWC RGB8).
pub const CROP_BYTES: usize = CROP_SIZE * CROP_SIZE * 3;

/// A dataset could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// File system.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A malformed line of `index.csv`.
    #[error("{path}:{line}: {message}")]
    Index {
        /// The index file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A crop image that is not a 192×192 RGB PNG.
    #[error("{path}: {message}")]
    Image {
        /// The image.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The synthetic scene refused its configuration.
    #[error(transparent)]
    Scene(#[from] hde_scene::SceneError),
    /// A synthetic dataset specification that cannot be rendered.
    #[error("synthetic dataset: {0}")]
    Spec(String),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DataError + '_ {
    move |source| DataError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Actor class of a crop (0 unknown, 1 person, 2 car, as `ActorClass`).
pub type Class = u8;

/// One crop.
#[derive(Debug, Clone)]
pub struct Crop {
    /// 192×192 RGB8, row-major HWC.
    pub pixels: Vec<u8>,
    /// θ_image, radians; `None` when unlabeled.
    pub theta: Option<f32>,
    /// Actor class.
    pub class: Class,
    /// Sequence id.
    pub sequence: u32,
    /// Frame index within the sequence.
    pub frame: u32,
    /// Which of the training folders it came from (0 for one folder):
    /// what `train --mix` weighs.
    pub source: u16,
    /// The pose teacher's body landmarks, the auxiliary target of `train
    /// --aux-landmarks` ([`crate::landmarks`]); `None` for most crops.
    pub landmarks: Option<Box<crate::landmarks::Landmarks>>,
    /// The PNG it was read from ([`Dataset::read`]); `None` for crops
    /// generated in memory. What ties a crop to its recording's files.
    pub file: Option<PathBuf>,
}

/// Crops grouped by sequence (each sequence's crops are contiguous and in
/// frame order).
#[derive(Debug, Clone, Default)]
pub struct Dataset {
    /// All crops.
    pub crops: Vec<Crop>,
}

/// The index's name of a class.
pub fn class_name(c: Class) -> &'static str {
    match c {
        1 => "person",
        2 => "car",
        _ => "unknown",
    }
}

fn class_of(name: &str) -> Option<Class> {
    match name {
        "person" => Some(1),
        "car" => Some(2),
        "unknown" => Some(0),
        _ => None,
    }
}

/// Parameters of a synthetic dataset.
#[derive(Debug, Clone)]
pub struct SyntheticSpec {
    /// Seed of the first sequence; sequence `i` uses `seed + i`.
    pub seed: u64,
    /// Number of sequences.
    pub sequences: u32,
    /// Crops per sequence.
    pub frames: u32,
    /// Simulation frames between consecutive crops (at 30 fps).
    pub step: u64,
    /// Rendered image size.
    pub width: u32,
    /// Rendered image size.
    pub height: u32,
    /// Jitter the ground-truth box like an imperfect detector.
    pub box_jitter: bool,
    /// Camera range, metres.
    pub range_m: (f64, f64),
    /// Camera elevation above the actor's horizon, degrees.
    pub elevation_deg: (f64, f64),
    /// Actors, taken in turn: sequence `i` shows `actors[i % len]`.
    pub actors: Vec<ActorKind>,
    /// How the actors are drawn.
    pub look: Look,
}

impl SyntheticSpec {
    /// The scene of sequence `s`: what [`Dataset::synthetic`] renders, for
    /// tools that need the geometry behind a dataset's crops (a person when
    /// `actors` is empty, which `synthetic` refuses).
    pub fn scene_config(&self, s: u32) -> SceneConfig {
        let seed = self.seed + s as u64;
        SceneConfig {
            seed,
            width: self.width,
            height: self.height,
            actor: match self.actors.len() {
                0 => ActorKind::Person,
                n => self.actors[s as usize % n],
            },
            range_m: self.range_m,
            elevation_deg: self.elevation_deg,
            noise: 1.0 + (seed % 5) as f64,
            look: self.look,
            ..SceneConfig::default()
        }
    }
}

impl Default for SyntheticSpec {
    fn default() -> Self {
        SyntheticSpec {
            seed: 1,
            sequences: 40,
            frames: 24,
            step: 3,
            width: 480,
            height: 360,
            box_jitter: true,
            range_m: (5.0, 60.0),
            elevation_deg: (5.0, 75.0),
            actors: vec![ActorKind::Person, ActorKind::Car],
            look: Look::Blocks,
        }
    }
}

/// Converts a normalised NCHW tensor to HWC RGB8 (the quantisation
/// `hde_vision::crop::tensor_to_rgb8` defines, shared with `hde record`).
fn to_pixels(t: &[f32]) -> Vec<u8> {
    let mut out = Vec::with_capacity(CROP_BYTES);
    hde_vision::crop::tensor_to_rgb8(t, &mut out);
    out
}

impl Dataset {
    /// Renders synthetic sequences (deterministic in `spec`), calling
    /// `progress` after each sequence.
    pub fn synthetic(
        spec: &SyntheticSpec,
        mut progress: impl FnMut(u32),
    ) -> Result<Dataset, DataError> {
        if spec.actors.is_empty() {
            return Err(DataError::Spec("no actor kind to render".into()));
        }
        let mut crops = Vec::with_capacity((spec.sequences * spec.frames) as usize);
        for s in 0..spec.sequences {
            let cfg = spec.scene_config(s);
            let (kind, seed) = (cfg.actor, cfg.seed);
            let (w, h) = (cfg.width as usize, cfg.height as usize);
            let mut scene = Scene::new(cfg)?;
            let mut rgb = vec![0u8; w * h * 3];
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x005e_ed0f_b0c5);
            for f in 0..spec.frames {
                let st = scene.state_at(f as u64 * spec.step);
                scene.render(&st, &mut rgb, w * 3)?;
                let r = st.truth.rect;
                let (mut cx, mut cy) = (0.5 * (r.x0 + r.x1), 0.5 * (r.y0 + r.y1));
                let (mut bw, mut bh) = (r.x1 - r.x0, r.y1 - r.y0);
                if spec.box_jitter {
                    cx += rng.random_range(-0.08..0.08) * bw;
                    cy += rng.random_range(-0.08..0.08) * bh;
                    bw *= rng.random_range(0.9..1.15);
                    bh *= rng.random_range(0.9..1.15);
                }
                let b = PixelBox {
                    x0: (cx - bw / 2.0) as f32,
                    y0: (cy - bh / 2.0) as f32,
                    x1: (cx + bw / 2.0) as f32,
                    y1: (cy + bh / 2.0) as f32,
                };
                let frame = FrameView {
                    data: &rgb,
                    width: w as u32,
                    height: h as u32,
                    stride: w * 3,
                };
                let Ok((t, _)) = crop_to_vec(&frame, &b, &BoxLimits::default()) else {
                    continue;
                };
                let mut pixels = to_pixels(&t);
                // Motion blur on about a third of the crops (drone or actor
                // motion during exposure), as in the paper's Figure 3.
                if rng.random_bool(0.3) {
                    let angle: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                    motion_blur(&mut pixels, angle, rng.random_range(2..7));
                }
                crops.push(Crop {
                    pixels,
                    theta: Some(st.truth.theta_image as f32),
                    class: if kind == ActorKind::Person { 1 } else { 2 },
                    sequence: s,
                    frame: f,
                    source: 0,
                    landmarks: None,
                    file: None,
                });
            }
            progress(s + 1);
        }
        Ok(Dataset { crops })
    }

    /// Writes the dataset in the documented on-disk format.
    pub fn write(&self, dir: &Path) -> Result<(), DataError> {
        let crops_dir = dir.join("crops");
        std::fs::create_dir_all(&crops_dir).map_err(io(&crops_dir))?;
        let index = dir.join("index.csv");
        let mut out = std::io::BufWriter::new(std::fs::File::create(&index).map_err(io(&index))?);
        writeln!(out, "file,sequence,frame,class,theta_image").map_err(io(&index))?;
        for c in &self.crops {
            let rel = format!("crops/s{:05}_f{:05}.png", c.sequence, c.frame);
            let path = dir.join(&rel);
            let file = std::fs::File::create(&path).map_err(io(&path))?;
            let mut enc = png::Encoder::new(
                std::io::BufWriter::new(file),
                CROP_SIZE as u32,
                CROP_SIZE as u32,
            );
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let img_err = |e: png::EncodingError| DataError::Image {
                path: path.clone(),
                message: e.to_string(),
            };
            let mut w = enc.write_header().map_err(img_err)?;
            w.write_image_data(&c.pixels).map_err(img_err)?;
            w.finish().map_err(img_err)?;
            let theta = c.theta.map(|t| format!("{t:.6}")).unwrap_or_default();
            writeln!(
                out,
                "{rel},{},{},{},{theta}",
                c.sequence,
                c.frame,
                class_name(c.class)
            )
            .map_err(io(&index))?;
        }
        out.flush().map_err(io(&index))
    }

    /// Reads a dataset in the documented on-disk format.
    pub fn read(dir: &Path) -> Result<Dataset, DataError> {
        let index = dir.join("index.csv");
        let file = std::fs::File::open(&index).map_err(io(&index))?;
        let mut crops = Vec::new();
        for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
            let line = line.map_err(io(&index))?;
            if i == 0 || line.trim().is_empty() {
                continue;
            }
            let bad = |message: String| DataError::Index {
                path: index.clone(),
                line: i + 1,
                message,
            };
            let cols: Vec<&str> = line.split(',').collect();
            if cols.len() != 5 {
                return Err(bad(format!(
                    "expected 5 columns (file,sequence,frame,class,theta_image), found {}",
                    cols.len()
                )));
            }
            let sequence = cols[1]
                .parse()
                .map_err(|_| bad(format!("sequence {:?} is not an integer", cols[1])))?;
            let frame = cols[2]
                .parse()
                .map_err(|_| bad(format!("frame {:?} is not an integer", cols[2])))?;
            let class = class_of(cols[3])
                .ok_or_else(|| bad(format!("class {:?} is not person, car or unknown", cols[3])))?;
            let theta = match cols[4].trim() {
                "" => None,
                t => Some(
                    t.parse::<f32>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| bad(format!("theta_image {t:?} is not a finite number")))?,
                ),
            };
            let path = dir.join(cols[0]);
            crops.push(Crop {
                pixels: read_png(&path)?,
                theta,
                class,
                sequence,
                frame,
                source: 0,
                landmarks: None,
                file: Some(path),
            });
        }
        crops.sort_by_key(|c| (c.sequence, c.frame));
        Ok(Dataset { crops })
    }

    /// Adds `other`'s crops, renumbering its sequences after this one's so
    /// that no sequence spans both (the continuity loss's windows stay
    /// inside one).
    pub fn append(&mut self, other: Dataset) {
        let offset = self.crops.iter().map(|c| c.sequence + 1).max().unwrap_or(0);
        self.crops.extend(other.crops.into_iter().map(|mut c| {
            c.sequence += offset;
            c
        }));
    }

    /// Marks every crop as coming from training folder `source`.
    pub fn set_source(&mut self, source: u16) {
        for c in &mut self.crops {
            c.source = source;
        }
    }

    /// Forgets the labels of all but `fraction` of the labeled crops
    /// (deterministic in `seed`); the crops stay as unlabeled data.
    pub fn keep_labels(&mut self, fraction: f64, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x1abe1);
        for c in &mut self.crops {
            if c.theta.is_some() && !rng.random_bool(fraction.clamp(0.0, 1.0)) {
                c.theta = None;
            }
        }
    }

    /// Indices of labeled crops.
    pub fn labeled(&self) -> Vec<usize> {
        (0..self.crops.len())
            .filter(|&i| self.crops[i].theta.is_some())
            .collect()
    }

    /// Start indices of every window of `len` consecutive frames of one
    /// sequence.
    pub fn windows(&self, len: usize) -> Vec<usize> {
        let c = &self.crops;
        (0..c.len().saturating_sub(len - 1))
            .filter(|&i| {
                (1..len).all(|k| {
                    c[i + k].sequence == c[i].sequence && c[i + k].frame == c[i].frame + k as u32
                })
            })
            .collect()
    }
}

fn read_png(path: &Path) -> Result<Vec<u8>, DataError> {
    let file = std::fs::File::open(path).map_err(io(path))?;
    let bad = |message: String| DataError::Image {
        path: path.to_owned(),
        message,
    };
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .map_err(|e| bad(e.to_string()))?;
    let mut buf = vec![
        0u8;
        reader
            .output_buffer_size()
            .ok_or_else(|| bad("image too large".into()))?
    ];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| bad(e.to_string()))?;
    if info.width as usize != CROP_SIZE || info.height as usize != CROP_SIZE {
        return Err(bad(format!(
            "is {}x{}, expected {CROP_SIZE}x{CROP_SIZE}",
            info.width, info.height
        )));
    }
    if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
        return Err(bad(format!(
            "is {:?} {:?}, expected 8-bit RGB",
            info.color_type, info.bit_depth
        )));
    }
    buf.truncate(info.buffer_size());
    Ok(buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two 4-frame sequences of `actors` in turn.
    fn tiny_of(actors: &[ActorKind]) -> Dataset {
        Dataset::synthetic(
            &SyntheticSpec {
                seed: 5,
                sequences: 2,
                frames: 4,
                width: 320,
                height: 240,
                range_m: (5.0, 20.0),
                actors: actors.to_vec(),
                ..SyntheticSpec::default()
            },
            |_| {},
        )
        .unwrap()
    }

    fn tiny() -> Dataset {
        tiny_of(&ActorKind::ALL)
    }

    #[test]
    fn actors_are_taken_in_turn_and_appended_sets_keep_their_sequences_apart() {
        let persons = tiny_of(&[ActorKind::Person]);
        assert!(persons.crops.iter().all(|c| c.class == 1), "persons only");
        let mut d = tiny();
        let classes: Vec<u8> = d.crops.iter().map(|c| c.class).collect();
        assert_eq!(classes, [1, 1, 1, 1, 2, 2, 2, 2], "person, then car");
        // Both sets number their sequences 0 and 1.
        d.append(persons);
        let seqs: Vec<u32> = d.crops.iter().map(|c| c.sequence).collect();
        assert_eq!(seqs, [0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3]);
        // Windows of 3 frames: two per sequence, none across sets.
        assert_eq!(d.windows(3), [0, 1, 4, 5, 8, 9, 12, 13]);
        let none = SyntheticSpec {
            actors: Vec::new(),
            ..SyntheticSpec::default()
        };
        assert!(matches!(
            Dataset::synthetic(&none, |_| {}),
            Err(DataError::Spec(_))
        ));
    }

    #[test]
    fn the_spec_sets_the_scenes_range_and_elevation() {
        let spec = SyntheticSpec {
            seed: 31,
            sequences: 4,
            range_m: (40.0, 60.0),
            elevation_deg: (55.0, 75.0),
            ..SyntheticSpec::default()
        };
        for s in 0..spec.sequences {
            let mut scene = Scene::new(spec.scene_config(s)).unwrap();
            for f in 0..24 {
                let t = scene.state_at(f * 3).truth;
                // The rig's own smoothing lets both stray a little (as the
                // scene crate's tests allow).
                assert!(t.range_m > 39.0 && t.range_m < 61.5, "range {}", t.range_m);
                assert!(
                    t.elevation_deg > 54.0 && t.elevation_deg < 76.0,
                    "elevation {}",
                    t.elevation_deg
                );
            }
        }
    }

    #[test]
    fn datasets_round_trip_through_disk() {
        let d = tiny();
        assert_eq!(d.crops.len(), 8);
        let dir = std::env::temp_dir().join(format!("hde-train-data-{}", std::process::id()));
        d.write(&dir).unwrap();
        let back = Dataset::read(&dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(back.crops.len(), d.crops.len());
        for (a, b) in d.crops.iter().zip(&back.crops) {
            assert_eq!(a.pixels, b.pixels);
            assert_eq!(
                (a.sequence, a.frame, a.class),
                (b.sequence, b.frame, b.class)
            );
            assert!((a.theta.unwrap() - b.theta.unwrap()).abs() < 1e-5);
        }
        assert_eq!(back.windows(3), vec![0, 1, 4, 5]);
    }

    #[test]
    fn malformed_index_lines_are_named() {
        let dir = std::env::temp_dir().join(format!("hde-train-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("index.csv"),
            "file,sequence,frame,class,theta_image\nx.png,0,zero,person,\n",
        )
        .unwrap();
        let e = Dataset::read(&dir).unwrap_err().to_string();
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(e.contains(":2:") && e.contains("frame \"zero\""), "{e}");
    }

    #[test]
    fn keeping_a_fraction_of_labels_is_deterministic() {
        let mut a = tiny();
        let mut b = tiny();
        a.keep_labels(0.5, 3);
        b.keep_labels(0.5, 3);
        assert_eq!(a.labeled(), b.labeled());
        assert!(a.labeled().len() < 8);
    }
}
