//! biax-dem: contact dynamics for cohesive rigid discs (see `shared/docs/DEM.md`).
