//! `dry_run::ready`, which polls the simulators' futures without a runtime: a future that
//! stays pending must end in an error that says so, not in a spin that never returns.

use std::future::Future;
use std::pin::Pin;
use std::sync::mpsc;
use std::task::{Context, Poll};
use std::time::Duration;

use biax_dry_run::ready;

/// Runs `ready` on a thread, so that a spin fails the test instead of hanging it.
fn ready_within<F, T>(future: F, limit: Duration) -> Result<T, biax_rig::Error>
where
    F: Future<Output = Result<T, biax_rig::Error>> + Send + 'static,
    T: Send + 'static,
{
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(ready(future));
    });
    rx.recv_timeout(limit)
        .unwrap_or_else(|_| panic!("ready() did not return within {limit:?}: it spins"))
}

#[test]
fn a_future_that_stays_pending_is_an_error() {
    let future = std::future::pending::<Result<(), biax_rig::Error>>();
    let result = ready_within(future, Duration::from_secs(60));
    let e = result.expect_err("a future that never completes has no value");
    assert!(e.message().contains("still pending"), "{}", e.message());
}

/// Pending a few times, then ready: a future that yields is still waited for.
struct ReadyAfter(u32);

impl Future for ReadyAfter {
    type Output = Result<u32, biax_rig::Error>;
    fn poll(mut self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<Self::Output> {
        if self.0 == 0 {
            Poll::Ready(Ok(7))
        } else {
            self.0 -= 1;
            Poll::Pending
        }
    }
}

#[test]
fn a_future_that_yields_a_few_times_is_waited_for() {
    let value =
        ready_within(ReadyAfter(10), Duration::from_secs(60)).expect("ready after 10 polls");
    assert_eq!(value, 7);
}
