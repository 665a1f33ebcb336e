//! The Kortex arm's TCP stream: frames read as the client reads them (prefix, length checked
//! against the 64 KiB limit before anything is buffered, then the protobuf frame), in pieces
//! of any size, and each frame's error payload described as a refusal is.
#![no_main]
lams_fuzz::capped!();

use lams::arm::kortex::frame::{Frame, MAX_FRAME_LEN, read_frame};
use lams::arm::kortex::messages::describe_error;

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
            }
            Ok(None) | Err(_) => break,
        }
    }
});
