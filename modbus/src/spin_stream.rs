//! Bounded busy polling of a TCP socket: spin, then park.
//!
//! One Modbus request at a time on a fast link is dominated not by work but by wake-ups: the
//! answer to a request arrives a few tens of microseconds after it was sent, and by then the
//! thread that waits for it has parked in `epoll_wait`. Waking a parked thread costs an
//! interrupt and a scheduler round trip, and on a virtual machine whose idle vCPU has halted it
//! costs far more (an inter-processor interrupt into the hypervisor: ~40 µs on the KVM
//! machine the benchmark ran on, against ~10 µs of work for the whole round trip). A device's
//! firmware loop, which never sleeps, does not pay this on its side; a host can avoid it on its
//! own side by not going to sleep while an answer is imminent.
//!
//! [`SpinStream`] wraps a tokio [`TcpStream`]. With a budget of zero it is that stream,
//! unchanged. With a budget, it takes the socket out of tokio's reactor (`into_std`) and reads
//! the non-blocking socket itself: a read that finds nothing keeps trying, with
//! [`std::hint::spin_loop`] between tries, until data arrives or the budget is spent; only then
//! is the socket registered with the reactor and the task parked until it is readable. The read
//! that then gets the data takes the socket out of the reactor again, so it is in the reactor
//! only while a read (or a write that would block) waits.
//!
//! Why out of the reactor: a socket registered with epoll has epoll's callback on its wait
//! queue, and every segment that arrives for it runs that callback (locks taken with
//! interrupts off) in the *sender's* send call, even when no thread waits in `epoll_wait`. On
//! the benchmark VM that was ~0.9 µs of every send, paid twice a round trip when both ends
//! busy-poll, out of ~10 µs. Moving in and out costs an `epoll_ctl` each way, paid only when
//! the peer was slower than the spin, after the spin has already spent its budget.
//!
//! A read the spin takes uses the task's cooperative budget like any tokio read, so a peer that
//! always sends within the spin does not starve the other tasks on the thread.
//!
//! Correctness does not depend on the spin: a read that found nothing within it registers the
//! socket with the reactor, which reports data that came before the registration as readiness
//! at once, and the parked task is woken as for any tokio socket. Writes are tried on the socket directly
//! (Modbus frames are far smaller than the send buffer); one that would block registers and
//! parks the same way.
//!
//! **The cost**: while it spins the thread does nothing else, for up to the budget on every
//! read that would wait: a CPU core busy for up to `busy_poll_us` per request when the peer is
//! slow or silent, and other tasks of the same runtime thread held up as long. It pays only
//! where the peer runs on another core (another thread or process) and answers within the
//! budget; against a peer on the same single-threaded runtime it only delays that peer. Nor
//! does it pay on a machine without a free core for each spinner: the spinning threads take the
//! CPU the peer and other work need (on the 2-core benchmark VM, busy with other work, both ends
//! spinning did fewer round trips than both ends parking).

use std::io::{Read, Write};
use std::pin::Pin;
use std::task::{Context, Poll, ready};
use std::time::{Duration, Instant};

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::TcpStream;

/// The most one read asks the kernel for. The spare room of the caller's buffer is zeroed
/// before each read (no `unsafe` here), and tokio-util's framed readers offer 8 KiB of it: a
/// Modbus TCP frame is at most 260 bytes, so a larger stream just takes more reads.
const MAX_READ: usize = 512;

/// A TCP stream whose reads spin on the socket for up to a budget before parking the task.
#[derive(Debug)]
pub struct SpinStream(Inner);

#[derive(Debug)]
enum Inner {
    /// No budget: tokio's stream, parking at once.
    Parking(TcpStream),
    Spinning(Spinning),
}

#[derive(Debug)]
struct Spinning {
    /// `None` only after a move into or out of the reactor failed, which closed the socket.
    socket: Option<Socket>,
    budget: Duration,
}

/// The socket out of tokio's reactor, or in it while a read or write waits for a slow peer.
#[derive(Debug)]
enum Socket {
    Free(std::net::TcpStream),
    Registered(TcpStream),
}

impl SpinStream {
    /// Wrap a stream; reads spin for up to `busy_poll` (zero: never, the stream as it is).
    /// Fails only if the socket cannot be taken out of tokio's reactor.
    pub fn new(inner: TcpStream, busy_poll: Duration) -> std::io::Result<SpinStream> {
        if busy_poll.is_zero() {
            return Ok(SpinStream(Inner::Parking(inner)));
        }
        // Non-blocking, as tokio left it.
        let socket = inner.into_std()?;
        Ok(SpinStream(Inner::Spinning(Spinning {
            socket: Some(Socket::Free(socket)),
            budget: busy_poll,
        })))
    }
}

fn lost() -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::NotConnected,
        "the socket was closed when it could not be moved into or out of the reactor",
    )
}

impl Spinning {
    /// The socket, whichever side of the reactor it is on, for direct reads and writes.
    fn sock(&self) -> std::io::Result<socket2::SockRef<'_>> {
        match &self.socket {
            Some(Socket::Free(s)) => Ok(socket2::SockRef::from(s)),
            Some(Socket::Registered(s)) => Ok(socket2::SockRef::from(s)),
            None => Err(lost()),
        }
    }

    /// One read of what is there, into at most `MAX_READ` bytes of `buf`: `None` when there is
    /// nothing.
    fn try_read(&self, buf: &mut ReadBuf<'_>) -> Option<std::io::Result<()>> {
        let sock = match self.sock() {
            Ok(s) => s,
            Err(e) => return Some(Err(e)),
        };
        let room = buf.remaining().min(MAX_READ);
        loop {
            match (&*sock).read(buf.initialize_unfilled_to(room)) {
                // n == 0 is the end of the stream, as from tokio's read.
                Ok(n) => {
                    buf.advance(n);
                    return Some(Ok(()));
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return None,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Some(Err(e)),
            }
        }
    }

    /// The socket in tokio's reactor (an `epoll_ctl` if it was out).
    fn registered(&mut self) -> std::io::Result<&mut TcpStream> {
        if let Some(Socket::Free(_)) = &self.socket {
            let Some(Socket::Free(free)) = self.socket.take() else {
                unreachable!("matched above");
            };
            self.socket = Some(Socket::Registered(TcpStream::from_std(free)?));
        }
        match &mut self.socket {
            Some(Socket::Registered(s)) => Ok(s),
            _ => Err(lost()),
        }
    }

    /// The socket out of tokio's reactor (an `epoll_ctl` if it was in).
    fn free(&mut self) -> std::io::Result<()> {
        if let Some(Socket::Registered(_)) = &self.socket {
            let Some(Socket::Registered(registered)) = self.socket.take() else {
                unreachable!("matched above");
            };
            self.socket = Some(Socket::Free(registered.into_std()?));
        }
        Ok(())
    }

    fn poll_read(
        &mut self,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        if buf.remaining() == 0 {
            return Poll::Ready(Ok(()));
        }
        // A read counts against the task's cooperative budget as tokio's own reads do; once
        // the budget is spent the task yields (tokio has arranged its wake-up) instead of
        // spinning, so a connection that always has its next request within the spin cannot
        // keep the other tasks of its runtime thread from running.
        let coop = ready!(tokio::task::coop::poll_proceed(cx));
        let deadline = Instant::now() + self.budget;
        loop {
            if let Some(r) = self.try_read(buf) {
                coop.made_progress();
                // The peer is quick (again): out of the reactor (see the module's notes).
                if r.is_ok()
                    && let Err(e) = self.free()
                {
                    return Poll::Ready(Err(e));
                }
                return Poll::Ready(r);
            }
            if Instant::now() >= deadline {
                break;
            }
            std::hint::spin_loop();
        }
        // Spent: wait with the reactor, which reports data that came before the registration.
        match self.registered() {
            Ok(s) => Pin::new(s).poll_read(cx, buf),
            Err(e) => Poll::Ready(Err(e)),
        }
    }

    fn poll_write(&mut self, cx: &mut Context<'_>, data: &[u8]) -> Poll<std::io::Result<usize>> {
        match self.sock() {
            Ok(sock) => loop {
                match (&*sock).write(data) {
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                    r => return Poll::Ready(r),
                }
            },
            Err(e) => return Poll::Ready(Err(e)),
        }
        // The send buffer is full: wait with the reactor until it drains.
        match self.registered() {
            Ok(s) => Pin::new(s).poll_write(cx, data),
            Err(e) => Poll::Ready(Err(e)),
        }
    }

    fn shutdown(&self) -> std::io::Result<()> {
        self.sock()?.shutdown(std::net::Shutdown::Write)
    }
}

impl AsyncRead for SpinStream {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        match &mut self.get_mut().0 {
            Inner::Parking(s) => Pin::new(s).poll_read(cx, buf),
            Inner::Spinning(s) => s.poll_read(cx, buf),
        }
    }
}

impl AsyncWrite for SpinStream {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        match &mut self.get_mut().0 {
            Inner::Parking(s) => Pin::new(s).poll_write(cx, buf),
            Inner::Spinning(s) => s.poll_write(cx, buf),
        }
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        match &mut self.get_mut().0 {
            Inner::Parking(s) => Pin::new(s).poll_flush(cx),
            // Nothing is buffered here: a write that returned went to the kernel.
            Inner::Spinning(_) => Poll::Ready(Ok(())),
        }
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        match &mut self.get_mut().0 {
            Inner::Parking(s) => Pin::new(s).poll_shutdown(cx),
            Inner::Spinning(s) => Poll::Ready(s.shutdown()),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use tokio::io::{AsyncReadExt, AsyncWriteExt};

    use super::SpinStream;

    async fn pair(busy_poll: Duration) -> (SpinStream, tokio::net::TcpStream) {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (client, server) = tokio::join!(tokio::net::TcpStream::connect(addr), async {
            listener.accept().await.unwrap().0
        });
        (SpinStream::new(client.unwrap(), busy_poll).unwrap(), server)
    }

    /// Data sent by a peer on another thread while the reader spins (or has parked) arrives
    /// whole, in order, and the end of the stream is seen.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn reads_what_the_peer_sends_and_sees_the_end() {
        for budget_us in [0, 50, 5_000] {
            let (mut spin, mut peer) = pair(Duration::from_micros(budget_us)).await;
            let writer = tokio::spawn(async move {
                for i in 0..200u32 {
                    peer.write_all(&i.to_be_bytes()).await.unwrap();
                    if i % 50 == 0 {
                        // Longer than any budget: the reader must park and be woken.
                        tokio::time::sleep(Duration::from_millis(10)).await;
                    }
                }
            });
            for i in 0..200u32 {
                let mut word = [0u8; 4];
                spin.read_exact(&mut word).await.unwrap();
                assert_eq!(u32::from_be_bytes(word), i, "budget {budget_us} µs");
            }
            writer.await.unwrap();
            let mut rest = Vec::new();
            assert_eq!(spin.read_to_end(&mut rest).await.unwrap(), 0);
        }
    }

    /// A peer that always sends within the spin (a writer on another thread, a little slower
    /// than the reader) does not keep the reader's thread to itself: a task spawned on the same
    /// single-threaded runtime runs while the reader is still reading.
    #[tokio::test(flavor = "current_thread")]
    async fn a_peer_that_always_sends_within_the_spin_does_not_starve_the_thread() {
        use std::io::Write;
        use std::sync::Arc;
        use std::sync::atomic::{AtomicBool, Ordering};
        const N: u32 = 20_000;
        let (mut spin, peer) = pair(Duration::from_millis(500)).await;
        let mut peer = peer.into_std().unwrap();
        peer.set_nonblocking(false).unwrap();
        let writer = std::thread::spawn(move || {
            for i in 0..N {
                peer.write_all(&i.to_be_bytes()).unwrap();
                // A few µs apart, far within the spin: the reader keeps catching up and spins.
                let t = std::time::Instant::now();
                while t.elapsed() < Duration::from_micros(3) {
                    std::hint::spin_loop();
                }
            }
        });
        let ran = Arc::new(AtomicBool::new(false));
        let mut ran_in_time = false;
        for i in 0..N {
            if i == N / 2 {
                let ran = ran.clone();
                tokio::spawn(async move { ran.store(true, Ordering::SeqCst) });
            }
            let mut word = [0u8; 4];
            spin.read_exact(&mut word).await.unwrap();
            assert_eq!(u32::from_be_bytes(word), i);
            if i == N - 1 {
                ran_in_time = ran.load(Ordering::SeqCst);
            }
        }
        writer.join().unwrap();
        assert!(
            ran_in_time,
            "the other task never ran while the reader spun on a busy peer"
        );
    }

    /// Writes go through, and a read with nothing to read still parks and times out (the spin is
    /// bounded).
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn writes_pass_and_a_silent_peer_is_waited_for_not_spun_on_forever() {
        let (mut spin, mut peer) = pair(Duration::from_micros(200)).await;
        spin.write_all(b"ping").await.unwrap();
        let mut got = [0u8; 4];
        peer.read_exact(&mut got).await.unwrap();
        assert_eq!(&got, b"ping");
        let mut buf = [0u8; 4];
        let r = tokio::time::timeout(Duration::from_millis(50), spin.read(&mut buf)).await;
        assert!(r.is_err(), "nothing was sent, yet the read returned {r:?}");
        peer.write_all(b"pong").await.unwrap();
        spin.read_exact(&mut buf).await.unwrap();
        assert_eq!(&buf, b"pong");
    }

    /// A write far larger than the socket's buffers would block: it waits with the reactor
    /// until the peer (on another task, reading only later) has drained it, and everything
    /// arrives in order. Reads still spin and park after that, and a shutdown is seen as the
    /// end of the stream.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_write_that_would_block_waits_for_the_peer_and_arrives_whole() {
        const LEN: usize = 32 << 20;
        let (mut spin, mut peer) = pair(Duration::from_micros(200)).await;
        let data: Vec<u8> = (0..LEN).map(|i| (i % 251) as u8).collect();
        let sent = data.clone();
        let writer = tokio::spawn(async move {
            spin.write_all(&sent).await.unwrap();
            let mut done = [0u8; 4];
            spin.read_exact(&mut done).await.unwrap();
            assert_eq!(&done, b"done");
            spin.shutdown().await.unwrap();
        });
        // Nobody reads yet: 32 MiB cannot all be in the kernel's buffers, so the write waits.
        tokio::time::sleep(Duration::from_millis(100)).await;
        assert!(
            !writer.is_finished(),
            "a 32 MiB write to a peer that reads nothing finished"
        );
        let mut got = vec![0u8; LEN];
        peer.read_exact(&mut got).await.unwrap();
        assert!(got == data, "the data arrived damaged or out of order");
        peer.write_all(b"done").await.unwrap();
        let mut rest = Vec::new();
        peer.read_to_end(&mut rest).await.unwrap();
        assert!(rest.is_empty());
        writer.await.unwrap();
    }

    /// The socket is in tokio's reactor only while a read waits for a peer slower than the
    /// spin: a read that had to park has registered it (and stays so if given up), the read
    /// that then gets data takes it out again.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_socket_is_in_the_reactor_only_after_a_read_had_to_park() {
        use super::{Inner, Socket};
        let (mut spin, mut peer) = pair(Duration::from_micros(50)).await;
        let state = |s: &SpinStream| match &s.0 {
            Inner::Spinning(sp) => match sp.socket {
                Some(Socket::Free(_)) => "free",
                Some(Socket::Registered(_)) => "registered",
                None => "lost",
            },
            Inner::Parking(_) => "parking",
        };
        assert_eq!(state(&spin), "free");
        let mut buf = [0u8; 4];
        let gave_up = tokio::time::timeout(Duration::from_millis(20), spin.read(&mut buf)).await;
        assert!(gave_up.is_err(), "read {gave_up:?} from a silent peer");
        assert_eq!(state(&spin), "registered");
        let late = tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(20)).await;
            peer.write_all(b"late").await.unwrap();
            peer
        });
        spin.read_exact(&mut buf).await.unwrap();
        assert_eq!(&buf, b"late");
        assert_eq!(state(&spin), "free");
        let mut peer = late.await.unwrap();
        peer.write_all(b"soon").await.unwrap();
        spin.read_exact(&mut buf).await.unwrap();
        assert_eq!(&buf, b"soon");
        assert_eq!(state(&spin), "free");
        let (plain, _peer) = pair(Duration::ZERO).await;
        assert_eq!(state(&plain), "parking");
    }
}
