//! Cutting a screen into rows and columns, and fitting text into them: the helpers the
//! screen's layouts, its panels and the rule editor share.

use ratatui::layout::Rect;

/// `text` broken at spaces into rows of at most `room` characters; a word longer than a row
/// is split.
pub(crate) fn wrap(text: &str, room: usize) -> Vec<String> {
    let room = room.max(1);
    let mut rows = vec![];
    let mut row = String::new();
    let mut row_len = 0;
    for word in text.split_whitespace() {
        let mut word: Vec<char> = word.chars().collect();
        while word.len() > room {
            if row_len > 0 {
                rows.push(std::mem::take(&mut row));
                row_len = 0;
            }
            rows.push(word.drain(..room).collect());
        }
        if word.is_empty() {
            continue;
        }
        let gap = usize::from(row_len > 0);
        if row_len + gap + word.len() > room {
            rows.push(std::mem::take(&mut row));
            row_len = 0;
        } else if gap == 1 {
            row.push(' ');
            row_len += 1;
        }
        row_len += word.len();
        row.extend(word);
    }
    if row_len > 0 || rows.is_empty() {
        rows.push(row);
    }
    rows
}

/// `text` cut to `room` characters, ending in "…" when cut.
pub(crate) fn ellipsize(text: &str, room: usize) -> String {
    if text.chars().count() <= room {
        return text.to_owned();
    }
    let mut out: String = text.chars().take(room.saturating_sub(1)).collect();
    if room > 0 {
        out.push('…');
    }
    out
}

/// `text` cut from the front to `room` characters, starting with "…" when cut (a path's end
/// says the most).
pub(crate) fn ellipsize_start(text: &str, room: usize) -> String {
    let len = text.chars().count();
    if len <= room {
        return text.to_owned();
    }
    let kept: String = text.chars().skip(len - room.saturating_sub(1)).collect();
    if room > 0 { format!("…{kept}") } else { kept }
}

/// `percent` of `cells`, without the overflow `cells * percent` has on a huge terminal.
pub(crate) fn share(cells: u16, percent: u32) -> u16 {
    u16::try_from(u32::from(cells) * percent / 100).unwrap_or(u16::MAX)
}

pub(crate) fn take_top(rect: &mut Rect, rows: u16) -> Rect {
    let rows = rows.min(rect.height);
    let top = Rect::new(rect.x, rect.y, rect.width, rows);
    rect.y = rect.y.saturating_add(rows);
    rect.height -= rows;
    top
}

pub(crate) fn take_bottom(rect: &mut Rect, rows: u16) -> Rect {
    let rows = rows.min(rect.height);
    rect.height -= rows;
    Rect::new(rect.x, rect.y.saturating_add(rect.height), rect.width, rows)
}

pub(crate) fn take_right(rect: &mut Rect, cols: u16) -> Rect {
    let cols = cols.min(rect.width);
    rect.width -= cols;
    Rect::new(rect.x.saturating_add(rect.width), rect.y, cols, rect.height)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipsize_cuts_at_room_and_marks_it() {
        assert_eq!(ellipsize("Move up", 10), "Move up");
        assert_eq!(ellipsize("Move up", 7), "Move up");
        assert_eq!(ellipsize("Move up", 5), "Move…");
        assert_eq!(ellipsize("Move up", 1), "…");
        assert_eq!(ellipsize_start("/a/b/trial1.jsonl", 8), "…1.jsonl");
        assert_eq!(ellipsize_start("/a/b", 8), "/a/b");
        assert_eq!(ellipsize("Move up", 0), "");
    }

    #[test]
    fn wrap_breaks_at_spaces_and_splits_long_words() {
        assert_eq!(wrap("Move up to lift", 7), ["Move up", "to lift"]);
        assert_eq!(wrap("abcdefghij x", 4), ["abcd", "efgh", "ij x"]);
        assert_eq!(wrap("", 5), [""]);
        assert_eq!(wrap("a  b", 0), ["a", "b"]);
    }

    #[test]
    fn taking_rows_never_exceeds_the_rect() {
        let mut r = Rect::new(2, 3, 10, 4);
        assert_eq!(take_top(&mut r, 9), Rect::new(2, 3, 10, 4));
        assert_eq!(r.height, 0);
        let mut r = Rect::new(2, 3, 10, 4);
        assert_eq!(take_bottom(&mut r, 1), Rect::new(2, 6, 10, 1));
        assert_eq!(take_right(&mut r, 99), Rect::new(2, 3, 10, 3));
        assert_eq!(r.width, 0);
    }
}
