//! The read buffer of a receiving connection.

use tokio::io::AsyncReadExt;

/// Messages at least this large are read into a buffer of their own and handed over without
/// a copy.
pub(crate) const LARGE_MESSAGE: usize = 256 * 1024;

/// How much more room a large message's buffer is given at a time, beyond what has arrived.
pub(crate) const LARGE_STEP: usize = 1 << 20;

/// A growable read buffer with a consumed-prefix offset (compacted lazily).
pub(crate) struct Buf {
    pub(crate) data: Vec<u8>,
    pub(crate) start: usize,
}

impl Buf {
    pub(crate) fn new() -> Self {
        Buf { data: Vec::with_capacity(64 * 1024), start: 0 }
    }
    pub(crate) fn filled(&self) -> &[u8] {
        &self.data[self.start..]
    }
    pub(crate) fn consume(&mut self, n: usize) {
        self.start += n;
        if self.start == self.data.len() {
            self.data.clear();
            self.start = 0;
        }
    }
    /// Reads more bytes (room for at least `want` of them); `Ok(false)` at end of stream.
    pub(crate) async fn fill<R: tokio::io::AsyncRead + Unpin>(
        &mut self,
        r: &mut R,
        want: usize,
    ) -> std::io::Result<bool> {
        if self.start > 0 && (self.start > self.data.len() / 2 || self.data.capacity() - self.data.len() < 4096) {
            self.data.drain(..self.start);
            self.start = 0;
        }
        self.data.reserve(want.max(4096));
        let n = r.read_buf(&mut self.data).await?;
        Ok(n > 0)
    }
}
