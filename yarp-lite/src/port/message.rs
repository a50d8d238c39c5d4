//! What a port's reader gets: [`Message`]s, their recycled buffers, and the input queue.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};

use tokio::sync::{oneshot, Notify};

use crate::sync::Relock;
use crate::transport::delivery::Later;
use crate::{Bottle, Stamp};

/// A received message: Bottle bytes, with its envelope and sender read atomically with it.
#[derive(Debug)]
pub struct Message {
    /// Holds the encoded Bottle from `start` on (large messages keep the bytes where the
    /// socket put them, framing included, rather than being copied).
    pub(crate) buf: Vec<u8>,
    pub(crate) start: usize,
    /// End of the Bottle in `buf`; the envelope text, if any, follows it (no allocation of
    /// its own).
    pub(crate) end: usize,
    pub(crate) has_envelope: bool,
    /// Sender port name.
    pub from: Arc<str>,
    /// When it was queued at this port (the reader may take it later: staleness is measured
    /// from here).
    pub arrived: std::time::Instant,
    pub(crate) reply: Option<oneshot::Sender<Later>>,
    /// Where `data`'s buffer goes back when the message is dropped.
    pub(crate) pool: Option<Arc<BufPool>>,
}

/// Receive buffers recycled between messages, so that a steady stream costs no allocation.
pub(crate) struct BufPool(Mutex<PoolInner>);

struct PoolInner {
    free: Vec<Vec<u8>>,
    bytes: usize,
}

impl Default for BufPool {
    fn default() -> Self {
        // Room for every kept buffer up front: giving one back never grows the list (that
        // would allocate on the reader's thread).
        BufPool(Mutex::new(PoolInner { free: Vec::with_capacity(BufPool::KEEP), bytes: 0 }))
    }
}

impl BufPool {
    const KEEP: usize = 64;
    /// Bytes the pool may hold in all: big messages are recycled too (fresh large buffers
    /// cost page faults), but an idle port never pins more than this.
    const MAX_BYTES: usize = 64 << 20;

    pub(crate) fn take(&self) -> Vec<u8> {
        let mut p = self.0.locked();
        match p.free.pop() {
            Some(b) => {
                p.bytes -= b.capacity();
                b
            }
            None => Vec::new(),
        }
    }

    pub(crate) fn give(&self, mut b: Vec<u8>) {
        let mut p = self.0.locked();
        if p.free.len() < Self::KEEP && p.bytes + b.capacity() <= Self::MAX_BYTES {
            b.clear();
            p.bytes += b.capacity();
            p.free.push(b);
        }
    }
}

impl std::fmt::Debug for BufPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("BufPool")
    }
}

impl Drop for Message {
    fn drop(&mut self) {
        if let Some(p) = self.pool.take() {
            p.give(std::mem::take(&mut self.buf));
        }
    }
}

impl Message {
    /// The encoded Bottle.
    pub fn data(&self) -> &[u8] {
        &self.buf[self.start..self.end]
    }

    /// The envelope text (YARP `Stamp`: `"count time"`), if the sender attached one.
    pub fn envelope(&self) -> Option<&str> {
        if self.has_envelope {
            std::str::from_utf8(&self.buf[self.end..]).ok()
        } else {
            None
        }
    }

    /// Takes the encoded Bottle out of the message.
    pub fn into_data(mut self) -> Vec<u8> {
        self.pool = None;
        let mut b = std::mem::take(&mut self.buf);
        b.truncate(self.end);
        b.drain(..self.start);
        b
    }

    /// Decodes the Bottle.
    pub fn bottle(&self) -> Result<Bottle, crate::DecodeError> {
        Bottle::decode(self.data())
    }

    /// Decodes a typed message.
    pub fn decode<'a, T: serde::Deserialize<'a>>(&'a self) -> Result<T, crate::serde::SerdeError> {
        crate::serde::from_bytes(self.data())
    }

    /// The envelope as a YARP [`Stamp`]; [`Stamp::NONE`] (count -1) when the sender attached
    /// none, or an envelope that is not a stamp.
    pub fn stamp(&self) -> Stamp {
        self.envelope().and_then(Stamp::from_envelope).unwrap_or(Stamp::NONE)
    }

    /// True when the sender waits for a reply.
    pub fn wants_reply(&self) -> bool {
        self.reply.is_some()
    }

    /// Sends the reply (RPC servers). Without a call, dropping the message replies with an
    /// empty Bottle so that the client never hangs.
    pub fn reply(mut self, b: &Bottle) {
        if let Some(tx) = self.reply.take() {
            let _ = tx.send(Later { bytes: b.encode(), raw: false });
        }
    }

    /// Sends an already-encoded reply.
    pub fn reply_encoded(mut self, bytes: Vec<u8>) {
        if let Some(tx) = self.reply.take() {
            let _ = tx.send(Later { bytes, raw: false });
        }
    }
}

/// A port's input queue, and what wakes its readers and its blocked connections.
pub(crate) struct Queue {
    pub(crate) q: Mutex<VecDeque<Message>>,
    pub(crate) cond: Condvar,
    pub(crate) data: Notify,
    pub(crate) space: Arc<Notify>,
    pub(crate) free: Arc<BufPool>,
}
