//! Semihosting output without `core::fmt` (whose error paths would defeat the panic-never link
//! check): fixed words, decimal and hex numbers, one line per record.

use cortex_m_semihosting::hio;

/// A line under construction; sent on [`Line::send`]. Over-long lines are truncated, never a panic.
pub struct Line {
    buf: [u8; 256],
    len: usize,
}

impl Line {
    /// Start a line with a record tag, e.g. `DEC`.
    pub fn new(tag: &str) -> Line {
        let mut l = Line {
            buf: [0; 256],
            len: 0,
        };
        l.push_str(tag);
        l
    }

    fn push(&mut self, b: u8) {
        if let Some(slot) = self.buf.get_mut(self.len) {
            *slot = b;
            self.len += 1;
        }
    }

    fn push_str(&mut self, s: &str) {
        for &b in s.as_bytes() {
            self.push(b);
        }
    }

    /// Append ` key=` and a decimal number.
    pub fn dec(mut self, key: &str, v: u64) -> Line {
        self.push(b' ');
        self.push_str(key);
        self.push(b'=');
        let mut digits = [0u8; 20];
        let mut n = 0;
        let mut x = v;
        loop {
            if let Some(d) = digits.get_mut(n) {
                *d = b'0' + (x % 10) as u8;
            }
            n += 1;
            x /= 10;
            if x == 0 || n >= digits.len() {
                break;
            }
        }
        for i in (0..n).rev() {
            let d = digits.get(i).copied().unwrap_or(b'?');
            self.push(d);
        }
        self
    }

    /// Append ` key=` and a 32-bit value as 8 hex digits (used for f32 bit patterns).
    pub fn hex(mut self, key: &str, v: u32) -> Line {
        self.push(b' ');
        self.push_str(key);
        self.push(b'=');
        self.hex_digits(v);
        self
    }

    /// Append ` key=` and a comma-separated list of f32 bit patterns in hex.
    pub fn hex_list(mut self, key: &str, vs: &[f32]) -> Line {
        self.push(b' ');
        self.push_str(key);
        self.push(b'=');
        for (i, v) in vs.iter().enumerate() {
            if i > 0 {
                self.push(b',');
            }
            self.hex_digits(v.to_bits());
        }
        self
    }

    /// Append ` key=word`.
    pub fn word(mut self, key: &str, w: &str) -> Line {
        self.push(b' ');
        self.push_str(key);
        self.push(b'=');
        self.push_str(w);
        self
    }

    fn hex_digits(&mut self, v: u32) {
        for shift in (0..8).rev() {
            let nib = ((v >> (shift * 4)) & 0xF) as u8;
            self.push(if nib < 10 {
                b'0' + nib
            } else {
                b'a' + nib - 10
            });
        }
    }

    /// Send the line (with a newline) to the host's stdout; output errors are ignored.
    pub fn send(mut self) {
        self.push(b'\n');
        if let Ok(mut out) = hio::hstdout() {
            let _ = out.write_all(self.buf.get(..self.len).unwrap_or(&[]));
        }
    }
}
