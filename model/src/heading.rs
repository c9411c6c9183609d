//! The heading model: ONNX Runtime through `ort`, with the model contract of
//! `docs/architecture.md` ("The model contract") checked at load.
//!
//! Contract: one input `crop`, float32 `[N, 3, 192, 192]`; one output
//! `heading`, float32 `[N, 2]` = `(cos θ_image, sin θ_image)`. `N` may be
//! dynamic (−1) or 1.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use hde_shm_types::{CROP_SIZE, CROP_TENSOR_LEN};
use ort::session::Session;
use ort::value::{TensorElementType, TensorRef, ValueType};

/// Name of the model's input.
pub const INPUT_NAME: &str = "crop";
/// Name of the model's output.
pub const OUTPUT_NAME: &str = "heading";

/// The model could not be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The ONNX Runtime library could not be loaded.
    #[error("cannot load ONNX Runtime from {path}: {reason}")]
    Runtime {
        /// The library.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The model file is missing or unreadable.
    #[error("cannot read model {path}: {reason}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// ONNX Runtime refused the file (not ONNX, truncated, unsupported ops).
    #[error("ONNX Runtime cannot load model {path}: {reason}")]
    Load {
        /// The file.
        path: PathBuf,
        /// ONNX Runtime's message.
        reason: String,
    },
    /// The model does not honour the contract.
    #[error("model {path} does not honour the hde model contract: {mismatch}")]
    Contract {
        /// The file.
        path: PathBuf,
        /// What differs.
        mismatch: ContractMismatch,
    },
    /// Inference failed.
    #[error("inference failed: {0}")]
    Run(String),
}

/// How a model differs from the contract.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ContractMismatch {
    /// Wrong number of inputs or outputs.
    #[error("it has {inputs} input(s) and {outputs} output(s); expected exactly 1 input `crop` and 1 output `heading`")]
    Arity {
        /// Inputs.
        inputs: usize,
        /// Outputs.
        outputs: usize,
    },
    /// An input or output has another name.
    #[error("its {role} is named `{found}`; expected `{expected}`")]
    Name {
        /// "input" or "output".
        role: &'static str,
        /// Name found.
        found: String,
        /// Name expected.
        expected: &'static str,
    },
    /// Wrong element type.
    #[error("`{name}` has element type {found}; expected float32")]
    ElementType {
        /// Tensor name.
        name: String,
        /// Type found.
        found: String,
    },
    /// Wrong shape.
    #[error("`{name}` has shape {found:?}; expected {expected}")]
    Shape {
        /// Tensor name.
        name: String,
        /// Shape found (−1 = dynamic).
        found: Vec<i64>,
        /// Shape expected.
        expected: &'static str,
    },
    /// Not a tensor.
    #[error("`{0}` is not a tensor")]
    NotATensor(String),
}

/// Checks one tensor description against the contract.
pub fn check_tensor(
    role: &'static str,
    name: &str,
    dtype: &ValueType,
    expected_name: &'static str,
    expected_dims: &[i64],
    expected_text: &'static str,
) -> Result<(), ContractMismatch> {
    if name != expected_name {
        return Err(ContractMismatch::Name {
            role,
            found: name.to_owned(),
            expected: expected_name,
        });
    }
    let ValueType::Tensor { ty, shape, .. } = dtype else {
        return Err(ContractMismatch::NotATensor(name.to_owned()));
    };
    if *ty != TensorElementType::Float32 {
        return Err(ContractMismatch::ElementType {
            name: name.to_owned(),
            found: format!("{ty:?}"),
        });
    }
    let dims: &[i64] = shape;
    let batch_ok = dims.first().is_some_and(|&n| n == -1 || n == 1);
    if dims.len() != expected_dims.len() || !batch_ok || dims[1..] != expected_dims[1..] {
        return Err(ContractMismatch::Shape {
            name: name.to_owned(),
            found: dims.to_vec(),
            expected: expected_text,
        });
    }
    Ok(())
}

static ENVIRONMENT: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();

/// Loads ONNX Runtime from `library` once per process.
pub fn environment(library: &Path) -> Result<&'static ort::environment::Environment, ModelError> {
    ENVIRONMENT
        .get_or_init(|| {
            ort::init_from(library)
                .map_err(|e| e.to_string())?
                .with_name("hde")
                .with_telemetry(false)
                .build()
                .map_err(|e| e.to_string())
        })
        .as_ref()
        .map_err(|reason| ModelError::Runtime {
            path: library.to_owned(),
            reason: reason.clone(),
        })
}

/// A loaded heading model.
pub struct HeadingModel {
    session: Session,
    /// First 8 bytes of the FNV-1a hash of the file: identifies the model in
    /// every `headings` sample.
    pub id: u64,
    /// The file it came from.
    pub path: PathBuf,
}

/// How an ONNX Runtime session runs (`[detect]` and `[model]` threads).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SessionOptions {
    /// Intra-op threads (1: the calling thread only).
    pub threads: usize,
    /// Whether idle intra-op threads spin for work (ONNX Runtime's default)
    /// instead of sleeping; only matters with more than one thread.
    pub spinning: bool,
    /// Graph optimisation level.
    pub optimization: Optimization,
}

impl SessionOptions {
    /// `threads` intra-op threads, ONNX Runtime's defaults otherwise.
    pub fn threads(threads: usize) -> SessionOptions {
        SessionOptions {
            threads,
            spinning: true,
            optimization: Optimization::All,
        }
    }
}

/// ONNX Runtime's graph optimisation levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Optimization {
    /// None.
    Disable,
    /// Basic: constant folding, redundant nodes, simple fusions.
    Basic,
    /// Extended: complex fusions.
    Extended,
    /// Layout: NCHWc and other layout transformations on top.
    Layout,
    /// All (ONNX Runtime's default).
    All,
}

impl From<Optimization> for ort::session::builder::GraphOptimizationLevel {
    fn from(o: Optimization) -> Self {
        use ort::session::builder::GraphOptimizationLevel as L;
        match o {
            Optimization::Disable => L::Disable,
            Optimization::Basic => L::Level1,
            Optimization::Extended => L::Level2,
            Optimization::Layout => L::Level3,
            Optimization::All => L::All,
        }
    }
}

/// Reads the model at `path` and opens an ONNX Runtime session on it with
/// `opts` (and one inter-op thread); returns the session and the model's id
/// (FNV-1a of its bytes).
pub(crate) fn open_session(
    library: &Path,
    path: &Path,
    opts: &SessionOptions,
) -> Result<(Session, u64), ModelError> {
    let env = environment(library)?;
    let bytes = std::fs::read(path).map_err(|e| ModelError::Read {
        path: path.to_owned(),
        reason: e.to_string(),
    })?;
    let load_err = |reason: String| ModelError::Load {
        path: path.to_owned(),
        reason,
    };
    let session = Session::builder(env)
        .map_err(|e| load_err(e.to_string()))?
        .with_optimization_level(opts.optimization.into())
        .map_err(|e| load_err(e.to_string()))?
        .with_intra_threads(opts.threads)
        .map_err(|e| load_err(e.to_string()))?
        .with_intra_op_spinning(opts.spinning)
        .map_err(|e| load_err(e.to_string()))?
        .with_inter_threads(1)
        .map_err(|e| load_err(e.to_string()))?
        .commit_from_memory(&bytes)
        .map_err(|e| load_err(e.to_string()))?;
    Ok((session, fnv1a(&bytes)))
}

/// 64-bit FNV-1a.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01B3)
    })
}

impl HeadingModel {
    /// Loads `path` with ONNX Runtime (loaded from `library`) and checks the
    /// contract.
    pub fn load(library: &Path, path: &Path, threads: usize) -> Result<HeadingModel, ModelError> {
        Self::load_with(library, path, &SessionOptions::threads(threads))
    }

    /// [`HeadingModel::load`] with every session option.
    pub fn load_with(
        library: &Path,
        path: &Path,
        opts: &SessionOptions,
    ) -> Result<HeadingModel, ModelError> {
        let (session, id) = open_session(library, path, opts)?;
        Self::check_contract(&session).map_err(|mismatch| ModelError::Contract {
            path: path.to_owned(),
            mismatch,
        })?;
        Ok(HeadingModel {
            session,
            id,
            path: path.to_owned(),
        })
    }

    fn check_contract(session: &Session) -> Result<(), ContractMismatch> {
        let (inputs, outputs) = (session.inputs(), session.outputs());
        if inputs.len() != 1 || outputs.len() != 1 {
            return Err(ContractMismatch::Arity {
                inputs: inputs.len(),
                outputs: outputs.len(),
            });
        }
        let s = CROP_SIZE as i64;
        check_tensor(
            "input",
            inputs[0].name(),
            inputs[0].dtype(),
            INPUT_NAME,
            &[-1, 3, s, s],
            "[N, 3, 192, 192]",
        )?;
        check_tensor(
            "output",
            outputs[0].name(),
            outputs[0].dtype(),
            OUTPUT_NAME,
            &[-1, 2],
            "[N, 2]",
        )
    }

    /// Runs the model on one `[3, 192, 192]` tensor, borrowed (not copied)
    /// from `crop`. Returns the raw `(cos, sin)`.
    pub fn run(&mut self, crop: &[f32]) -> Result<[f32; 2], ModelError> {
        if crop.len() != CROP_TENSOR_LEN {
            return Err(ModelError::Run(format!(
                "crop tensor has {} elements, expected {CROP_TENSOR_LEN}",
                crop.len()
            )));
        }
        let input = TensorRef::from_array_view(([1usize, 3, CROP_SIZE, CROP_SIZE], crop))
            .map_err(|e| ModelError::Run(e.to_string()))?;
        let outputs = self
            .session
            .run(ort::inputs![INPUT_NAME => input])
            .map_err(|e| ModelError::Run(e.to_string()))?;
        let (_, data) = outputs[OUTPUT_NAME]
            .try_extract_tensor::<f32>()
            .map_err(|e| ModelError::Run(e.to_string()))?;
        match data {
            [c, s, ..] if c.is_finite() && s.is_finite() => Ok([*c, *s]),
            [_, _, ..] => Err(ModelError::Run("model output is not finite".into())),
            _ => Err(ModelError::Run(format!(
                "model output has {} values, expected 2",
                data.len()
            ))),
        }
    }
}
