//! Store ingest benchmark: realistic 3-load-cell samples through a `RunWriter` into a fresh
//! store, then read back. Prints figures; asserts nothing about time.
//!
//! `cargo bench --bench store_ingest` (`BIAX_BENCH_SAMPLES=N` to change the 1 000 000).
//! Goal: ≥ 200 000 samples/s ingest, so 1 kHz acquisition uses < 1 % of the store.

use std::time::Instant;

use biax::store::synthetic::{SampleGenerator, ScratchDir};
use biax::store::{RunStart, RunState, RunStop, SampleRange, Store, WriterConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let samples: u64 = match std::env::var("BIAX_BENCH_SAMPLES") {
        Ok(n) => n.parse()?,
        Err(_) => 1_000_000,
    };
    let dir = ScratchDir::new("bench-store")?;
    let store = Store::open(dir.path())?;

    // What the producer alone costs (it runs beside the writer thread in the ingest below).
    let mut generator = SampleGenerator::new(1);
    let t = Instant::now();
    let mut checksum = 0.0;
    for _ in 0..100_000 {
        checksum += generator.next_sample().derived.stress_x_pa;
    }
    let generate_per_s = 100_000.0 / t.elapsed().as_secs_f64();
    std::hint::black_box(checksum);

    // The codec alone: what the writer thread spends per batch before SQLite sees it.
    let mut generator = SampleGenerator::new(3);
    let batch: Vec<_> = (0..1000).map(|_| generator.next_sample()).collect();
    let mut encoder = biax::store::codec::Encoder::default();
    let mut blob = Vec::new();
    let t = Instant::now();
    for _ in 0..100 {
        encoder.encode(&batch, &mut blob);
    }
    let encode_per_s = 100_000.0 / t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mut decoded = 0u64;
    for _ in 0..100 {
        biax::store::codec::decode(&blob, |_| {
            decoded += 1;
            true
        })?;
    }
    let decode_per_s = decoded as f64 / t.elapsed().as_secs_f64();

    let start = RunStart {
        name: "bench".into(),
        operator: "bench".into(),
        tags: vec!["bench".into()],
        backend: "kinematic".into(),
        software_version: env!("CARGO_PKG_VERSION").into(),
        protocol: serde_json::json!(null),
        rig_description: serde_json::json!(null),
        calibration_ids: vec![],
        specimen: serde_json::json!({ "powder": "synthetic" }),
    };
    let mut generator = SampleGenerator::new(2);
    let t = Instant::now();
    let mut writer = store.begin_run(&start, WriterConfig::default())?;
    for _ in 0..samples {
        writer.push_blocking(generator.next_sample())?;
    }
    let stats = writer.finish(RunStop {
        state: RunState::Done,
        reason: "bench".into(),
        fault: None,
    })?;
    let ingest_s = t.elapsed().as_secs_f64();
    assert_eq!(stats.samples_stored, samples, "every sample must be stored");

    // Fold the WAL into the main file so the size on disk is the data's.
    {
        let conn = rusqlite::Connection::open(store.db_path())?;
        conn.query_row("PRAGMA wal_checkpoint(TRUNCATE)", [], |_| Ok(()))?;
    }
    let db_bytes = std::fs::metadata(store.db_path())?.len();

    let t = Instant::now();
    let mut read = 0u64;
    let mut last_sequence = 0;
    for sample in store.samples(writer.run(), SampleRange::ALL, 1)? {
        last_sequence = sample?.sequence;
        read += 1;
    }
    let read_s = t.elapsed().as_secs_f64();
    assert_eq!(read, samples);
    assert_eq!(last_sequence, samples - 1);

    let csv_rows = samples.min(200_000);
    let t = Instant::now();
    let range = SampleRange {
        to_sequence: Some(csv_rows - 1),
        ..SampleRange::ALL
    };
    let exported = store.write_csv(writer.run(), range, 1, std::io::sink())?;
    let csv_s = t.elapsed().as_secs_f64();
    assert_eq!(exported, csv_rows);

    println!("store ingest benchmark ({samples} samples, 3 load cells, 91 fields each)");
    println!(
        "  ingest:    {:>10.0} samples/s  ({ingest_s:.2} s; {} batches in {} commits)",
        samples as f64 / ingest_s,
        stats.batches_stored,
        stats.commits
    );
    println!(
        "  codec:     {encode_per_s:>10.0} samples/s encode, {decode_per_s:.0} decode (alone)"
    );
    println!("  producer:  {generate_per_s:>10.0} samples/s  (generating alone, for reference)");
    println!(
        "  on disk:   {:>10.1} MB        ({:.0} bytes/sample)",
        db_bytes as f64 / 1e6,
        db_bytes as f64 / samples as f64
    );
    println!(
        "  read back: {:>10.0} samples/s  ({read_s:.2} s, decoded and checked)",
        samples as f64 / read_s
    );
    println!(
        "  CSV:       {:>10.0} rows/s     ({csv_rows} rows to a sink)",
        csv_rows as f64 / csv_s
    );
    println!(
        "  1 kHz acquisition uses {:.2} % of the ingest rate",
        100.0 * 1000.0 / (samples as f64 / ingest_s)
    );
    Ok(())
}
