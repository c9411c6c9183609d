//! Where the ONNX Runtime library and the bundled model are found.
//!
//! Search order, first hit wins: the command-line flag, the environment
//! variable (`HDE_ORT_LIB`, `HDE_MODEL`), the config key (`model.ort_library`,
//! `model.path`), beside the executable (`<exe dir>/`, `<exe dir>/../lib/hde/`
//! resp. `<exe dir>/models/`, `<exe dir>/../share/hde/models/`), and the
//! repository's folders (`.deps/onnxruntime/` resp. `models/`) relative to the
//! working directory and to a `target/<profile>/` executable.

use std::path::{Path, PathBuf};

/// File name of the ONNX Runtime library fetched by setup.
pub const ORT_LIBRARY: &str = "libonnxruntime.so.1.31.1";
/// File name of the person / vehicle detector fetched by setup.
pub const DETECTOR_MODEL: &str = "ssd-mobilenetv2-oidv4.onnx";
/// File name of the detector's static int8 quantization made by setup.
pub const DETECTOR_MODEL_INT8: &str = "ssd-mobilenetv2-oidv4.int8.onnx";
/// File name of the bundled default model.
pub const DEFAULT_MODEL: &str = "heading-mobilenet-a025.onnx";

/// Nothing was found where we looked.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what} not found; looked in: {}. Run `make setup` or pass {flag}", .tried.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))]
pub struct NotFound {
    /// "ONNX Runtime library" or "model".
    pub what: &'static str,
    /// The flag that sets it.
    pub flag: &'static str,
    /// Every path tried, in order.
    pub tried: Vec<PathBuf>,
}

fn exe_dir() -> Option<PathBuf> {
    std::env::current_exe()
        .ok()?
        .parent()
        .map(Path::to_path_buf)
}

fn search(
    what: &'static str,
    flag_name: &'static str,
    flag: Option<&Path>,
    env: &str,
    config: &str,
    beside: &[&str],
    repo: &str,
) -> Result<PathBuf, NotFound> {
    // An explicit choice is never second-guessed: if it is missing, say so.
    if let Some(p) = flag {
        return exists(what, flag_name, p.to_path_buf());
    }
    if let Some(p) = std::env::var_os(env).filter(|v| !v.is_empty()) {
        return exists(what, flag_name, PathBuf::from(p));
    }
    if !config.is_empty() {
        return exists(what, flag_name, PathBuf::from(config));
    }
    let mut tried = Vec::new();
    if let Some(dir) = exe_dir() {
        for b in beside {
            tried.push(dir.join(b));
        }
        // target/<profile>/hde → repository root two levels up.
        if let Some(root) = dir.parent().and_then(Path::parent) {
            tried.push(root.join(repo));
        }
    }
    if let Ok(cwd) = std::env::current_dir() {
        tried.push(cwd.join(repo));
    }
    match tried.iter().find(|p| p.is_file()) {
        Some(p) => Ok(p.clone()),
        None => Err(NotFound {
            what,
            flag: flag_name,
            tried,
        }),
    }
}

fn exists(what: &'static str, flag: &'static str, p: PathBuf) -> Result<PathBuf, NotFound> {
    if p.is_file() {
        Ok(p)
    } else {
        Err(NotFound {
            what,
            flag,
            tried: vec![p],
        })
    }
}

/// Finds the ONNX Runtime shared library.
pub fn ort_library(flag: Option<&Path>, config: &str) -> Result<PathBuf, NotFound> {
    search(
        "ONNX Runtime library",
        "--ort-lib",
        flag,
        "HDE_ORT_LIB",
        config,
        &[ORT_LIBRARY, &format!("../lib/hde/{ORT_LIBRARY}")],
        &format!(".deps/onnxruntime/{ORT_LIBRARY}"),
    )
}

/// Finds the heading model.
pub fn model(flag: Option<&Path>, config: &str) -> Result<PathBuf, NotFound> {
    search(
        "model",
        "--model",
        flag,
        "HDE_MODEL",
        config,
        &[
            &format!("models/{DEFAULT_MODEL}"),
            &format!("../share/hde/models/{DEFAULT_MODEL}"),
        ],
        &format!("models/{DEFAULT_MODEL}"),
    )
}

/// Finds the detector model (`detect.model`, `HDE_DETECTOR`, beside the
/// executable, or `.deps/models/` where setup puts it).
pub fn detector(flag: Option<&Path>, config: &str) -> Result<PathBuf, NotFound> {
    detector_file(flag, config, DETECTOR_MODEL)
}

/// [`detector`] for the conversion named `file` (e.g.
/// [`DETECTOR_MODEL_INT8`]) where nothing names a path.
pub fn detector_file(flag: Option<&Path>, config: &str, file: &str) -> Result<PathBuf, NotFound> {
    search(
        "detector model",
        "--detector",
        flag,
        "HDE_DETECTOR",
        config,
        &[
            &format!("models/{file}"),
            &format!("../share/hde/models/{file}"),
        ],
        &format!(".deps/models/{file}"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_explicit_missing_path_is_an_error_naming_it() {
        let e = ort_library(Some(Path::new("/nonexistent/libx.so")), "").unwrap_err();
        assert_eq!(e.tried, vec![PathBuf::from("/nonexistent/libx.so")]);
        assert!(
            e.to_string().contains("/nonexistent/libx.so") && e.to_string().contains("--ort-lib")
        );
        let e = model(None, "/nonexistent/m.onnx").unwrap_err();
        assert!(e.to_string().contains("/nonexistent/m.onnx"));
    }
}
