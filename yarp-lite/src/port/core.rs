//! The shared state of one port ([`Core`]): the receiving handler of its connections, the
//! owner of its outputs, its write paths and its closing.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use std::time::Instant;
use tokio::sync::Notify;

use super::message::{Message, Queue};
use super::network::{Network, Registered};
use super::options::PortOptions;
use super::PortError;
use crate::name::{Contact, NameError};
use crate::sync::Relock;
use crate::transport::delivery as input;
use crate::transport::output::{self, Output, OutputOwner};
use crate::wire::Carrier;

/// A callback that answers requests inline on the connection task (fastest RPC path): given
/// the request's bytes, it writes the reply's and returns true, or returns false to have the
/// message queued for the port's readers as if there were no handler.
pub type RequestHandler = dyn Fn(&str, &[u8], &mut Vec<u8>) -> bool + Send + Sync;

/// Counters of a port; every dropped message is counted here.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PortStats {
    /// Messages written (once per `write`, whatever the number of connections).
    pub written: u64,
    /// Messages dropped from output queues (slow or dead readers).
    pub output_dropped: u64,
    /// Messages received.
    pub received: u64,
    /// Messages dropped from the input queue (policy `Latest` or `Fifo` overflow).
    pub input_dropped: u64,
    /// Open input connections.
    pub inputs: usize,
    /// Output connections.
    pub outputs: usize,
}

pub(crate) struct Core {
    pub(crate) name: String,
    pub(crate) contact: Mutex<Contact>,
    pub(crate) opts: PortOptions,
    /// Answers `d` (reply-wanted) messages through [`Message::reply`] (an RPC server)
    /// instead of ignoring the reply request (a plain reader).
    pub(crate) rpc_server: bool,
    pub(crate) net: Network,
    pub(crate) closed: AtomicBool,
    pub(crate) inputs: input::Inputs,
    /// The output connections, copy-on-write: a writer takes a snapshot (an `Arc` clone, no
    /// allocation) and writes without holding the lock, so a writer that waits for a slow
    /// reader never holds up another writer, a connect or a disconnect.
    pub(crate) outputs: Mutex<Arc<Vec<Arc<Output>>>>,
    pub(crate) queue: Queue,
    pub(crate) handler: Mutex<Option<Arc<RequestHandler>>>,
    pub(crate) written: AtomicU64,
    pub(crate) output_dropped: Arc<AtomicU64>,
    pub(crate) received: AtomicU64,
    pub(crate) input_dropped: AtomicU64,
    pub(crate) frames: Mutex<output::FramePool>,
    /// Scratch for the index and command of directly written messages.
    pub(crate) header: Mutex<Vec<u8>>,
    pub(crate) local_port: u16,
    pub(crate) shutdown: Notify,
}

impl Registered for Core {
    fn name(&self) -> &str {
        &self.name
    }
    fn contact(&self) -> Contact {
        self.contact.locked().clone()
    }
    fn set_contact(&self, c: Contact) {
        *self.contact.locked() = c;
    }
    fn is_closed(&self) -> bool {
        // SeqCst: the watchdog's look after re-registering must see a close that raced it.
        self.closed.load(Ordering::SeqCst)
    }
}

impl OutputOwner for Core {
    fn sender(&self) -> &str {
        &self.name
    }
    fn is_closed(&self) -> bool {
        self.closed.load(Ordering::Relaxed)
    }
    fn locate(&self, target: &str) -> input::BoxFuture<Result<Option<SocketAddr>, ()>> {
        let net = self.net.clone();
        let target = target.to_string();
        Box::pin(async move {
            match net.lookup(&target).await {
                Ok(Some(c)) => c.resolve().await.map(Some).map_err(|_| ()),
                Ok(None) => Ok(None),
                Err(_) => Err(()),
            }
        })
    }
    fn remove(&self, out: &Arc<Output>) {
        Arc::make_mut(&mut *self.outputs.locked()).retain(|o| !Arc::ptr_eq(o, out));
    }
}

impl Core {
    pub(crate) fn check_open(&self) -> Result<(), PortError> {
        if self.closed.load(Ordering::Relaxed) {
            Err(PortError::Closed)
        } else {
            Ok(())
        }
    }

    pub(crate) fn stats(&self) -> PortStats {
        PortStats {
            written: self.written.load(Ordering::Relaxed),
            output_dropped: self.output_dropped.load(Ordering::Relaxed),
            received: self.received.load(Ordering::Relaxed),
            input_dropped: self.input_dropped.load(Ordering::Relaxed),
            inputs: self.inputs.locked().len(),
            outputs: self.outputs.locked().len(),
        }
    }

    /// Opens an output connection to `target` (a registered port name) with `carrier`.
    pub(crate) async fn add_output(self: &Arc<Self>, target: &str, carrier: Carrier) -> Result<(), PortError> {
        if !carrier.can_send() {
            return Err(PortError::UnsupportedCarrier(carrier.name().into()));
        }
        if self.outputs.locked().iter().any(|o| o.target == target && !o.is_closed()) {
            return Ok(());
        }
        let contact = self.net.lookup(target).await?.ok_or_else(|| PortError::NoSuchPort(target.to_string()))?;
        let addr = contact.resolve().await?;
        let opts = output::OutputOptions { dropped: self.output_dropped.clone(), shm_ring: self.opts.shm_ring };
        let out = crate::transport::connection::connect(self.clone(), &contact.name, addr, carrier, opts).await?;
        Arc::make_mut(&mut *self.outputs.locked()).push(out);
        Ok(())
    }

    pub(crate) fn remove_output(&self, target: &str) -> bool {
        let mut guard = self.outputs.locked();
        let outs = Arc::make_mut(&mut *guard);
        let before = outs.len();
        outs.retain(|o| {
            if o.target == target {
                o.close();
                false
            } else {
                true
            }
        });
        before != outs.len()
    }

    pub(crate) fn remove_input(&self, from: &str) -> bool {
        let inputs = self.inputs.locked();
        let mut found = false;
        for c in inputs.iter().filter(|c| c.info.from == from) {
            c.kill();
            found = true;
        }
        found
    }

    /// The output connections now, and the instant by which this write must be done with
    /// all of them (`None` when it may not wait at all): `max_wait` bounds the whole write,
    /// not each connection.
    pub(crate) fn write_targets(&self) -> (Arc<Vec<Arc<Output>>>, Option<Instant>) {
        let outputs = self.outputs.locked().clone();
        let wait = self.opts.output.max_wait;
        let deadline = if wait.is_zero() || outputs.is_empty() { None } else { Some(Instant::now() + wait) };
        (outputs, deadline)
    }

    /// Sends already-encoded payload bytes. Connections whose socket is free get them straight
    /// from `payload` (scatter write, no copy); the others share one queued frame.
    pub(crate) fn write_parts(&self, envelope: Option<&str>, payload: &[u8]) {
        self.written.fetch_add(1, Ordering::Relaxed);
        let (outputs, deadline) = self.write_targets();
        if outputs.is_empty() {
            return;
        }
        // Taken out of its lock for the whole write, so no other writer waits on it; a writer
        // that finds it taken starts a buffer of its own.
        let mut header = std::mem::take(&mut *self.header.locked());
        header.clear();
        crate::wire::encode_message_header(
            &mut header,
            |o| crate::wire::encode_data_command(false, envelope, o),
            payload.len(),
        );
        let mut frame: Option<Arc<output::Frame>> = None;
        for o in outputs.iter() {
            o.push_parts(&header, payload, &self.opts.output, deadline, || {
                frame
                    .get_or_insert_with(|| {
                        let r: Result<_, std::convert::Infallible> =
                            self.frames.locked().encode_with(false, envelope, |out| {
                                out.extend_from_slice(payload);
                                Ok(())
                            });
                        match r {
                            Ok(f) => f,
                            Err(e) => match e {},
                        }
                    })
                    .clone()
            });
        }
        *self.header.locked() = header;
    }

    pub(crate) fn write_with<E>(
        &self,
        envelope: Option<&str>,
        payload: impl FnOnce(&mut Vec<u8>) -> Result<(), E>,
    ) -> Result<(), E> {
        let frame = self.frames.locked().encode_with(false, envelope, payload)?;
        self.written.fetch_add(1, Ordering::Relaxed);
        let (outputs, deadline) = self.write_targets();
        for o in outputs.iter() {
            o.push(frame.clone(), &self.opts.output, deadline);
        }
        Ok(())
    }

    /// Closes the port's own side at once, without a network round trip: refuses new data,
    /// ends every connection, drops what the queue holds. Returns false if it was closed
    /// already.
    pub(crate) fn close_local(&self) -> bool {
        if self.closed.swap(true, Ordering::SeqCst) {
            return false;
        }
        let closing = std::mem::take(&mut *self.outputs.locked());
        for o in closing.iter() {
            o.close();
        }
        for c in self.inputs.locked().iter() {
            c.kill();
        }
        // Drop what the queue holds: unanswered requests release their connections (which
        // end, telling their clients), and nothing keeps buffers of a closed port.
        let held: Vec<Message> = self.queue.q.locked().drain(..).collect();
        drop(held);
        self.queue.space.notify_waiters();
        self.shutdown.notify_one();
        self.queue.cond.notify_all();
        self.queue.data.notify_waiters();
        self.net.forget(&self.name);
        true
    }

    /// Removes the name from the name server if it still points at this port (a restarted
    /// peer may own it now). Blocking: a name-server round trip, bounded by its timeout.
    pub(crate) fn unregister_blocking(name: &str, me: &Contact, net: &Network) -> Result<(), NameError> {
        let Some(nc) = net.client() else { return Ok(()) };
        match nc.query(name)? {
            Some(c) if c.port == me.port => nc.unregister(name),
            _ => Ok(()),
        }
    }

    /// The last handle went without [`Port::close`]: close now, and unregister in the
    /// background when this thread belongs to an async runtime (a runtime worker must not
    /// wait for the name server), inline otherwise.
    pub(crate) fn close_on_drop(&self) {
        if !self.close_local() {
            return;
        }
        let (name, me, net) = (self.name.clone(), self.contact.locked().clone(), self.net.clone());
        let unregister = move || {
            if let Err(e) = Core::unregister_blocking(&name, &me, &net) {
                tracing::debug!(port = %name, "unregister on drop: {e}");
            }
        };
        if tokio::runtime::Handle::try_current().is_ok() {
            drop(crate::runtime::handle().spawn_blocking(unregister));
        } else {
            unregister();
        }
    }
}
