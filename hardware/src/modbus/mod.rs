//! Modbus backends of the rig (in progress): drive register maps first; the transport, the
//! drivers and the simulated devices follow.

pub mod map;
pub mod sim_device;
