//! A device's raw `input_event` stream, read and mapped as lams does with a device or a
//! replayed recording (`input::device::pump`: the raw reader over a stream in pieces, the
//! mapper fed every event, the device's loss at the end), under a built-in mapping or one read
//! from the input, with absolute-axis ranges from the input as a device reports them.
//!
//! Beside no panic: every reading is finite and within its range, and once the device is lost
//! nothing it pressed is still held (no switch, no dead-man), so the arm cannot keep moving on
//! a device that is gone.
//!
//! The input: a byte choosing the mapping (a built-in one, or a mapping file: two bytes of
//! length then its text), a byte counting the axis ranges (up to 3, 14 bytes each: the code,
//! then min, max and flat), then the stream as `lams_fuzz::Pieces` reads it.
#![no_main]
lams_fuzz::capped!();

use lams::input::device::{Device, pump};
use lams::input::mapper::{Mapper, Range};
use lams::input::mapping::{self, Mapping};
use lams::input::{Command, InputEvent};
use lams::session::InputSource;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::LazyLock;

static BUILTINS: LazyLock<Vec<Mapping>> = LazyLock::new(Mapping::builtins);

fuzz_target!(|data: &[u8]| {
    let Some((mapping, rest)) = mapping_of(data) else {
        return;
    };
    let Some((ranges, stream)) = ranges_of(rest) else {
        return;
    };
    let device = Device::new(
        InputSource::Device(7),
        "fuzz".into(),
        Mapper::new(mapping, ranges),
    );
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    // A replay's clock: the records' own times.
    let why = pump(
        &device,
        lams_fuzz::Pieces::from_input(stream),
        &|ev| ev.time,
        &tx,
    );
    assert!(why.is_none(), "memory does not fail: {why:?}");
    device.report(lams::core::Time::from_secs(1 << 20), &tx);
    drop(tx);
    let mut held = BTreeSet::new();
    let mut deadman = false;
    let mut lost = false;
    while let Ok(event) = rx.try_recv() {
        match event {
            InputEvent::Stick(_, s) => {
                assert!(s.x.is_finite() && s.y.is_finite(), "{s:?}");
                assert!(s.x.abs() <= 1.0 && s.y.abs() <= 1.0, "{s:?}");
            }
            InputEvent::Axis(_, a) => assert!(a.is_finite() && a.abs() <= 1.0, "axis {a}"),
            InputEvent::Switch(_, s, true) => {
                assert!(!lost, "pressed after the loss");
                held.insert(format!("{s:?}"));
            }
            InputEvent::Switch(_, s, false) => {
                held.remove(&format!("{s:?}"));
            }
            InputEvent::Command(_, Command::Deadman(d)) => {
                assert!(!lost || !d, "dead-man held after the loss");
                deadman = d;
            }
            InputEvent::Lost(..) => {
                assert!(!lost, "lost twice");
                assert!(held.is_empty(), "lost with {held:?} held");
                assert!(!deadman, "lost with the dead-man held");
                lost = true;
            }
            _ => {}
        }
    }
    assert!(lost, "the end of the stream is the device's loss");
});

/// The mapping the input chooses, and the rest of the input.
fn mapping_of(data: &[u8]) -> Option<(Mapping, &[u8])> {
    let (&pick, rest) = data.split_first()?;
    if let Some(m) = BUILTINS.get(pick as usize) {
        return Some((m.clone(), rest));
    }
    let len = u16::from_le_bytes([*rest.first()?, *rest.get(1)?]) as usize;
    let text = std::str::from_utf8(rest.get(2..2 + len)?).ok()?;
    let m = mapping::parse(text, "/fuzz/inputs/fuzz.toml", "fuzz").ok()?;
    Some((m, &rest[2 + len..]))
}

/// The absolute axes' ranges the input gives, as `EVIOCGABS` reports them, and the stream.
fn ranges_of(data: &[u8]) -> Option<(BTreeMap<u16, Range>, &[u8])> {
    let (&count, mut rest) = data.split_first()?;
    let mut ranges = BTreeMap::new();
    for _ in 0..count % 4 {
        let (r, tail) = rest.split_at_checked(14)?;
        let i32_at = |i: usize| i32::from_le_bytes([r[i], r[i + 1], r[i + 2], r[i + 3]]);
        let range = Range {
            min: i32_at(2),
            max: i32_at(6),
            flat: i32_at(10),
        };
        ranges.insert(u16::from_le_bytes([r[0], r[1]]), range);
        rest = tail;
    }
    Some((ranges, rest))
}
