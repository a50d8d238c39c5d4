//! An output connection's life: opened ([`connect`]), then one task that pumps its queue
//! over its carrier's link and reconnects while its target stays registered.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, Weak};
use std::time::Duration;

use tokio::sync::Notify;

use super::dial::dial;
use super::link::{DialError, Link};
use super::output::{OutQueue, Output, OutputOptions, OutputOwner};
use super::{shm, tcp, udp};
use crate::wire::Carrier;

/// Connects to `target` at `addr` with `carrier` and starts the connection's task,
/// which reconnects through `owner` when the connection breaks.
pub(crate) async fn connect(
    owner: Arc<dyn OutputOwner>,
    target: &str,
    addr: SocketAddr,
    carrier: Carrier,
    opts: OutputOptions,
) -> Result<Arc<Output>, DialError> {
    let mut link = dial(owner.sender(), target, addr, carrier, opts.shm_ring).await?;
    let out = Arc::new(Output {
        sender: owner.sender().to_string(),
        target: target.to_string(),
        carrier,
        queue: Mutex::new(OutQueue {
            frames: VecDeque::new(),
            rest: None,
            busy: false,
            direct: None,
            conn: 0,
            last_direct: None,
        }),
        ready: Notify::new(),
        room: Condvar::new(),
        closed: AtomicBool::new(false),
        dropped: opts.dropped,
        in_flight: AtomicUsize::new(0),
        shm: Mutex::new(None),
        space: Condvar::new(),
        shm_ring: AtomicUsize::new(opts.shm_ring),
        renew: AtomicBool::new(false),
        warned_large: AtomicBool::new(false),
    });
    out.attach(&mut link);
    let o = out.clone();
    let owner = Arc::downgrade(&owner);
    crate::runtime::handle().spawn(async move {
        run(o, link, addr, owner).await;
    });
    Ok(out)
}

/// The connection's task: pumps the queue over the link of its carrier, and reconnects while
/// the target stays registered (a restarting peer comes back).
async fn run(out: Arc<Output>, mut link: Link, mut addr: SocketAddr, owner: Weak<dyn OutputOwner>) {
    let mut backoff = Duration::from_millis(50);
    loop {
        let r = match link {
            Link::Tcp(s) => tcp::pump(&out, s).await,
            Link::Udp(u) => udp::pump(&out, u, addr).await,
            Link::Shm(s, _) => shm::pump(&out, s).await,
        };
        if out.is_closed() {
            return;
        }
        // An `shm` connection ended on purpose, to go on with a bigger ring: no pause.
        let mut at_once = matches!(&r, Err(e) if e.kind() == std::io::ErrorKind::Interrupted);
        if !at_once {
            tracing::info!(to = %out.target, "output connection lost ({r:?}); reconnecting while {} stays registered", out.target);
        }
        loop {
            if !at_once {
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(1));
            }
            at_once = false;
            let Some(port) = owner.upgrade() else { return };
            if out.is_closed() || port.is_closed() {
                return;
            }
            match port.locate(&out.target).await {
                Ok(Some(a)) => addr = a,
                Ok(None) => {
                    tracing::info!(to = %out.target, "target unregistered: dropping the output");
                    out.close();
                    port.remove(&out);
                    return;
                }
                Err(()) => {} // the name server cannot tell: try where it was
            }
            drop(port);
            let ring = out.shm_ring.load(Ordering::SeqCst);
            if let Ok(mut l) = dial(&out.sender, &out.target, addr, out.carrier, ring).await {
                out.attach(&mut l);
                link = l;
                backoff = Duration::from_millis(50);
                out.in_flight.store(0, Ordering::SeqCst);
                break;
            }
        }
    }
}
