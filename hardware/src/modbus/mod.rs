//! Modbus backends of the rig: drive and amplifier register maps, the transport (one task per
//! line or link), the drive and amplifier drivers, the real rig built from them, and simulated
//! devices behind TCP and RTU servers with fault injection; and a TCP stream that busy-polls
//! its socket for a bounded time before parking, for links where wake-ups dominate latency.

pub mod amplifier;
pub mod bus;
pub mod drive;
pub mod map;
pub mod real;
pub mod sim_device;
pub mod sim_server;
pub mod spin_stream;
