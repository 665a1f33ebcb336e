//! The Kortex arm's TCP stream: frames read as the client reads them (prefix, length checked
//! against the 64 KiB limit before anything is buffered, then the protobuf frame), in pieces
//! of any size; each frame's error payload described as a refusal is, and each frame read as
//! the client reads a response (`read_answer`: the refusal, the pose, the gripper reading)
//! against one of the requests the client sends, chosen by the frame's message id. A pose read
//! is finite and a gripper reading is within 0 (open) to 1 (closed).
#![no_main]
lams_fuzz::capped!();

use lams::arm::kortex::frame::{Frame, FunctionUid, MAX_FRAME_LEN, read_frame};
use lams::arm::kortex::messages::describe_error;
use lams::arm::kortex::{Answer, read_answer};

/// Every request the client sends and awaits an answer to.
const REQUESTS: [FunctionUid; 11] = [
    FunctionUid::CREATE_SESSION,
    FunctionUid::CLOSE_SESSION,
    FunctionUid::KEEP_ALIVE,
    FunctionUid::STOP,
    FunctionUid::GET_MEASURED_CARTESIAN_POSE,
    FunctionUid::SEND_TWIST_COMMAND,
    FunctionUid::SEND_GRIPPER_COMMAND,
    FunctionUid::GET_MEASURED_GRIPPER_MOVEMENT,
    FunctionUid::APPLY_EMERGENCY_STOP,
    FunctionUid::CLEAR_FAULTS,
    FunctionUid::SET_SERVOING_MODE,
];

fuzz_target!(|data: &[u8]| {
    // The first byte is the size of the stream's pieces; the rest is the stream, and is also
    // decoded as one whole frame.
    let _ = Frame::decode(data.get(1..).unwrap_or_default());
    let mut stream = lams_fuzz::Pieces::from_input(data);
    // A stream holds at most one frame per 12 bytes of prefix.
    for _ in 0..=data.len() / 12 {
        match lams_fuzz::now(read_frame(&mut stream, MAX_FRAME_LEN)) {
            Ok(Some(frame)) => {
                let _ = describe_error("Fuzz", 3, 25, &frame.payload);
                let request = REQUESTS[usize::from(frame.header.message_id) % REQUESTS.len()];
                match read_answer(request, &frame) {
                    Ok(Answer::Pose(p)) => assert!(p.is_finite(), "a non-finite pose: {p:?}"),
                    Ok(Answer::Gripper(g)) => assert!((0.0..=1.0).contains(&g), "gripper {g}"),
                    Ok(Answer::Refused(r)) => assert!(!r.text.is_empty()),
                    Ok(Answer::Done) | Err(_) => {}
                }
                let _ = read_answer(frame.header.function, &frame);
            }
            Ok(None) | Err(_) => break,
        }
    }
});
