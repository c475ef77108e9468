//! The live stream: one broadcast channel from the control task to every SSE client. Lossy per
//! client (a client that lags is told how many messages it missed, then resumes), never for
//! the store, and never slowing the control loop: sending to a broadcast channel does not wait.

use std::sync::Arc;

use biax_rig::Sample;
use serde_json::Value;

/// Capacity of the broadcast ring: 4 s of samples at 1 kHz.
pub const STREAM_CAPACITY: usize = 4096;

/// One stream message.
#[derive(Debug, Clone)]
pub struct StreamMsg {
    /// Strictly increasing over all messages.
    pub seq: u64,
    /// What it carries.
    pub body: StreamBody,
}

/// The payload: samples stay typed (clients serialise only what they forward after
/// decimation); everything else is JSON already.
#[derive(Debug, Clone)]
pub enum StreamBody {
    /// A rig sample, and the run it belongs to.
    Sample(Arc<Sample>, Option<i64>),
    /// A run state change, a supervisor event or an alarm: (`run`, `supervisor`, `alarm`).
    Event(&'static str, Arc<Value>),
}

impl StreamMsg {
    /// The SSE event name.
    pub fn kind(&self) -> &'static str {
        match &self.body {
            StreamBody::Sample(..) => "sample",
            StreamBody::Event(k, _) => k,
        }
    }

    /// The JSON data.
    pub fn data(&self) -> String {
        match &self.body {
            StreamBody::Sample(s, run) => {
                serde_json::json!({ "seq": self.seq, "run_id": run, "sample": &**s }).to_string()
            }
            StreamBody::Event(_, v) => {
                serde_json::json!({ "seq": self.seq, "data": &**v }).to_string()
            }
        }
    }
}
