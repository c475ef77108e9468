//! How `biax dem sweep` runs its series, in 2D and 3D alike: every independent point of every
//! series in one pool of threads (a slow point of one series no longer leaves a core idle
//! while the next series waits), each finished point written at once to its own file in
//! `OUT_DIR/points/`, and with `--resume` the points an interrupted sweep left reused instead
//! of run again. A sweep of the converged Fig. 4 takes hours; a killed one now loses at most
//! the points in flight.
//!
//! A point's file is named by a SHA-256 key of everything its result depends on: the
//! dimension, this build's version, the configuration's JSON, the compaction parameters' JSON
//! and the bits of x. Runs are deterministic, so a point with the same key is the same point;
//! a file that does not parse or names another key is run again (and overwritten). The key
//! cannot see a changed solver between two builds of one version: delete the folder then.

use std::path::{Path, PathBuf};

use anyhow::Context;
use biax_dem::experiment::{CompactionResult, SweepMode};
use biax_dem::sphere::experiment::SphereCompactionResult;
use rayon::iter::{ParallelBridge, ParallelIterator};
use serde::Serialize;
use serde::de::DeserializeOwned;
use sha2::Digest;

/// What the sweep needs of a point's result, 2D or 3D.
pub(super) trait PointResult: Serialize + DeserializeOwned + Send + Clone {
    /// x (2D: F_C/(σ r); 3D: x₃ = F_C/(σ r²)).
    fn x(&self) -> f64;
    fn porosity(&self) -> f64;
    fn reached_static(&self) -> bool;
    /// One line for the log: what the point gave and what it cost.
    fn describe(&self) -> String;
}

macro_rules! point_result {
    ($t:ty, $x:literal) => {
        impl PointResult for $t {
            fn x(&self) -> f64 {
                self.x
            }
            fn porosity(&self) -> f64 {
                self.porosity
            }
            fn reached_static(&self) -> bool {
                self.reached_static
            }
            fn describe(&self) -> String {
                format!(
                    concat!(
                        $x,
                        " = {:.3e}, ε = {:.4}, steps {}, static {}, mean sweeps {:.1}, ",
                        "capped {:.1} %, {:.0} s"
                    ),
                    self.x,
                    self.porosity,
                    self.steps,
                    self.reached_static,
                    self.mean_iterations,
                    100.0 * self.capped_fraction,
                    self.wall_time_s
                )
            }
        }
    };
}
point_result!(CompactionResult, "x");
point_result!(SphereCompactionResult, "x₃");

/// One configuration to sweep.
pub(super) struct Series<'a, C> {
    pub label: String,
    pub config: &'a C,
    /// The configuration's JSON (part of each point's key).
    pub config_json: String,
}

/// What every series shares.
pub(super) struct Plan<'a> {
    pub out_dir: &'a Path,
    pub resume: bool,
    pub dim: u8,
    pub xs: &'a [f64],
    pub modes: &'a [SweepMode],
    /// The compaction parameters' JSON (part of each point's key).
    pub params_json: String,
}

/// The curve of one series in one mode, in the order of the plan's xs (ramp: descending x).
pub(super) struct Curve<R> {
    /// The series label, with " (ramp)" when both modes run.
    pub name: String,
    pub series: usize,
    pub results: Vec<R>,
}

impl<R: PointResult> Curve<R> {
    /// The points to draw: (x, ε, reached static).
    pub fn points(&self) -> impl Iterator<Item = (f64, f64, bool)> + '_ {
        self.results
            .iter()
            .map(|r| (r.x(), r.porosity(), r.reached_static()))
    }
}

/// The series of labelled configurations `(label, configuration, period)`, each with its JSON.
pub(super) fn series<C, P>(
    configs: &[(String, C, P)],
    to_json: impl Fn(&C) -> biax_dem::Result<String>,
) -> anyhow::Result<Vec<Series<'_, C>>> {
    configs
        .iter()
        .map(|(label, c, _)| {
            Ok(Series {
                label: label.clone(),
                config: c,
                config_json: to_json(c)?,
            })
        })
        .collect()
}

/// The library's sweep of one configuration: `(config, xs, mode, progress)`.
pub(super) type SweepFn<'f, C, R> =
    dyn Fn(&C, &[f64], SweepMode, &(dyn Fn(&R) + Sync)) -> biax_dem::Result<Vec<R>> + Sync + 'f;

/// Run the plan: the independent points of all series in one pool (reusing stored points
/// with `--resume`), then each series' ramp, if asked. Returns the curves series by series,
/// independent before ramp.
pub(super) fn run<C: Sync, R: PointResult>(
    plan: &Plan<'_>,
    series: &[Series<'_, C>],
    sweep: &SweepFn<'_, C, R>,
) -> anyhow::Result<Vec<Curve<R>>> {
    let store = PointStore::open(plan.out_dir)?;
    let total = series.len() * plan.modes.len() * plan.xs.len();
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} points, eta {eta}",
        )?
        .progress_chars("=> "),
    );
    // A hidden bar (output not a terminal) swallows println: log to stderr then.
    let log = |line: String| {
        if bar.is_hidden() {
            eprintln!("{line}")
        } else {
            bar.println(line)
        }
    };
    let name = |s: &Series<'_, C>, mode: SweepMode| {
        if mode == SweepMode::Ramp && plan.modes.len() > 1 {
            format!("{} (ramp)", s.label)
        } else {
            s.label.clone()
        }
    };
    let independent = if plan.modes.contains(&SweepMode::Independent) {
        let jobs: Vec<(usize, usize, String)> = series
            .iter()
            .enumerate()
            .flat_map(|(k, s)| {
                plan.xs
                    .iter()
                    .enumerate()
                    .map(move |(i, &x)| (k, i, point_key(plan, &s.config_json, x)))
            })
            .collect();
        let mut found: Vec<Option<R>> = vec![None; jobs.len()];
        if plan.resume {
            for (slot, (k, _, key)) in found.iter_mut().zip(&jobs) {
                if let Some(r) = store.load::<R>(key, &log) {
                    log(format!(
                        "{}: {} (reused: {})",
                        series[*k].label,
                        r.describe(),
                        store.path(key).display()
                    ));
                    bar.inc(1);
                    *slot = Some(r);
                }
            }
        }
        let missing: Vec<usize> = (0..jobs.len()).filter(|&j| found[j].is_none()).collect();
        let ran: Vec<(usize, R)> = missing
            .into_iter()
            .par_bridge()
            .map(|j| -> anyhow::Result<(usize, R)> {
                let (k, i, key) = &jobs[j];
                let s = &series[*k];
                let mut r = sweep(s.config, &plan.xs[*i..=*i], SweepMode::Independent, &|_| {})
                    .with_context(|| format!("{} at x = {:.3e}", s.label, plan.xs[*i]))?;
                let r = r.pop().context("a one-point sweep gave no point")?;
                store.save(key, &s.label, plan.xs[*i], &r)?;
                log(format!("{}: {}", s.label, r.describe()));
                bar.inc(1);
                Ok((j, r))
            })
            .collect::<anyhow::Result<_>>()?;
        for (j, r) in ran {
            found[j] = Some(r);
        }
        let mut found = found.into_iter();
        series
            .iter()
            .map(|_| {
                let curve: Vec<R> = found.by_ref().take(plan.xs.len()).flatten().collect();
                curve
            })
            .collect()
    } else {
        Vec::new()
    };
    let mut independent = independent.into_iter();
    let mut curves = Vec::new();
    for (k, s) in series.iter().enumerate() {
        for &mode in plan.modes {
            let results = match mode {
                SweepMode::Independent => independent.next().unwrap_or_default(),
                SweepMode::Ramp => {
                    let n = name(s, mode);
                    let progress = |r: &R| {
                        log(format!("{n}: {}", r.describe()));
                        bar.inc(1);
                    };
                    sweep(s.config, plan.xs, SweepMode::Ramp, &progress)
                        .with_context(|| format!("the ramp of {}", s.label))?
                }
            };
            curves.push(Curve {
                name: name(s, mode),
                series: k,
                results,
            });
        }
    }
    bar.finish();
    Ok(curves)
}

/// The SHA-256 key of one independent point (hex).
fn point_key(plan: &Plan<'_>, config_json: &str, x: f64) -> String {
    let mut h = sha2::Sha256::new();
    for part in [
        "biax dem sweep point v1",
        env!("CARGO_PKG_VERSION"),
        &plan.dim.to_string(),
        config_json,
        &plan.params_json,
        &format!("{:016x}", x.to_bits()),
    ] {
        h.update(part.as_bytes());
        h.update([0]);
    }
    h.finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<String>()
}

/// The folder of point files.
struct PointStore {
    dir: PathBuf,
}

/// A point's file.
#[derive(Serialize, serde::Deserialize)]
struct PointFile<R> {
    key: String,
    /// The build that ran it.
    biax: String,
    series: String,
    x: f64,
    result: R,
}

impl PointStore {
    fn open(out_dir: &Path) -> anyhow::Result<Self> {
        let dir = out_dir.join("points");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        Ok(Self { dir })
    }

    fn path(&self, key: &str) -> PathBuf {
        self.dir.join(format!("{key}.json"))
    }

    /// The stored point of `key`, if a whole one is there (a broken file is said and rerun).
    fn load<R: PointResult>(&self, key: &str, log: &dyn Fn(String)) -> Option<R> {
        let path = self.path(key);
        let text = std::fs::read_to_string(&path).ok()?;
        match serde_json::from_str::<PointFile<R>>(&text) {
            Ok(f) if f.key == key => Some(f.result),
            Ok(f) => {
                log(format!(
                    "{} names key {}, not its own: run again",
                    path.display(),
                    f.key
                ));
                None
            }
            Err(e) => {
                log(format!(
                    "{} does not parse ({e}): run again",
                    path.display()
                ));
                None
            }
        }
    }

    /// Write a point atomically: a temporary file renamed into place, so a sweep killed
    /// mid-write leaves no partial point.
    fn save<R: PointResult>(&self, key: &str, series: &str, x: f64, r: &R) -> anyhow::Result<()> {
        let file = PointFile {
            key: key.to_string(),
            biax: env!("CARGO_PKG_VERSION").to_string(),
            series: series.to_string(),
            x,
            result: r.clone(),
        };
        let path = self.path(key);
        let tmp = self.dir.join(format!(".{key}.tmp"));
        std::fs::write(&tmp, serde_json::to_string_pretty(&file)?)
            .with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, &path)
            .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
        Ok(())
    }
}
