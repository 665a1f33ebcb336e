//! The LLM server's answer body as the client reads it (`LimitedBody`: its `Content-Length`
//! checked against the limit first, then its chunks as they come, refused once they pass the
//! limit), then parsed as a completion. The input's first byte splits the rest into chunks and
//! says whether the server sent a length and which limit holds (the default 4 MiB, or 1 KiB
//! so that the refusal is reached); the next four bytes are the length it claims.
#![no_main]
lams_fuzz::capped!();

use lams::llm::{Completion, LimitedBody, LlmConfig, LlmError};

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let (claim, body) = rest.split_at(rest.len().min(4));
    let mut len = [0u8; 4];
    len[..claim.len()].copy_from_slice(claim);
    let content_length = (mode & 1 == 1).then(|| u64::from(u32::from_be_bytes(len)));
    let limit = if mode & 2 == 2 {
        1024
    } else {
        LlmConfig::default().max_body_bytes
    };
    let chunk = usize::from(mode >> 2) + 1;
    let read = LimitedBody::new(content_length, limit).and_then(|mut b| {
        for piece in body.chunks(chunk) {
            b.push(piece)?;
        }
        Ok(b.into_bytes())
    });
    match read {
        Ok(bytes) => {
            assert!(
                bytes.len() <= limit && bytes == body,
                "the body read is not what came"
            );
            let _ = Completion::from_json(&bytes);
        }
        Err(LlmError::BodyTooLarge { limit: l }) => {
            assert_eq!(l, limit);
            assert!(body.len() > limit || content_length.is_some_and(|n| n > limit as u64));
        }
        Err(e) => panic!("a body read failed otherwise: {e}"),
    }
});
