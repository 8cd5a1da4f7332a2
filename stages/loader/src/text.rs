//! Byte-level helpers shared by the text formats (OFF, OBJ): line splitting with 1-based
//! line numbers, `#` comments, whitespace tokens, and number parsing without allocation.

/// Lines of a byte buffer with their 1-based numbers; `\n` and `\r\n` endings, and a `#`
/// comment (to the end of the line) removed.
pub(crate) struct Lines<'a> {
    bytes: &'a [u8],
    pos: usize,
    line: usize,
}

impl<'a> Lines<'a> {
    pub(crate) fn new(bytes: &'a [u8]) -> Self {
        Lines {
            bytes,
            pos: 0,
            line: 0,
        }
    }

    /// Bytes not yet consumed (an upper bound for what later lines can hold).
    pub(crate) fn remaining(&self) -> usize {
        self.bytes.len().saturating_sub(self.pos)
    }

    /// Number of the last line returned (0 before the first).
    pub(crate) fn line(&self) -> usize {
        self.line
    }

    /// The next line that has at least one token, with its number and its tokens.
    pub(crate) fn next_nonempty(&mut self) -> Option<(usize, Tokens<'a>)> {
        for (number, text) in self.by_ref() {
            let mut tokens = Tokens::new(text);
            if tokens.peek().is_some() {
                return Some((number, tokens));
            }
        }
        None
    }
}

impl<'a> Iterator for Lines<'a> {
    type Item = (usize, &'a [u8]);

    fn next(&mut self) -> Option<Self::Item> {
        let rest = self.bytes.get(self.pos..)?;
        if rest.is_empty() {
            return None;
        }
        // The first '#' or newline ends the text; a '#' then runs to the newline.
        let (text, advance) = match memchr::memchr2(b'\n', b'#', rest) {
            Some(end) if rest[end] == b'\n' => (&rest[..end], end + 1),
            Some(hash) => {
                let advance =
                    memchr::memchr(b'\n', &rest[hash..]).map_or(rest.len(), |n| hash + n + 1);
                (&rest[..hash], advance)
            }
            None => (rest, rest.len()),
        };
        self.pos += advance;
        self.line += 1;
        Some((self.line, text))
    }
}

/// Whitespace-separated tokens of one line.
#[derive(Clone)]
pub(crate) struct Tokens<'a> {
    rest: &'a [u8],
}

impl<'a> Tokens<'a> {
    pub(crate) fn new(line: &'a [u8]) -> Self {
        Tokens { rest: line }
    }

    /// The next token without consuming it.
    pub(crate) fn peek(&mut self) -> Option<&'a [u8]> {
        let start = self.rest.iter().position(|b| !b.is_ascii_whitespace())?;
        self.rest = &self.rest[start..];
        let end = self
            .rest
            .iter()
            .position(|b| b.is_ascii_whitespace())
            .unwrap_or(self.rest.len());
        Some(&self.rest[..end])
    }
}

impl<'a> Iterator for Tokens<'a> {
    type Item = &'a [u8];

    fn next(&mut self) -> Option<&'a [u8]> {
        let token = self.peek()?;
        self.rest = &self.rest[token.len()..];
        Some(token)
    }
}

/// Parses a decimal float (Rust syntax: also `inf`, `nan`, which callers reject as
/// non-finite with a clearer error).
pub(crate) fn parse_f64(token: &[u8]) -> Option<f64> {
    std::str::from_utf8(token).ok()?.parse::<f64>().ok()
}

/// Parses a decimal integer with an optional sign; `None` on anything else or overflow.
pub(crate) fn parse_i64(token: &[u8]) -> Option<i64> {
    let (negative, digits) = match token.split_first()? {
        (b'-', rest) => (true, rest),
        (b'+', rest) => (false, rest),
        _ => (false, token),
    };
    if digits.is_empty() {
        return None;
    }
    let mut value: i64 = 0;
    for &d in digits {
        if !d.is_ascii_digit() {
            return None;
        }
        value = value.checked_mul(10)?.checked_add(i64::from(d - b'0'))?;
    }
    Some(if negative { -value } else { value })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_strip_comments_and_cr() {
        let text = b"a b # c\r\n\n  # only\nlast";
        let lines: Vec<(usize, &[u8])> = Lines::new(text).collect();
        assert_eq!(lines.len(), 4);
        assert_eq!(lines[0], (1, &b"a b "[..]));
        assert_eq!(lines[3], (4, &b"last"[..]));
        let tokens: Vec<&[u8]> = Tokens::new(b"a\tb\r").collect();
        assert_eq!(tokens, vec![&b"a"[..], &b"b"[..]]);
        let mut l = Lines::new(text);
        let (n, mut t) = l.next_nonempty().unwrap();
        assert_eq!((n, t.next()), (1, Some(&b"a"[..])));
        let (n, mut t) = l.next_nonempty().unwrap();
        assert_eq!((n, t.next()), (4, Some(&b"last"[..])));
        assert!(l.next_nonempty().is_none());
    }

    #[test]
    fn integers() {
        assert_eq!(parse_i64(b"42"), Some(42));
        assert_eq!(parse_i64(b"-7"), Some(-7));
        assert_eq!(parse_i64(b"+7"), Some(7));
        assert_eq!(parse_i64(b"-"), None);
        assert_eq!(parse_i64(b"1.0"), None);
        assert_eq!(parse_i64(b"99999999999999999999"), None);
        assert_eq!(parse_f64(b"1e3"), Some(1000.0));
        assert_eq!(parse_f64(b"x"), None);
    }
}
