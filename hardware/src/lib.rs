//! biax-hardware
