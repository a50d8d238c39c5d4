//! The handle users hold: [`Port`], opened through [`super::PortBuilder`], and what it does
//! (write, read, connect, close).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::Notify;

use super::core::{Core, PortStats};
use super::message::{BufPool, Message, Queue};
use super::network::{register, Network};
use super::options::PortOptions;
use super::PortError;
use crate::name::Contact;
use crate::sync::{Relock, Rewait};
use crate::transport::output;
use crate::wire::Carrier;
use crate::{Bottle, Stamp};

/// A YARP port. Cloning gives another handle to the same port; the port closes when the last
/// handle is dropped (or at [`Port::close`]).
#[derive(Clone)]
pub struct Port {
    core: Arc<PortHandle>,
}

struct PortHandle(Arc<Core>);

impl Drop for PortHandle {
    fn drop(&mut self) {
        self.0.close_on_drop();
    }
}

impl std::fmt::Debug for Port {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Port").field("name", &self.core.0.name).finish()
    }
}

impl Port {
    /// Listens, registers the name (refused if a live port owns it), starts accepting.
    pub(super) async fn open_inner(
        net: Network,
        name: String,
        opts: PortOptions,
        rpc_server: bool,
    ) -> Result<Port, PortError> {
        let name = name.as_str();
        let net = &net;
        crate::name::check_port_name(name)?;
        let listener = std::net::TcpListener::bind(opts.listen)
            .map_err(|e| PortError::Io { context: format!("listen on {}", opts.listen), source: e })?;
        listener.set_nonblocking(true).map_err(|e| PortError::Io { context: "listener".into(), source: e })?;
        let local_port =
            listener.local_addr().map_err(|e| PortError::Io { context: "listener".into(), source: e })?.port();
        let nc = net.client_or_err()?;
        let n = name.to_string();
        let contact = crate::runtime::handle()
            .spawn_blocking(move || register(&nc, &n, local_port))
            .await
            .map_err(|e| PortError::Protocol(e.to_string()))??;
        let core = Arc::new(Core {
            name: name.to_string(),
            contact: Mutex::new(contact),
            opts,
            rpc_server,
            net: net.clone(),
            closed: AtomicBool::new(false),
            inputs: Mutex::new(Vec::new()),
            outputs: Mutex::new(Arc::new(Vec::new())),
            queue: Queue {
                q: Mutex::new(VecDeque::new()),
                cond: Condvar::new(),
                data: Notify::new(),
                space: Arc::new(Notify::new()),
                free: Arc::new(BufPool::default()),
            },
            handler: Mutex::new(None),
            written: AtomicU64::new(0),
            output_dropped: Arc::new(AtomicU64::new(0)),
            received: AtomicU64::new(0),
            input_dropped: AtomicU64::new(0),
            frames: Mutex::new(output::FramePool::default()),
            header: Mutex::new(Vec::with_capacity(256)),
            local_port,
            shutdown: Notify::new(),
        });
        let weak = Arc::downgrade(&core);
        let slots = crate::transport::Slots::new(core.opts.max_connections);
        let rt = crate::runtime::handle();
        let listener = {
            let _guard = rt.enter();
            tokio::net::TcpListener::from_std(listener)
                .map_err(|e| PortError::Io { context: "listener".into(), source: e })?
        };
        rt.spawn(async move {
            loop {
                let Some(c) = weak.upgrade() else { return };
                let accepted = tokio::select! {
                    a = listener.accept() => a,
                    _ = c.shutdown.notified() => return,
                };
                if c.closed.load(Ordering::Relaxed) {
                    return;
                }
                drop(c);
                match accepted {
                    Ok((s, _)) => {
                        if let Some(c) = weak.upgrade() {
                            let name = c.name.clone();
                            crate::transport::dispatch(s, c, &slots, &name);
                        }
                    }
                    Err(e) => {
                        tracing::warn!("accept: {e}");
                        tokio::time::sleep(Duration::from_millis(10)).await;
                    }
                }
            }
        });
        net.track(&core);
        Ok(Port { core: Arc::new(PortHandle(core)) })
    }

    /// The port's name.
    pub fn name(&self) -> &str {
        &self.core.0.name
    }

    /// Where the port is registered.
    pub fn contact(&self) -> Contact {
        self.core.0.contact.locked().clone()
    }

    /// Counters (writes, reads, drops, connections).
    pub fn stats(&self) -> PortStats {
        self.core.0.stats()
    }

    /// Names of the ports connected to this one (inputs).
    pub fn inputs(&self) -> Vec<String> {
        self.core.0.inputs.locked().iter().filter(|c| c.is_alive()).map(|c| c.info.from.clone()).collect()
    }

    /// Names of the ports this one sends to (outputs).
    pub fn outputs(&self) -> Vec<String> {
        self.core.0.outputs.locked().iter().map(|o| o.target.clone()).collect()
    }

    /// Sends a Bottle to every output connection. Never blocks beyond the output policy.
    /// Fails only on a closed port; what a slow reader's queue drops is counted in
    /// [`PortStats::output_dropped`].
    pub fn write(&self, b: &Bottle) -> Result<(), PortError> {
        self.core.0.check_open()?;
        self.core.0.write_with(None, |out| {
            b.encode_into(out);
            Ok::<(), PortError>(())
        })
    }

    /// Sends a typed message (see [`crate::serde`]), serialized straight into the frame that
    /// goes on the wire, with an optional envelope.
    pub fn write_typed<T: serde::Serialize + ?Sized>(&self, v: &T, envelope: Option<&str>) -> Result<(), PortError> {
        self.core.0.check_open()?;
        self.core.0.write_with(envelope, |out| crate::serde::to_bytes_into(v, out).map_err(PortError::from))
    }

    /// Sends already-encoded Bottle bytes, with an optional envelope (e.g. a Stamp
    /// `"count time"`, which readers get atomically with the data). Connections with nothing
    /// queued get the bytes straight from `bytes` (a scatter write, no copy); only what a
    /// socket does not take is copied for the connection's task. The cheapest way to send
    /// large messages (images, blobs).
    pub fn write_encoded(&self, bytes: &[u8], envelope: Option<&str>) -> Result<(), PortError> {
        self.core.0.check_open()?;
        self.core.0.write_parts(envelope, bytes);
        Ok(())
    }

    /// Sends already-encoded Bottle bytes with a YARP [`Stamp`] envelope.
    pub fn write_stamped(&self, bytes: &[u8], stamp: Stamp) -> Result<(), PortError> {
        self.write_encoded(bytes, Some(stamp.to_envelope().as_str()))
    }

    /// Waits until every message written so far has been delivered on every output
    /// connection: sent, and on acked carriers (`tcp`, the default) acknowledged by the
    /// reader, which acks a message once it is in the reader's queue. A barrier between
    /// connections: a message written and flushed here is queued at its reader before
    /// anything this process sends afterwards on another connection arrives anywhere.
    /// Carriers without acks (`udp`, `fast_tcp`, `mcast`) only guarantee the message was sent.
    /// Fails with [`PortError::Timeout`] if that takes longer than `timeout`.
    pub fn flush_blocking(&self, timeout: Duration) -> Result<(), PortError> {
        self.core.0.check_open()?;
        let deadline = Instant::now() + timeout;
        let outputs = self.core.0.outputs.locked().clone();
        for o in outputs.iter() {
            if !o.wait_delivered(deadline) {
                return Err(PortError::Timeout("flush", timeout));
            }
        }
        Ok(())
    }

    /// Waits for the next message.
    pub async fn read(&self) -> Result<Message, PortError> {
        let c = &self.core.0;
        loop {
            let notified = c.queue.data.notified();
            if let Some(m) = c.queue.q.locked().pop_front() {
                c.queue.space.notify_one();
                return Ok(m);
            }
            if c.closed.load(Ordering::Relaxed) {
                return Err(PortError::Closed);
            }
            notified.await;
        }
    }

    /// Blocking read: waits up to `timeout` (forever if `None`); `Ok(None)` on timeout.
    pub fn read_blocking(&self, timeout: Option<Duration>) -> Result<Option<Message>, PortError> {
        let c = &self.core.0;
        let start = Instant::now();
        let deadline = timeout.map(|t| start + t);
        let mut poll = c.opts.read_poll.min(timeout.unwrap_or(Duration::MAX));
        if !poll.is_zero() && crate::os::real_time_thread() {
            // A real-time thread's yield lets nothing else run on its CPU: it would only
            // delay the I/O thread it waits for.
            poll = Duration::ZERO;
        }
        let mut q = c.queue.q.locked();
        loop {
            if let Some(m) = q.pop_front() {
                drop(q);
                c.queue.space.notify_one();
                return Ok(Some(m));
            }
            if c.closed.load(Ordering::Relaxed) {
                return Err(PortError::Closed);
            }
            if !poll.is_zero() {
                // Look again, yielding the CPU between looks, before sleeping (see
                // `PortOptions::read_poll`).
                drop(q);
                while start.elapsed() < poll {
                    if c.closed.load(Ordering::Relaxed) || c.queue.q.try_lock().is_ok_and(|q| !q.is_empty()) {
                        break;
                    }
                    std::thread::yield_now();
                }
                poll = Duration::ZERO;
                q = c.queue.q.locked();
                continue;
            }
            q = match deadline {
                None => c.queue.cond.wait_relock(q),
                Some(d) => {
                    let now = Instant::now();
                    if now >= d {
                        return Ok(None);
                    }
                    c.queue.cond.wait_timeout_relock(q, d - now).0
                }
            };
        }
    }

    /// Takes a message if one is queued, without waiting.
    pub fn try_read(&self) -> Option<Message> {
        let c = &self.core.0;
        let m = c.queue.q.locked().pop_front();
        if m.is_some() {
            c.queue.space.notify_one();
        }
        m
    }

    /// Answers reply-wanted messages inline with `f(request_bytes, reply_bytes)` instead of
    /// queueing them (the lowest-latency RPC server).
    pub fn set_request_handler(&self, f: impl Fn(&[u8], &mut Vec<u8>) + Send + Sync + 'static) {
        *self.core.0.handler.locked() = Some(Arc::new(move |_: &str, req: &[u8], out: &mut Vec<u8>| {
            f(req, out);
            true
        }));
    }

    /// Answers inline the requests `f(request_bytes, reply_bytes)` takes (it returns true),
    /// and queues the others for [`Port::read_blocking`] and the like (it returns false, its
    /// reply bytes discarded): e.g. short requests answered on the connection task, long ones
    /// on a thread of the server's own. `f` runs on the I/O runtime, so it must not block
    /// for long.
    pub fn set_request_filter(&self, f: impl Fn(&[u8], &mut Vec<u8>) -> bool + Send + Sync + 'static) {
        *self.core.0.handler.locked() = Some(Arc::new(move |_: &str, req: &[u8], out: &mut Vec<u8>| f(req, out)));
    }

    /// [`Port::set_request_filter`] with the name of the port the request came from (its
    /// connection's, from the handshake): `f(sender, request_bytes, reply_bytes)`.
    pub fn set_request_filter_from(&self, f: impl Fn(&str, &[u8], &mut Vec<u8>) -> bool + Send + Sync + 'static) {
        *self.core.0.handler.locked() = Some(Arc::new(f));
    }

    /// Connects this port's output to `target` (like `yarp connect <this> <target> <carrier>`).
    pub async fn connect_to(&self, target: &str, carrier: Carrier) -> Result<(), PortError> {
        self.core.0.add_output(target, carrier).await
    }

    /// Blocking [`Port::connect_to`].
    pub fn connect_to_blocking(&self, target: &str, carrier: Carrier) -> Result<(), PortError> {
        crate::runtime::block_on(self.connect_to(target, carrier))?
    }

    /// Removes the output to `target`; true if there was one.
    pub fn disconnect_from(&self, target: &str) -> bool {
        self.core.0.remove_output(target)
    }

    /// Closes the port: ends its connections at once, drops what its queue holds (requests
    /// waiting for a reply end their connections, so their clients learn at once), then
    /// unregisters its name. The port is closed even when this returns an error, which says
    /// only that the name server could not be told (the name then goes at the name
    /// server's next liveness check). Closing a closed port does nothing.
    pub async fn close(&self) -> Result<(), PortError> {
        let c = &self.core.0;
        if !c.close_local() {
            return Ok(());
        }
        let (name, me, net) = (c.name.clone(), c.contact.locked().clone(), c.net.clone());
        crate::runtime::handle()
            .spawn_blocking(move || Core::unregister_blocking(&name, &me, &net))
            .await
            .map_err(|e| PortError::Protocol(e.to_string()))??;
        Ok(())
    }

    /// Blocking [`Port::close`].
    pub fn close_blocking(&self) -> Result<(), PortError> {
        crate::runtime::block_on(self.close())?
    }

    /// True once the port is closed.
    pub fn is_closed(&self) -> bool {
        self.core.0.closed.load(Ordering::SeqCst)
    }
}
