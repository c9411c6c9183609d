//! Service names of one hde instance.

/// Longest accepted instance prefix; iceoryx2 names are bounded and the
/// longest suffix (`/ground_truth`) must still fit.
pub const MAX_PREFIX_LEN: usize = 64;

/// An instance prefix that is not usable as the first part of a service name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    /// The prefix is empty.
    #[error("the instance prefix is empty; use something like \"hde\"")]
    Empty,
    /// The prefix is too long.
    #[error("the instance prefix {0:?} is longer than {MAX_PREFIX_LEN} characters")]
    TooLong(String),
    /// The prefix has a character outside `[A-Za-z0-9_-]`.
    #[error("the instance prefix {0:?} may only contain letters, digits, '_' and '-'")]
    BadCharacter(String),
}

/// The names of every service of one instance: `<prefix>/frames`, ….
///
/// Several cameras or instances run side by side under different prefixes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    prefix: String,
}

impl ServiceNames {
    /// Validates `prefix` (letters, digits, `_`, `-`; 1 to 64 characters).
    pub fn new(prefix: &str) -> Result<Self, NameError> {
        if prefix.is_empty() {
            return Err(NameError::Empty);
        }
        if prefix.len() > MAX_PREFIX_LEN {
            return Err(NameError::TooLong(prefix.to_owned()));
        }
        if !prefix
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err(NameError::BadCharacter(prefix.to_owned()));
        }
        Ok(ServiceNames {
            prefix: prefix.to_owned(),
        })
    }

    /// The instance prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    fn join(&self, leaf: &str) -> String {
        format!("{}/{leaf}", self.prefix)
    }

    /// Frames from capture.
    pub fn frames(&self) -> String {
        self.join("frames")
    }
    /// Boxes from detect or an external tracker.
    pub fn detections(&self) -> String {
        self.join("detections")
    }
    /// Camera intrinsics and pose.
    pub fn camera_pose(&self) -> String {
        self.join("camera_pose")
    }
    /// Crop tensors.
    pub fn crops(&self) -> String {
        self.join("crops")
    }
    /// Model outputs.
    pub fn headings(&self) -> String {
        self.join("headings")
    }
    /// World poses for the planner.
    pub fn actor_pose(&self) -> String {
        self.join("actor_pose")
    }
    /// Per-stage statistics.
    pub fn stats(&self) -> String {
        self.join("stats")
    }
    /// Ground truth of synthetic sources.
    pub fn ground_truth(&self) -> String {
        self.join("ground_truth")
    }
    /// Node name of a stage process of this instance.
    pub fn node(&self, role: &str) -> String {
        self.join(role)
    }
    /// Whether a service name belongs to this instance.
    pub fn owns(&self, service_name: &str) -> bool {
        service_name
            .strip_prefix(&self.prefix)
            .is_some_and(|rest| rest.starts_with('/'))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_are_validated() {
        assert_eq!(ServiceNames::new(""), Err(NameError::Empty));
        assert!(matches!(
            ServiceNames::new("a/b"),
            Err(NameError::BadCharacter(_))
        ));
        assert!(matches!(
            ServiceNames::new(&"x".repeat(65)),
            Err(NameError::TooLong(_))
        ));
        let n = ServiceNames::new("cam-2_test").unwrap();
        assert_eq!(n.frames(), "cam-2_test/frames");
        assert!(n.owns("cam-2_test/stats"));
        assert!(!n.owns("cam-2_tests/stats"));
        assert!(!n.owns("cam-2_test"));
    }
}
