//! Export to ONNX honouring the model contract: input `crop`
//! `[1, 3, 192, 192]`, output `heading` `[1, 2]`.
//!
//! burn-onnx captures the forward pass and names the graph's tensors itself;
//! the graph's input and output are renamed to the contract's names.

use std::path::Path;

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use burn_onnx::export::OnnxExporter;
use onnx_ir::{Message, ModelProto};

use crate::net::HeadingNet;

/// Export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// burn-onnx could not capture or lower the graph.
    #[error("burn-onnx export failed: {0}")]
    Capture(String),
    /// The produced protobuf could not be edited.
    #[error("cannot rename the graph's tensors: {0}")]
    Proto(String),
    /// Writing the file.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// Renames the single graph input and output of an ONNX model.
pub fn rename_io(bytes: &[u8], input: &str, output: &str) -> Result<Vec<u8>, ExportError> {
    let mut m =
        ModelProto::parse_from_bytes(bytes).map_err(|e| ExportError::Proto(e.to_string()))?;
    let g = m.graph.mut_or_insert_default();
    if g.input.len() != 1 || g.output.len() != 1 {
        return Err(ExportError::Proto(format!(
            "graph has {} inputs and {} outputs, expected 1 and 1",
            g.input.len(),
            g.output.len()
        )));
    }
    let old_in = std::mem::replace(&mut g.input[0].name, input.to_owned());
    let old_out = std::mem::replace(&mut g.output[0].name, output.to_owned());
    for node in g.node.iter_mut() {
        for n in node.input.iter_mut() {
            if *n == old_in {
                *n = input.to_owned();
            }
        }
        for n in node.output.iter_mut() {
            if *n == old_out {
                *n = output.to_owned();
            }
        }
    }
    m.write_to_bytes()
        .map_err(|e| ExportError::Proto(e.to_string()))
}

/// What the exported graph computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Graph {
    /// One forward pass ([`HeadingNet::forward`]).
    #[default]
    Plain,
    /// The crop and its mirror image, averaged
    /// ([`HeadingNet::forward_mirror_averaged`]): two forward passes, about
    /// 2.2× the inference time in ONNX Runtime.
    MirrorAveraged,
}

/// The ONNX bytes of `model` (switched to validation mode first).
pub fn to_onnx(model: &HeadingNet, graph: Graph) -> Result<Vec<u8>, ExportError> {
    let model = model.valid();
    let device = Device::default();
    let s = hde_shm_types::CROP_SIZE;
    let sample = Tensor::<4>::zeros([1, 3, s, s], &device);
    let forward = match graph {
        Graph::Plain => HeadingNet::forward,
        Graph::MirrorAveraged => HeadingNet::forward_mirror_averaged,
    };
    let onnx = OnnxExporter::new()
        .export(&model, sample, forward)
        .map_err(|e| ExportError::Capture(e.to_string()))?;
    rename_io(
        onnx.as_bytes(),
        hde_model::heading::INPUT_NAME,
        hde_model::heading::OUTPUT_NAME,
    )
}

/// Writes `model` as ONNX to `path`.
pub fn export(model: &HeadingNet, graph: Graph, path: &Path) -> Result<(), ExportError> {
    let bytes = to_onnx(model, graph)?;
    std::fs::write(path, bytes).map_err(|source| ExportError::Write {
        path: path.to_owned(),
        source,
    })
}
