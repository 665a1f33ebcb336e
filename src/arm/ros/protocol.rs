//! rosbridge's JSON operations (RobotWebTools/rosbridge_suite, ROSBRIDGE_PROTOCOL.md:
//! advertise, publish, subscribe, call_service, send_action_goal out; publish, status,
//! service_response and action_result in) and the messages lams exchanges through them, as
//! pure functions on `serde_json::Value`. The test suite's fake rosbridge reads the same
//! shapes with its own code.

use super::config::{GripperSpec, Interface, PoseSource, ServiceCall, TwistFrame, TwistShape};
use super::frames::{TfTree, frame_name, twist_in};
use crate::core::{Pose, Twist};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde_json::{Value, json};
use std::time::SystemTime;

/// Why a message from rosbridge could not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MessageError {
    #[error("not JSON: {0}")]
    NotJson(String),
    #[error("not a rosbridge operation (no \"op\")")]
    NoOp,
    #[error("{op} lacks {field}")]
    Missing { op: String, field: String },
    #[error("{topic}: {what}")]
    Shape { topic: String, what: String },
}

/// An operation from rosbridge.
#[derive(Debug, Clone, PartialEq)]
pub enum Incoming {
    Publish {
        topic: String,
        msg: Value,
    },
    Status {
        level: String,
        msg: String,
    },
    ServiceResponse {
        id: String,
        service: String,
        result: bool,
        values: Value,
    },
    ActionResult {
        id: String,
        action: String,
        result: bool,
    },
    /// action_feedback and the like: nothing lams needs.
    Ignored(String),
    /// An op rosbridge's protocol does not have.
    Unknown(String),
}

pub fn parse(text: &str) -> Result<Incoming, MessageError> {
    let v: Value = serde_json::from_str(text).map_err(|e| MessageError::NotJson(e.to_string()))?;
    let op = v
        .get("op")
        .and_then(Value::as_str)
        .ok_or(MessageError::NoOp)?;
    let field = |name: &str| {
        v.get(name).cloned().ok_or_else(|| MessageError::Missing {
            op: op.to_string(),
            field: name.to_string(),
        })
    };
    let text_of = |name: &str| field(name).map(|f| f.as_str().unwrap_or_default().to_string());
    Ok(match op {
        "publish" => Incoming::Publish {
            topic: text_of("topic")?,
            msg: field("msg")?,
        },
        "status" => Incoming::Status {
            level: v["level"].as_str().unwrap_or("info").to_string(),
            msg: text_of("msg")?,
        },
        "service_response" => Incoming::ServiceResponse {
            id: v["id"].as_str().unwrap_or_default().to_string(),
            service: text_of("service")?,
            result: v["result"].as_bool().unwrap_or(false),
            values: v.get("values").cloned().unwrap_or(Value::Null),
        },
        "action_result" => Incoming::ActionResult {
            id: v["id"].as_str().unwrap_or_default().to_string(),
            action: text_of("action")?,
            result: v["result"].as_bool().unwrap_or(false),
        },
        "action_feedback" | "png" | "fragment" | "set_level" => Incoming::Ignored(op.into()),
        other => Incoming::Unknown(other.chars().take(40).collect()),
    })
}

/// What a service's answer says: whether the service did what it was asked (rosbridge's
/// `result`, and the service's own `success` when it has one: a service may answer and still
/// say no, as ServiceCommandType does), and the answer as text for the user.
pub fn service_outcome(result: bool, values: &Value) -> (bool, String) {
    let refused = values.get("success").and_then(Value::as_bool) == Some(false);
    // rosbridge's failure answer carries the error as a string.
    let why = match values {
        Value::String(text) => text.clone(),
        other => other.to_string(),
    };
    (result && !refused, why)
}

pub fn advertise(topic: &str, message_type: &str) -> Value {
    json!({"op": "advertise", "id": format!("lams:{topic}"), "topic": topic, "type": message_type})
}

/// A subscription that keeps only the newest message (lams wants the latest pose, not a queue).
pub fn subscribe(topic: &str, message_type: &str) -> Value {
    json!({"op": "subscribe", "id": format!("lams:{topic}"), "topic": topic,
           "type": message_type, "queue_length": 1})
}

pub fn publish(topic: &str, msg: Value) -> Value {
    json!({"op": "publish", "topic": topic, "msg": msg})
}

pub fn call_service(id: &str, call: &ServiceCall) -> Value {
    let args = serde_json::to_value(&call.args).unwrap_or(Value::Null);
    json!({"op": "call_service", "id": id, "service": call.service,
           "type": call.service_type, "args": args})
}

/// A time stamp in ROS 1's or ROS 2's shape.
pub fn stamp(at: SystemTime, ros: u8) -> Value {
    let d = at
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap_or_default();
    let (s, ns) = (d.as_secs(), d.subsec_nanos());
    if ros == 1 {
        json!({"secs": s, "nsecs": ns})
    } else {
        json!({"sec": s, "nanosec": ns})
    }
}

fn xyz(v: &Vector3<f64>) -> Value {
    json!({"x": v.x, "y": v.y, "z": v.z})
}

/// The twist message for `t` (lams' MIXED twist) in the interface's frame and units, measured
/// from `pose`, stamped `at`.
pub fn twist_message(iface: &Interface, t: &Twist, pose: &Pose, at: SystemTime) -> Value {
    let spec = &iface.twist;
    let (linear, angular) = twist_in(t, spec.frame, spec.angular, pose);
    match spec.shape {
        TwistShape::Twist => json!({"linear": xyz(&linear), "angular": xyz(&angular)}),
        TwistShape::TwistStamped => json!({
            "header": {"stamp": stamp(at, iface.ros), "frame_id": spec.frame_id},
            "twist": {"linear": xyz(&linear), "angular": xyz(&angular)},
        }),
        TwistShape::KortexTwistCommand => json!({
            // kortex_driver/CartesianReferenceFrame: MIXED 1, TOOL 2, BASE 3.
            "reference_frame": match spec.frame {
                TwistFrame::Mixed => 1,
                TwistFrame::Tool => 2,
                TwistFrame::Base => 3,
            },
            "twist": {
                "linear_x": linear.x, "linear_y": linear.y, "linear_z": linear.z,
                "angular_x": angular.x, "angular_y": angular.y, "angular_z": angular.z,
            },
            "duration": 0,
        }),
    }
}

/// The operation that sets the gripper's speed `g` (-1 closing to 1 opening, lams' sign), or
/// `None` when the interface has no gripper command. `measured` (0 open, 1 closed) is where a
/// position-goal gripper is told to stay when `g` is 0.
pub fn gripper_command(g: &GripperSpec, speed: f64, measured: f64, id: &str) -> Option<Value> {
    use super::config::GripperCommandKind as K;
    match g.command {
        K::None => None,
        K::KortexService => Some(json!({
            "op": "call_service", "id": id, "service": g.name, "type": g.message_type,
            // kortex_driver/GripperMode: GRIPPER_SPEED = 2; Kortex speeds open when positive.
            "args": {"input": {"mode": 2, "duration": 0,
                     "gripper": {"finger": [{"finger_identifier": g.finger, "value": speed}]}}},
        })),
        K::Action => {
            let fraction = if speed > 0.0 {
                0.0
            } else if speed < 0.0 {
                1.0
            } else {
                measured.clamp(0.0, 1.0)
            };
            let position = g.open_position + fraction * (g.closed_position - g.open_position);
            Some(json!({
                "op": "send_action_goal", "id": id, "action": g.name, "action_type": g.message_type,
                "args": {"command": {"position": position, "max_effort": g.max_effort}},
            }))
        }
    }
}

fn shape_error(topic: &str, what: impl Into<String>) -> MessageError {
    MessageError::Shape {
        topic: topic.to_string(),
        what: what.into(),
    }
}

/// A finite number at `path` (dot-separated keys and indices) in `v`.
pub fn number(v: &Value, path: &str, topic: &str) -> Result<f64, MessageError> {
    let mut at = v;
    for key in path.split('.') {
        at = match key.parse::<usize>() {
            Ok(i) => at.get(i),
            Err(_) => at.get(key),
        }
        .ok_or_else(|| shape_error(topic, format!("no {path}")))?;
    }
    match at.as_f64() {
        Some(x) if x.is_finite() => Ok(x),
        _ => Err(shape_error(topic, format!("{path} is not a finite number"))),
    }
}

fn vector(v: &Value, path: &str, topic: &str) -> Result<Vector3<f64>, MessageError> {
    Ok(Vector3::new(
        number(v, &format!("{path}.x"), topic)?,
        number(v, &format!("{path}.y"), topic)?,
        number(v, &format!("{path}.z"), topic)?,
    ))
}

fn rotation(v: &Value, path: &str, topic: &str) -> Result<UnitQuaternion<f64>, MessageError> {
    let q = Quaternion::new(
        number(v, &format!("{path}.w"), topic)?,
        number(v, &format!("{path}.x"), topic)?,
        number(v, &format!("{path}.y"), topic)?,
        number(v, &format!("{path}.z"), topic)?,
    );
    if !(0.5..2.0).contains(&q.norm()) {
        return Err(shape_error(topic, format!("{path} is not a rotation")));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

/// A `geometry_msgs/PoseStamped`'s pose, refused when its header names a frame other than
/// `base_frame` (when both are given).
pub fn pose_stamped(msg: &Value, topic: &str, base_frame: &str) -> Result<Pose, MessageError> {
    let position = vector(msg, "pose.position", topic)?;
    let r = rotation(msg, "pose.orientation", topic)?;
    if let Some(f) = msg.pointer("/header/frame_id").and_then(Value::as_str)
        && !f.is_empty()
        && !base_frame.is_empty()
        && frame_name(f) != frame_name(base_frame)
    {
        return Err(shape_error(
            topic,
            format!("pose in frame '{f}', not the base frame '{base_frame}'"),
        ));
    }
    Ok(Pose(Isometry3::from_parts(position.into(), r)))
}

/// Puts a `tf2_msgs/TFMessage`'s transforms into `tf`; returns their child frames (without
/// ROS 1's leading slash).
pub fn read_tf(tf: &mut TfTree, topic: &str, msg: &Value) -> Result<Vec<String>, MessageError> {
    let transforms = msg
        .get("transforms")
        .and_then(Value::as_array)
        .ok_or_else(|| shape_error(topic, "no transforms list"))?;
    let mut children = Vec::with_capacity(transforms.len());
    for (i, t) in transforms.iter().enumerate() {
        let parent = t.pointer("/header/frame_id").and_then(Value::as_str);
        let child = t.get("child_frame_id").and_then(Value::as_str);
        let (Some(parent), Some(child)) = (parent, child) else {
            return Err(shape_error(
                topic,
                format!("transform {i} lacks its frames"),
            ));
        };
        let tr = vector(t, "transform.translation", topic)?;
        let r = rotation(t, "transform.rotation", topic)?;
        tf.set(
            parent,
            child,
            Isometry3::from_parts(Translation3::from(tr), r),
        );
        children.push(frame_name(child).to_string());
    }
    Ok(children)
}

/// The child frames a `tf2_msgs/TFMessage` names, without reading the rest.
pub fn tf_children(msg: &Value) -> Vec<String> {
    msg.get("transforms")
        .and_then(Value::as_array)
        .map(|ts| {
            ts.iter()
                .filter_map(|t| t.get("child_frame_id").and_then(Value::as_str))
                .map(|c| frame_name(c).to_string())
                .collect()
        })
        .unwrap_or_default()
}

/// What a message on a subscribed topic said.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Reading {
    pub pose: Option<Pose>,
    /// 0 open, 1 closed.
    pub gripper: Option<f64>,
}

/// Reads a message on `topic` against the interface; TF messages go into `tf` first.
pub fn read(
    iface: &Interface,
    tf: &mut TfTree,
    topic: &str,
    msg: &Value,
) -> Result<Reading, MessageError> {
    let mut out = Reading::default();
    let p = &iface.pose;
    let is_pose_topic = topic == p.topic || (!p.static_topic.is_empty() && topic == p.static_topic);
    if is_pose_topic {
        match p.source {
            PoseSource::PoseStamped => {
                out.pose = Some(pose_stamped(msg, topic, &p.base_frame)?);
            }
            PoseSource::Tf => {
                read_tf(tf, topic, msg)?;
                out.pose = tf.lookup(&p.base_frame, &p.tool_frame).map(Pose);
            }
            PoseSource::KortexFeedback => {
                // Kortex BaseFeedback: tool pose in metres and degrees (Kinova's Euler angles).
                let m = |k: &str| number(msg, &format!("base.tool_pose_{k}"), topic);
                let k = [
                    m("x")? * 100.0,
                    m("y")? * 100.0,
                    m("z")? * 100.0,
                    m("theta_x")?,
                    m("theta_y")?,
                    m("theta_z")?,
                ];
                out.pose = Some(Pose::from_kinova(k));
                if iface.gripper.feedback == super::config::GripperFeedbackKind::KortexFeedback {
                    let pct = number(
                        msg,
                        "interconnect.oneof_tool_feedback.gripper_feedback.0.motor.0.position",
                        topic,
                    )?;
                    out.gripper = Some((pct / 100.0).clamp(0.0, 1.0));
                }
            }
        }
    }
    // Each number of the message is finite, but a position of 1e308 m is not once it is in
    // centimetres: the session must never steer by such a pose.
    if out.pose.as_ref().is_some_and(|p| !p.is_finite()) {
        return Err(shape_error(
            topic,
            "the pose is too far out to be a position",
        ));
    }
    let g = &iface.gripper;
    if g.feedback == super::config::GripperFeedbackKind::JointState && topic == g.feedback_topic {
        let names = msg
            .get("name")
            .and_then(Value::as_array)
            .ok_or_else(|| shape_error(topic, "no name list"))?;
        // A JointState without the gripper's joint (another publisher on /joint_states) says
        // nothing about it.
        if let Some(i) = names.iter().position(|n| n.as_str() == Some(&g.joint)) {
            let q = number(msg, &format!("position.{i}"), topic)?;
            let f = (q - g.open_position) / (g.closed_position - g.open_position);
            out.gripper = Some(f.clamp(0.0, 1.0));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arm::ros::config::RosConfig;

    fn iface(preset: &str) -> Interface {
        RosConfig {
            preset: preset.into(),
            ..RosConfig::default()
        }
        .interface()
        .unwrap()
    }

    #[test]
    fn incoming_operations_and_their_errors() {
        assert_eq!(
            parse(r#"{"op":"publish","topic":"/a","msg":{"x":1}}"#).unwrap(),
            Incoming::Publish {
                topic: "/a".into(),
                msg: json!({"x": 1})
            }
        );
        assert!(matches!(parse("{{nope"), Err(MessageError::NotJson(_))));
        assert_eq!(parse(r#"{"topic":"/a"}"#), Err(MessageError::NoOp));
        assert!(matches!(
            parse(r#"{"op":"publish","msg":{}}"#),
            Err(MessageError::Missing { .. })
        ));
        assert_eq!(
            parse(r#"{"op":"teleport"}"#).unwrap(),
            Incoming::Unknown("teleport".into())
        );
        let r = parse(r#"{"op":"service_response","service":"/s","id":"7","result":false}"#);
        assert!(matches!(
            r,
            Ok(Incoming::ServiceResponse { result: false, .. })
        ));
    }

    #[test]
    fn stamps_take_each_ros_versions_shape() {
        let at = SystemTime::UNIX_EPOCH + std::time::Duration::new(1_700_000_000, 5);
        assert_eq!(stamp(at, 2), json!({"sec": 1_700_000_000u64, "nanosec": 5}));
        assert_eq!(stamp(at, 1), json!({"secs": 1_700_000_000u64, "nsecs": 5}));
    }

    #[test]
    fn a_kortex_feedback_gives_pose_and_gripper_and_a_bad_one_is_named() {
        let i = iface("ros_kortex");
        let msg = json!({"base": {"tool_pose_x": 0.4, "tool_pose_y": 0.35, "tool_pose_z": 0.2,
            "tool_pose_theta_x": 180.0, "tool_pose_theta_y": 0.0, "tool_pose_theta_z": 90.0},
            "interconnect": {"oneof_tool_feedback": {"gripper_feedback": [
                {"motor": [{"position": 25.0}]}]}}});
        let r = read(&i, &mut TfTree::default(), "/my_gen3/base_feedback", &msg).unwrap();
        let k = r.pose.unwrap().to_kinova();
        assert!(
            (k[0] - 40.0).abs() < 1e-9 && (k[5] - 90.0).abs() < 1e-9,
            "{k:?}"
        );
        assert_eq!(r.gripper, Some(0.25));
        let bad = json!({"base": {"tool_pose_x": "far"}});
        let e = read(&i, &mut TfTree::default(), "/my_gen3/base_feedback", &bad).unwrap_err();
        assert!(
            e.to_string()
                .contains("base.tool_pose_x is not a finite number"),
            "{e}"
        );
        // Other topics say nothing.
        let r = read(&i, &mut TfTree::default(), "/other", &bad).unwrap();
        assert_eq!(r, Reading::default());
    }

    /// Found by the `ros_ops` fuzz target (fuzz/regressions/ros_ops): each number finite, the
    /// pose they make not.
    #[test]
    fn a_pose_too_far_out_to_be_finite_is_refused_not_read() {
        // Kortex feedback: 1e308 m is finite, in centimetres it is not.
        let msg = json!({"base": {"tool_pose_x": 1e308, "tool_pose_y": 0.0, "tool_pose_z": 0.43,
            "tool_pose_theta_x": 90.0, "tool_pose_theta_y": 0.0, "tool_pose_theta_z": 90.0},
            "interconnect": {"oneof_tool_feedback": {"gripper_feedback": [
                {"motor": [{"position": 35.0}]}]}}});
        let topic = "/my_gen3/base_feedback";
        let e = read(&iface("ros_kortex"), &mut TfTree::default(), topic, &msg).unwrap_err();
        assert_eq!(
            e.to_string(),
            "/my_gen3/base_feedback: the pose is too far out to be a position"
        );
        // TF: two links of 1.5e308 m each, base to tool; their sum is not finite.
        let link = |parent: &str, child: &str, x: f64| {
            json!({"header": {"frame_id": parent}, "child_frame_id": child,
                   "transform": {"translation": {"x": x, "y": 0, "z": 0},
                                 "rotation": {"x": 0, "y": 0, "z": 0, "w": 1}}})
        };
        let msg = json!({"transforms": [link("base_link", "a", 1.5e308),
            link("a", "b", 1.5e308), link("b", "tool_frame", 0.0)]});
        let mut tf = TfTree::default();
        let r = read(&iface("moveit_servo"), &mut tf, "/tf", &msg).unwrap();
        assert_eq!(r.pose, None, "no pose from a chain that overflows");
        assert!(tf.lookup("base_link", "tool_frame").is_none());
    }
}
