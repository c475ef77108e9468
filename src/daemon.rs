//! Putting the daemon together: open the store, pick the backend, start the control task and
//! the HTTP server; at shutdown stop motion first, close the run, flush the store, then stop
//! serving — within a deadline.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use biax_protocols::plan::RigContext;
use biax_rig::description::Backend;
use biax_rig::supervisor::SupervisedRig;
use biax_rig::{Clock, ValidRig};
use tokio::net::TcpListener;
use tokio::sync::oneshot;
use tracing::{info, warn};

use crate::api::{AppState, app};
use crate::auth::{Role, Tokens, generate_token};
use crate::config::{DaemonConfig, TokenConfig};
use crate::control::{self, ControlHandle, Request};
use crate::metrics::Metrics;
use crate::store::Store;

/// The most threads the daemon's runtime starts for blocking work (store reads, exports).
pub const MAX_BLOCKING_THREADS: usize = 16;

/// Catches SIGXFSZ (a file-size limit, `ulimit -f`, reached by the store): its default action
/// kills the process at once, with the plates moving and the run open. Caught, the write
/// fails with EFBIG instead, the store's writer fails, and the run is faulted like on a full
/// disk. Logged once per signal. Needs a running tokio runtime.
pub fn catch_file_size_limit() {
    #[cfg(unix)]
    match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::from_raw(libc::SIGXFSZ)) {
        Ok(mut signals) => {
            tokio::spawn(async move {
                while signals.recv().await.is_some() {
                    warn!(
                        message = "File size limit reached (SIGXFSZ): the store cannot grow; a running run is faulted and its plates stopped. Raise `ulimit -f`."
                    );
                }
            });
        }
        Err(e) => {
            warn!(message = "Cannot catch SIGXFSZ; a file-size limit would kill the daemon.", error = %e)
        }
    }
}

/// A running daemon.
#[derive(Debug)]
pub struct Daemon {
    /// Where it listens (useful with port 0).
    pub local_addr: SocketAddr,
    /// Where the e-stop's own listener is, if configured.
    pub estop_addr: Option<SocketAddr>,
    /// The control task's handles (for tests and benchmarks).
    pub control: ControlHandle,
    /// Counters.
    pub metrics: Arc<Metrics>,
    /// The store.
    pub store: Store,
    /// Tokens generated at start-up because none were configured (name, secret).
    pub generated_token: Option<(String, String)>,
    /// The handlers' state (tests drive `app(state)` with `oneshot`).
    pub state: AppState,
    deadline: Duration,
    shutdown_http: Option<oneshot::Sender<()>>,
    shutdown_estop: Option<oneshot::Sender<()>>,
    control_task: Option<std::thread::JoinHandle<()>>,
    http_task: tokio::task::JoinHandle<std::io::Result<()>>,
}

/// Read or create the admin token kept in the data directory when no tokens are configured.
/// Its file is private (0600) either way, or start-up fails: a token others can read is
/// anyone's admin access.
fn local_admin_token(data_dir: &std::path::Path) -> anyhow::Result<String> {
    let path = data_dir.join("admin.token");
    let kept = std::fs::read_to_string(&path)
        .ok()
        .map(|t| t.trim().to_string())
        .filter(|t| t.len() >= 16);
    let token = match kept {
        Some(t) => t,
        None => {
            let token = generate_token();
            write_private(&path, &format!("{token}\n"))
                .with_context(|| format!("writing {}", path.display()))?;
            token
        }
    };
    make_private(&path, owner_only)?;
    Ok(token)
}

/// Writes `text` to a file created readable by its owner alone (on Unix), so that the secret
/// is never readable by others, not even until a later chmod.
fn write_private(path: &std::path::Path, text: &str) -> std::io::Result<()> {
    use std::io::Write;
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
    options.open(path)?.write_all(text.as_bytes())
}

/// Mode 0600 (owner only) on Unix; elsewhere the data directory's permissions are all there is.
fn owner_only(path: &std::path::Path) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600))
    }
    #[cfg(not(unix))]
    {
        let _ = path;
        Ok(())
    }
}

/// Applies `restrict` to the admin token file; its failure is start-up's failure, named.
fn make_private(
    path: &std::path::Path,
    restrict: impl FnOnce(&std::path::Path) -> std::io::Result<()>,
) -> anyhow::Result<()> {
    restrict(path).with_context(|| {
        format!(
            "cannot make the admin token file {} readable by its owner only (mode 0600); \
             not starting with a token others may read: fix the file's permissions or remove it",
            path.display()
        )
    })
}

/// Creates the data directory, private from the start (0700: the store keeps runs, the audit
/// log and the admin token), and opens the run store in it.
async fn open_store(config: &DaemonConfig) -> anyhow::Result<Store> {
    let mut dirs = std::fs::DirBuilder::new();
    dirs.recursive(true);
    #[cfg(unix)]
    std::os::unix::fs::DirBuilderExt::mode(&mut dirs, 0o700);
    dirs.create(&config.data_dir).with_context(|| {
        format!(
            "cannot create the data directory {}",
            config.data_dir.display()
        )
    })?;
    let data_dir = config.data_dir.clone();
    let store = tokio::task::spawn_blocking(move || Store::open(&data_dir))
        .await?
        .with_context(|| format!("opening the run store in {}", config.data_dir.display()))?;
    for id in store.interrupted_at_open() {
        warn!(
            message = "A run was interrupted (the daemon stopped without closing it); its data stays readable.",
            run = id.0
        );
    }
    Ok(store)
}

/// With no tokens configured, an admin token kept in the data directory (name, secret).
fn generate_admin_token_if_none(
    config: &mut DaemonConfig,
) -> anyhow::Result<Option<(String, String)>> {
    if !config.tokens.is_empty() {
        return Ok(None);
    }
    let token = local_admin_token(&config.data_dir)?;
    config.tokens.push(TokenConfig {
        name: "local-admin".into(),
        token: token.clone(),
        role: Role::Admin,
    });
    Ok(Some(("local-admin".to_string(), token)))
}

/// The control task, on the backend asked for, and the real backend's Modbus links (empty for
/// the simulators).
async fn spawn_control(
    rig: &ValidRig,
    backend: Backend,
    config: &DaemonConfig,
    settings: control::LoopSettings,
    store: &Store,
    metrics: &Arc<Metrics>,
) -> anyhow::Result<(
    ControlHandle,
    std::thread::JoinHandle<()>,
    biax_modbus::real::RealBuses,
)> {
    let supervisor_cfg = rig.description.control.supervisor;
    let writer_config = crate::store::WriterConfig {
        test_disk_limit_extra_pages: config.test_store_page_limit,
        ..crate::store::WriterConfig::default()
    };
    // The simulated backends: the same rig type, each with its own way to fill the box.
    let spawn_sim = |sim: biax_sim::KinematicRig,
                     h: biax_sim::SimHandle,
                     prepare: control::RunPrepare,
                     initial: Option<control::SpecimenInBox>,
                     settings: control::LoopSettings| {
        // A new specimen empties the simulated box before the tare.
        let empty: Arc<dyn Fn() + Send + Sync> =
            Arc::new(move || h.install(Box::new(biax_sim::specimen::EmptyBox)));
        control::spawn(
            SupervisedRig::new(sim, supervisor_cfg),
            settings,
            writer_config.clone(),
            store.clone(),
            metrics.clone(),
            control::Filling {
                prepare: Some(prepare),
                empty: Some(empty),
                initial,
            },
        )
    };
    // The real backend's Modbus links, for their health in the API and the metrics.
    let mut links = biax_modbus::real::RealBuses::default();
    let (handle, control_task) = match backend {
        Backend::Kinematic => {
            let (sim, sim_handle) = biax_sim::kinematic_rig(rig.clone(), Clock::real())
                .context("starting the kinematic simulator")?;
            let base_powder = rig.description.sim.powder.clone();
            let empty_handle = sim_handle.clone();
            // Each run fills the simulated box with its own specimen.
            let prepare: control::RunPrepare = Arc::new(move |_, plan| {
                let powder = biax_dry_run::sim_powder_for(plan, &base_powder);
                let h = sim_handle.clone();
                Ok(control::PreparedRun {
                    install: Box::new(move || h.refill(powder)),
                    mass: None,
                    events: Vec::new(),
                })
            });
            // The rig file's powder is in the box from the start (the first run replaces
            // it with its own specimen).
            spawn_sim(
                sim,
                empty_handle,
                prepare,
                Some(control::SpecimenInBox::at_start_up(
                    "the rig file's simulated powder",
                )),
                settings,
            )
        }
        Backend::Twin => {
            // The twin runs on its own clock: rig time is simulated time (see LoopSettings).
            let clock = Clock::stepped();
            let settings = control::LoopSettings {
                rig_clock: Some(clock.clone()),
                ..settings
            };
            let (sim, sim_handle) =
                biax_twin::twin_rig(rig.clone(), clock).context("starting the twin")?;
            // The twin's box is empty until a run fills it.
            spawn_sim(
                sim,
                sim_handle.clone(),
                crate::twin::run_prepare(rig, sim_handle, config.data_dir.clone()),
                None,
                settings,
            )
        }
        Backend::Real => {
            // The bus tasks run on this (the daemon's) runtime; the control thread talks to
            // them over channels.
            let (real, buses, offline) =
                biax_modbus::real::real_rig_allowing_offline(rig.clone(), Clock::real())
                    .await
                    .context("starting the real backend")?;
            // Devices may be powered after the daemon: it starts, the supervisor trips on the
            // failing samples (GET /rig says why), and a reset once they answer enables them.
            for e in &offline {
                warn!(message = "A drive does not answer; starting without it (reset once it is on).", error = %e);
            }
            links = buses;
            control::spawn(
                SupervisedRig::new(real, supervisor_cfg),
                settings,
                writer_config,
                store.clone(),
                metrics.clone(),
                control::Filling {
                    prepare: None,
                    empty: None,
                    initial: None,
                },
            )
        }
    };
    Ok((handle, control_task, links))
}

/// Serves `state`'s API on `listener` until the returned sender is used (or dropped).
fn serve_api(
    listener: TcpListener,
    state: AppState,
) -> (
    oneshot::Sender<()>,
    tokio::task::JoinHandle<std::io::Result<()>>,
) {
    let (http_tx, http_rx) = oneshot::channel::<()>();
    let router = app(state);
    let http_task = tokio::spawn(async move {
        axum::serve(
            listener,
            router.into_make_service_with_connect_info::<SocketAddr>(),
        )
        .with_graceful_shutdown(async {
            let _ = http_rx.await;
        })
        .await
    });
    (http_tx, http_task)
}

/// Start the daemon.
pub async fn start(
    mut config: DaemonConfig,
    rig: ValidRig,
    backend: Backend,
) -> anyhow::Result<Daemon> {
    config.validate()?;
    let store = open_store(&config).await?;
    let generated_token = generate_admin_token_if_none(&mut config)?;
    let mut rig = rig;
    // The control task and the run records name the backend actually running.
    rig.description.rig.backend = backend;
    if let Some(rate) = config.control_rate_hz {
        rig.description.control.control_rate_hz = rate;
    }
    let rate = rig.description.control.control_rate_hz;
    let metrics = Arc::new(Metrics::default());
    let settings = control::LoopSettings {
        rate_hz: rate,
        stream_capacity: config.stream_capacity,
        realtime_priority: (config.control_realtime_priority > 0)
            .then_some(config.control_realtime_priority),
        rig_clock: None,
    };
    let (handle, control_task, links) =
        spawn_control(&rig, backend, &config, settings.clone(), &store, &metrics).await?;
    let ctx = RigContext::from_rig(&rig);
    let state = AppState {
        rig: Arc::new(rig),
        ctx: Arc::new(ctx),
        backend,
        control: handle.clone(),
        store: store.clone(),
        tokens: Arc::new(Tokens::new(&config.tokens)),
        audit: crate::audit::AuditSink::start(store.clone())
            .context("starting the audit log's writer thread")?,
        refused_log: Arc::new(crate::audit::RefusedLog::default()),
        heavy: Arc::new(crate::api::HeavyWork::new()),
        dry_runs: Arc::new(tokio::sync::Semaphore::new(
            crate::api::protocols::DRY_RUN_CONCURRENCY,
        )),
        lease: Arc::new(crate::auth::ControlLease::default()),
        metrics: metrics.clone(),
        links: Arc::new(links),
        config: Arc::new(config.clone()),
        started: Instant::now(),
    };
    let listener = TcpListener::bind(config.listen)
        .await
        .with_context(|| format!("cannot listen on {}", config.listen))?;
    let local_addr = listener.local_addr()?;
    let (http_tx, http_task) = serve_api(listener, state.clone());
    let (estop_addr, shutdown_estop) = match config.estop_listen {
        Some(addr) => {
            let (a, tx) = serve_estop(addr, state.clone(), settings.realtime_priority)?;
            (Some(a), Some(tx))
        }
        None => (None, None),
    };
    info!(message = "Listening.", addr = %local_addr, estop_addr = ?estop_addr, ?backend, rate_hz = rate);
    Ok(Daemon {
        local_addr,
        estop_addr,
        shutdown_estop,
        control: handle,
        metrics,
        store,
        generated_token,
        state,
        deadline: Duration::from_secs_f64(config.shutdown_deadline_s),
        shutdown_http: Some(http_tx),
        control_task: Some(control_task),
        http_task,
    })
}

/// Serves [`crate::api::estop_app`] on `addr` from a thread of its own, with its own
/// single-threaded runtime, one real-time priority step below the control loop: however busy
/// the API's workers are, an e-stop sent here is read and carried out at once.
fn serve_estop(
    addr: SocketAddr,
    state: AppState,
    control_priority: Option<u8>,
) -> anyhow::Result<(SocketAddr, oneshot::Sender<()>)> {
    let listener = std::net::TcpListener::bind(addr)
        .with_context(|| format!("cannot listen for the e-stop on {addr}"))?;
    listener.set_nonblocking(true)?;
    let local = listener.local_addr()?;
    let (tx, rx) = oneshot::channel::<()>();
    std::thread::Builder::new()
        .name("biax-estop".into())
        .spawn(move || {
            crate::realtime::raise_current_thread(control_priority.map(|p| p.saturating_sub(1).max(1)));
            let rt = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
                Ok(rt) => rt,
                Err(e) => {
                    tracing::error!(message = "Cannot start the e-stop listener's runtime.", error = %e);
                    return;
                }
            };
            rt.block_on(async move {
                let listener = match TcpListener::from_std(listener) {
                    Ok(l) => l,
                    Err(e) => {
                        tracing::error!(message = "Cannot serve the e-stop listener.", error = %e);
                        return;
                    }
                };
                let router = crate::api::estop_app(state);
                let served = axum::serve(
                    listener,
                    router.into_make_service_with_connect_info::<SocketAddr>(),
                )
                .with_graceful_shutdown(async {
                    let _ = rx.await;
                })
                .await;
                if let Err(e) = served {
                    tracing::error!(message = "The e-stop listener failed.", error = %e);
                }
            });
        })
        .context("starting the e-stop listener's thread")?;
    Ok((local, tx))
}

impl Daemon {
    /// Stop motion, close the running run as aborted ("shutdown"), flush the store, then stop
    /// serving; gives up waiting after the configured deadline.
    pub async fn shutdown(mut self) -> anyhow::Result<()> {
        let control = self.control.clone();
        let stopped = tokio::time::timeout(self.deadline, async {
            let _ = control.ask(Request::Shutdown).await;
            if let Some(t) = self.control_task.take() {
                let _ = tokio::task::spawn_blocking(move || t.join()).await;
            }
        })
        .await;
        if stopped.is_err() {
            warn!(
                message = "The control task did not stop within the deadline.",
                deadline_s = self.deadline.as_secs_f64()
            );
            // The thread ends when its request channel closes, once the daemon is dropped.
        }
        if let Some(tx) = self.shutdown_http.take() {
            let _ = tx.send(());
        }
        if let Some(tx) = self.shutdown_estop.take() {
            let _ = tx.send(());
        }
        match tokio::time::timeout(Duration::from_secs(2), &mut self.http_task).await {
            Ok(r) => r??,
            Err(_) => self.http_task.abort(),
        }
        // The last requests' audit rows.
        if !self.state.audit.flush(Duration::from_secs(5)).await {
            warn!(message = "The audit log could not be flushed at shutdown.");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("biax-daemon-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// The chmod of the admin token file is a security step: its failure stops start-up,
    /// naming the file, instead of leaving a token others may read.
    #[test]
    fn a_token_file_that_cannot_be_made_private_fails_start_up() {
        let path = std::path::Path::new("/data/admin.token");
        let refused =
            |_: &std::path::Path| Err(std::io::Error::from(std::io::ErrorKind::PermissionDenied));
        let e = make_private(path, refused).unwrap_err();
        let message = format!("{e:#}");
        assert!(message.contains("/data/admin.token"), "{message}");
        assert!(message.contains("0600"), "{message}");
    }

    /// A token file found readable by others (written by hand, or by an older biax) is made
    /// private before its token is used.
    #[cfg(unix)]
    #[test]
    fn a_kept_token_file_is_made_private() {
        use std::os::unix::fs::PermissionsExt;
        let dir = scratch("token-mode");
        let path = dir.join("admin.token");
        std::fs::write(&path, "a-token-kept-from-before-0001\n").unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let token = local_admin_token(&dir).unwrap();
        assert_eq!(token, "a-token-kept-from-before-0001");
        let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "mode {mode:o}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A new token file is created private.
    #[cfg(unix)]
    #[test]
    fn a_new_token_file_is_private() {
        use std::os::unix::fs::PermissionsExt;
        let dir = scratch("token-new");
        let token = local_admin_token(&dir).unwrap();
        assert!(token.len() >= 16);
        let mode = std::fs::metadata(dir.join("admin.token"))
            .unwrap()
            .permissions()
            .mode()
            & 0o777;
        assert_eq!(mode, 0o600, "mode {mode:o}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
