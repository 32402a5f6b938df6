//! Unprintable text: which characters a name may not hold, and how messages show them.
//!
//! A name is written into tables, traces, SVG and HTML. Control characters (C0, DEL, C1) break
//! terminals and are not allowed in XML at all; the invisible formatting characters (bidi
//! overrides and isolates, zero-width marks, the byte-order mark, line and paragraph separators)
//! make two different names look the same or reorder what is printed around them.

use std::borrow::Cow;
use std::fmt::Write as _;

/// Whether `c` may not appear in a name: a control character or an invisible formatting one.
pub fn is_unprintable(c: char) -> bool {
    c.is_control()
        || matches!(
            c,
            '\u{061C}'
                | '\u{200B}'..='\u{200F}'
                | '\u{2028}'..='\u{202E}'
                | '\u{2060}'..='\u{2064}'
                | '\u{2066}'..='\u{2069}'
                | '\u{FEFF}'
                | '\u{FFF9}'..='\u{FFFB}'
        )
}

/// What kind of unprintable character `c` is, for a message.
pub fn kind_of(c: char) -> &'static str {
    if c.is_control() {
        "a control character"
    } else {
        "an invisible formatting character"
    }
}

/// `s` with every unprintable character written as `\u{..}`, so that a message shows what
/// a file holds without passing raw control bytes to the terminal.
pub fn escaped(s: &str) -> Cow<'_, str> {
    if !s.chars().any(is_unprintable) {
        return Cow::Borrowed(s);
    }
    let mut out = String::with_capacity(s.len() + 8);
    for c in s.chars() {
        if is_unprintable(c) {
            let _ = write!(out, "\\u{{{:X}}}", c as u32);
        } else {
            out.push(c);
        }
    }
    Cow::Owned(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn controls_and_invisible_marks_are_unprintable() {
        for c in [
            '\0', '\u{7}', '\t', '\n', '\u{1B}', '\u{7F}', '\u{85}', '\u{9F}', '\u{202E}', '\u{2066}',
            '\u{200B}', '\u{FEFF}',
        ] {
            assert!(is_unprintable(c), "{:X}", c as u32);
        }
        for c in ['a', ' ', '<', '&', '"', 'é', 'µ', '→', '中', '\u{1F600}'] {
            assert!(!is_unprintable(c), "{c}");
        }
    }

    #[test]
    fn escaped_shows_code_points() {
        assert_eq!(escaped("M1"), "M1");
        assert_eq!(escaped("M\u{0}1\u{7}"), "M\\u{0}1\\u{7}");
        assert_eq!(escaped("a\u{202E}b"), "a\\u{202E}b");
    }
}
