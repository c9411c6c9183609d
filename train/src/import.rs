//! Weights back from an exported ONNX model, so a model shipped as `.onnx`
//! (the daemon's only artefact) can be fine-tuned without its burn checkpoint.
//!
//! burn-onnx names each initializer by the parameter's module path
//! (`blocks.3.pointwise.bn.running_var`); [`load_onnx_weights`] walks a
//! [`HeadingNet`] with the same path rules and replaces every float
//! parameter and running statistic by the initializer of that name. A
//! parameter without an initializer, or with another shape or element type,
//! is an error: a partial load would fine-tune a half-random network.
//!
//! ```no_run
//! use burn::tensor::Device;
//! use hde_train::net::HeadingNet;
//!
//! let device = Device::default().autodiff();
//! let fresh = HeadingNet::new(0.25, &device);
//! let model = hde_train::import::load_onnx_weights(
//!     fresh,
//!     std::path::Path::new("models/heading-mobilenet-a025.onnx"),
//! )?;
//! # Ok::<(), hde_train::import::ImportError>(())
//! ```

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{Tensor, TensorData};
use onnx_ir::{Message, ModelProto, TensorProto};

use crate::net::HeadingNet;

/// ONNX `TensorProto.DataType.FLOAT`.
const ONNX_FLOAT: i32 = 1;

/// Loading weights from an ONNX file failed.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not an ONNX protobuf.
    #[error("{path} is not an ONNX model: {message}")]
    NotOnnx {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A parameter of the network has no initializer of its name.
    #[error(
        "{path} has no initializer `{name}`: it was not exported from a HeadingNet \
         of this width (try another --alpha)"
    )]
    Missing {
        /// The file.
        path: PathBuf,
        /// The parameter's module path.
        name: String,
    },
    /// An initializer does not fit the parameter.
    #[error("{path}: initializer `{name}` {found}, the network expects {expected}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// The parameter's module path.
        name: String,
        /// What the file holds.
        found: String,
        /// What the parameter needs.
        expected: String,
    },
}

/// The float initializers of an ONNX model, by name: shape and values.
fn initializers(path: &Path) -> Result<HashMap<String, TensorProto>, ImportError> {
    let bytes = std::fs::read(path).map_err(|source| ImportError::Read {
        path: path.to_owned(),
        source,
    })?;
    let model = ModelProto::parse_from_bytes(&bytes).map_err(|e| ImportError::NotOnnx {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    Ok(model
        .graph
        .into_option()
        .map(|g| g.initializer)
        .unwrap_or_default()
        .into_iter()
        .map(|t| (t.name.clone(), t))
        .collect())
}

/// The `f32` values of an initializer (raw little-endian bytes or the
/// `float_data` field, as the writer chose).
fn values(t: &TensorProto) -> Option<Vec<f32>> {
    if t.data_type != ONNX_FLOAT {
        return None;
    }
    if !t.raw_data.is_empty() {
        if !t.raw_data.len().is_multiple_of(4) {
            return None;
        }
        return Some(
            t.raw_data
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect(),
        );
    }
    Some(t.float_data.clone())
}

struct Loader<'a> {
    file: &'a Path,
    inits: HashMap<String, TensorProto>,
    path: Vec<String>,
    loaded: usize,
    error: Option<ImportError>,
    /// Widen narrower initializers to the network's shapes (see
    /// [`crate::widen`]) instead of refusing them.
    widen: Option<Widening>,
}

/// How [`load_onnx_weights_widened`] breaks the copies' symmetry.
#[derive(Debug, Clone)]
pub struct Widening {
    /// Noise amplitude relative to each tensor's standard deviation.
    pub noise: f32,
    /// Seeds the noise.
    pub rng: rand_chacha::ChaCha8Rng,
}

impl Loader<'_> {
    fn replace<const D: usize>(&mut self, t: Tensor<D>) -> Result<Tensor<D>, ImportError> {
        let name = self.path.join(".");
        let expected: Vec<usize> = t.dims().to_vec();
        let init = self.inits.get(&name).ok_or_else(|| ImportError::Missing {
            path: self.file.to_owned(),
            name: name.clone(),
        })?;
        let dims: Vec<usize> = init.dims.iter().map(|&d| d.max(0) as usize).collect();
        let mismatch = |found: String| ImportError::Mismatch {
            path: self.file.to_owned(),
            name: name.clone(),
            found,
            expected: format!("f32 {expected:?}"),
        };
        let mut v =
            values(init).ok_or_else(|| mismatch(format!("has element type {}", init.data_type)))?;
        if v.len() != dims.iter().product::<usize>() {
            return Err(mismatch(format!("holds {} values", v.len())));
        }
        if dims != expected {
            let Some(w) = self.widen.as_mut() else {
                return Err(mismatch(format!("has shape {dims:?}")));
            };
            let split = crate::widen::Split::of_rank(expected.len());
            v = crate::widen::widen_values(&v, &dims, &expected, split, w.noise, &mut w.rng)
                .map_err(|e| mismatch(format!("has shape {dims:?} ({e})")))?;
        }
        self.loaded += 1;
        let grad = t.is_require_grad();
        Ok(
            Tensor::<D>::from_data(TensorData::new(v, expected), &t.device())
                .set_require_grad(grad),
        )
    }
}

impl ModuleMapper for Loader<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_owned());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if self.error.is_some() {
            return param;
        }
        param.map(|t| match self.replace(t.clone()) {
            Ok(new) => new,
            Err(e) => {
                self.error = Some(e);
                t
            }
        })
    }
}

/// `model` with every float parameter and batch-norm statistic replaced by
/// the initializer of the same module path in the ONNX file at `path`.
pub fn load_onnx_weights(model: HeadingNet, path: &Path) -> Result<HeadingNet, ImportError> {
    load(model, path, None)
}

/// [`load_onnx_weights`] from a *narrower* network of the same layout: each
/// initializer is widened to `model`'s shape by [`crate::widen`], so the
/// result computes exactly what the narrow network did (to rounding) and
/// its channel copies part once it trains. An initializer of the same shape
/// is loaded as it is.
pub fn load_onnx_weights_widened(
    model: HeadingNet,
    path: &Path,
    widening: Widening,
) -> Result<HeadingNet, ImportError> {
    load(model, path, Some(widening))
}

fn load(
    model: HeadingNet,
    path: &Path,
    widen: Option<Widening>,
) -> Result<HeadingNet, ImportError> {
    let mut loader = Loader {
        file: path,
        inits: initializers(path)?,
        path: Vec::new(),
        loaded: 0,
        error: None,
        widen,
    };
    let model = model.map(&mut loader);
    match loader.error {
        Some(e) => Err(e),
        None if loader.loaded == 0 => Err(ImportError::Missing {
            path: path.to_owned(),
            name: "(any parameter)".into(),
        }),
        None => Ok(model),
    }
}
