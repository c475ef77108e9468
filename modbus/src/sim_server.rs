//! The wire side of the simulated devices: Modbus TCP (MBAP framing) and Modbus RTU (CRC-16
//! framing) servers in front of [`SimDevices`], with fault-injection switches a test (through a
//! [`FaultHandle`]) or `biax sim-devices` (through flags) can set: delay replies, drop them,
//! answer with an exception, corrupt the CRC, drop the link. The framing is written here rather
//! than taken from tokio-modbus's server because a server that cannot send a damaged frame
//! cannot test what a driver does with one. A TCP server can also keep its connections "always
//! awake" like a device's firmware loop, busy-polling the socket between requests
//! ([`TcpServerOptions::busy_poll_us`]).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::TcpListener;

use crate::map::Table;
use crate::sim_device::{SimDevices, exception};
use crate::spin_stream::SpinStream;

/// What the server does wrong on purpose. The default does nothing wrong.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WireFaults {
    /// Only requests to this unit are affected (`None`: every unit).
    pub unit: Option<u8>,
    /// How many more requests are affected (`None`: until cleared).
    pub remaining: Option<u32>,
    /// Answer this much later (ms).
    pub delay_ms: u64,
    /// Act on requests but lose the answers (as a broken return line would).
    pub drop_replies: bool,
    /// Answer every request with this exception code.
    pub exception: Option<u8>,
    /// RTU: flip the last byte of the CRC.
    pub corrupt_crc: bool,
    /// The link is down: TCP connections are closed at once, RTU requests are ignored.
    pub link_down: bool,
}

impl WireFaults {
    fn is_clear(&self) -> bool {
        self.delay_ms == 0
            && !self.drop_replies
            && self.exception.is_none()
            && !self.corrupt_crc
            && !self.link_down
    }
}

/// Shared, settable faults of one server.
#[derive(Debug, Clone, Default)]
pub struct FaultHandle(Arc<Faults>);

#[derive(Debug, Default)]
struct Faults {
    now: Mutex<WireFaults>,
    /// True while any fault is set: a request to a server without faults (every request of a
    /// benchmark) does not take the lock.
    armed: AtomicBool,
}

impl FaultHandle {
    /// Replace the faults.
    pub fn set(&self, faults: WireFaults) {
        let mut now = self.lock();
        self.0.armed.store(!faults.is_clear(), Ordering::Release);
        *now = faults;
    }

    /// Clear every fault.
    pub fn clear(&self) {
        self.set(WireFaults::default());
    }

    /// The faults now.
    pub fn get(&self) -> WireFaults {
        self.lock().clone()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, WireFaults> {
        self.0.now.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The faults that apply to one request to `unit`, counting it against `remaining`.
    fn take_for(&self, unit: u8) -> WireFaults {
        if !self.0.armed.load(Ordering::Acquire) {
            return WireFaults::default();
        }
        let mut f = self.lock();
        if f.is_clear() || f.unit.is_some_and(|u| u != unit) {
            return WireFaults::default();
        }
        let applied = f.clone();
        if let Some(n) = f.remaining.as_mut() {
            *n = n.saturating_sub(1);
            if *n == 0 {
                *f = WireFaults::default();
                self.0.armed.store(false, Ordering::Release);
            }
        }
        applied
    }

    fn link_down(&self) -> bool {
        self.0.armed.load(Ordering::Acquire) && self.lock().link_down
    }
}

/// Answer one request PDU (function code first) for a unit: the response PDU, or `None` when
/// the unit does not exist (an RTU device that is not there does not answer).
pub fn answer_pdu(devices: &SimDevices, unit: u8, pdu: &[u8]) -> Option<Vec<u8>> {
    let mut out = Vec::new();
    answer_pdu_into(devices, unit, pdu, &mut out).then_some(out)
}

/// [`answer_pdu`], appending the response PDU to `out` (the servers build each frame in one
/// buffer they keep): false, with nothing appended, when the unit does not exist.
pub fn answer_pdu_into(devices: &SimDevices, unit: u8, pdu: &[u8], out: &mut Vec<u8>) -> bool {
    if !devices.has_unit(unit) {
        return false;
    }
    let Some(&function) = pdu.first() else {
        out.extend_from_slice(&[0x80, exception::ILLEGAL_FUNCTION]);
        return true;
    };
    let be =
        |k: usize| -> Option<u16> { Some(u16::from_be_bytes([*pdu.get(k)?, *pdu.get(k + 1)?])) };
    let mut refuse = |code: u8| {
        out.extend_from_slice(&[function | 0x80, code]);
        true
    };
    match function {
        3 | 4 => {
            let (Some(address), Some(quantity)) = (be(1), be(3)) else {
                return refuse(exception::ILLEGAL_DATA_VALUE);
            };
            let table = if function == 3 {
                Table::Holding
            } else {
                Table::Input
            };
            match devices.read(unit, table, address, quantity) {
                Ok(words) => {
                    out.extend_from_slice(&[function, (words.len() * 2) as u8]);
                    for w in words {
                        out.extend_from_slice(&w.to_be_bytes());
                    }
                    true
                }
                Err(code) => refuse(code),
            }
        }
        6 => {
            let (Some(address), Some(word)) = (be(1), be(3)) else {
                return refuse(exception::ILLEGAL_DATA_VALUE);
            };
            match devices.write(unit, address, &[word]) {
                Ok(()) => {
                    out.extend_from_slice(&pdu[..5]);
                    true
                }
                Err(code) => refuse(code),
            }
        }
        16 => {
            let (Some(address), Some(quantity), Some(&count)) = (be(1), be(3), pdu.get(5)) else {
                return refuse(exception::ILLEGAL_DATA_VALUE);
            };
            if usize::from(count) != usize::from(quantity) * 2
                || pdu.len() != 6 + usize::from(count)
                || quantity == 0
                || quantity > 123
            {
                return refuse(exception::ILLEGAL_DATA_VALUE);
            }
            let words: Vec<u16> = pdu[6..]
                .chunks_exact(2)
                .map(|c| u16::from_be_bytes([c[0], c[1]]))
                .collect();
            match devices.write(unit, address, &words) {
                Ok(()) => {
                    out.extend_from_slice(&pdu[..5]);
                    true
                }
                Err(code) => refuse(code),
            }
        }
        _ => refuse(exception::ILLEGAL_FUNCTION),
    }
}

/// Modbus RTU CRC-16 (polynomial 0xA001 reflected, initial 0xFFFF), sent low byte first: the
/// `crc` crate's catalogue entry, as tokio-modbus's own codec uses.
const MODBUS_CRC: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_MODBUS);

/// The Modbus RTU CRC-16 of `bytes`.
pub fn crc16(bytes: &[u8]) -> u16 {
    MODBUS_CRC.checksum(bytes)
}

#[cfg(test)]
mod crc_tests {
    /// The check value of the catalogue (CRC-16/MODBUS of "123456789") and a frame from the
    /// Modbus over serial line guide (read holding registers, unit 1, address 0, 1 register).
    #[test]
    fn the_crc_is_modbus_rtu_s() {
        assert_eq!(super::crc16(b"123456789"), 0x4B37);
        assert_eq!(
            super::crc16(&[0x01, 0x03, 0x00, 0x00, 0x00, 0x01]).to_le_bytes(),
            [0x84, 0x0A]
        );
    }
}

/// The answer to a request PDU with faults applied, appended to `out`: whether there is an
/// answer (nothing is appended when not), and the faults that applied.
async fn faulted_answer(
    devices: &SimDevices,
    faults: &FaultHandle,
    unit: u8,
    pdu: &[u8],
    out: &mut Vec<u8>,
) -> (bool, WireFaults) {
    let f = faults.take_for(unit);
    if f.delay_ms > 0 {
        tokio::time::sleep(Duration::from_millis(f.delay_ms)).await;
    }
    if f.link_down {
        return (false, f);
    }
    if let Some(code) = f.exception {
        let function = pdu.first().copied().unwrap_or(0);
        out.extend_from_slice(&[function | 0x80, code]);
        return (true, f);
    }
    // A dropped reply is lost on its way back: the device has acted on the request.
    let start = out.len();
    let answered = answer_pdu_into(devices, unit, pdu, out);
    if f.drop_replies {
        out.truncate(start);
        return (false, f);
    }
    (answered, f)
}

/// How a TCP server behaves, besides its faults. The default is a plain server.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TcpServerOptions {
    /// Keep each connection "always awake", as a device's firmware loop is: when it waits for
    /// the next request, spin on the socket for up to this long (µs) before parking (see
    /// [`crate::spin_stream`]). A request that comes within it is taken without a
    /// thread wake-up. **Cost**: a CPU core busy for up to this long after every answer, and
    /// the runtime thread's other tasks (other connections) held up as long. 0: off.
    pub busy_poll_us: u64,
}

/// Serve the devices on a TCP listener until the future is dropped, without faults.
pub async fn serve_tcp(listener: TcpListener, devices: SimDevices) -> std::io::Result<()> {
    serve_tcp_with_faults(listener, devices, FaultHandle::default()).await
}

/// Serve the devices on a TCP listener until the future is dropped, with settable faults.
pub async fn serve_tcp_with_faults(
    listener: TcpListener,
    devices: SimDevices,
    faults: FaultHandle,
) -> std::io::Result<()> {
    serve_tcp_with_options(listener, devices, faults, TcpServerOptions::default()).await
}

/// Serve the devices on a TCP listener until the future is dropped, with settable faults and
/// [`TcpServerOptions`].
pub async fn serve_tcp_with_options(
    listener: TcpListener,
    devices: SimDevices,
    faults: FaultHandle,
    options: TcpServerOptions,
) -> std::io::Result<()> {
    let busy_poll = Duration::from_micros(options.busy_poll_us);
    loop {
        let (stream, _) = listener.accept().await?;
        if faults.link_down() {
            drop(stream);
            continue;
        }
        let _ = stream.set_nodelay(true);
        let devices = devices.clone();
        let faults = faults.clone();
        tokio::spawn(async move {
            // A connection that cannot be set up is closed, as a device that is full would.
            if let Ok(stream) = SpinStream::new(stream, busy_poll) {
                let _ = serve_tcp_connection(stream, &devices, &faults).await;
            }
        });
    }
}

async fn serve_tcp_connection(
    stream: SpinStream,
    devices: &SimDevices,
    faults: &FaultHandle,
) -> std::io::Result<()> {
    // Header and PDU usually arrive together: one read for both.
    let mut reader = tokio::io::BufReader::new(stream);
    let mut header = [0u8; 7];
    let mut pdu = Vec::with_capacity(260);
    let mut frame = Vec::with_capacity(260);
    loop {
        reader.read_exact(&mut header).await?;
        let length = usize::from(u16::from_be_bytes([header[4], header[5]]));
        if !(2..=254).contains(&length) || header[2..4] != [0, 0] {
            // Not Modbus: a real server closes such a connection.
            return Ok(());
        }
        pdu.resize(length - 1, 0);
        reader.read_exact(&mut pdu).await?;
        if faults.link_down() {
            return Ok(());
        }
        let unit = header[6];
        // Transaction and protocol ids as asked, the length when it is known, the unit.
        frame.clear();
        frame.extend_from_slice(&header[..4]);
        frame.extend_from_slice(&[0, 0, unit]);
        let (answered, applied) = faulted_answer(devices, faults, unit, &pdu, &mut frame).await;
        if applied.link_down {
            return Ok(());
        }
        if !answered {
            if applied.drop_replies {
                continue;
            }
            // Over TCP a missing unit is the gateway's exception, not silence.
            frame.extend_from_slice(&[
                pdu.first().copied().unwrap_or(0) | 0x80,
                exception::GATEWAY_TARGET_FAILED,
            ]);
        }
        let length = (frame.len() - 6) as u16;
        frame[4..6].copy_from_slice(&length.to_be_bytes());
        reader.get_mut().write_all(&frame).await?;
    }
}

/// How long a request frame is, from its first bytes (unit, function, ...), or `None` if it
/// cannot be known yet. Only the functions the devices serve are framed; anything else is
/// line noise to be skipped.
fn rtu_request_len(buf: &[u8]) -> Option<Result<usize, ()>> {
    let function = *buf.get(1)?;
    match function {
        3 | 4 | 6 => Some(Ok(8)),
        16 => {
            let count = *buf.get(6)?;
            Some(Ok(9 + usize::from(count)))
        }
        _ => Some(Err(())),
    }
}

/// Serve the devices as RTU slaves on a byte stream (a serial port) until it closes.
pub async fn serve_rtu<T>(
    mut port: T,
    devices: SimDevices,
    faults: FaultHandle,
) -> std::io::Result<()>
where
    T: AsyncRead + AsyncWrite + Unpin,
{
    let mut buf: Vec<u8> = Vec::with_capacity(512);
    let mut chunk = [0u8; 256];
    let mut out: Vec<u8> = Vec::with_capacity(260);
    loop {
        // Take every complete frame in the buffer.
        loop {
            let len = match rtu_request_len(&buf) {
                None => break,
                Some(Err(())) => {
                    // Unknown function: drop a byte and look for the next frame start.
                    buf.remove(0);
                    continue;
                }
                Some(Ok(len)) => len,
            };
            if buf.len() < len {
                break;
            }
            let frame: Vec<u8> = buf.drain(..len).collect();
            let (body, crc) = frame.split_at(len - 2);
            if crc16(body).to_le_bytes() != [crc[0], crc[1]] {
                // A damaged request: a slave keeps silent, and the line resynchronises on
                // the master's timeout.
                buf.clear();
                continue;
            }
            let unit = body[0];
            if unit == 0 {
                // Broadcast: acted on, never answered.
                let _ = answer_pdu(&devices, unit, &body[1..]);
                continue;
            }
            out.clear();
            out.push(unit);
            let (answered, applied) =
                faulted_answer(&devices, &faults, unit, &body[1..], &mut out).await;
            if !answered {
                continue;
            }
            let mut crc = crc16(&out).to_le_bytes();
            if applied.corrupt_crc {
                crc[1] ^= 0xFF;
            }
            out.extend_from_slice(&crc);
            port.write_all(&out).await?;
            port.flush().await?;
        }
        let n = port.read(&mut chunk).await?;
        if n == 0 {
            return Ok(());
        }
        buf.extend_from_slice(&chunk[..n]);
    }
}

#[cfg(test)]
mod tests {
    use super::crc16;

    #[test]
    fn crc_matches_the_modbus_specification_example() {
        // Read 2 holding registers at 0 from unit 1: 01 03 00 00 00 02 C4 0B.
        assert_eq!(
            crc16(&[0x01, 0x03, 0x00, 0x00, 0x00, 0x02]).to_le_bytes(),
            [0xC4, 0x0B]
        );
    }
}
