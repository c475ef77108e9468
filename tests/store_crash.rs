//! `kill -9` in the middle of a run: the store loses at most the last commit interval, and
//! the next open marks the run interrupted with every committed sample readable.
//!
//! The test re-executes its own binary as the writer (selected by an environment variable),
//! so the child dies exactly as a daemon would under SIGKILL: no destructors, no flush.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use biax::store::synthetic::{SampleGenerator, ScratchDir};
use biax::store::{RunStart, RunState, SampleRange, Store, WriterConfig};

/// Set in the child: the data directory to write to.
const CHILD_ENV: &str = "BIAX_STORE_CRASH_CHILD_DIR";
const TEST_NAME: &str = "kill_9_mid_run_loses_under_a_second_and_the_run_is_interrupted";
const SEED: u64 = 42;
/// Starts each report line of the child.
const MARK: &str = "@store-crash@ ";
/// One second of samples at the 1 kHz the child acquires at.
const ONE_SECOND_OF_SAMPLES: u64 = 1000;

#[test]
fn kill_9_mid_run_loses_under_a_second_and_the_run_is_interrupted() {
    if let Ok(dir) = std::env::var(CHILD_ENV) {
        child(Path::new(&dir));
        return;
    }
    let dir = ScratchDir::new("crash").expect("scratch dir");
    let exe = std::env::current_exe().expect("test binary path");
    let mut child = Command::new(exe)
        .args(["--exact", TEST_NAME, "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, dir.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("child starts");
    let stdout = child.stdout.take().expect("piped stdout");
    let (lines, reports) = mpsc::channel::<String>();
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if lines.send(line).is_err() {
                break;
            }
        }
    });

    // Wait for the run to start, let it acquire ~1.5 s, then SIGKILL it.
    let mut seen = Reports::default();
    let give_up = Instant::now() + Duration::from_secs(10);
    while seen.run_id.is_none() && Instant::now() < give_up {
        if let Ok(line) = reports.recv_timeout(Duration::from_millis(100)) {
            seen.note(&line);
        }
    }
    let run_id = seen.run_id.expect("the child reported its run");
    let kill_at = Instant::now() + Duration::from_millis(1500);
    while let Some(left) = kill_at.checked_duration_since(Instant::now()) {
        if let Ok(line) = reports.recv_timeout(left) {
            seen.note(&line);
        }
    }
    child.kill().expect("SIGKILL");
    child.wait().expect("child reaped");
    reader.join().expect("reader thread");
    // Lines written before the kill still count.
    while let Ok(line) = reports.try_recv() {
        seen.note(&line);
    }
    let (last_committed, last_pushed) = (seen.committed, seen.pushed);
    assert!(last_committed > 0, "the child never reported a commit");
    // A sanity bound only: on a loaded machine the child may fall behind real time.
    assert!(
        last_pushed >= 300,
        "the child pushed only {last_pushed} samples in 1.5 s"
    );

    let store = Store::open(dir.path()).expect("reopens after the crash");
    let run = biax::store::RunId(run_id);
    assert_eq!(store.interrupted_at_open(), [run]);
    let record = store.get_run(run).expect("run readable");
    assert_eq!(record.state, RunState::Interrupted);
    let samples: Vec<_> = store
        .samples(run, SampleRange::ALL, 1)
        .expect("reader")
        .collect::<Result<_, _>>()
        .expect("samples decode");
    let stored = samples.len() as u64;
    assert_eq!(stored, record.sample_count);
    assert!(
        stored >= last_committed,
        "{stored} stored, but the child saw {last_committed} committed"
    );
    assert!(
        stored + ONE_SECOND_OF_SAMPLES >= last_pushed,
        "{stored} stored of at least {last_pushed} pushed: more than a second lost"
    );
    // Exactly the samples the child made, in order, without gaps.
    let mut generator = SampleGenerator::new(SEED);
    for sample in &samples {
        assert!(
            *sample == generator.next_sample(),
            "sample {} differs",
            sample.sequence
        );
    }
    eprintln!(
        "kill -9: {last_pushed}+ pushed, {last_committed} reported committed, {stored} stored"
    );
}

/// What the child has reported so far.
#[derive(Debug, Default)]
struct Reports {
    run_id: Option<i64>,
    /// The last `samples_stored` the child saw after a commit.
    committed: u64,
    /// The most samples the child said it had pushed.
    pushed: u64,
}

impl Reports {
    fn note(&mut self, line: &str) {
        // libtest may have printed `test NAME ... ` on the same line before the first report.
        let Some((_, report)) = line.split_once(MARK) else {
            return;
        };
        let number = |word: &str| word.parse::<u64>().unwrap_or(0);
        match report.split_whitespace().collect::<Vec<_>>().as_slice() {
            ["started", id] => self.run_id = id.parse().ok(),
            ["committed", stored, "pushed", pushed] => {
                self.committed = self.committed.max(number(stored));
                self.pushed = self.pushed.max(number(pushed));
            }
            ["pushed", pushed] => self.pushed = self.pushed.max(number(pushed)),
            _ => {}
        }
    }
}

/// The writer process: acquires at 1 kHz in real time until killed (or 20 s pass).
fn child(dir: &Path) {
    let store = Store::open(dir).expect("child opens the store");
    let start = RunStart {
        name: "crash".into(),
        operator: "test".into(),
        tags: vec![],
        backend: "kinematic".into(),
        software_version: env!("CARGO_PKG_VERSION").into(),
        protocol: serde_json::json!(null),
        rig_description: serde_json::json!(null),
        calibration_ids: vec![],
        specimen: serde_json::json!({ "powder": "cip" }),
    };
    let writer = store
        .begin_run(&start, WriterConfig::default())
        .expect("child begins the run");
    let mut out = std::io::stdout().lock();
    let report = |out: &mut std::io::StdoutLock<'_>, line: String| {
        // A closed pipe means the parent is gone: nothing to report to.
        let _ = writeln!(out, "{MARK}{line}").and_then(|()| out.flush());
    };
    report(&mut out, format!("started {}", writer.run()));
    let mut generator = SampleGenerator::new(SEED);
    let begin = Instant::now();
    let mut committed = 0;
    for k in 0u64..20_000 {
        let due = begin + Duration::from_millis(k);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        writer.push(generator.next_sample()).expect("child push");
        let pushed = k + 1;
        let stored = writer.stats().samples_stored;
        if stored != committed {
            committed = stored;
            report(&mut out, format!("committed {stored} pushed {pushed}"));
        } else if pushed % 10 == 0 {
            report(&mut out, format!("pushed {pushed}"));
        }
    }
}
