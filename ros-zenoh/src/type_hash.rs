//! The RIHS01 type hash (REP-2011) that ROS 2 since Iron puts in every
//! topic's key: SHA-256 of the type's description (its fields, and every
//! type it refers to sorted by name, default values left out) written as
//! compact JSON the way `rosidl_generator_type_description` writes it
//! (Python's `json.dumps` with `", "` and `": "` separators).

use sha2::{Digest, Sha256};

/// A field's type as `type_description_interfaces/msg/FieldType` numbers it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldType {
    /// Another message type (`FIELD_TYPE_NESTED_TYPE`).
    Nested(&'static str),
    /// `int32`.
    Int32,
    /// `uint32`.
    Uint32,
    /// `float64`.
    Double,
    /// `string` (unbounded).
    String,
    /// `float64[N]`.
    DoubleArray(u64),
}

impl FieldType {
    /// (type_id, capacity, nested_type_name).
    fn parts(self) -> (u32, u64, &'static str) {
        // Arrays are the element's id + 48 (bounded sequences + 96,
        // unbounded + 144).
        const ARRAY: u32 = 48;
        match self {
            FieldType::Nested(n) => (1, 0, n),
            FieldType::Int32 => (6, 0, ""),
            FieldType::Uint32 => (7, 0, ""),
            FieldType::Double => (11, 0, ""),
            FieldType::String => (17, 0, ""),
            FieldType::DoubleArray(n) => (11 + ARRAY, n, ""),
        }
    }
}

/// A message type: its full name (`pkg/msg/Type`) and its fields in order.
#[derive(Debug, Clone, Copy)]
pub struct TypeDescription {
    /// `pkg/msg/Type`.
    pub name: &'static str,
    /// (name, type) in the `.msg` file's order.
    pub fields: &'static [(&'static str, FieldType)],
}

impl TypeDescription {
    fn json(&self) -> String {
        let fields: Vec<String> = self
            .fields
            .iter()
            .map(|(name, t)| {
                let (id, capacity, nested) = t.parts();
                format!(
                    "{{\"name\": \"{name}\", \"type\": {{\"type_id\": {id}, \"capacity\": {capacity}, \
                     \"string_capacity\": 0, \"nested_type_name\": \"{nested}\"}}}}"
                )
            })
            .collect();
        format!(
            "{{\"type_name\": \"{}\", \"fields\": [{}]}}",
            self.name,
            fields.join(", ")
        )
    }
}

/// The hashed text of `main` with the types it refers to (directly or
/// not; given in any order, sorted here by name).
pub fn hashable_json(main: &TypeDescription, referenced: &[TypeDescription]) -> String {
    let mut refs: Vec<&TypeDescription> = referenced.iter().collect();
    refs.sort_by(|a, b| a.name.cmp(b.name));
    let refs: Vec<String> = refs.iter().map(|t| t.json()).collect();
    format!(
        "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
        main.json(),
        refs.join(", ")
    )
}

/// `RIHS01_` and the SHA-256 of [`hashable_json`] in lower-case hex.
pub fn rihs01(main: &TypeDescription, referenced: &[TypeDescription]) -> String {
    let digest = Sha256::digest(hashable_json(main, referenced).as_bytes());
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    format!("RIHS01_{hex}")
}

/// `builtin_interfaces/msg/Time`.
pub const TIME: TypeDescription = TypeDescription {
    name: "builtin_interfaces/msg/Time",
    fields: &[("sec", FieldType::Int32), ("nanosec", FieldType::Uint32)],
};
/// `std_msgs/msg/Header`.
pub const HEADER: TypeDescription = TypeDescription {
    name: "std_msgs/msg/Header",
    fields: &[
        ("stamp", FieldType::Nested(TIME.name)),
        ("frame_id", FieldType::String),
    ],
};
/// `geometry_msgs/msg/Point`.
pub const POINT: TypeDescription = TypeDescription {
    name: "geometry_msgs/msg/Point",
    fields: &[
        ("x", FieldType::Double),
        ("y", FieldType::Double),
        ("z", FieldType::Double),
    ],
};
/// `geometry_msgs/msg/Quaternion` (its default w = 1 is not hashed).
pub const QUATERNION: TypeDescription = TypeDescription {
    name: "geometry_msgs/msg/Quaternion",
    fields: &[
        ("x", FieldType::Double),
        ("y", FieldType::Double),
        ("z", FieldType::Double),
        ("w", FieldType::Double),
    ],
};
/// `geometry_msgs/msg/Pose`.
pub const POSE: TypeDescription = TypeDescription {
    name: "geometry_msgs/msg/Pose",
    fields: &[
        ("position", FieldType::Nested(POINT.name)),
        ("orientation", FieldType::Nested(QUATERNION.name)),
    ],
};
/// `geometry_msgs/msg/PoseWithCovariance`.
pub const POSE_WITH_COVARIANCE: TypeDescription = TypeDescription {
    name: "geometry_msgs/msg/PoseWithCovariance",
    fields: &[
        ("pose", FieldType::Nested(POSE.name)),
        ("covariance", FieldType::DoubleArray(36)),
    ],
};
/// `geometry_msgs/msg/PoseWithCovarianceStamped`.
pub const POSE_WITH_COVARIANCE_STAMPED: TypeDescription = TypeDescription {
    name: "geometry_msgs/msg/PoseWithCovarianceStamped",
    fields: &[
        ("header", FieldType::Nested(HEADER.name)),
        ("pose", FieldType::Nested(POSE_WITH_COVARIANCE.name)),
    ],
};

/// The types `geometry_msgs/msg/PoseWithCovarianceStamped` refers to.
pub const POSE_WITH_COVARIANCE_STAMPED_REFS: [TypeDescription; 6] =
    [TIME, HEADER, POINT, QUATERNION, POSE, POSE_WITH_COVARIANCE];

/// The RIHS01 hash of `geometry_msgs/msg/PoseWithCovarianceStamped`.
pub fn pose_with_covariance_stamped() -> String {
    rihs01(
        &POSE_WITH_COVARIANCE_STAMPED,
        &POSE_WITH_COVARIANCE_STAMPED_REFS,
    )
}
