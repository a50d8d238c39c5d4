//! The receiving side of a port: [`Core`] as the handler its connections deliver to (data,
//! replies, admin commands).

use std::sync::atomic::Ordering;
use std::sync::Arc;

use tokio::sync::oneshot;

use super::admin;
use super::core::Core;
use super::message::Message;
use super::options::InputPolicy;
use crate::sync::Relock;
use crate::transport::delivery::{self as input, ConnState, Delivery, Handler, Payload};
use crate::Bottle;

impl Handler for Core {
    fn local_port(&self) -> u16 {
        self.local_port
    }
    fn limits(&self) -> usize {
        self.opts.max_message
    }
    fn text_limit(&self) -> usize {
        self.opts.max_text.min(self.opts.max_message)
    }
    fn max_udp_inputs(&self) -> usize {
        self.opts.max_udp_inputs
    }
    fn input_thread(&self) -> Option<std::time::Duration> {
        self.opts.input_threads.then_some(self.opts.read_poll)
    }
    fn inputs(&self) -> &input::Inputs {
        &self.inputs
    }
    fn is_closed(&self) -> bool {
        self.closed.load(Ordering::SeqCst)
    }
    fn on_data(
        &self,
        conn: &ConnState,
        reply: bool,
        envelope: Option<&str>,
        data: &mut Payload<'_>,
        answer: &mut Vec<u8>,
    ) -> Delivery {
        // Cloned out first: an `if let` on the lock itself would hold it while the handler
        // runs, and a handler that panics would poison it for every later connection.
        let handler = self.handler.locked().clone();
        if let Some(h) = handler {
            if h(&conn.from, data.bytes(), answer) {
                self.received.fetch_add(1, Ordering::Relaxed);
                return if reply { Delivery::Replied } else { Delivery::Done };
            }
            answer.clear();
        }
        let mut q = self.queue.q.locked();
        if self.closed.load(Ordering::SeqCst) {
            // Closing: nothing more is queued (a request gets no reply, which its client
            // sees at once as the ack without one).
            return Delivery::Done;
        }
        let cap = match self.opts.input {
            InputPolicy::Latest => 1,
            InputPolicy::Fifo(n) | InputPolicy::Lossless(n) => n.max(1),
        };
        if q.len() >= cap {
            if let InputPolicy::Lossless(_) = self.opts.input {
                return Delivery::Full(self.queue.space.clone());
            }
            q.pop_front();
            self.input_dropped.fetch_add(1, Ordering::Relaxed);
        }
        let (tx, rx) = if reply && self.rpc_server {
            let (tx, rx) = oneshot::channel();
            (Some(tx), Some(rx))
        } else {
            (None, None)
        };
        let (mut buf, start) = match std::mem::replace(data, Payload::Slice(&[])) {
            Payload::Owned(b, start) => (b, start),
            Payload::Slice(d) => {
                let mut b = self.queue.free.take();
                b.extend_from_slice(d);
                (b, 0)
            }
        };
        let end = buf.len();
        if let Some(e) = envelope {
            buf.extend_from_slice(e.as_bytes());
        }
        q.push_back(Message {
            buf,
            start,
            end,
            has_envelope: envelope.is_some(),
            from: conn.from.clone(),
            arrived: std::time::Instant::now(),
            reply: tx,
            pool: Some(self.queue.free.clone()),
        });
        self.received.fetch_add(1, Ordering::Relaxed);
        drop(q);
        self.queue.cond.notify_one();
        self.queue.data.notify_one();
        match rx {
            Some(rx) => Delivery::Later(rx),
            None => Delivery::Done,
        }
    }
    fn remove_input(&self, from: &str) {
        Core::remove_input(self, from);
    }
    fn take_buffer(&self) -> Vec<u8> {
        self.queue.free.take()
    }
    fn on_admin(self: Arc<Self>, cmd: Bottle) -> input::BoxFuture<Bottle> {
        Box::pin(async move { admin::handle(&self, cmd).await })
    }
}
