//! Capture source selection (`--source`).

use std::path::PathBuf;

/// Where frames come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceUri {
    /// The built-in synthetic aerial scene (with ground truth).
    Synthetic,
    /// A video file through GStreamer's decodebin.
    File(PathBuf),
    /// Any GStreamer pipeline; hde appends the RGB caps and the appsink.
    Gst(String),
    /// A folder of images in name order.
    Images(PathBuf),
}

/// A `--source` that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SourceError {
    /// Unknown scheme.
    #[error("unknown source {0:?}: use synthetic, file:PATH, gst:PIPELINE or images:DIR")]
    Unknown(String),
    /// Scheme without its argument.
    #[error("source {0:?} needs an argument after the colon")]
    Empty(String),
    /// Known but not built into this release.
    #[error("source {kind}: is not yet supported in this release (only `synthetic` is)")]
    NotYetSupported {
        /// The scheme.
        kind: &'static str,
    },
}

impl SourceUri {
    /// Parses `synthetic`, `file:PATH`, `gst:PIPELINE` or `images:DIR`.
    pub fn parse(s: &str) -> Result<SourceUri, SourceError> {
        if s == "synthetic" {
            return Ok(SourceUri::Synthetic);
        }
        let (scheme, rest) = s
            .split_once(':')
            .ok_or_else(|| SourceError::Unknown(s.to_owned()))?;
        if rest.is_empty() {
            return Err(SourceError::Empty(s.to_owned()));
        }
        match scheme {
            "file" => Ok(SourceUri::File(rest.into())),
            "gst" => Ok(SourceUri::Gst(rest.to_owned())),
            "images" => Ok(SourceUri::Images(rest.into())),
            _ => Err(SourceError::Unknown(s.to_owned())),
        }
    }

    /// Fails for sources this release cannot open yet.
    pub fn ensure_supported(&self) -> Result<(), SourceError> {
        match self {
            SourceUri::Synthetic => Ok(()),
            SourceUri::File(_) => Err(SourceError::NotYetSupported { kind: "file" }),
            SourceUri::Gst(_) => Err(SourceError::NotYetSupported { kind: "gst" }),
            SourceUri::Images(_) => Err(SourceError::NotYetSupported { kind: "images" }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_scheme() {
        assert_eq!(SourceUri::parse("synthetic"), Ok(SourceUri::Synthetic));
        assert_eq!(
            SourceUri::parse("file:/a/b.avi"),
            Ok(SourceUri::File("/a/b.avi".into()))
        );
        assert_eq!(
            SourceUri::parse("gst:v4l2src device=/dev/video0"),
            Ok(SourceUri::Gst("v4l2src device=/dev/video0".into()))
        );
        assert!(matches!(
            SourceUri::parse("file:"),
            Err(SourceError::Empty(_))
        ));
        assert!(matches!(
            SourceUri::parse("rtsp"),
            Err(SourceError::Unknown(_))
        ));
        let e = SourceUri::parse("file:x.avi")
            .unwrap()
            .ensure_supported()
            .unwrap_err();
        assert!(e.to_string().contains("not yet supported"));
    }
}
