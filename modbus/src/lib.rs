//! biax-modbus: the real backend of the rig. Drive and amplifier register maps, the transport
//! (one task per line or link), the drive and amplifier drivers, load-cell amplifiers that
//! stream ASCII lines ([`amplifier_stream`]), the `[real]` section of a rig description that
//! says how to reach them all ([`config`]), the real rig built from them ([`real`]), and
//! simulated devices behind TCP and RTU servers with fault injection; and a TCP stream that
//! busy-polls its socket for a bounded time before parking, for links where wake-ups dominate
//! latency.

pub mod amplifier;
pub mod amplifier_stream;
pub mod bus;
pub mod checked_file;
pub mod config;
pub mod drive;
pub mod map;
pub mod real;
pub mod sim_device;
pub mod sim_server;
pub mod spin_stream;
