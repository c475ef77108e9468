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
//! [`SpinStream`] wraps a tokio [`TcpStream`]. When a read would wait (the inner `poll_read`
//! is `Pending`, which has registered the task's waker with the reactor), it keeps reading the
//! non-blocking socket itself, spinning with [`std::hint::spin_loop`] between tries, until
//! data arrives or the budget is spent; only then does it return `Pending` and let the task
//! park. tokio's own `try_read` cannot be used for this: once the reactor's readiness flag is
//! cleared it returns `WouldBlock` without asking the kernel, so the socket is read through
//! [`socket2::SockRef`], a borrowed view of the same descriptor.
//!
//! A read the spin takes uses the task's cooperative budget like any tokio read, so a peer that
//! always sends within the spin does not starve the other tasks on the thread.
//!
//! Correctness does not depend on the spin: the waker was registered before it started, so data
//! that arrives after the last try wakes the task as usual, and data taken by a try only leaves
//! the reactor a stale readiness event (one spurious, harmless wake-up of the task). A budget of
//! zero is the inner stream, unchanged.
//!
//! **The cost**: while it spins the thread does nothing else, for up to the budget on every
//! read that would wait: a CPU core busy for up to `busy_poll_us` per request when the peer is
//! slow or silent, and other tasks of the same runtime thread held up as long. It pays only
//! where the peer runs on another core (another thread or process) and answers within the
//! budget; against a peer on the same single-threaded runtime it only delays that peer. Nor
//! does it pay on a machine without a free core for each spinner: the spinning threads take the
//! CPU the peer and other work need (on the 2-core benchmark VM, busy with other work, both ends
//! spinning did fewer round trips than both ends parking). Writes are passed through untouched.

use std::io::Read;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::TcpStream;

/// A TCP stream whose reads spin on the socket for up to a budget before parking the task.
#[derive(Debug)]
pub struct SpinStream {
    inner: TcpStream,
    budget: Duration,
}

impl SpinStream {
    /// Wrap a stream; reads spin for up to `busy_poll` (zero: never).
    pub fn new(inner: TcpStream, busy_poll: Duration) -> SpinStream {
        SpinStream {
            inner,
            budget: busy_poll,
        }
    }
}

impl AsyncRead for SpinStream {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let this = self.get_mut();
        match Pin::new(&mut this.inner).poll_read(cx, buf) {
            Poll::Pending if !this.budget.is_zero() && buf.remaining() > 0 => {}
            ready_or_not_spinning => return ready_or_not_spinning,
        }
        // The inner poll has registered the waker: returning `Pending` after the spin is safe.
        // A read taken by the spin counts against the task's cooperative budget as tokio's own
        // reads do; once the budget is spent the task yields (tokio has arranged its wake-up)
        // instead of spinning, so a connection that always has its next request within the
        // spin cannot keep the other tasks of its runtime thread from running.
        let coop = std::task::ready!(tokio::task::coop::poll_proceed(cx));
        let deadline = Instant::now() + this.budget;
        let socket = socket2::SockRef::from(&this.inner);
        loop {
            // `initialize_unfilled` zeroes the spare room once; later tries reuse it.
            match (&*socket).read(buf.initialize_unfilled()) {
                Ok(n) => {
                    // n == 0 is the end of the stream, as from the inner read.
                    buf.advance(n);
                    coop.made_progress();
                    return Poll::Ready(Ok(()));
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Poll::Ready(Err(e)),
            }
            if Instant::now() >= deadline {
                return Poll::Pending;
            }
            std::hint::spin_loop();
        }
    }
}

impl AsyncWrite for SpinStream {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.get_mut().inner).poll_write(cx, buf)
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.get_mut().inner).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_shutdown(cx)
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
        (SpinStream::new(client.unwrap(), busy_poll), server)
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
}
