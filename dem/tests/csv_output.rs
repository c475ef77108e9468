//! The compaction sweep's CSV: unchanged bytes for ordinary labels, and labels with commas or
//! quotes that survive a round trip through a CSV reader.

use biax_dem::experiment::{CSV_HEADER, CompactionResult, csv_rows};

fn result(x: f64) -> CompactionResult {
    CompactionResult {
        x,
        stress: 2.0 / x,
        cohesion_force: 1.0,
        porosity: 0.214_285_714,
        void_ratio: 0.272_727_27,
        coordination: 3.456_78,
        sliding_fraction: 0.125,
        rolling_fraction: 0.062_5,
        height: 41.25,
        steps: 1234,
        mean_iterations: 17.456,
        contact_updates: 987_654,
        capped_fraction: 0.012_345,
        reached_static: x < 1.0,
        wall_time_s: 0.123_456,
    }
}

#[test]
fn ordinary_labels_keep_the_same_bytes() {
    let rows = csv_rows("hexagonal (ramp)", &[result(0.5), result(4.0)]);
    assert_eq!(
        rows,
        "hexagonal (ramp),5.000000e-1,4.000000e0,1.000000e0,0.214286,0.272727,3.4568,0.1250,0.0625,41.2500,1234,17.46,987654,true,0.123,0.0123\n\
         hexagonal (ramp),4.000000e0,5.000000e-1,1.000000e0,0.214286,0.272727,3.4568,0.1250,0.0625,41.2500,1234,17.46,987654,false,0.123,0.0123\n"
    );
    assert_eq!(csv_rows("none", &[]), "");
}

#[test]
fn labels_with_commas_and_quotes_survive_a_csv_reader() {
    let label = r#"deposit, "loose" (ramp)"#;
    let text = format!(
        "{CSV_HEADER}\n{}",
        csv_rows(label, &[result(0.5), result(4.0)])
    );
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let header = reader.headers().expect("header").clone();
    assert_eq!(header.len(), 16);
    let records: Vec<csv::StringRecord> = reader
        .records()
        .collect::<Result<_, _>>()
        .expect("every row parses");
    assert_eq!(records.len(), 2);
    for (record, x) in records.iter().zip(["5.000000e-1", "4.000000e0"]) {
        assert_eq!(record.len(), header.len(), "{record:?}");
        assert_eq!(&record[0], label);
        assert_eq!(&record[1], x);
    }
}
