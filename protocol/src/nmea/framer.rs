//! Splits a byte stream (serial bytes or UDP datagrams alike) into candidate sentence lines.

/// Longest line kept while looking for its end; longer ones are dropped as overlong (the
/// standard allows 82, real receivers' proprietary sentences a little more).
pub const MAX_LINE_BYTES: usize = 128;

/// What the framer saw, for the caller's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FramerStats {
    /// Bytes outside any `$…` line (binary protocols, comments, line noise).
    pub bytes_skipped: u64,
    /// Lines dropped for exceeding [`MAX_LINE_BYTES`].
    pub overlong: u64,
    /// Lines cut short by a new `$` before their end.
    pub truncated: u64,
}

/// A bounded line splitter. A line starts at `$` or `!` and ends at `\n` (a preceding `\r` is
/// dropped). A start byte inside a line restarts it (resynchronisation after garbage).
#[derive(Debug, Default)]
pub struct LineFramer {
    buf: Vec<u8>,
    in_line: bool,
    discarding: bool,
    /// Counts of what was skipped, dropped or cut since the framer was made.
    pub stats: FramerStats,
}

impl LineFramer {
    /// A framer outside any line, its counters at zero.
    pub fn new() -> Self {
        Self {
            buf: Vec::with_capacity(MAX_LINE_BYTES),
            ..Default::default()
        }
    }

    /// Feeds bytes; calls `on_line` with each complete line (without CR/LF). Memory stays
    /// within [`MAX_LINE_BYTES`] whatever is fed.
    pub fn push(&mut self, bytes: &[u8], mut on_line: impl FnMut(&[u8])) {
        for &b in bytes {
            match b {
                b'$' | b'!' => {
                    if self.in_line && !self.buf.is_empty() {
                        self.stats.truncated += 1;
                    }
                    self.buf.clear();
                    self.buf.push(b);
                    self.in_line = true;
                    self.discarding = false;
                }
                b'\n' => {
                    if self.in_line && !self.discarding {
                        // CRLF, a lone LF, CR CR LF (some modems), and blanks before the end:
                        // none of it is part of the sentence or its checksum.
                        while matches!(self.buf.last(), Some(b'\r' | b' ' | b'\t')) {
                            self.buf.pop();
                        }
                        on_line(&self.buf);
                    } else if !self.in_line {
                        self.stats.bytes_skipped += 1;
                    }
                    self.buf.clear();
                    self.in_line = false;
                    self.discarding = false;
                }
                _ if self.in_line && !self.discarding => {
                    if self.buf.len() >= MAX_LINE_BYTES {
                        self.stats.overlong += 1;
                        self.buf.clear();
                        self.discarding = true;
                    } else {
                        self.buf.push(b);
                    }
                }
                _ => self.stats.bytes_skipped += 1,
            }
        }
    }

    /// End of input (a file read to its end): a pending line is passed on as if a line feed
    /// had followed it (recordings often lack the last newline).
    pub fn finish(&mut self, on_line: impl FnMut(&[u8])) {
        if self.in_line && !self.discarding && !self.buf.is_empty() {
            self.push(b"\n", on_line);
        }
        self.buf.clear();
        self.in_line = false;
        self.discarding = false;
    }

    /// Bytes held for an unfinished line.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(input: &[&[u8]]) -> (Vec<Vec<u8>>, FramerStats) {
        let mut f = LineFramer::new();
        let mut out = vec![];
        for chunk in input {
            f.push(chunk, |l| out.push(l.to_vec()));
        }
        (out, f.stats)
    }

    #[test]
    fn splits_across_chunks_and_strips_crlf() {
        let (l, _) = lines(&[b"$GPHDT,1", b"2.0,T*00\r\n$GP", b"X*00\n"]);
        assert_eq!(l, vec![b"$GPHDT,12.0,T*00".to_vec(), b"$GPX*00".to_vec()]);
    }

    #[test]
    fn resyncs_on_a_new_start_and_skips_garbage() {
        let (l, s) = lines(&[b"\x01\x02garbage$GPGGA,12$GPHDT,1,T*00\r\n# comment\n"]);
        assert_eq!(l, vec![b"$GPHDT,1,T*00".to_vec()]);
        assert_eq!(s.truncated, 1);
        assert!(s.bytes_skipped >= 9);
    }

    #[test]
    fn overlong_lines_are_dropped_and_memory_is_bounded() {
        let mut f = LineFramer::new();
        let mut n = 0;
        let long = vec![b'A'; 10_000];
        f.push(b"$", |_| n += 1);
        f.push(&long, |_| n += 1);
        assert!(f.pending() <= MAX_LINE_BYTES);
        f.push(b"\n$GPHDT,1,T*00\n", |_| n += 1);
        assert_eq!((n, f.stats.overlong), (1, 1));
    }

    #[test]
    fn line_ends_real_receivers_write_are_all_one_line_end() {
        for input in [
            &b"$GPHDT,1.0,T*00\r\n"[..],
            b"$GPHDT,1.0,T*00\n",
            b"$GPHDT,1.0,T*00\r\r\n",
            b"$GPHDT,1.0,T*00 \r\n",
            b"$GPHDT,1.0,T*00\t \r\r\n",
        ] {
            let mut lines = vec![];
            LineFramer::new().push(input, |l| lines.push(l.to_vec()));
            assert_eq!(lines, vec![b"$GPHDT,1.0,T*00".to_vec()], "{input:?}");
        }
    }
}
