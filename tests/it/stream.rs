//! The SSE stream: a fast client receives decimated samples and run events; a deliberately
//! slow client is told how many messages it missed — and neither the control loop nor the
//! fast client slows down.

use std::io::{BufRead, BufReader, Read, Write};
use std::time::{Duration, Instant};

use crate::common::{self, VIEWER};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slow_client_gets_dropped_counts_and_slows_nobody() {
    let mut cfg = common::config("stream-slow");
    cfg.stream_capacity = 64;
    cfg.control_rate_hz = Some(500.0);
    let d = common::start_with(cfg).await;
    let addr = d.local_addr;
    let snap = d.control.snapshot.clone();
    tokio::task::spawn_blocking(move || {
        // The slow client: a tiny receive buffer, and it does not read for 3 s.
        let sock = socket2_like_connect(addr);
        let mut slow = sock;
        write!(slow, "GET /api/v1/stream?rate_hz=1000 HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {VIEWER}\r\n\r\n").unwrap();
        // The fast client reads for the same 3 s.
        let fast = common::agent()
            .get(format!("http://{addr}/api/v1/stream?rate_hz=50"))
            .header("Authorization", format!("Bearer {VIEWER}"))
            .call()
            .unwrap();
        assert_eq!(fast.status().as_u16(), 200);
        let mut lines = BufReader::new(fast.into_body().into_reader()).lines();
        let ticks0 = snap.borrow().ticks;
        let t0 = Instant::now();
        let mut fast_samples = 0;
        while t0.elapsed() < Duration::from_secs(3) {
            let line = lines.next().unwrap().unwrap();
            if line == "event: sample" {
                fast_samples += 1;
            }
        }
        let ticks = snap.borrow().ticks - ticks0;
        let elapsed = t0.elapsed().as_secs_f64();
        // The loop was not held up by the slow client (it would stop dead if a send waited on
        // it), and the fast client kept receiving. Loose bounds: this checks blocking, not speed
        // (the benchmark measures speed), on a machine that may be busy with other tests.
        assert!(ticks as f64 > 0.5 * 500.0 * elapsed, "loop held up: {ticks} ticks in {elapsed} s");
        assert!(fast_samples as f64 > 0.5 * 50.0 * 3.0, "fast client starved: {fast_samples}");
        // Now the slow client reads: it must find a `dropped` message with a count.
        slow.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let mut buf = Vec::new();
        let mut chunk = [0u8; 65536];
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut found = None;
        while Instant::now() < deadline && found.is_none() {
            let n = slow.read(&mut chunk).unwrap();
            if n == 0 {
                break;
            }
            buf.extend_from_slice(&chunk[..n]);
            let text = String::from_utf8_lossy(&buf);
            if let Some(i) = text.find("event: dropped\ndata: ") {
                let rest = &text[i + "event: dropped\ndata: ".len()..];
                if let Some(end) = rest.find('\n') {
                    found = Some(rest[..end].to_string());
                }
            }
        }
        let dropped = found.expect("the slow client never got a `dropped` message");
        let v: serde_json::Value = serde_json::from_str(&dropped).unwrap();
        assert!(v["dropped"].as_u64().unwrap() > 0, "{dropped}");
    })
    .await
    .unwrap();
    let text = d.metrics.render();
    assert!(
        !text.contains("biax_stream_dropped_total 0\n"),
        "drops counted: {text}"
    );
    d.shutdown().await.unwrap();
}

/// A TCP connection with a small receive buffer, so a client that does not read fills up fast.
fn socket2_like_connect(addr: std::net::SocketAddr) -> std::net::TcpStream {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let s = tokio::net::TcpSocket::new_v4().unwrap();
        s.set_recv_buffer_size(4096).unwrap();
        s.connect(addr).await.unwrap().into_std().unwrap()
    })
    .tap_blocking()
}

trait TapBlocking {
    fn tap_blocking(self) -> Self;
}

impl TapBlocking for std::net::TcpStream {
    fn tap_blocking(self) -> Self {
        self.set_nonblocking(false).unwrap();
        self
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_stream_needs_a_token_and_checks_its_rate() {
    let d = common::start("stream-auth").await;
    let base = format!("http://{}", d.local_addr);
    tokio::task::spawn_blocking(move || {
        let (s, _) = common::call("GET", &format!("{base}/api/v1/stream"), None, None);
        assert_eq!(s, 401);
        let (s, b) = common::call(
            "GET",
            &format!("{base}/api/v1/stream?rate_hz=0"),
            Some(VIEWER),
            None,
        );
        assert_eq!(s, 400, "{b}");
        // EventSource cannot send headers: the token may come in the query.
        let resp = common::agent()
            .get(format!("{base}/api/v1/stream?access_token={VIEWER}"))
            .call()
            .unwrap();
        assert_eq!(resp.status().as_u16(), 200);
        let mut lines = BufReader::new(resp.into_body().into_reader()).lines();
        assert_eq!(lines.next().unwrap().unwrap(), "event: hello");
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}

/// The dashboard URL-encodes the token it puts in the stream's query: a token with `+`, `/`,
/// `%` or `=` must be decoded before it is looked up.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_query_token_is_percent_decoded() {
    const ODD: &str = "viewer+with/odd%chars=0001";
    let mut cfg = common::config("stream-odd-token");
    cfg.tokens.push(biax::config::TokenConfig {
        name: "odd".into(),
        token: ODD.into(),
        role: biax::auth::Role::Viewer,
    });
    let d = common::start_with(cfg).await;
    let base = format!("http://{}", d.local_addr);
    tokio::task::spawn_blocking(move || {
        // As the dashboard's encodeURIComponent sends it.
        let encoded = "viewer%2Bwith%2Fodd%25chars%3D0001";
        let resp = common::agent()
            .get(format!(
                "{base}/api/v1/stream?rate_hz=5&access_token={encoded}"
            ))
            .call()
            .unwrap();
        assert_eq!(resp.status().as_u16(), 200);
        let mut lines = BufReader::new(resp.into_body().into_reader()).lines();
        assert_eq!(lines.next().unwrap().unwrap(), "event: hello");
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}
