//! Two calls to the OS that the port and transport layers share: whether this thread runs
//! under a real-time scheduler (a poller there would starve the threads it waits for), and a
//! non-blocking read of a blocking socket.

use std::net::TcpStream;

/// Whether the calling thread runs under a real-time scheduling policy.
pub(crate) fn real_time_thread() -> bool {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: a query about the calling thread.
        let policy = unsafe { libc::sched_getscheduler(0) };
        policy == libc::SCHED_FIFO || policy == libc::SCHED_RR
    }
    #[cfg(not(target_os = "linux"))]
    {
        false
    }
}

/// One non-blocking read: `None` if nothing is there yet.
pub(crate) fn try_read(s: &TcpStream, buf: &mut [u8]) -> Option<std::io::Result<usize>> {
    use std::os::fd::AsRawFd;
    // SAFETY: reads into a buffer we own, from a descriptor `s` keeps open.
    let n = unsafe { libc::recv(s.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len(), libc::MSG_DONTWAIT) };
    if n >= 0 {
        return Some(Ok(n as usize));
    }
    let e = std::io::Error::last_os_error();
    match e.kind() {
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::Interrupted => None,
        _ => Some(Err(e)),
    }
}
