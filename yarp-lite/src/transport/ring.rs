//! The shared-memory ring of the `shm` carrier (see `super::shm` for the protocol): the
//! file in `/dev/shm` and its mapping, the writer's and the reader's ends, and the output's
//! hold on a ring with its doorbell. Nothing here knows connections or ports.

use std::fs::File;
use std::io;
use std::io::Write as _;
use std::net::IpAddr;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

use crate::wire::{self, RingRecord, ShmDescriptor, WireError, RING_RECORD_HEADER, SHM_VERSION};

/// Bytes before the data area.
const HEADER: usize = 4096;
const SEG_MAGIC: [u8; 8] = *b"yl-ring\0";
const OFF_VERSION: usize = 8;
const OFF_CAPACITY: usize = 16;
const OFF_TOKEN: usize = 24;
const OFF_HEAD: usize = 128;
const OFF_TAIL: usize = 256;
const OFF_READER_WAITING: usize = 384;
const OFF_WRITER_WAITING: usize = 512;

/// Smallest ring either side accepts.
pub const MIN_RING: usize = 64 * 1024;
/// Largest ring either side accepts.
pub const MAX_RING: usize = 1 << 30;
/// Ring size of new `shm` connections unless [`crate::PortOptions::shm_ring`] says otherwise.
/// Small, because it is reserved per connection; a larger message renews the connection
/// with a ring that holds four of it.
pub const DEFAULT_RING: usize = 1 << 20;

const FILE_PREFIX: &str = "yarp-lite-shm-";

/// Where rings live: `/dev/shm` (memory) when it exists, else the temporary directory.
fn ring_dir() -> PathBuf {
    let shm = Path::new("/dev/shm");
    if shm.is_dir() {
        shm.to_path_buf()
    } else {
        std::env::temp_dir()
    }
}

/// A shared mapping of a ring file.
struct Mapping {
    ptr: *mut u8,
    len: usize,
}

// SAFETY: the mapping is plain memory; all shared state in it is accessed through atomics,
// and record bytes only by the side that owns them at that moment (see the ring protocol).
unsafe impl Send for Mapping {}
unsafe impl Sync for Mapping {}

impl Mapping {
    fn new(file: &File, len: usize) -> io::Result<Mapping> {
        // SAFETY: a fresh shared mapping of a file we hold open; checked for failure.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED | libc::MAP_POPULATE,
                file.as_raw_fd(),
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            return Err(io::Error::last_os_error());
        }
        Ok(Mapping { ptr: ptr as *mut u8, len })
    }

    fn u64_at(&self, off: usize) -> &AtomicU64 {
        debug_assert!(off.is_multiple_of(8) && off + 8 <= HEADER);
        // SAFETY: in bounds, 8-aligned (the mapping is page-aligned), and only ever accessed
        // atomically by both processes.
        unsafe { &*(self.ptr.add(off) as *const AtomicU64) }
    }

    fn u32_at(&self, off: usize) -> &AtomicU32 {
        debug_assert!(off.is_multiple_of(4) && off + 4 <= HEADER);
        // SAFETY: as for `u64_at`.
        unsafe { &*(self.ptr.add(off) as *const AtomicU32) }
    }

    fn head(&self) -> &AtomicU64 {
        self.u64_at(OFF_HEAD)
    }
    fn tail(&self) -> &AtomicU64 {
        self.u64_at(OFF_TAIL)
    }
    fn reader_waiting(&self) -> &AtomicU32 {
        self.u32_at(OFF_READER_WAITING)
    }
    fn writer_waiting(&self) -> &AtomicU32 {
        self.u32_at(OFF_WRITER_WAITING)
    }

    /// The data area.
    fn data(&self) -> *mut u8 {
        // SAFETY: HEADER < len for every mapping made here.
        unsafe { self.ptr.add(HEADER) }
    }
}

impl Drop for Mapping {
    fn drop(&mut self) {
        // SAFETY: unmaps exactly what `new` mapped; nothing borrows it any more.
        unsafe {
            libc::munmap(self.ptr as *mut libc::c_void, self.len);
        }
    }
}

fn random_token() -> io::Result<[u8; 16]> {
    let mut t = [0u8; 16];
    let mut got = 0;
    while got < t.len() {
        // SAFETY: writes at most the remaining bytes of `t`.
        let n = unsafe { libc::getrandom(t[got..].as_mut_ptr() as *mut libc::c_void, t.len() - got, 0) };
        if n < 0 {
            let e = io::Error::last_os_error();
            if e.kind() == io::ErrorKind::Interrupted {
                continue;
            }
            return Err(e);
        }
        got += n as usize;
    }
    Ok(t)
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// Removes ring files left by processes that died during a handshake (their names carry the
/// creator's pid). Rings are unlinked as soon as both sides have them mapped, so only a crash
/// in that window leaves one.
fn sweep_stale(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(rest) = name.to_str().and_then(|n| n.strip_prefix(FILE_PREFIX)) else { continue };
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<libc::pid_t>().ok()) else { continue };
        // SAFETY: signal 0 only checks whether the process exists.
        let gone = unsafe { libc::kill(pid, 0) } != 0 && io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH);
        if gone {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// A ring the writer has created and not yet seen mapped by its reader: dropping it unlinks
/// the file (the mapping lives on in the [`RingWriter`]).
pub(crate) struct NewRing {
    path: PathBuf,
    writer: Option<RingWriter>,
    descriptor: ShmDescriptor,
}

impl NewRing {
    /// Creates a ring of about `capacity` bytes (rounded up to whole pages, clamped to
    /// [`MIN_RING`]..=[`MAX_RING`]), its memory reserved now so that a full `/dev/shm` is an
    /// error here rather than a fault later.
    pub(crate) fn create(capacity: usize) -> io::Result<NewRing> {
        use std::os::unix::fs::OpenOptionsExt;
        let cap = capacity.clamp(MIN_RING, MAX_RING).div_ceil(4096) * 4096;
        let dir = ring_dir();
        sweep_stale(&dir);
        let token = random_token()?;
        let path = dir.join(format!("{FILE_PREFIX}{}-{}", std::process::id(), hex(&token)));
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(libc::O_CLOEXEC)
            .open(&path)?;
        let mut ring = NewRing {
            path,
            writer: None,
            descriptor: ShmDescriptor { capacity: cap as u64, token, path: String::new() },
        };
        ring.descriptor.path = ring
            .path
            .to_str()
            .filter(|p| p.len() <= wire::MAX_SHM_PATH)
            .ok_or_else(|| io::Error::other("ring path too long or not UTF-8"))?
            .to_string();
        let len = HEADER + cap;
        // SAFETY: plain call on a descriptor we own.
        let r = unsafe { libc::posix_fallocate(file.as_raw_fd(), 0, len as libc::off_t) };
        if r != 0 {
            return Err(io::Error::from_raw_os_error(r));
        }
        let map = Mapping::new(&file, len)?;
        // SAFETY: nobody else has the file yet; these bytes are the header's.
        unsafe {
            std::ptr::copy_nonoverlapping(SEG_MAGIC.as_ptr(), map.ptr, 8);
            std::ptr::copy_nonoverlapping(SHM_VERSION.to_le_bytes().as_ptr(), map.ptr.add(OFF_VERSION), 4);
            std::ptr::copy_nonoverlapping((cap as u64).to_le_bytes().as_ptr(), map.ptr.add(OFF_CAPACITY), 8);
            std::ptr::copy_nonoverlapping(token.as_ptr(), map.ptr.add(OFF_TOKEN), 16);
        }
        ring.writer = Some(RingWriter { map, cap, head: 0 });
        Ok(ring)
    }

    /// What the reader needs to map it.
    pub(crate) fn descriptor(&self) -> &ShmDescriptor {
        &self.descriptor
    }

    /// The writing end; the file is unlinked.
    pub(crate) fn into_writer(mut self) -> RingWriter {
        self.writer.take().expect("writer taken once")
    }
}

impl Drop for NewRing {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Why a reader refused a ring.
#[derive(Debug, thiserror::Error)]
pub(crate) enum OpenError {
    #[error("{0}")]
    Refused(String),
    #[error("cannot open {path}: {source}")]
    Io { path: String, source: io::Error },
}

/// Maps the ring a writer described, after checking that it is one: in the ring directory,
/// named as rings are, a regular file of this user of exactly the described size, whose
/// header repeats the descriptor.
pub(crate) fn open_ring(d: &ShmDescriptor) -> Result<RingReader, OpenError> {
    use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
    let refused = |s: String| Err(OpenError::Refused(s));
    let cap = d.capacity;
    if cap < MIN_RING as u64 || cap > MAX_RING as u64 || !cap.is_multiple_of(4096) {
        return refused(format!("ring capacity {cap} outside {MIN_RING}..={MAX_RING} or not whole pages"));
    }
    let cap = cap as usize;
    let path = Path::new(&d.path);
    let named_as_ring = path.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with(FILE_PREFIX));
    if !named_as_ring || path.parent() != Some(ring_dir().as_path()) {
        return refused(format!("{} is not a ring file of {}", d.path, ring_dir().display()));
    }
    let io_err = |source| OpenError::Io { path: d.path.clone(), source };
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
        .open(path)
        .map_err(io_err)?;
    let meta = file.metadata().map_err(io_err)?;
    // SAFETY: no arguments, no failure.
    let me = unsafe { libc::geteuid() };
    if !meta.is_file() || meta.len() != (HEADER + cap) as u64 || meta.uid() != me {
        return refused(format!(
            "{} is not a ring of {cap} bytes owned by this user (size {}, uid {})",
            d.path,
            meta.len(),
            meta.uid()
        ));
    }
    let map = Mapping::new(&file, HEADER + cap).map_err(io_err)?;
    let mut hdr = [0u8; 40];
    // SAFETY: reads the first 40 header bytes of the mapping.
    unsafe { std::ptr::copy_nonoverlapping(map.ptr, hdr.as_mut_ptr(), hdr.len()) };
    let version = u32::from_le_bytes(hdr[OFF_VERSION..OFF_VERSION + 4].try_into().unwrap());
    let capacity = u64::from_le_bytes(hdr[OFF_CAPACITY..OFF_CAPACITY + 8].try_into().unwrap());
    if hdr[..8] != SEG_MAGIC || version != SHM_VERSION || capacity != cap as u64 || hdr[OFF_TOKEN..40] != d.token {
        return refused(format!("{} does not hold the described ring", d.path));
    }
    let tail = map.tail().load(Ordering::SeqCst);
    Ok(RingReader { map, cap, tail })
}

/// What [`RingWriter::put`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Put {
    /// The message is in the ring.
    Done,
    /// Not enough room now.
    Full,
    /// The message can never fit in this ring.
    TooLarge,
    /// The reader's counter makes no sense: the connection is unusable.
    Broken,
}

/// Rounds up to the record alignment.
fn padded(n: usize) -> usize {
    (n + 7) & !7
}

/// The writing end of a ring.
pub(crate) struct RingWriter {
    map: Mapping,
    cap: usize,
    head: u64,
}

impl RingWriter {
    /// Bytes the reader has not consumed, if its counter is sane.
    fn used(&self) -> Option<usize> {
        let tail = self.map.tail().load(Ordering::SeqCst);
        (tail <= self.head && self.head - tail <= self.cap as u64).then(|| (self.head - tail) as usize)
    }

    fn publish(&mut self, head: u64) -> bool {
        self.head = head;
        self.map.head().store(head, Ordering::SeqCst);
        // Seen after the store above (both SeqCst): a reader that armed before it is rung, one
        // that arms after it sees the new head when it looks again.
        self.map.reader_waiting().swap(0, Ordering::SeqCst) != 0
    }

    /// Copies one message (the concatenation of `parts`) into the ring. The second value is
    /// true when the reader sleeps and must be woken through the doorbell.
    pub(crate) fn put(&mut self, parts: &[&[u8]]) -> (Put, bool) {
        let len: usize = parts.iter().map(|p| p.len()).sum();
        let rec = RING_RECORD_HEADER + padded(len);
        if rec > self.cap || len > u32::MAX as usize {
            return (Put::TooLarge, false);
        }
        let Some(used) = self.used() else { return (Put::Broken, false) };
        let mut free = self.cap - used;
        let mut pos = (self.head % self.cap as u64) as usize;
        let mut bell = false;
        let to_end = self.cap - pos;
        if rec > to_end {
            // Records never wrap: pad to the end first, on its own if need be, so that a
            // large record waits for room at the start instead of for a ring that never empties.
            if to_end > free {
                return (Put::Full, false);
            }
            // SAFETY: pos is 8-aligned and at least 8 bytes from the end; the reader does not
            // look past `head`, so these bytes are ours.
            unsafe {
                let word = wire::encode_ring_record(RingRecord::Pad).to_le_bytes();
                std::ptr::copy_nonoverlapping(word.as_ptr(), self.map.data().add(pos), 8);
            }
            bell = self.publish(self.head + to_end as u64);
            free -= to_end;
            pos = 0;
        }
        if rec > free {
            return (Put::Full, bell);
        }
        // SAFETY: [pos, pos + rec) lies inside the data area (rec <= cap - pos here) and
        // beyond `head`, where the reader does not read until the store in `publish`.
        unsafe {
            let dst = self.map.data().add(pos);
            let word = wire::encode_ring_record(RingRecord::Frame(len)).to_le_bytes();
            std::ptr::copy_nonoverlapping(word.as_ptr(), dst, 8);
            let mut at = RING_RECORD_HEADER;
            for p in parts {
                std::ptr::copy_nonoverlapping(p.as_ptr(), dst.add(at), p.len());
                at += p.len();
            }
        }
        bell |= self.publish(self.head + rec as u64);
        (Put::Done, bell)
    }

    /// Asks the reader to ring when it frees room, then tells whether `len` bytes already fit
    /// (the reader may have freed room just before the request).
    pub(crate) fn wait_for_room(&self, len: usize) -> bool {
        self.map.writer_waiting().store(1, Ordering::SeqCst);
        let rec = RING_RECORD_HEADER + padded(len);
        let pos = (self.head % self.cap as u64) as usize;
        let need = if rec > self.cap - pos { self.cap - pos } else { rec };
        match self.used() {
            Some(used) => self.cap - used >= need,
            None => true, // broken: let `put` say so
        }
    }
}

/// The reading end of a ring.
pub(crate) struct RingReader {
    map: Mapping,
    cap: usize,
    tail: u64,
}

impl RingReader {
    /// Copies the next frame into `out` (replacing its contents) and gives its space back at
    /// once (the frame lives on in `out`). Returns whether there was a frame, and whether the
    /// writer waits for room and must be woken through the doorbell.
    pub(crate) fn next(&mut self, out: &mut Vec<u8>, limit: usize) -> Result<(bool, bool), WireError> {
        let mut bell = false;
        loop {
            let head = self.map.head().load(Ordering::Acquire);
            if head == self.tail {
                return Ok((false, bell));
            }
            if head < self.tail || head - self.tail > self.cap as u64 || !head.is_multiple_of(8) {
                return Err(WireError::Shm(format!("ring head {head} against tail {}", self.tail)));
            }
            let pos = (self.tail % self.cap as u64) as usize;
            let mut word = [0u8; 8];
            // SAFETY: pos is 8-aligned (tail only advances by multiples of 8) and below cap.
            unsafe { std::ptr::copy_nonoverlapping(self.map.data().add(pos), word.as_mut_ptr(), 8) };
            let avail = head - self.tail;
            match wire::decode_ring_record(u64::from_le_bytes(word), pos, self.cap, limit)? {
                RingRecord::Pad => {
                    let skip = (self.cap - pos) as u64;
                    if skip > avail {
                        return Err(WireError::Shm("ring pad beyond the writer's head".into()));
                    }
                    bell |= self.release(skip);
                }
                RingRecord::Frame(len) => {
                    let rec = (RING_RECORD_HEADER + padded(len)) as u64;
                    if rec > avail {
                        return Err(WireError::Shm("ring record beyond the writer's head".into()));
                    }
                    out.clear();
                    out.reserve(len);
                    // SAFETY: the record lies inside the data area (checked by
                    // decode_ring_record) and before `head`, so the writer has finished it and
                    // does not touch it before `release`; `out` has room for `len` bytes.
                    unsafe {
                        let src = self.map.data().add(pos + RING_RECORD_HEADER);
                        std::ptr::copy_nonoverlapping(src, out.as_mut_ptr(), len);
                        out.set_len(len);
                    }
                    bell |= self.release(rec);
                    return Ok((true, bell));
                }
            }
        }
    }

    fn release(&mut self, n: u64) -> bool {
        self.tail += n;
        self.map.tail().store(self.tail, Ordering::SeqCst);
        self.map.writer_waiting().swap(0, Ordering::SeqCst) != 0
    }

    /// Asks the writer to ring when it writes, then tells whether something is already there.
    pub(crate) fn wait_for_data(&self) -> bool {
        self.map.reader_waiting().store(1, Ordering::SeqCst);
        self.map.head().load(Ordering::SeqCst) != self.tail
    }
}

/// Whether `ip` is an address of this host (loopback, or one a socket can bind).
pub(crate) fn is_local(ip: IpAddr) -> bool {
    ip.is_loopback() || std::net::UdpSocket::bind((ip, 0)).is_ok()
}

/// The ring of an `shm` connection, and the doorbell that wakes its reader.
pub(crate) struct ShmOut {
    pub(super) ring: RingWriter,
    /// The connection's socket (non-blocking), for the one-byte wake-ups.
    pub(super) bell: std::net::TcpStream,
}

impl ShmOut {
    pub(super) fn ring_bell(&self) {
        // One pending byte is enough: if the socket cannot take it, the reader has unread
        // bytes and wakes anyway.
        let _ = (&self.bell).write(&[1]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pair(capacity: usize) -> (RingWriter, RingReader) {
        let ring = NewRing::create(capacity).unwrap();
        let reader = open_ring(ring.descriptor()).unwrap();
        (ring.into_writer(), reader)
    }

    #[test]
    fn records_wrap_with_pads_and_arrive_whole_and_in_order() {
        let (mut w, mut r) = pair(MIN_RING);
        let mut out = Vec::new();
        let mut expect = std::collections::VecDeque::new();
        // Sizes that do not divide the ring: every wrap needs a pad.
        for round in 0..2000usize {
            let n = round as u32;
            let len = 1 + (round * 7919) % 20_000;
            let msg: Vec<u8> = (0..len).map(|i| (i as u32 ^ n) as u8).collect();
            loop {
                match w.put(&[&msg[..len / 2], &msg[len / 2..]]).0 {
                    Put::Done => break,
                    Put::Full => {
                        let (got, _) = r.next(&mut out, 1 << 20).unwrap();
                        assert!(got, "a full ring has something to read");
                        assert_eq!(out, expect.pop_front().unwrap());
                    }
                    other => panic!("{other:?}"),
                }
            }
            expect.push_back(msg);
        }
        while let (true, _) = r.next(&mut out, 1 << 20).unwrap() {
            assert_eq!(out, expect.pop_front().unwrap());
        }
        assert!(expect.is_empty());
    }

    #[test]
    fn a_record_larger_than_the_free_space_at_the_end_still_goes_through() {
        let (mut w, mut r) = pair(MIN_RING);
        let mut out = Vec::new();
        let small = vec![1u8; 1000];
        let big = vec![2u8; MIN_RING - 64];
        assert_eq!(w.put(&[&small]).0, Put::Done);
        // The big one needs the whole ring: it waits for the small one to be read, then for
        // the pad to the end to be consumed.
        assert_eq!(w.put(&[&big]).0, Put::Full);
        assert!(r.next(&mut out, 1 << 20).unwrap().0);
        assert_eq!(out, small);
        assert_eq!(w.put(&[&big]).0, Put::Full, "the pad alone went in");
        assert!(!r.next(&mut out, 1 << 20).unwrap().0, "the pad is no message");
        assert_eq!(w.put(&[&big]).0, Put::Done);
        assert!(r.next(&mut out, 1 << 20).unwrap().0);
        assert_eq!(out, big);
        assert_eq!(w.put(&[&vec![0u8; MIN_RING]]).0, Put::TooLarge);
    }

    #[test]
    fn wake_ups_are_asked_for_and_given() {
        let (mut w, mut r) = pair(MIN_RING);
        let mut out = Vec::new();
        // A reader that found the ring empty is rung by the next write, once.
        assert!(!r.wait_for_data());
        assert_eq!(w.put(&[b"x"]), (Put::Done, true));
        assert_eq!(w.put(&[b"y"]), (Put::Done, false));
        // A writer that found it full is rung by the read that frees room.
        let fill = vec![0u8; MIN_RING / 2];
        while w.put(&[&fill]).0 == Put::Done {}
        assert!(!w.wait_for_room(fill.len()));
        let (got, bell) = r.next(&mut out, 1 << 20).unwrap();
        assert!(got && bell);
    }

    #[test]
    fn the_reader_refuses_what_is_not_the_described_ring() {
        let ring = NewRing::create(MIN_RING).unwrap();
        let d = ring.descriptor().clone();
        let other = |f: &dyn Fn(&mut ShmDescriptor)| {
            let mut x = d.clone();
            f(&mut x);
            open_ring(&x).err().expect("refused").to_string()
        };
        assert!(other(&|x| x.token[0] ^= 1).contains("does not hold"));
        assert!(other(&|x| x.capacity *= 2).contains("not a ring of"));
        assert!(other(&|x| x.capacity = 12345).contains("capacity"));
        assert!(other(&|x| x.path = "/etc/passwd".into()).contains("not a ring file"));
        assert!(other(&|x| x.path = format!("{}/../etc/passwd", ring_dir().display())).contains("not a ring file"));
        assert!(other(&|x| x.path.push_str("-gone")).contains("cannot open"));
        drop(ring);
        // Unlinked when the handshake is over.
        assert!(!Path::new(&d.path).exists());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]
        /// Whatever a broken or hostile writer leaves in the ring and its counters, the reader
        /// returns frames within bounds or an error: it never panics or reads outside.
        #[test]
        fn a_corrupt_ring_is_an_error_never_a_crash(
            words in proptest::collection::vec((0usize..MIN_RING / 8, any::<u64>()), 0..64),
            head in any::<u64>(),
            tail in any::<u64>(),
        ) {
            let (w, mut r) = pair(MIN_RING);
            for (at, v) in &words {
                // SAFETY: inside the data area.
                unsafe { std::ptr::copy_nonoverlapping(v.to_le_bytes().as_ptr(), w.map.data().add(at * 8), 8) };
            }
            let tail = tail % (4 * MIN_RING as u64) / 8 * 8;
            r.tail = tail;
            w.map.head().store(head % (8 * MIN_RING as u64), Ordering::SeqCst);
            let mut out = Vec::new();
            for _ in 0..100 {
                match r.next(&mut out, 32 * 1024) {
                    Ok((true, _)) => prop_assert!(out.len() <= 32 * 1024),
                    Ok((false, _)) | Err(_) => break,
                }
            }
        }
    }
}
