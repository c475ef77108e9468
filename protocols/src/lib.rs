//! biax-protocols: the test-protocol language, its validation against a rig, and a pure
//! executor (no I/O, no tokio).
//!
//! - [`document`]: the raw document's shape (duplicate keys, arrays for objects, depth), then
//!   its parse into the [`spec`] types;
//! - [`error`]: validation errors (path and message), shared by every check;
//! - [`spec`]: the JSON language as posted (serde, unknown fields rejected; JSON Schema via
//!   schemars);
//! - [`cost`]: the expanded size of a protocol, bounded before anything is expanded;
//! - [`plan`]: validation against the rig description (errors name the step, field and limit),
//!   repeats expanded, each step one [`plan::Action`];
//! - [`rig_context`]: what validation and execution need to know of the rig;
//! - [`reach`]: where the plates may be at each step, for the box checks (`plan::box_checks`);
//! - [`run_time`]: the longest a step and a run may last (`plan::time_checks`);
//! - [`start`]: whether the rig is where a protocol needs it to start;
//! - [`executor`]: `tick(sample) -> commands` at the control rate; pause, resume, abort, halt;
//! - [`control`]: PID stress control and stop conditions;
//! - [`dry_run`]: a protocol run against the kinematic simulator on a stepped clock.

pub mod control;
pub mod cost;
pub mod document;
pub mod dry_run;
pub mod error;
pub mod executor;
pub mod plan;
pub mod reach;
pub mod rig_context;
pub mod run_time;
pub mod spec;
pub mod start;
