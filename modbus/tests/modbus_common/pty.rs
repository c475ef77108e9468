//! A socat pty pair for the RTU tests (shared by the hardware tests, the bench and the daemon's
//! integration tests, which include this file by path).

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};

/// A socat pty pair; killed on drop.
#[derive(Debug)]
pub struct PtyPair {
    child: Child,
    pub a: PathBuf,
    pub b: PathBuf,
}

impl PtyPair {
    pub fn new(tag: &str) -> PtyPair {
        let dir = std::env::temp_dir();
        let n = format!(
            "{}-{}-{tag}",
            std::process::id(),
            std::thread::current()
                .name()
                .unwrap_or("t")
                .replace("::", "-")
        );
        let a = dir.join(format!("biax-pty-{n}-a"));
        let b = dir.join(format!("biax-pty-{n}-b"));
        let _ = std::fs::remove_file(&a);
        let _ = std::fs::remove_file(&b);
        // Dropping the pair (also on the panic below) kills and reaps socat.
        let pair = PtyPair {
            child: Command::new("socat")
                .arg(format!("pty,raw,echo=0,link={}", a.display()))
                .arg(format!("pty,raw,echo=0,link={}", b.display()))
                .stderr(Stdio::null())
                .spawn()
                .expect("socat is installed by scripts/test-all (apt-get install socat)"),
            a,
            b,
        };
        // socat makes the links once both ptys are open; wait for them (bounded).
        for _ in 0..500 {
            if pair.a.exists() && pair.b.exists() {
                return pair;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        panic!(
            "socat made no pty pair at {} and {}",
            pair.a.display(),
            pair.b.display()
        );
    }
}

impl Drop for PtyPair {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
