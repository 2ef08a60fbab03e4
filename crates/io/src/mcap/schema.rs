//! The JSON schemas of the messages segslam writes to MCAP, and a small validator.
//!
//! The `foxglove.*` schemas describe the fields of Foxglove's message types as documented
//! by Foxglove (<https://docs.foxglove.dev/docs/visualization/message-schemas>), written
//! here by hand, self-contained (no `$ref`), for the fields segslam uses: `time` is
//! `{sec, nsec}`, poses are `{position: {x, y, z}, orientation: {x, y, z, w}}`. The
//! primitive arrays of `foxglove.SceneEntity` that segslam leaves empty (arrows, cubes,
//! spheres, cylinders, triangles, models) are declared as arrays of objects. The
//! `segslam.*` schemas describe segslam's own exact channels.
//!
//! [`validate`] checks a JSON value against a schema: `type` (one type or a list),
//! `properties`, `required`, `items`, `minimum`, `maximum`, `oneOf` of `const` values
//! (enumerations) and `additionalProperties: false`. In strict mode any property that the
//! schema does not declare is an error too (a typo in a field name would otherwise pass).

use serde_json::{Value, json};

/// Every schema name segslam writes.
pub const SCHEMA_NAMES: &[&str] = &[
    "foxglove.LaserScan",
    "foxglove.PoseInFrame",
    "foxglove.FrameTransform",
    "foxglove.SceneUpdate",
    "segslam.LaserScan",
    "segslam.Odometry",
    "segslam.PoseEstimate",
    "segslam.MapSnapshot",
];

fn time(description: &str) -> Value {
    json!({
        "type": "object",
        "title": "time",
        "description": description,
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
        },
        "required": ["sec", "nsec"]
    })
}

fn duration(description: &str) -> Value {
    json!({
        "type": "object",
        "title": "duration",
        "description": description,
        "properties": {
            "sec": {"type": "integer"},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
        },
        "required": ["sec", "nsec"]
    })
}

fn vector3(title: &str, description: &str) -> Value {
    json!({
        "title": title,
        "description": description,
        "type": "object",
        "properties": {
            "x": {"type": "number"},
            "y": {"type": "number"},
            "z": {"type": "number"}
        },
        "required": ["x", "y", "z"]
    })
}

fn quaternion(description: &str) -> Value {
    json!({
        "title": "foxglove.Quaternion",
        "description": description,
        "type": "object",
        "properties": {
            "x": {"type": "number"},
            "y": {"type": "number"},
            "z": {"type": "number"},
            "w": {"type": "number"}
        },
        "required": ["x", "y", "z", "w"]
    })
}

fn pose(description: &str) -> Value {
    json!({
        "title": "foxglove.Pose",
        "description": description,
        "type": "object",
        "properties": {
            "position": vector3("foxglove.Vector3", "Position (m)"),
            "orientation": quaternion("Orientation")
        },
        "required": ["position", "orientation"]
    })
}

fn color(description: &str) -> Value {
    json!({
        "title": "foxglove.Color",
        "description": description,
        "type": "object",
        "properties": {
            "r": {"type": "number", "minimum": 0, "maximum": 1},
            "g": {"type": "number", "minimum": 0, "maximum": 1},
            "b": {"type": "number", "minimum": 0, "maximum": 1},
            "a": {"type": "number", "minimum": 0, "maximum": 1}
        },
        "required": ["r", "g", "b", "a"]
    })
}

fn line_primitive() -> Value {
    json!({
        "title": "foxglove.LinePrimitive",
        "description": "Points connected by lines",
        "type": "object",
        "properties": {
            "type": {
                "title": "foxglove.LineType",
                "description": "0: LINE_STRIP, 1: LINE_LOOP, 2: LINE_LIST",
                "oneOf": [
                    {"title": "LINE_STRIP", "const": 0},
                    {"title": "LINE_LOOP", "const": 1},
                    {"title": "LINE_LIST", "const": 2}
                ]
            },
            "pose": pose("Origin of the points in the entity's frame"),
            "thickness": {"type": "number", "minimum": 0},
            "scale_invariant": {"type": "boolean"},
            "points": {"type": "array", "items": vector3("foxglove.Point3", "A point (m)")},
            "color": color("Colour of the whole line (used when `colors` is empty)"),
            "colors": {"type": "array", "items": color("Per-point colour")},
            "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}}
        },
        "required": ["type", "pose", "thickness", "scale_invariant", "points", "color", "colors", "indices"]
    })
}

fn text_primitive() -> Value {
    json!({
        "title": "foxglove.TextPrimitive",
        "description": "A text label",
        "type": "object",
        "properties": {
            "pose": pose("Centre of the text"),
            "billboard": {"type": "boolean"},
            "font_size": {"type": "number", "minimum": 0},
            "scale_invariant": {"type": "boolean"},
            "color": color("Colour of the text"),
            "text": {"type": "string"}
        },
        "required": ["pose", "billboard", "font_size", "scale_invariant", "color", "text"]
    })
}

fn unused_primitives(description: &str) -> Value {
    json!({"type": "array", "description": description, "items": {"type": "object"}})
}

fn scene_entity() -> Value {
    json!({
        "title": "foxglove.SceneEntity",
        "description": "A visual element of a 3D scene",
        "type": "object",
        "properties": {
            "timestamp": time("Time of the entity"),
            "frame_id": {"type": "string"},
            "id": {"type": "string"},
            "lifetime": duration("Zero: until replaced or deleted"),
            "frame_locked": {"type": "boolean"},
            "metadata": {
                "type": "array",
                "items": {
                    "title": "foxglove.KeyValuePair",
                    "type": "object",
                    "properties": {"key": {"type": "string"}, "value": {"type": "string"}},
                    "required": ["key", "value"]
                }
            },
            "arrows": unused_primitives("foxglove.ArrowPrimitive (not used by segslam)"),
            "cubes": unused_primitives("foxglove.CubePrimitive (not used by segslam)"),
            "spheres": unused_primitives("foxglove.SpherePrimitive (not used by segslam)"),
            "cylinders": unused_primitives("foxglove.CylinderPrimitive (not used by segslam)"),
            "lines": {"type": "array", "items": line_primitive()},
            "triangles": unused_primitives("foxglove.TriangleListPrimitive (not used by segslam)"),
            "texts": {"type": "array", "items": text_primitive()},
            "models": unused_primitives("foxglove.ModelPrimitive (not used by segslam)")
        },
        "required": [
            "timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata", "arrows",
            "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"
        ]
    })
}

fn pose2(description: &str) -> Value {
    json!({
        "type": "object",
        "description": description,
        "properties": {
            "x": {"type": "number"},
            "y": {"type": "number"},
            "theta": {"type": "number"}
        },
        "required": ["x", "y", "theta"],
        "additionalProperties": false
    })
}

/// The JSON schema of a message type segslam writes, by schema name (see
/// [`SCHEMA_NAMES`]).
#[must_use]
pub fn schema(name: &str) -> Option<Value> {
    let s = match name {
        "foxglove.LaserScan" => json!({
            "title": "foxglove.LaserScan",
            "description": "A scan of a planar laser range finder",
            "type": "object",
            "properties": {
                "timestamp": time("Time of the scan"),
                "frame_id": {"type": "string"},
                "pose": pose("Origin of the scan in `frame_id`; beams lie in its x-y plane"),
                "start_angle": {"type": "number", "description": "Bearing of the first beam (rad)"},
                "end_angle": {"type": "number", "description": "Bearing of the last beam (rad)"},
                "ranges": {"type": "array", "items": {"type": "number"}, "description": "Ranges (m), evenly spaced from start_angle to end_angle"},
                "intensities": {"type": "array", "items": {"type": "number"}}
            },
            "required": ["timestamp", "frame_id", "pose", "start_angle", "end_angle", "ranges", "intensities"]
        }),
        "foxglove.PoseInFrame" => json!({
            "title": "foxglove.PoseInFrame",
            "description": "A timestamped pose in a reference frame",
            "type": "object",
            "properties": {
                "timestamp": time("Time of the pose"),
                "frame_id": {"type": "string"},
                "pose": pose("The pose in `frame_id`")
            },
            "required": ["timestamp", "frame_id", "pose"]
        }),
        "foxglove.FrameTransform" => json!({
            "title": "foxglove.FrameTransform",
            "description": "The pose of a child frame in a parent frame",
            "type": "object",
            "properties": {
                "timestamp": time("Time of the transform"),
                "parent_frame_id": {"type": "string"},
                "child_frame_id": {"type": "string"},
                "translation": vector3("foxglove.Vector3", "The child frame's origin in the parent frame (m)"),
                "rotation": quaternion("The child frame's orientation in the parent frame")
            },
            "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"]
        }),
        "foxglove.SceneUpdate" => json!({
            "title": "foxglove.SceneUpdate",
            "description": "An update of the entities of a 3D scene",
            "type": "object",
            "properties": {
                "deletions": {
                    "type": "array",
                    "items": {
                        "title": "foxglove.SceneEntityDeletion",
                        "type": "object",
                        "properties": {
                            "timestamp": time("Entities older than this are deleted"),
                            "type": {
                                "title": "foxglove.SceneEntityDeletionType",
                                "oneOf": [
                                    {"title": "MATCHING_ID", "const": 0},
                                    {"title": "ALL", "const": 1}
                                ]
                            },
                            "id": {"type": "string"}
                        },
                        "required": ["timestamp", "type", "id"]
                    }
                },
                "entities": {"type": "array", "items": scene_entity()}
            },
            "required": ["deletions", "entities"]
        }),
        "segslam.LaserScan" => json!({
            "title": "segslam.LaserScan",
            "description": "A segslam_geometry::LaserScan, exactly (non-finite ranges as null)",
            "type": "object",
            "properties": {
                "timestamp": {"type": "number"},
                "angles": {"type": "array", "items": {"type": "number"}},
                "ranges": {"type": "array", "items": {"type": ["number", "null"]}},
                "range_min": {"type": "number"},
                "range_max": {"type": "number"},
                "robot_from_sensor": pose2("The sensor's pose on the robot (m, m, rad)")
            },
            "required": ["timestamp", "angles", "ranges", "range_min", "range_max", "robot_from_sensor"],
            "additionalProperties": false
        }),
        "segslam.Odometry" => json!({
            "title": "segslam.Odometry",
            "description": "A segslam_geometry::Odometry: a pose in the odometry frame, or an increment in the robot frame",
            "type": "object",
            "properties": {
                "timestamp": {"type": "number"},
                "kind": {"oneOf": [{"const": "pose"}, {"const": "increment"}]},
                "x": {"type": "number"},
                "y": {"type": "number"},
                "theta": {"type": "number"}
            },
            "required": ["timestamp", "kind", "x", "y", "theta"],
            "additionalProperties": false
        }),
        "segslam.PoseEstimate" => json!({
            "title": "segslam.PoseEstimate",
            "description": "A robot pose (estimate or reference) with an optional 3x3 covariance (row-major, m and rad)",
            "type": "object",
            "properties": {
                "timestamp": {"type": "number"},
                "role": {"oneOf": [{"const": "estimate"}, {"const": "reference"}]},
                "frame_id": {"type": "string"},
                "pose": pose2("world_from_robot (m, m, rad)"),
                "covariance": {"type": ["array", "null"], "items": {"type": "number"}}
            },
            "required": ["timestamp", "role", "frame_id", "pose", "covariance"],
            "additionalProperties": false
        }),
        "segslam.MapSnapshot" => json!({
            "title": "segslam.MapSnapshot",
            "description": "A segment map with covariances (the segslam-map JSON document)",
            "type": "object",
            "properties": {
                "format": {"const": "segslam-map", "type": "string"},
                "version": {"type": "integer", "minimum": 1},
                "timestamp": {"type": "number"},
                "covariance_of": {"type": "string"},
                "segments": {
                    "type": "array",
                    "items": {
                        "type": "object",
                        "properties": {
                            "id": {"type": "integer", "minimum": 0},
                            "frame": pose2("The segment's frame in the world"),
                            "extent": {"type": "array", "items": {"type": "number"}},
                            "endpoints": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}},
                            "length": {"type": "number", "minimum": 0},
                            "covariance": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}},
                            "lateral_std": {"type": "array", "items": {"type": "number", "minimum": 0}}
                        },
                        "required": ["id", "frame", "extent", "endpoints", "length", "covariance", "lateral_std"],
                        "additionalProperties": false
                    }
                }
            },
            "required": ["format", "version", "timestamp", "covariance_of", "segments"],
            "additionalProperties": false
        }),
        _ => return None,
    };
    Some(s)
}

/// Where and why a value does not match its schema.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("at `{path}`: {why}")]
pub struct SchemaViolation {
    /// JSON path of the offending value (`$.entities[0].lines[2].type`).
    pub path: String,
    /// What was expected and found.
    pub why: String,
}

fn type_matches(t: &str, v: &Value) -> bool {
    match t {
        "object" => v.is_object(),
        "array" => v.is_array(),
        "string" => v.is_string(),
        "boolean" => v.is_boolean(),
        "null" => v.is_null(),
        "number" => v.is_number(),
        "integer" => v.is_i64() || v.is_u64(),
        _ => false,
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "boolean",
        Value::Number(n) if n.is_f64() => "number",
        Value::Number(_) => "integer",
        Value::String(_) => "string",
        Value::Array(_) => "array",
        Value::Object(_) => "object",
    }
}

/// Checks `value` against `schema` (see the module docs for the keywords supported). With
/// `strict`, properties the schema does not declare are errors.
///
/// # Errors
/// The first [`SchemaViolation`] found.
pub fn validate(schema: &Value, value: &Value, strict: bool) -> Result<(), SchemaViolation> {
    check(schema, value, "$", strict)
}

fn check(schema: &Value, v: &Value, path: &str, strict: bool) -> Result<(), SchemaViolation> {
    let fail = |why: String| Err(SchemaViolation { path: path.to_string(), why });
    let Some(s) = schema.as_object() else {
        return fail("schema is not an object".into());
    };
    if let Some(t) = s.get("type") {
        let ok = match t {
            Value::String(t) => type_matches(t, v),
            Value::Array(ts) => ts.iter().filter_map(Value::as_str).any(|t| type_matches(t, v)),
            _ => false,
        };
        if !ok {
            return fail(format!("expected type {t}, found {} ({v})", kind(v)));
        }
    }
    if let Some(c) = s.get("const")
        && c != v
    {
        return fail(format!("expected the constant {c}, found {v}"));
    }
    if let Some(Value::Array(options)) = s.get("oneOf") {
        let matching = options.iter().filter(|o| check(o, v, path, strict).is_ok()).count();
        if matching != 1 {
            return fail(format!(
                "expected exactly one of {} alternatives to match {v}, {matching} did",
                options.len()
            ));
        }
    }
    if let Some(x) = v.as_f64() {
        if let Some(min) = s.get("minimum").and_then(Value::as_f64)
            && x < min
        {
            return fail(format!("expected a value >= {min}, found {x}"));
        }
        if let Some(max) = s.get("maximum").and_then(Value::as_f64)
            && x > max
        {
            return fail(format!("expected a value <= {max}, found {x}"));
        }
    }
    if let Value::Object(obj) = v {
        let props = s.get("properties").and_then(Value::as_object);
        if let Some(Value::Array(req)) = s.get("required") {
            for r in req.iter().filter_map(Value::as_str) {
                if !obj.contains_key(r) {
                    return fail(format!("missing required property `{r}`"));
                }
            }
        }
        let closed = strict || s.get("additionalProperties") == Some(&Value::Bool(false));
        for (key, val) in obj {
            match props.and_then(|p| p.get(key)) {
                Some(sub) => check(sub, val, &format!("{path}.{key}"), strict)?,
                None if closed && props.is_some() => {
                    return fail(format!("property `{key}` is not in the schema"));
                }
                None => {}
            }
        }
    }
    if let (Value::Array(items), Some(item_schema)) = (v, s.get("items")) {
        for (i, item) in items.iter().enumerate() {
            check(item_schema, item, &format!("{path}[{i}]"), strict)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_is_named_and_self_contained() {
        for name in SCHEMA_NAMES {
            let s = schema(name).expect(name);
            assert_eq!(s["title"], *name);
            assert!(!s.to_string().contains("$ref"), "{name}");
        }
        assert!(schema("foxglove.Nope").is_none());
    }

    #[test]
    fn the_validator_catches_what_it_claims_to() {
        let s = schema("foxglove.PoseInFrame").unwrap();
        let good = json!({
            "timestamp": {"sec": 1, "nsec": 5},
            "frame_id": "map",
            "pose": {"position": {"x": 1.0, "y": 2, "z": 0.0},
                     "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
        });
        validate(&s, &good, true).unwrap();
        let mut missing = good.clone();
        missing.as_object_mut().unwrap().remove("frame_id");
        let e = validate(&s, &missing, true).unwrap_err();
        assert!(e.why.contains("frame_id"), "{e}");
        let mut bad_type = good.clone();
        bad_type["pose"]["position"]["x"] = json!("1");
        assert_eq!(validate(&s, &bad_type, true).unwrap_err().path, "$.pose.position.x");
        let mut nan = good.clone();
        nan["pose"]["orientation"]["w"] = Value::Null; // what serde_json makes of NaN
        assert!(validate(&s, &nan, true).is_err());
        let mut neg = good.clone();
        neg["timestamp"]["nsec"] = json!(1_000_000_000u64);
        assert!(validate(&s, &neg, true).is_err());
        let mut float_sec = good.clone();
        float_sec["timestamp"]["sec"] = json!(1.5);
        assert!(validate(&s, &float_sec, true).is_err());
        let mut extra = good.clone();
        extra["frame"] = json!("typo");
        assert!(validate(&s, &extra, true).is_err());
        validate(&s, &extra, false).unwrap();
        let scene = schema("foxglove.SceneUpdate").unwrap();
        let mut line = json!({"deletions": [], "entities": []});
        validate(&scene, &line, true).unwrap();
        line["deletions"] = json!([{"timestamp": {"sec": 0, "nsec": 0}, "type": 3, "id": ""}]);
        assert!(validate(&scene, &line, true).is_err());
    }
}
