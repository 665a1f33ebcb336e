//! The text of a rule being typed: the characters and the cursor, edited a key at a time, and
//! laid out in rows that fit the editor (wide characters take two cells).

use ratatui::text::Span;

/// A rule longer than this is refused while typing: the rule writer's rules are one sentence.
pub const MAX_RULE_CHARS: usize = 400;

/// The text being typed and where the cursor is in it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct Draft {
    chars: Vec<char>,
    /// In characters, 0..=chars.len().
    cursor: usize,
}

impl Draft {
    /// `text` with the cursor at its end.
    pub(super) fn new(text: &str) -> Draft {
        let chars: Vec<char> = text.chars().collect();
        Draft {
            cursor: chars.len(),
            chars,
        }
    }

    pub(super) fn chars(&self) -> &[char] {
        &self.chars
    }

    pub(super) fn cursor(&self) -> usize {
        self.cursor
    }

    pub(super) fn text(&self) -> String {
        self.chars.iter().collect()
    }

    /// Types `c` at the cursor; false (and nothing typed) when the rule is full.
    pub(super) fn insert(&mut self, c: char) -> bool {
        if self.chars.len() >= MAX_RULE_CHARS {
            return false;
        }
        self.chars.insert(self.cursor, c);
        self.cursor += 1;
        true
    }

    /// Backspace: the character before the cursor.
    pub(super) fn erase_back(&mut self) {
        if self.cursor > 0 {
            self.cursor -= 1;
            self.chars.remove(self.cursor);
        }
    }

    /// Delete: the character after the cursor.
    pub(super) fn erase_forward(&mut self) {
        if self.cursor < self.chars.len() {
            self.chars.remove(self.cursor);
        }
    }

    pub(super) fn left(&mut self) {
        self.cursor = self.cursor.saturating_sub(1);
    }

    pub(super) fn right(&mut self) {
        self.cursor = (self.cursor + 1).min(self.chars.len());
    }

    pub(super) fn home(&mut self) {
        self.cursor = 0;
    }

    pub(super) fn end(&mut self) {
        self.cursor = self.chars.len();
    }
}

/// Display width of one character, as the terminal lays it out.
fn char_width(c: char) -> usize {
    let mut buf = [0u8; 4];
    Span::raw(&*c.encode_utf8(&mut buf)).width()
}

/// Rows of the text being typed, so each fits in `room` cells: `(start, end)` char ranges, at
/// least one row. Rows break after a space where they can (a space may hang past the edge, as
/// in any editor), inside a word only when the word is longer than a row.
pub(super) fn wrap_chars(text: &[char], room: usize) -> Vec<(usize, usize)> {
    let room = room.max(1);
    let mut rows = Vec::new();
    let mut start = 0;
    let mut used = 0;
    // Just after the last space of the current row, and the row's width up to there.
    let mut last_break: Option<(usize, usize)> = None;
    for (i, &c) in text.iter().enumerate() {
        let w = char_width(c);
        while c != ' ' && used + w > room && i > start {
            match last_break {
                Some((b, wb)) if b > start && b <= i => {
                    rows.push((start, b));
                    start = b;
                    used -= wb;
                }
                _ => {
                    rows.push((start, i));
                    start = i;
                    used = 0;
                }
            }
            last_break = None;
        }
        used += w;
        if c == ' ' {
            last_break = Some((i + 1, used));
        }
    }
    rows.push((start, text.len()));
    rows
}

/// The row and column (in cells) of the cursor before character `cursor`.
pub(super) fn cursor_cell(text: &[char], cursor: usize, room: usize) -> (usize, usize) {
    let room = room.max(1);
    let rows = wrap_chars(text, room);
    for (r, &(start, end)) in rows.iter().enumerate() {
        if cursor < end || (cursor == end && r + 1 == rows.len()) {
            let col: usize = text[start..cursor.min(end)]
                .iter()
                .map(|&c| char_width(c))
                .sum();
            // At the very end of a full row the cursor sits on the next row.
            if col >= room {
                return (r + 1, 0);
            }
            return (r, col);
        }
    }
    (0, 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cursor_follows_hard_wrapped_rows() {
        let text: Vec<char> = "abcdefgh".chars().collect();
        assert_eq!(wrap_chars(&text, 3), [(0, 3), (3, 6), (6, 8)]);
        assert_eq!(cursor_cell(&text, 0, 3), (0, 0));
        assert_eq!(cursor_cell(&text, 3, 3), (1, 0));
        assert_eq!(cursor_cell(&text, 8, 3), (2, 2));
        let full: Vec<char> = "abcdef".chars().collect();
        assert_eq!(cursor_cell(&full, 6, 3), (2, 0));
        assert_eq!(wrap_chars(&[], 3), [(0, 0)]);
        assert_eq!(cursor_cell(&[], 0, 0), (0, 0));
    }

    #[test]
    fn typed_text_wraps_after_spaces() {
        let rows = |t: &str, room| {
            let t: Vec<char> = t.chars().collect();
            wrap_chars(&t, room)
                .into_iter()
                .map(|(a, b)| t[a..b].iter().collect::<String>())
                .collect::<Vec<_>>()
        };
        assert_eq!(rows("ab cd ef", 5), ["ab cd ", "ef"]);
        assert_eq!(rows("ab cde", 4), ["ab ", "cde"]);
        assert_eq!(rows("ab cdefgh", 4), ["ab ", "cdef", "gh"]);
        let t: Vec<char> = "ab cd ef".chars().collect();
        // The cursor after a hanging space is on the next row.
        assert_eq!(cursor_cell(&t, 6, 5), (1, 0));
        assert_eq!(cursor_cell(&t, 5, 5), (1, 0));
    }

    #[test]
    fn wide_characters_take_two_cells() {
        let text: Vec<char> = "a水b".chars().collect();
        assert_eq!(wrap_chars(&text, 2), [(0, 1), (1, 2), (2, 3)]);
        assert_eq!(cursor_cell(&text, 2, 4), (0, 3));
    }

    #[test]
    fn the_cursor_moves_and_erases_within_the_text() {
        let mut d = Draft::new("ab");
        assert_eq!(d.cursor(), 2);
        d.right();
        assert_eq!(d.cursor(), 2, "not past the end");
        d.left();
        assert!(d.insert('x'));
        assert_eq!(d.text(), "axb");
        d.erase_forward();
        assert_eq!(d.text(), "ax");
        d.home();
        d.erase_back();
        d.left();
        assert_eq!((d.text().as_str(), d.cursor()), ("ax", 0));
        d.end();
        d.erase_forward();
        d.erase_back();
        assert_eq!(d.text(), "a");
        let mut full = Draft::new(&"r".repeat(MAX_RULE_CHARS));
        assert!(!full.insert('s'));
        assert_eq!(full.chars().len(), MAX_RULE_CHARS);
    }
}
