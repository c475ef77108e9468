//! The Modbus transport: one task owns each line (RTU over a serial port) or link (TCP), and
//! devices on it are a unit id plus a cheap handle that sends requests to that task over a
//! channel and waits for the answer on a oneshot.
//!
//! tokio-modbus has no timeout of its own (a read nobody answers never returns), so every
//! request here runs under `tokio::time::timeout`. What happens after a failure depends on the
//! medium:
//! - RTU: the port is closed and reopened, then everything that arrives until the line has been
//!   quiet for `flush_quiet_ms` is thrown away, so a late reply to the request that timed out
//!   is never taken for the answer to the next one (RTU frames carry no transaction id);
//! - TCP: the connection is dropped and made again, with a backoff between failed attempts so
//!   a dead link costs a failed request, not a connect storm. A TCP link can busy-poll its
//!   socket for a bounded time while an answer is due ([`BusConfig::busy_poll_us`]).
//!
//! Reads may be retried (`read_retries`); writes never are, here: a write that moves a plate
//! must not be sent twice blindly, so the drive driver reads the target back instead.
//! A device exception is [`ErrorKind::DeviceException`]; no answer is [`ErrorKind::Timeout`];
//! a lost link is [`ErrorKind::Disconnected`]; a damaged answer is [`ErrorKind::Garbled`].

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use tokio::io::AsyncReadExt;
use tokio::sync::{mpsc, oneshot};
use tokio::time::Instant;
use tokio_modbus::client::{Client, Context, Reader, Writer};
use tokio_modbus::prelude::{ExceptionCode, Slave, SlaveContext};

use crate::spin_stream::SpinStream;

mod stats;
use biax_rig::error::{Error, ErrorKind};
pub use stats::{BusStats, LinkFailure, LinkHealth};

/// Parity of a serial line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Parity {
    /// No parity bit.
    None,
    /// Even parity.
    Even,
    /// Odd parity.
    Odd,
}

/// A serial line's settings (8 data bits always, as Modbus RTU requires).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SerialSettings {
    /// The port (`/dev/ttyUSB0`, a pty).
    pub path: PathBuf,
    /// Baud rate (bit/s).
    pub baud: u32,
    /// Parity.
    pub parity: Parity,
    /// Stop bits (1 or 2).
    pub stop_bits: u8,
}

impl SerialSettings {
    /// Bits on the wire per byte: start + 8 data + parity + stop.
    pub fn bits_per_byte(&self) -> u32 {
        1 + 8 + u32::from(self.parity != Parity::None) + u32::from(self.stop_bits)
    }

    /// How long one byte takes on the wire (s).
    pub fn byte_time_s(&self) -> f64 {
        f64::from(self.bits_per_byte()) / f64::from(self.baud.max(1))
    }
}

/// Where a bus goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Link {
    /// Modbus TCP to a server (a drive, a gateway).
    Tcp(SocketAddr),
    /// Modbus RTU on a serial line.
    Rtu(SerialSettings),
}

impl std::fmt::Display for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Link::Tcp(a) => write!(f, "modbus tcp://{a}"),
            Link::Rtu(s) => write!(f, "modbus rtu {} at {} baud", s.path.display(), s.baud),
        }
    }
}

/// How a bus behaves.
#[derive(Debug, Clone, PartialEq)]
pub struct BusConfig {
    /// The line or link.
    pub link: Link,
    /// Longest wait for one answer (ms).
    pub timeout_ms: u64,
    /// How many times a read that got no (or a damaged) answer is sent again.
    pub read_retries: u32,
    /// RTU: after a failure, how long the line must stay quiet before the next request (ms).
    pub flush_quiet_ms: u64,
    /// RTU: silence kept on the line between the end of one frame and the start of the next
    /// (µs): a slave finds where a request ends by this silence. 3.5 character times by
    /// default; the Modbus serial-line guide recommends a fixed 1750 µs above 19200 baud.
    pub inter_frame_gap_us: u64,
    /// TCP: the first wait before reconnecting after a failed attempt (ms); doubles per failure.
    pub reconnect_min_ms: u64,
    /// TCP: the longest wait between reconnection attempts (ms).
    pub reconnect_max_ms: u64,
    /// TCP: after a request has gone out, read the socket in a spin for up to this long (µs)
    /// before parking the task to wait for the answer (see [`crate::spin_stream`]).
    /// An answer that comes within it is taken without the two thread wake-ups a parked wait
    /// costs, which dominate a round trip on loopback or a fast LAN. **Cost**: the thread
    /// burns a CPU core for up to this long on every request (the whole budget when the
    /// device is slow or silent), and other tasks on that runtime thread wait as long. 0 (the
    /// default) parks at once. Timeouts, reconnection and error kinds are unchanged. Ignored
    /// on RTU.
    pub busy_poll_us: u64,
}

impl BusConfig {
    /// Defaults for a link: 2 read retries, a quiet time of twice the timeout, 50 ms–2 s
    /// backoff, no busy polling.
    pub fn new(link: Link, timeout_ms: u64) -> Self {
        let inter_frame_gap_us = match &link {
            Link::Rtu(s) => (3.5 * s.byte_time_s() * 1e6).ceil() as u64,
            Link::Tcp(_) => 0,
        };
        BusConfig {
            link,
            timeout_ms,
            read_retries: 2,
            flush_quiet_ms: timeout_ms.saturating_mul(2).max(20),
            inter_frame_gap_us,
            reconnect_min_ms: 50,
            reconnect_max_ms: 2000,
            busy_poll_us: 0,
        }
    }
}

/// One Modbus operation.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Op {
    /// Function 3.
    ReadHolding {
        /// First register.
        address: u16,
        /// How many.
        quantity: u16,
    },
    /// Function 4.
    ReadInput {
        /// First register.
        address: u16,
        /// How many.
        quantity: u16,
    },
    /// Function 16 (function 6 for one word would be a different frame; 16 works for all).
    WriteMultiple {
        /// First register.
        address: u16,
        /// The words.
        words: Vec<u16>,
    },
}

impl Op {
    fn is_read(&self) -> bool {
        !matches!(self, Op::WriteMultiple { .. })
    }

    fn describe(&self) -> String {
        match self {
            Op::ReadHolding { address, quantity } => {
                format!("reading {quantity} holding register(s) at {address}")
            }
            Op::ReadInput { address, quantity } => {
                format!("reading {quantity} input register(s) at {address}")
            }
            Op::WriteMultiple { address, words } => {
                format!("writing {} holding register(s) at {address}", words.len())
            }
        }
    }
}

struct Job {
    unit: u8,
    op: Op,
    reply: oneshot::Sender<Result<Vec<u16>, Error>>,
}

/// A handle on a bus task; clones share the task. The task ends when every handle is gone.
#[derive(Debug, Clone)]
pub struct Bus {
    tx: mpsc::UnboundedSender<Job>,
    link: Arc<str>,
    stats: Arc<BusStats>,
}

/// One device on a bus: a unit id and the bus handle.
#[derive(Debug, Clone)]
pub struct Device {
    bus: Bus,
    unit: u8,
}

impl Bus {
    /// Start the task that owns the link, on the current tokio runtime. Nothing is opened until
    /// the first request, so a rig can be assembled before its devices are powered.
    pub fn spawn(config: BusConfig) -> Bus {
        // Unbounded costs no semaphore per request. It holds at most one job per waiting caller:
        // a caller waits for its answer before it sends again, and the jobs of callers that
        // gave up are dropped unsent (see `run`).
        let (tx, rx) = mpsc::unbounded_channel();
        let stats = Arc::new(BusStats::default());
        let link: Arc<str> = config.link.to_string().into();
        tokio::spawn(run(config, rx, stats.clone()));
        Bus { tx, link, stats }
    }

    /// A device on this bus.
    pub fn device(&self, unit: u8) -> Device {
        Device {
            bus: self.clone(),
            unit,
        }
    }

    /// The bus's counters.
    pub fn stats(&self) -> &BusStats {
        &self.stats
    }

    /// The link, for messages.
    pub fn link(&self) -> &str {
        &self.link
    }
}

impl Device {
    /// The unit id.
    pub fn unit(&self) -> u8 {
        self.unit
    }

    /// The bus the device is on.
    pub fn bus(&self) -> &Bus {
        &self.bus
    }

    /// Send one operation and wait for its answer (words read; empty for a write).
    pub async fn call(&self, op: Op) -> Result<Vec<u16>, Error> {
        let (reply, rx) = oneshot::channel();
        let gone = || {
            Error::new(
                ErrorKind::Disconnected,
                format!("{}: the bus task has stopped", self.bus.link),
            )
        };
        self.bus
            .tx
            .send(Job {
                unit: self.unit,
                op,
                reply,
            })
            .map_err(|_| gone())?;
        rx.await.map_err(|_| gone())?
    }

    /// Function 3.
    pub async fn read_holding(&self, address: u16, quantity: u16) -> Result<Vec<u16>, Error> {
        self.call(Op::ReadHolding { address, quantity }).await
    }

    /// Function 4.
    pub async fn read_input(&self, address: u16, quantity: u16) -> Result<Vec<u16>, Error> {
        self.call(Op::ReadInput { address, quantity }).await
    }

    /// Function 16.
    pub async fn write(&self, address: u16, words: &[u16]) -> Result<(), Error> {
        self.call(Op::WriteMultiple {
            address,
            words: words.to_vec(),
        })
        .await
        .map(|_| ())
    }
}

/// Why one try failed, before it becomes an [`Error`].
enum Failure {
    Exception(ExceptionCode),
    Timeout,
    Disconnected(String),
    /// Not tried: the link is down and the next connection attempt is not due yet.
    NotConnected(String),
    Garbled(String),
}

struct Connection {
    config: BusConfig,
    ctx: Option<Context>,
    /// TCP: no new connection attempt before this instant, which is this many ms after the
    /// last one, and why that one failed.
    next_attempt: Option<(Instant, u64, String)>,
    backoff_ms: u64,
    /// RTU: the line must be flushed before the next request.
    dirty: bool,
    /// RTU: bytes received on the open port, to tell "nothing came" from "garbage came".
    received: Arc<AtomicU64>,
    /// RTU: when the line last carried a frame's end (the next frame waits the gap after it).
    line_quiet_since: Option<std::time::Instant>,
    stats: Arc<BusStats>,
}

async fn run(config: BusConfig, mut rx: mpsc::UnboundedReceiver<Job>, stats: Arc<BusStats>) {
    let link = config.link.to_string();
    let mut conn = Connection {
        backoff_ms: config.reconnect_min_ms,
        config,
        ctx: None,
        next_attempt: None,
        dirty: false,
        received: Arc::new(AtomicU64::new(0)),
        line_quiet_since: None,
        stats,
    };
    while let Some(job) = rx.recv().await {
        // The caller gave up (its future was dropped): nobody would see the answer, and a
        // write it no longer waits for must not move a plate later than it thinks.
        if job.reply.is_closed() {
            continue;
        }
        let outcome = conn.execute(job.unit, &job.op).await;
        let tried = !matches!(outcome, Err(Failure::NotConnected(_)));
        let result = outcome.map_err(|f| {
            let what = format!("{link}, unit {}: {}", job.unit, job.op.describe());
            match f {
                Failure::Exception(code) => Error::new(
                    ErrorKind::DeviceException,
                    format!("{what}: the device answered with exception {code:?}"),
                ),
                Failure::Timeout => Error::new(
                    ErrorKind::Timeout,
                    format!("{what}: no answer within {} ms", conn.config.timeout_ms),
                ),
                Failure::Disconnected(why) | Failure::NotConnected(why) => {
                    Error::new(ErrorKind::Disconnected, format!("{what}: {why}"))
                }
                Failure::Garbled(why) => Error::new(
                    ErrorKind::Garbled,
                    format!("{what}: the answer was damaged: {why}"),
                ),
            }
        });
        // A request refused without a try would hide the failure that took the link down.
        if tried && let Err(e) = &result {
            conn.stats.record_failure(job.unit, e);
        }
        // The requester may have given up; nothing to do then.
        let _ = job.reply.send(result);
    }
    if let Some(mut ctx) = conn.ctx.take() {
        let _ = ctx.disconnect().await;
    }
}

/// `fut` under a timeout, with the timer armed only if `fut` does not finish on its first
/// poll. A busy-polling link usually has its answer by then, and a tokio timer costs a lock
/// of the time driver when it is dropped even if it never fired; the deadline still counts
/// from `start`.
async fn within<F: std::future::Future>(
    start: Instant,
    timeout: Duration,
    fut: F,
) -> Result<F::Output, tokio::time::error::Elapsed> {
    let mut fut = std::pin::pin!(fut);
    let first = std::future::poll_fn(|cx| std::task::Poll::Ready(fut.as_mut().poll(cx))).await;
    match first {
        std::task::Poll::Ready(out) => Ok(out),
        std::task::Poll::Pending => tokio::time::timeout_at(start + timeout, fut).await,
    }
}

impl Connection {
    async fn execute(&mut self, unit: u8, op: &Op) -> Result<Vec<u16>, Failure> {
        let tries = if op.is_read() {
            1 + self.config.read_retries
        } else {
            1
        };
        let mut last: Option<Failure> = None;
        for _ in 0..tries {
            let result = self.try_once(unit, op).await;
            if let Err(f) = &result {
                self.stats.count_failure(f);
            }
            match result {
                Ok(words) => return Ok(words),
                // The device answered: asking again gets the same answer.
                Err(f @ Failure::Exception(_)) => return Err(f),
                // A retry refused while the link waits to reconnect says less than the
                // failure that took the link down: keep that one.
                Err(Failure::NotConnected(_)) if last.is_some() => {}
                Err(f) => last = Some(f),
            }
        }
        Err(last.unwrap_or(Failure::Timeout))
    }

    /// One try; counts answers and round trips (failures are counted by `execute`).
    async fn try_once(&mut self, unit: u8, op: &Op) -> Result<Vec<u16>, Failure> {
        self.ensure_open().await?;
        let timeout = Duration::from_millis(self.config.timeout_ms);
        let Some(ctx) = self.ctx.as_mut() else {
            return Err(Failure::Disconnected("not connected".into()));
        };
        ctx.set_slave(Slave(unit));
        if let Some(t) = self.line_quiet_since {
            wait_until(t + Duration::from_micros(self.config.inter_frame_gap_us)).await;
        }
        let received_before = self.received.load(Ordering::Relaxed);
        let sent = Instant::now();
        let answer = within(sent, timeout, async {
            match op {
                Op::ReadHolding { address, quantity } => {
                    ctx.read_holding_registers(*address, *quantity).await
                }
                Op::ReadInput { address, quantity } => {
                    ctx.read_input_registers(*address, *quantity).await
                }
                Op::WriteMultiple { address, words } => ctx
                    .write_multiple_registers(*address, words)
                    .await
                    .map(|r| r.map(|()| Vec::new())),
            }
        })
        .await;
        if matches!(self.config.link, Link::Rtu(_)) {
            self.line_quiet_since = Some(std::time::Instant::now());
        }
        let failure = match answer {
            Ok(Ok(Ok(words))) => {
                self.stats.record_answer(sent.elapsed(), false);
                let expected = match op {
                    Op::ReadHolding { quantity, .. } | Op::ReadInput { quantity, .. } => {
                        usize::from(*quantity)
                    }
                    Op::WriteMultiple { .. } => 0,
                };
                if words.len() == expected {
                    return Ok(words);
                }
                Failure::Garbled(format!(
                    "{} word(s) in the answer, {expected} asked for",
                    words.len()
                ))
            }
            Ok(Ok(Err(code))) => {
                self.stats.record_answer(sent.elapsed(), true);
                return Err(Failure::Exception(code));
            }
            Ok(Err(tokio_modbus::Error::Protocol(e))) => Failure::Garbled(e.to_string()),
            Ok(Err(tokio_modbus::Error::Transport(e))) => match e.kind() {
                std::io::ErrorKind::InvalidData => Failure::Garbled(e.to_string()),
                _ => Failure::Disconnected(format!("the link failed: {e}")),
            },
            Err(_) => {
                // tokio-modbus's RTU decoder skips bytes that do not make a frame with a good
                // CRC and keeps waiting, so a damaged answer surfaces as a timeout: tell it
                // apart by whether anything arrived.
                let came = self.received.load(Ordering::Relaxed) - received_before;
                if came > 0 {
                    Failure::Garbled(format!(
                        "{came} byte(s) came within {} ms but made no valid frame (bad CRC or framing)",
                        self.config.timeout_ms
                    ))
                } else {
                    Failure::Timeout
                }
            }
        };
        // Whatever is left in the connection (a half-read frame, a reply still on its way)
        // belongs to this request: drop it all.
        self.close();
        Err(failure)
    }

    fn close(&mut self) {
        self.ctx = None;
        self.stats.connected.store(false, Ordering::Relaxed);
        if matches!(self.config.link, Link::Rtu(_)) {
            self.dirty = true;
        }
    }

    async fn ensure_open(&mut self) -> Result<(), Failure> {
        if self.ctx.is_some() {
            return Ok(());
        }
        match self.config.link.clone() {
            Link::Tcp(addr) => self.connect_tcp(addr).await,
            Link::Rtu(serial) => self.open_rtu(&serial).await,
        }
    }

    async fn connect_tcp(&mut self, addr: SocketAddr) -> Result<(), Failure> {
        if let Some((t, wait_ms, why)) = &self.next_attempt
            && Instant::now() < *t
        {
            // The same words until the next attempt, so a caller that logs each new message
            // (the control loop) logs one line per attempt, not one per request.
            return Err(Failure::NotConnected(format!(
                "not connected: the last attempt failed ({why}); the next is {wait_ms} ms after it"
            )));
        }
        let timeout = Duration::from_millis(self.config.timeout_ms.max(100));
        let stream = match tokio::time::timeout(timeout, tokio::net::TcpStream::connect(addr)).await
        {
            Ok(Ok(s)) => s,
            failed => {
                let why = match failed {
                    Ok(Err(e)) => e.to_string(),
                    _ => format!("no connection within {} ms", timeout.as_millis()),
                };
                let wait_ms = self.backoff_ms;
                self.next_attempt = Some((
                    Instant::now() + Duration::from_millis(wait_ms),
                    wait_ms,
                    why.clone(),
                ));
                self.backoff_ms = (self.backoff_ms * 2).min(self.config.reconnect_max_ms);
                return Err(Failure::Disconnected(format!("cannot connect: {why}")));
            }
        };
        // Requests are small and answered one at a time: Nagle would add a delay to each.
        let _ = stream.set_nodelay(true);
        self.stats.reconnects.fetch_add(1, Ordering::Relaxed);
        self.next_attempt = None;
        self.backoff_ms = self.config.reconnect_min_ms;
        let stream = SpinStream::new(stream, Duration::from_micros(self.config.busy_poll_us))
            .map_err(|e| Failure::Disconnected(format!("cannot set up busy polling: {e}")))?;
        self.ctx = Some(tokio_modbus::client::tcp::attach_slave(stream, Slave(0)));
        self.stats.connected.store(true, Ordering::Relaxed);
        Ok(())
    }

    async fn open_rtu(&mut self, serial: &SerialSettings) -> Result<(), Failure> {
        let mut port = open_serial(serial).map_err(|e| {
            Failure::Disconnected(format!("cannot open {}: {e}", serial.path.display()))
        })?;
        if self.dirty {
            // Throw away whatever arrives until the line has been quiet long enough: a late
            // reply to the request that failed must not become the next request's answer.
            let quiet = Duration::from_millis(self.config.flush_quiet_ms);
            let mut buf = [0u8; 256];
            while let Ok(Ok(n)) = tokio::time::timeout(quiet, port.read(&mut buf)).await {
                if n == 0 {
                    break;
                }
                self.stats
                    .flushed_bytes
                    .fetch_add(n as u64, Ordering::Relaxed);
            }
            self.stats.reconnects.fetch_add(1, Ordering::Relaxed);
            self.dirty = false;
        }
        let port = CountingPort {
            inner: port,
            received: self.received.clone(),
        };
        self.ctx = Some(tokio_modbus::client::rtu::attach_slave(port, Slave(0)));
        self.stats.connected.store(true, Ordering::Relaxed);
        Ok(())
    }
}

/// Wait until `deadline` more finely than tokio's 1 ms timer: sleep on the timer while more
/// than a few milliseconds are left, then yield until the moment (RTU gaps are a fraction of a
/// millisecond at high baud rates, and rounding each up to a millisecond would cost a third of
/// the line's throughput at 115200 baud).
async fn wait_until(deadline: std::time::Instant) {
    loop {
        let now = std::time::Instant::now();
        if now >= deadline {
            return;
        }
        let left = deadline - now;
        if left > Duration::from_millis(3) {
            tokio::time::sleep(left - Duration::from_millis(2)).await;
        } else {
            tokio::task::yield_now().await;
        }
    }
}

/// Open a serial port with the line settings (8 data bits).
pub fn open_serial(serial: &SerialSettings) -> std::io::Result<tokio_serial::SerialStream> {
    use tokio_serial::SerialPortBuilderExt;
    let parity = match serial.parity {
        Parity::None => tokio_serial::Parity::None,
        Parity::Even => tokio_serial::Parity::Even,
        Parity::Odd => tokio_serial::Parity::Odd,
    };
    let stop_bits = if serial.stop_bits == 2 {
        tokio_serial::StopBits::Two
    } else {
        tokio_serial::StopBits::One
    };
    tokio_serial::new(serial.path.to_string_lossy(), serial.baud)
        .data_bits(tokio_serial::DataBits::Eight)
        .parity(parity)
        .stop_bits(stop_bits)
        .open_native_async()
        .map_err(std::io::Error::other)
}

/// A byte stream that counts what it reads.
#[derive(Debug)]
struct CountingPort<T> {
    inner: T,
    received: Arc<AtomicU64>,
}

impl<T: tokio::io::AsyncRead + Unpin> tokio::io::AsyncRead for CountingPort<T> {
    fn poll_read(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
        buf: &mut tokio::io::ReadBuf<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        let before = buf.filled().len();
        let r = std::pin::Pin::new(&mut self.inner).poll_read(cx, buf);
        let n = buf.filled().len() - before;
        self.received.fetch_add(n as u64, Ordering::Relaxed);
        r
    }
}

impl<T: tokio::io::AsyncWrite + Unpin> tokio::io::AsyncWrite for CountingPort<T> {
    fn poll_write(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
        buf: &[u8],
    ) -> std::task::Poll<std::io::Result<usize>> {
        std::pin::Pin::new(&mut self.inner).poll_write(cx, buf)
    }

    fn poll_flush(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        std::pin::Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        std::pin::Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}
