//! Where a byte offset of a configuration file (a TOML span) is, for messages of
//! the form `file:line: key: reason` — the one helper every crate's file loaders
//! use (airframes, scenarios, companion configs and parameter files).

/// Line (1-based) of byte `offset` in `text`; an offset past the end counts as the
/// end.
pub fn line(text: &str, offset: usize) -> usize {
    line_col(text, offset).0
}

/// Line and column (both 1-based; the column counts bytes) of byte `offset` in
/// `text`; an offset past the end counts as the end.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text.as_bytes()[..offset.min(text.len())];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let column = before.len()
        - before
            .iter()
            .rposition(|&b| b == b'\n')
            .map_or(0, |i| i + 1)
        + 1;
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_and_columns_count_from_one() {
        let text = "a = 1\nbb = 2\n\nccc = 3";
        assert_eq!(line_col(text, 0), (1, 1));
        assert_eq!(line_col(text, 4), (1, 5));
        assert_eq!(line_col(text, 6), (2, 1));
        assert_eq!(line_col(text, 8), (2, 3));
        assert_eq!(line_col(text, 13), (3, 1));
        assert_eq!(line(text, 14), 4);
        // Past the end: the end. Inside a multi-byte character: no panic.
        assert_eq!(line(text, 1000), 4);
        assert_eq!(line_col("é\nx", 1), (1, 2));
    }
}
