//! Putting the daemon together: pick the backend, start the rig task, serve the API, and shut
//! down with motion stopped.

use std::net::SocketAddr;
use std::sync::Arc;

use anyhow::Context;
use biax_hardware::description::Backend;
use biax_hardware::{Clock, ValidRig};
use tokio::net::TcpListener;
use tokio::sync::oneshot;
use tracing::info;

use crate::api::{AppState, app};
use crate::rig_task;

/// A running daemon.
#[derive(Debug)]
pub struct Daemon {
    /// Where it listens (useful with port 0).
    pub local_addr: SocketAddr,
    shutdown_rig: Option<oneshot::Sender<()>>,
    shutdown_http: Option<oneshot::Sender<()>>,
    rig_task: tokio::task::JoinHandle<()>,
    http_task: tokio::task::JoinHandle<std::io::Result<()>>,
}

/// Start the daemon for a rig description with a backend.
pub async fn start(rig: ValidRig, backend: Backend, listen: SocketAddr) -> anyhow::Result<Daemon> {
    let rate = rig.description.control.control_rate_hz;
    let (rig_tx, rig_rx) = oneshot::channel();
    let (handle, rig_task) = match backend {
        Backend::Kinematic => {
            let (sim, _) = biax_hardware::sim::kinematic_rig(rig.clone(), Clock::real())
                .context("starting the kinematic simulator")?;
            rig_task::spawn(sim, rate, rig_rx)
        }
        Backend::Twin | Backend::Real => {
            anyhow::bail!("backend {backend:?} is not part of this build yet; use --rig kinematic")
        }
    };
    let state = AppState {
        rig: Arc::new(rig),
        rig_handle: handle,
    };
    let listener = TcpListener::bind(listen)
        .await
        .with_context(|| format!("cannot listen on {listen}"))?;
    let local_addr = listener.local_addr()?;
    let (http_tx, http_rx) = oneshot::channel::<()>();
    let http_task = tokio::spawn(async move {
        axum::serve(listener, app(state))
            .with_graceful_shutdown(async {
                let _ = http_rx.await;
            })
            .await
    });
    info!(message = "Listening.", addr = %local_addr, ?backend);
    Ok(Daemon {
        local_addr,
        shutdown_rig: Some(rig_tx),
        shutdown_http: Some(http_tx),
        rig_task,
        http_task,
    })
}

impl Daemon {
    /// Stop motion first, then the HTTP server.
    pub async fn shutdown(mut self) -> anyhow::Result<()> {
        if let Some(tx) = self.shutdown_rig.take() {
            let _ = tx.send(());
        }
        let _ = (&mut self.rig_task).await;
        if let Some(tx) = self.shutdown_http.take() {
            let _ = tx.send(());
        }
        (&mut self.http_task).await??;
        Ok(())
    }
}
