//! The few Kortex protobuf messages lams exchanges, written by hand with the field numbers of
//! Kinova's `Session.proto`, `Base.proto`, `Common.proto`, `Frame.proto` and `Errors.proto`,
//! and the error codes turned into words for the screen.

use super::Password;
use prost::Message;

/// `Session.CreateSessionInfo`. Timeouts are in milliseconds.
#[derive(Clone, PartialEq, Message)]
#[prost(skip_debug)]
pub struct CreateSessionInfo {
    #[prost(string, tag = "1")]
    pub username: String,
    #[prost(uint32, tag = "2")]
    pub session_inactivity_timeout: u32,
    #[prost(string, tag = "3")]
    pub password: String,
    #[prost(uint32, tag = "4")]
    pub connection_inactivity_timeout: u32,
}

/// The password never reaches a log through this message.
impl std::fmt::Debug for CreateSessionInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CreateSessionInfo")
            .field("username", &self.username)
            .field(
                "session_inactivity_timeout",
                &self.session_inactivity_timeout,
            )
            .field("password", &Password::REDACTED)
            .field(
                "connection_inactivity_timeout",
                &self.connection_inactivity_timeout,
            )
            .finish()
    }
}

/// `Base.ServoingMode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, prost::Enumeration)]
#[repr(i32)]
pub enum ServoingMode {
    Unspecified = 0,
    SingleLevel = 2,
    LowLevel = 3,
    Bypass = 4,
}

/// `Base.ServoingModeInformation`.
#[derive(Clone, PartialEq, Message)]
pub struct ServoingModeInformation {
    #[prost(enumeration = "ServoingMode", tag = "1")]
    pub servoing_mode: i32,
}

/// `Common.CartesianReferenceFrame`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, prost::Enumeration)]
#[repr(i32)]
pub enum CartesianReferenceFrame {
    Unspecified = 0,
    /// Translation in the base frame, rotation in the tool frame.
    Mixed = 1,
    Tool = 2,
    Base = 3,
}

/// `Base.Twist`: m/s and deg/s.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct Twist {
    #[prost(float, tag = "1")]
    pub linear_x: f32,
    #[prost(float, tag = "2")]
    pub linear_y: f32,
    #[prost(float, tag = "3")]
    pub linear_z: f32,
    #[prost(float, tag = "4")]
    pub angular_x: f32,
    #[prost(float, tag = "5")]
    pub angular_y: f32,
    #[prost(float, tag = "6")]
    pub angular_z: f32,
}

/// `Base.TwistCommand`. `duration` is "not implemented yet" on the arm, so lams leaves it 0
/// and stops the arm itself.
#[derive(Clone, PartialEq, Message)]
pub struct TwistCommand {
    #[prost(enumeration = "CartesianReferenceFrame", tag = "1")]
    pub reference_frame: i32,
    #[prost(message, optional, tag = "2")]
    pub twist: Option<Twist>,
    #[prost(uint32, tag = "3")]
    pub duration: u32,
}

/// `Base.GripperMode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, prost::Enumeration)]
#[repr(i32)]
pub enum GripperMode {
    Unspecified = 0,
    Force = 1,
    Speed = 2,
    Position = 3,
}

/// `Base.Finger`. In speed mode `value` is in [-1, 1], positive opens; in position mode it is
/// in [0, 1], 0 fully open.
#[derive(Clone, PartialEq, Message)]
pub struct Finger {
    #[prost(uint32, tag = "1")]
    pub finger_identifier: u32,
    #[prost(float, tag = "2")]
    pub value: f32,
}

/// `Base.Gripper`.
#[derive(Clone, PartialEq, Message)]
pub struct Gripper {
    #[prost(message, repeated, tag = "1")]
    pub finger: Vec<Finger>,
}

/// `Base.GripperCommand`.
#[derive(Clone, PartialEq, Message)]
pub struct GripperCommand {
    #[prost(enumeration = "GripperMode", tag = "1")]
    pub mode: i32,
    #[prost(message, optional, tag = "2")]
    pub gripper: Option<Gripper>,
    #[prost(uint32, tag = "3")]
    pub duration: u32,
}

/// `Base.GripperRequest`.
#[derive(Clone, PartialEq, Message)]
pub struct GripperRequest {
    #[prost(enumeration = "GripperMode", tag = "1")]
    pub mode: i32,
}

/// `Base.Pose`: metres and degrees (Kinova's extrinsic X-Y-Z Euler angles).
#[derive(Clone, Copy, PartialEq, Message)]
pub struct Pose {
    #[prost(float, tag = "1")]
    pub x: f32,
    #[prost(float, tag = "2")]
    pub y: f32,
    #[prost(float, tag = "3")]
    pub z: f32,
    #[prost(float, tag = "4")]
    pub theta_x: f32,
    #[prost(float, tag = "5")]
    pub theta_y: f32,
    #[prost(float, tag = "6")]
    pub theta_z: f32,
}

/// `Frame.Error`: the payload of a response whose header carries an error code.
#[derive(Clone, PartialEq, Message)]
pub struct Error {
    #[prost(int32, tag = "1")]
    pub error_code: i32,
    #[prost(uint32, tag = "2")]
    pub error_sub_code: u32,
    #[prost(string, tag = "3")]
    pub error_sub_string: String,
}

/// `Errors.ErrorCodes`, in words.
pub fn error_code_name(code: u32) -> &'static str {
    match code {
        0 => "no error",
        1 => "protocol server error",
        2 => "protocol client error",
        3 => "device error",
        4 => "internal error",
        _ => "unknown error",
    }
}

/// `Errors.SubErrorCodes` lams may meet, in words; others by number.
pub fn sub_error_name(sub: u32) -> Option<&'static str> {
    Some(match sub {
        1 => "method failed",
        2 => "unimplemented method",
        3 => "invalid parameter",
        4 => "unsupported service",
        5 => "unsupported method",
        8 => "frame decoding error",
        9 => "incompatible header version",
        10 => "unsupported frame type",
        12 => "invalid session",
        13 => "payload decoding error",
        15 => "invalid password",
        16 => "user not found",
        18 => "robot movement in progress",
        19 => "robot not moving",
        21 => "robot not ready",
        22 => "robot in fault",
        23 => "robot in maintenance",
        24 => "robot in update mode",
        25 => "robot in emergency stop",
        26 => "robot is in single-level servoing",
        27 => "robot is in low-level servoing",
        53 => "safety threshold reached",
        54 => "access not allowed for this session",
        55 => "manually stopped",
        56 => "outside the robot's workspace",
        59 => "invalid speed",
        60 => "speed too high",
        75 => "wrong servoing mode",
        130 => "session not in control",
        131 => "method timed out",
        _ => return None,
    })
}

/// Text that came from the network, made safe for one line of a terminal: control
/// characters (escape sequences above all) become spaces, and it is cut to `max` characters.
pub fn sanitize(text: &str, max: usize) -> String {
    let mut out: String = text
        .chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .take(max)
        .collect();
    if text.chars().count() > max {
        out.push('…');
    }
    out.trim().to_string()
}

/// A readable description of an error response: `function refused: device error / robot in
/// emergency stop: <the arm's text>`.
pub fn describe_error(function: &str, code: u32, sub: u32, payload: &[u8]) -> String {
    let detail = Error::decode(payload).ok();
    let (code, sub) = match &detail {
        Some(e) if e.error_code != 0 => (e.error_code as u32, e.error_sub_code),
        _ => (code, sub),
    };
    let sub_text = match sub_error_name(sub) {
        Some(s) => s.to_string(),
        None => format!("sub-error {sub}"),
    };
    let text = detail
        .map(|e| sanitize(&e.error_sub_string, 160))
        .filter(|s| !s.is_empty());
    match text {
        Some(t) => format!(
            "{function} refused: {} / {sub_text}: {t}",
            error_code_name(code)
        ),
        None => format!("{function} refused: {} / {sub_text}", error_code_name(code)),
    }
}
