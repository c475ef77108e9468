//! Tests of the store as a whole, on real SQLite files in scratch directories.

use std::time::{Duration, Instant};

use biax_rig::types::Sample;
use serde_json::json;

use super::synthetic::{SampleGenerator, ScratchDir};
use super::*;

fn open_scratch(label: &str) -> (ScratchDir, Store) {
    let dir = ScratchDir::new(label).expect("scratch dir");
    let store = Store::open(dir.path()).expect("store opens");
    (dir, store)
}

fn start(name: &str, tags: &[&str], powder: &str) -> RunStart {
    RunStart {
        name: name.into(),
        operator: "ada".into(),
        tags: tags.iter().map(|t| t.to_string()).collect(),
        backend: "kinematic".into(),
        software_version: "0.1.0".into(),
        protocol: json!({ "steps": [{ "compact_x": { "stress_pa": 5000 } }] }),
        rig_description: json!({ "name": "braunschweig", "plates": 4 }),
        calibration_ids: vec!["lc1-2026-11-30".into(), "lc2-2026-11-30".into()],
        specimen: json!({ "powder": powder, "mass_kg": 0.8, "preparation": ["sieved", "poured"] }),
    }
}

fn samples(n: usize, seed: u64) -> Vec<Sample> {
    let mut generator = SampleGenerator::new(seed);
    (0..n).map(|_| generator.next_sample()).collect()
}

fn quick() -> WriterConfig {
    WriterConfig {
        commit_interval: Duration::from_millis(20),
        max_batch_samples: 100,
        ..WriterConfig::default()
    }
}

fn done() -> RunStop {
    RunStop {
        state: RunState::Done,
        reason: "protocol complete".into(),
        fault: None,
    }
}

fn read_all(store: &Store, run: RunId, range: SampleRange, every: u64) -> Vec<Sample> {
    store
        .samples(run, range, every)
        .expect("reader")
        .collect::<Result<Vec<_>>>()
        .expect("samples decode")
}

/// Writes `data` through a writer and finishes the run as done.
fn write_run(store: &Store, name: &str, data: &[Sample]) -> RunId {
    let mut writer = store
        .begin_run(&start(name, &[], "glass beads"), quick())
        .expect("begins");
    for sample in data {
        writer.push_blocking(sample.clone()).expect("push");
    }
    writer.finish(done()).expect("finish");
    writer.run()
}

#[test]
fn handles_can_be_shared_and_moved_between_threads() {
    fn send_sync<T: Send + Sync + Clone + 'static>() {}
    fn send<T: Send + 'static>() {}
    send_sync::<Store>();
    send::<RunWriter>();
    send::<SampleReader>();
    send::<StoreError>();
}

#[test]
fn samples_round_trip_field_for_field_with_ranges_and_decimation() {
    let (_dir, store) = open_scratch("roundtrip");
    let data = samples(2503, 11);
    let run = write_run(&store, "roundtrip", &data);

    let record = store.get_run(run).expect("record");
    assert_eq!(record.state, RunState::Done);
    assert_eq!(record.sample_count, 2503);
    assert_eq!(record.first_sequence, Some(0));
    assert_eq!(record.last_sequence, Some(2502));
    assert_eq!(record.last_sample_time_s, Some(data[2502].time_s));
    assert_eq!(
        record.stop.as_ref().map(|s| s.reason.as_str()),
        Some("protocol complete")
    );

    let all = read_all(&store, run, SampleRange::ALL, 1);
    assert_eq!(all.len(), data.len());
    assert!(all == data, "samples differ after the round trip");

    // Inclusive time bounds that fall inside batches (batches hold 100 samples).
    let range = SampleRange::time(Some(data[250].time_s), Some(data[1999].time_s));
    let window = read_all(&store, run, range, 1);
    assert_eq!(window.len(), 1750);
    assert_eq!(window[0], data[250]);
    assert_eq!(window[1749], data[1999]);

    // Every 7th of those, counted from the first in range.
    let decimated = read_all(&store, run, range, 7);
    assert_eq!(decimated.len(), 250);
    assert_eq!(decimated[1].sequence, 257);
    assert_eq!(decimated[249].sequence, 250 + 7 * 249);

    // Sequence bounds, a single sample, the very last one, and an empty range.
    let one = SampleRange {
        from_sequence: Some(100),
        to_sequence: Some(100),
        ..SampleRange::ALL
    };
    assert_eq!(read_all(&store, run, one, 1), vec![data[100].clone()]);
    let last = SampleRange {
        from_sequence: Some(2502),
        ..SampleRange::ALL
    };
    assert_eq!(read_all(&store, run, last, 1), vec![data[2502].clone()]);
    // Times relative to the run's first sample (the generator starts at 0 s, so shift it).
    let mut shifted = samples(300, 11);
    for sample in &mut shifted {
        sample.time_s += 1000.0;
    }
    let shifted_run = write_run(&store, "shifted", &shifted);
    let shifted_record = store.get_run(shifted_run).expect("record");
    let relative = SampleRange::since_run_start(&shifted_record, Some(0.0995), Some(0.2005));
    let window = read_all(&store, shifted_run, relative, 1);
    assert_eq!(window.first().map(|s| s.sequence), Some(100));
    assert_eq!(window.last().map(|s| s.sequence), Some(200));

    let before = SampleRange::time(None, Some(-1.0));
    assert!(read_all(&store, run, before, 1).is_empty());
    let after = SampleRange::time(Some(1e9), None);
    assert!(read_all(&store, run, after, 1).is_empty());

    let visited = store
        .for_each_sample(run, SampleRange::ALL, 1000, |_| Ok::<(), StoreError>(()))
        .expect("visits");
    assert_eq!(visited, 3);
    assert!(matches!(
        store.samples(run, SampleRange::ALL, 0),
        Err(StoreError::InvalidArgument(_))
    ));
    assert!(matches!(
        store.samples(RunId(999), SampleRange::ALL, 1),
        Err(StoreError::NotFound(RunId(999)))
    ));
}

#[test]
fn events_are_kept_in_order_with_the_stop() {
    let (_dir, store) = open_scratch("events");
    let mut writer = store
        .begin_run(&start("events", &[], "cip"), quick())
        .expect("begins");
    let data = samples(30, 3);
    for (i, sample) in data.iter().enumerate() {
        writer.push(sample.clone()).expect("push");
        if i % 10 == 0 {
            let event = RunEvent::now(
                sample.time_s,
                "step",
                format!("step {i}"),
                json!({ "i": i }),
            );
            writer.push_event(event).expect("event");
        }
    }
    let stats = writer
        .finish(RunStop {
            state: RunState::Faulted,
            reason: "plate x+ stalled".into(),
            fault: Some("drive fault 0x21".into()),
        })
        .expect("finish");
    assert_eq!(stats.samples_stored, 30);
    assert_eq!(stats.events_stored, 3);
    assert_eq!(stats.error, None);
    let events = store.events(writer.run()).expect("events");
    let messages: Vec<&str> = events.iter().map(|e| e.message.as_str()).collect();
    assert_eq!(messages, ["step 0", "step 10", "step 20"]);
    assert_eq!(events[2].data, json!({ "i": 20 }));
    let record = store.get_run(writer.run()).expect("record");
    assert_eq!(record.state, RunState::Faulted);
    let stop = record.stop.expect("stop");
    assert_eq!(stop.fault.as_deref(), Some("drive fault 0x21"));
    assert!(record.started_at.is_some() && record.stopped_at.is_some());
    // Finished: no more samples.
    assert!(matches!(
        writer.push(data[0].clone()),
        Err(StoreError::WriterFailed { .. })
    ));
}

#[test]
fn open_marks_unfinished_runs_interrupted_and_keeps_their_samples() {
    let dir = ScratchDir::new("interrupted").expect("dir");
    let data = samples(500, 5);
    let (queued, dropped, done_run) = {
        let store = Store::open(dir.path()).expect("opens");
        let queued = store
            .create_run(&start("never started", &[], "cip"))
            .expect("run");
        let done_run = write_run(&store, "finished", &data[..10]);
        // A run task that panics drops its writer: the thread flushes and closes the run.
        let writer = store
            .begin_run(&start("dropped", &[], "cip"), quick())
            .expect("begins");
        for sample in &data {
            writer.push(sample.clone()).expect("push");
        }
        let dropped = writer.run();
        drop(writer);
        (queued, dropped, done_run)
    };
    let store = Store::open(dir.path()).expect("reopens");
    assert_eq!(store.interrupted_at_open(), [queued]);
    let record = store.get_run(queued).expect("record");
    assert_eq!(record.state, RunState::Interrupted);
    assert_eq!(record.stop.expect("stop").reason, INTERRUPTED_REASON);
    assert_eq!(store.events(queued).expect("events")[0].kind, "interrupted");

    let record = store.get_run(dropped).expect("record");
    assert_eq!(record.state, RunState::Interrupted);
    assert!(record.stop.expect("stop").reason.contains("dropped"));
    assert_eq!(record.sample_count, 500);
    assert!(read_all(&store, dropped, SampleRange::ALL, 1) == data);
    assert_eq!(store.run_state(done_run).expect("state"), RunState::Done);
    // A third open finds nothing left to recover.
    drop(store);
    assert!(
        Store::open(dir.path())
            .expect("opens")
            .interrupted_at_open()
            .is_empty()
    );
}

#[test]
fn an_old_database_is_migrated_and_a_newer_one_refused() {
    let dir = ScratchDir::new("migrate").expect("dir");
    let path = dir.path().join(DB_FILE_NAME);
    {
        let mut conn = rusqlite::Connection::open(&path).expect("raw open");
        schema::migrate_to(&mut conn, 1).expect("v1");
        assert_eq!(schema::version(&conn).expect("version"), 1);
        let doc = serde_json::to_string(&start("from v1", &[], "cip")).expect("json");
        conn.execute(
            "INSERT INTO runs (name, operator, backend, state, created_at, start_doc, stop_reason) \
             VALUES ('from v1', 'ada', 'kinematic', 'done', '2026-01-01T00:00:00.000000Z', ?1, 'ok')",
            [doc],
        )
        .expect("insert");
    }
    let store = Store::open(dir.path()).expect("migrates");
    let conn = rusqlite::Connection::open(&path).expect("raw open");
    assert_eq!(
        schema::version(&conn).expect("version"),
        schema::LATEST_VERSION
    );
    assert_eq!(schema::LATEST_VERSION, 4);
    let indexes: i64 = conn
        .query_row(
            "SELECT count(*) FROM sqlite_master WHERE type = 'index' \
             AND name IN ('sample_batches_by_time', 'sample_batches_by_sequence')",
            [],
            |row| row.get(0),
        )
        .expect("schema readable");
    assert_eq!(indexes, 2, "the indexes of versions 3 and 4 exist");
    let old = store.get_run(RunId(1)).expect("old run readable");
    assert_eq!(old.start.name, "from v1");
    assert!(!old.deleted);
    // The tables of later versions exist and work.
    store
        .soft_delete(RunId(1), "ada", "test")
        .expect("v3 columns exist");
    assert_eq!(store.audit_list(10, 0).expect("v2 table").total, 1);
    drop(store);

    let future = schema::LATEST_VERSION + 1;
    conn.pragma_update(None, "user_version", future)
        .expect("bump");
    drop(conn);
    let error = Store::open(dir.path()).expect_err("refused");
    assert!(matches!(error, StoreError::SchemaTooNew { found, .. } if found == future));
    let message = error.to_string();
    assert!(
        message.contains(&format!("schema version {future}")),
        "{message}"
    );
    assert!(message.contains("upgrade biax"), "{message}");
    assert!(message.contains(DB_FILE_NAME), "{message}");
    assert!(matches!(
        Store::open_read_only(dir.path()),
        Err(StoreError::SchemaTooNew { .. })
    ));
}

#[test]
fn a_full_disk_is_reported_naming_the_run_and_committed_samples_survive() {
    let (dir, store) = open_scratch("diskfull");
    let data = samples(60_000, 9);
    let config = WriterConfig {
        // About 30 pages of 16 KiB: room for a few thousand samples.
        test_disk_limit_extra_pages: Some(30),
        ..quick()
    };
    let mut writer = store
        .begin_run(&start("full", &[], "cip"), config)
        .expect("begins");
    let run = writer.run();
    // Paced like acquisition, so several commits succeed before the limit is reached.
    let mut failure = None;
    'pushing: for chunk in data.chunks(200) {
        for sample in chunk {
            if let Err(e) = writer.push(sample.clone()) {
                failure = Some(e);
                break 'pushing;
            }
        }
        std::thread::sleep(Duration::from_millis(30));
    }
    let failure = failure.expect("the disk filled up");
    assert!(failure.is_disk_full(), "{failure}");
    let message = failure.to_string();
    assert!(message.contains(&format!("run {run}")), "{message}");
    assert!(message.contains("disk full"), "{message}");
    assert!(writer.error().is_some_and(|e| e.is_disk_full()));
    let stored_before = writer.stats().samples_stored;
    assert!(
        stored_before > 100,
        "only {stored_before} stored before the disk filled"
    );

    let stats = writer
        .finish(RunStop {
            state: RunState::Faulted,
            reason: "store: disk full".into(),
            fault: Some(message.clone()),
        })
        .expect("the stop is recorded even so");
    assert!(stats.disk_full);
    assert!(stats.samples_unsaved > 0);
    assert_eq!(
        stats.samples_stored + stats.samples_unsaved,
        stats.samples_pushed
    );

    drop(store);
    let store = Store::open(dir.path()).expect("reopens");
    let record = store.get_run(run).expect("record");
    assert_eq!(record.state, RunState::Faulted);
    assert!(
        record
            .stop
            .expect("stop")
            .reason
            .contains("could not be stored")
    );
    assert_eq!(record.sample_count, stats.samples_stored);
    let back = read_all(&store, run, SampleRange::ALL, 1);
    assert_eq!(back.len() as u64, stats.samples_stored);
    assert!(back[..] == data[..back.len()], "committed samples changed");
}

#[test]
fn a_full_queue_refuses_the_sample_and_loses_nothing_accepted() {
    let (_dir, store) = open_scratch("queue");
    let config = WriterConfig {
        queue_capacity: 4,
        ..quick()
    };
    let mut writer = store
        .begin_run(&start("queue", &[], "cip"), config)
        .expect("begins");
    writer.pause_for_tests(true);
    let data = samples(20, 1);
    let mut accepted = 0;
    let mut refusal = None;
    for sample in &data {
        match writer.push(sample.clone()) {
            Ok(()) => accepted += 1,
            Err(e) => {
                refusal = Some(e);
                break;
            }
        }
    }
    let refusal = refusal.expect("the queue filled");
    assert!(
        matches!(refusal, StoreError::QueueFull { capacity: 4, .. }),
        "{refusal}"
    );
    assert!(refusal.to_string().contains("must stop"));
    // 4 queued, plus at most one the thread took before it saw the pause.
    assert!((4..=5).contains(&accepted), "{accepted} accepted");
    assert_eq!(writer.stats().samples_pushed, accepted as u64);
    writer.pause_for_tests(false);
    let stats = writer.finish(done()).expect("finish");
    assert_eq!(stats.samples_stored, accepted as u64);
    let back = read_all(&store, writer.run(), SampleRange::ALL, 1);
    assert!(back[..] == data[..accepted]);
}

#[test]
fn runs_filter_by_state_tag_specimen_and_date_and_paginate() {
    let (_dir, store) = open_scratch("list");
    let mut ids = Vec::new();
    for (i, (tags, powder)) in [
        (vec!["cip", "history"], "Carbonyl iron CIP-HS"),
        (vec!["cip"], "carbonyl iron"),
        (vec![], "glass beads 100%"),
        (vec!["history"], "limestone"),
        (vec![], "Carbonyl iron"),
        (vec!["cip"], "glass beads"),
        (vec![], "limestone"),
    ]
    .into_iter()
    .enumerate()
    {
        let id = store
            .create_run(&start(&format!("run {i}"), &tags, powder))
            .expect("run");
        ids.push(id);
    }
    // Two done, one aborted, the rest queued.
    for (i, state) in [
        (0, RunState::Done),
        (3, RunState::Done),
        (5, RunState::Aborted),
    ] {
        let stop = RunStop {
            state,
            reason: "test".into(),
            fault: None,
        };
        store.stop_run(ids[i], &stop).expect("stop");
    }
    let list = |filter: RunFilter| store.list_runs(&filter).expect("lists");
    let names = |page: &Page<RunSummary>| page.items.iter().map(|r| r.id).collect::<Vec<_>>();

    let everything = list(RunFilter::default());
    assert_eq!(everything.total, 7);
    assert_eq!(
        names(&everything),
        ids.iter().rev().copied().collect::<Vec<_>>()
    );

    let done_runs = list(RunFilter {
        state: Some(RunState::Done),
        ..RunFilter::default()
    });
    assert_eq!(names(&done_runs), [ids[3], ids[0]]);
    let cip = list(RunFilter {
        tag: Some("cip".into()),
        ..RunFilter::default()
    });
    assert_eq!(names(&cip), [ids[5], ids[1], ids[0]]);
    assert_eq!(cip.items[2].tags, ["cip", "history"]);
    let carbonyl = list(RunFilter {
        specimen: Some("CARBONYL".into()),
        ..RunFilter::default()
    });
    assert_eq!(names(&carbonyl), [ids[4], ids[1], ids[0]]);
    assert_eq!(
        carbonyl.items[0].specimen_powder.as_deref(),
        Some("Carbonyl iron")
    );
    // LIKE wildcards in the search text are literal.
    let percent = list(RunFilter {
        specimen: Some("100%".into()),
        ..RunFilter::default()
    });
    assert_eq!(names(&percent), [ids[2]]);
    let underscore = list(RunFilter {
        specimen: Some("_".into()),
        ..RunFilter::default()
    });
    assert!(underscore.items.is_empty());
    let combined = list(RunFilter {
        tag: Some("cip".into()),
        state: Some(RunState::Queued),
        specimen: Some("iron".into()),
        ..RunFilter::default()
    });
    assert_eq!(names(&combined), [ids[1]]);

    let hour = chrono::Duration::hours(1);
    let now = chrono::Utc::now();
    let future = list(RunFilter {
        created_from: Some(now + hour),
        ..RunFilter::default()
    });
    assert_eq!(future.total, 0);
    let past = list(RunFilter {
        created_from: Some(now - hour),
        created_to: Some(now + hour),
        ..RunFilter::default()
    });
    assert_eq!(past.total, 7);

    let mut offset = 0;
    let mut pages = Vec::new();
    loop {
        let page = list(RunFilter {
            limit: 3,
            offset,
            ..RunFilter::default()
        });
        assert_eq!(page.total, 7);
        pages.push(page.items.len());
        match page.next_offset {
            Some(next) => offset = next,
            None => break,
        }
    }
    assert_eq!(pages, [3, 3, 1]);
}

#[test]
fn soft_delete_hides_keeps_data_and_audits_every_attempt() {
    let (_dir, store) = open_scratch("delete");
    let data = samples(50, 2);
    let run = write_run(&store, "to delete", &data);
    let live = store
        .begin_run(&start("live", &[], "cip"), quick())
        .expect("begins");

    store
        .soft_delete(run, "admin", "duplicate run")
        .expect("deletes");
    let listed = store.list_runs(&RunFilter::default()).expect("lists");
    assert_eq!(
        listed.items.iter().map(|r| r.id).collect::<Vec<_>>(),
        [live.run()]
    );
    let with_deleted = store
        .list_runs(&RunFilter {
            include_deleted: true,
            ..RunFilter::default()
        })
        .expect("lists");
    assert_eq!(with_deleted.total, 2);
    assert!(with_deleted.items[1].deleted);
    let record = store.get_run(run).expect("still readable");
    let deletion = record.deletion.expect("deletion recorded");
    assert_eq!(
        (deletion.by.as_str(), deletion.reason.as_str()),
        ("admin", "duplicate run")
    );
    assert_eq!(read_all(&store, run, SampleRange::ALL, 1).len(), 50);

    assert!(store.soft_delete(run, "admin", "again").is_err());
    assert!(matches!(
        store.soft_delete(live.run(), "admin", "oops"),
        Err(StoreError::InvalidState {
            state: RunState::Running,
            ..
        })
    ));
    assert!(matches!(
        store.soft_delete(RunId(77), "eve", "x"),
        Err(StoreError::NotFound(_))
    ));

    store
        .audit_append(&AuditEntry {
            who: "ada".into(),
            action: "POST /runs".into(),
            target: "run 2".into(),
            outcome: "ok".into(),
            detail: json!({ "protocol": "p1" }),
        })
        .expect("appends");
    let audit = store.audit_list(2, 0).expect("audit");
    assert_eq!(audit.total, 5);
    assert_eq!(audit.next_offset, Some(2));
    assert_eq!(audit.items[0].entry.action, "POST /runs");
    assert_eq!(audit.items[0].entry.detail, json!({ "protocol": "p1" }));
    let all = store.audit_list(100, 0).expect("audit");
    let outcomes: Vec<(&str, &str)> = all
        .items
        .iter()
        .rev()
        .map(|r| (r.entry.who.as_str(), r.entry.outcome.as_str()))
        .collect();
    assert_eq!(outcomes[0], ("admin", "ok"));
    assert!(outcomes[1].1.starts_with("refused: ") && outcomes[1].1.contains("already deleted"));
    assert!(outcomes[2].1.contains("running"));
    assert!(outcomes[3].1.contains("not found") && outcomes[3].0 == "eve");
    assert_eq!(all.items[4].entry.action, format!("DELETE /runs/{run}"));
    assert!(
        all.items
            .windows(2)
            .all(|w| w[0].id > w[1].id && w[0].time >= w[1].time)
    );

    // The database itself refuses to rewrite history.
    let conn = rusqlite::Connection::open(store.db_path()).expect("raw open");
    let update = conn.execute("UPDATE audit_log SET outcome = 'ok'", []);
    assert!(update.is_err_and(|e| e.to_string().contains("append-only")));
    assert!(conn.execute("DELETE FROM audit_log", []).is_err());
}

#[test]
fn csv_export_parses_back_to_the_stored_values() {
    let (_dir, store) = open_scratch("csv");
    let mut data = samples(1234, 4);
    data[20].derived.void_ratio = None;
    let run = write_run(&store, "csv", &data);
    let mut out = Vec::new();
    let rows = store
        .write_csv(run, SampleRange::ALL, 10, &mut out)
        .expect("exports");
    assert_eq!(rows, 124);

    let mut reader = csv::Reader::from_reader(out.as_slice());
    let header: Vec<String> = reader
        .headers()
        .expect("header")
        .iter()
        .map(String::from)
        .collect();
    assert_eq!(header, csv_header());
    let column = |name: &str| header.iter().position(|c| c == name).expect(name);
    let records: Vec<csv::StringRecord> = reader.records().collect::<Result<_, _>>().expect("rows");
    assert_eq!(records.len(), 124);
    for (k, record) in records.iter().enumerate() {
        let sample = &data[k * 10];
        assert_eq!(record.len(), header.len());
        let number = |name: &str| -> f64 { record[column(name)].parse().expect(name) };
        assert_eq!(
            record[column("sequence")].parse::<u64>().ok(),
            Some(sample.sequence)
        );
        assert_eq!(number("time_s"), sample.time_s);
        assert_eq!(number("x_plus_position_m"), sample.axes[1].position_m);
        assert_eq!(number("lc2_raw_1"), sample.load_cells[1].raw[0]);
        assert_eq!(
            number("lc3_moment_2_nm"),
            sample.load_cells[2].wrench.moment_2_nm
        );
        assert_eq!(number("stress_x_pa"), sample.derived.stress_x_pa);
        assert_eq!(&record[column("lc1_calibration_id")], "lc1-2026-11-30");
        assert_eq!(&record[column("x_minus_state")], "moving");
    }
    assert_eq!(&records[2][column("void_ratio")], "");
    assert!(records[3][column("void_ratio")].parse::<f64>().is_ok());
}

#[test]
fn json_export_is_one_parseable_document() {
    let (_dir, store) = open_scratch("json");
    let data = samples(300, 8);
    let mut writer = store
        .begin_run(&start("json", &["t"], "cip"), quick())
        .expect("begins");
    for sample in &data {
        writer.push(sample.clone()).expect("push");
    }
    writer
        .push_event(RunEvent::now(0.1, "tare", "tared lc1", json!(null)))
        .expect("event");
    writer.finish(done()).expect("finish");
    let run = writer.run();
    let mut out = Vec::new();
    let range = SampleRange::time(Some(data[100].time_s), None);
    let written = store.write_json(run, range, 2, &mut out).expect("exports");
    assert_eq!(written, 100);
    let doc: serde_json::Value = serde_json::from_slice(&out).expect("valid JSON");
    assert_eq!(doc["run"]["id"], json!(run.0));
    assert_eq!(doc["run"]["state"], json!("done"));
    assert_eq!(doc["run"]["start"]["tags"], json!(["t"]));
    assert_eq!(doc["events"].as_array().map(Vec::len), Some(1));
    let exported = doc["samples"].as_array().expect("samples");
    assert_eq!(exported.len(), 100);
    let sample: Sample = serde_json::from_value(exported[1].clone()).expect("a Sample");
    assert_eq!(sample.sequence, 102);
    assert_eq!(
        sample.load_cells[1].calibration_id,
        data[102].load_cells[1].calibration_id
    );
    let raw = sample.load_cells[1].raw[0];
    assert!((raw - data[102].load_cells[1].raw[0]).abs() <= raw.abs() * 1e-15);
}

#[test]
fn a_reader_sees_a_live_run_and_a_read_only_store_recovers_nothing() {
    let (dir, store) = open_scratch("live");
    let data = samples(400, 6);
    let mut writer = store
        .begin_run(&start("live", &[], "cip"), quick())
        .expect("begins");
    for sample in &data {
        writer.push(sample.clone()).expect("push");
    }
    let deadline = Instant::now() + Duration::from_secs(5);
    while writer.stats().samples_stored < 400 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(writer.stats().samples_stored, 400);
    // A tool (`biax export`) opens the store beside the daemon: the live run stays live.
    let tool = Store::open_read_only(dir.path()).expect("opens read-only");
    assert_eq!(
        tool.run_state(writer.run()).expect("state"),
        RunState::Running
    );
    assert_eq!(
        read_all(&tool, writer.run(), SampleRange::ALL, 1).len(),
        400
    );
    assert!(tool.create_run(&start("nope", &[], "cip")).is_err());
    writer.finish(done()).expect("finish");
    assert_eq!(tool.run_state(writer.run()).expect("state"), RunState::Done);
}

#[test]
fn reads_and_document_writes_run_beside_a_live_writer_without_busy_errors() {
    let (_dir, store) = open_scratch("concurrent");
    let data = samples(10_000, 12);
    let mut writer = store
        .begin_run(&start("busy", &["live"], "cip"), quick())
        .expect("begins");
    let run = writer.run();
    let stop_readers = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let readers: Vec<_> = (0..2)
        .map(|k| {
            let store = store.clone();
            let stop = stop_readers.clone();
            std::thread::spawn(move || -> Result<u64> {
                let mut rounds = 0;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    let seen = store.for_each_sample(run, SampleRange::ALL, 97, |_| Ok(()))?;
                    let record = store.get_run(run)?;
                    // A reader never sees more than was committed when it looked.
                    assert!(seen <= store.get_run(run)?.sample_count.div_ceil(97));
                    assert!(record.sample_count <= 10_000);
                    store.list_runs(&RunFilter::default())?;
                    if k == 0 {
                        store.audit_append(&AuditEntry {
                            who: "reader".into(),
                            action: "poll".into(),
                            target: format!("run {run}"),
                            outcome: "ok".into(),
                            detail: json!(rounds),
                        })?;
                    }
                    rounds += 1;
                }
                Ok(rounds)
            })
        })
        .collect();
    for sample in &data {
        writer.push_blocking(sample.clone()).expect("push");
    }
    let stats = writer.finish(done()).expect("finish");
    stop_readers.store(true, std::sync::atomic::Ordering::Relaxed);
    for reader in readers {
        let rounds = reader
            .join()
            .expect("reader thread")
            .expect("no store errors");
        assert!(rounds > 0);
    }
    assert_eq!(stats.samples_stored, 10_000);
    assert_eq!(stats.error, None);
    assert!(read_all(&store, run, SampleRange::ALL, 1) == data);
}

/// Waits (up to a minute, checking often) for `f` to hold.
fn eventually(what: &str, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < Duration::from_secs(60), "never: {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_busy_database_is_retried_and_never_faults_the_run() {
    let (dir, store) = open_scratch("busy");
    let data = samples(600, 4);
    let mut writer = store
        .begin_run(&start("busy", &[], "cip"), quick())
        .expect("begins");
    let run = writer.run();
    for s in &data[..200] {
        writer.push(s.clone()).expect("accepted");
    }
    eventually("the first samples are committed", || {
        writer.stats().samples_stored == 200
    });
    // Another connection holds the write lock longer than any busy timeout (a tool, a
    // checkpoint, a flood of audit rows): the run's commits must wait, not fail.
    let blocker = rusqlite::Connection::open(dir.path().join(DB_FILE_NAME)).unwrap();
    blocker.execute_batch("BEGIN IMMEDIATE").unwrap();
    let until = Instant::now() + Duration::from_secs(6);
    let mut i = 200;
    while Instant::now() < until {
        if i < 400 {
            writer
                .push(data[i].clone())
                .expect("accepted while the database is busy");
            i += 1;
        }
        assert!(writer.error().is_none(), "{:?}", writer.error());
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(
        writer.stats().samples_stored,
        200,
        "nothing gets past the lock"
    );
    blocker.execute_batch("COMMIT").unwrap();
    for s in &data[i..] {
        writer.push(s.clone()).expect("accepted after");
    }
    let stats = writer.finish(done()).expect("the stop is recorded");
    assert_eq!(stats.error, None);
    assert_eq!(stats.samples_stored, data.len() as u64);
    let record = store.get_run(run).unwrap();
    assert_eq!(record.state, RunState::Done);
    assert!(read_all(&store, run, SampleRange::ALL, 1) == data);
}

fn fill_then_fault(store: &Store, label: &str) -> (RunWriter, RunId, Vec<Sample>) {
    let data = samples(300, 8);
    let mut writer = store
        .begin_run(&start(label, &[], "cip"), quick())
        .expect("begins");
    let run = writer.run();
    for s in &data[..100] {
        writer.push(s.clone()).unwrap();
    }
    eventually("committed", || writer.stats().samples_stored == 100);
    writer.fail_writes_for_tests(true);
    let mut accepted = 100;
    for s in &data[100..] {
        if writer.push(s.clone()).is_err() {
            break;
        }
        accepted += 1;
        std::thread::sleep(Duration::from_millis(1));
    }
    eventually("the writer fails", || writer.error().is_some());
    let stop = RunStop {
        state: RunState::Faulted,
        reason: "the run store failed: disk full".into(),
        fault: Some("disk full".into()),
    };
    let e = writer.finish(stop).expect_err("the stop cannot be written");
    assert!(
        matches!(e, StoreError::StopPending { run: r, .. } if r == run),
        "{e}"
    );
    assert!(e.to_string().contains("pending-stops.json"), "{e}");
    let health = store.health();
    assert!(!health.writable, "{health:?}");
    assert_eq!(health.pending_stops, vec![run.0]);
    (writer, run, data[..accepted].to_vec())
}

#[test]
fn a_stop_the_full_disk_refused_is_retried_until_written_with_every_sample() {
    let (_dir, store) = open_scratch("stop-retry");
    let (writer, run, accepted) = fill_then_fault(&store, "retry");
    assert_eq!(store.get_run(run).unwrap().state, RunState::Running);
    // Space is freed: the writer's retry stores the samples it kept, then the stop.
    writer.fail_writes_for_tests(false);
    eventually("the stop is written", || {
        store.get_run(run).unwrap().state == RunState::Faulted
    });
    let record = store.get_run(run).unwrap();
    assert!(record.stop.unwrap().reason.contains("disk full"));
    assert_eq!(
        record.sample_count,
        accepted.len() as u64,
        "every accepted sample"
    );
    eventually("the journal is cleared", || store.health().writable);
}

#[test]
fn a_stop_kept_in_the_journal_survives_a_restart_with_its_reason() {
    let (dir, store) = open_scratch("stop-journal");
    let (_writer, run, _) = fill_then_fault(&store, "journal");
    let journal =
        std::fs::read_to_string(dir.path().join(super::pending_stops::FILE_NAME)).unwrap();
    assert!(journal.contains("disk full"), "{journal}");
    assert_eq!(journal.len(), super::pending_stops::RESERVE_BYTES);
    // The daemon stops before space is freed; the next start applies the journal.
    let reopened = Store::open(dir.path()).expect("reopens");
    let record = reopened.get_run(run).unwrap();
    assert_eq!(record.state, RunState::Faulted, "not `interrupted`");
    assert!(record.stop.unwrap().reason.contains("disk full"));
    assert!(reopened.interrupted_at_open().is_empty());
    assert!(reopened.health().pending_stops.is_empty());
}

#[test]
fn a_queued_run_starts_while_another_connection_holds_the_write_lock_for_a_while() {
    // On a loaded machine the previous run's writer (or a tool) may hold the write lock for
    // longer than the writer thread's short commit timeout when the next run starts: the start
    // must wait as any of the store's statements does, not fault the run ("database is locked").
    let (dir, store) = open_scratch("busy-start");
    let run = store.create_run(&start("busy start", &[], "cip")).unwrap();
    let blocker = rusqlite::Connection::open(dir.path().join(DB_FILE_NAME)).unwrap();
    blocker.execute_batch("BEGIN IMMEDIATE").unwrap();
    let release = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(600));
        blocker.execute_batch("COMMIT").unwrap();
    });
    let mut writer =
        RunWriter::start(&store, run, quick()).expect("starts once the lock is released");
    release.join().unwrap();
    let stats = writer.finish(done()).expect("the stop is recorded");
    assert_eq!(stats.error, None);
    assert_eq!(store.get_run(run).unwrap().state, RunState::Done);
}
