//! Measurement models of the aiding sources that need more than a position: how a camera fix
//! depends on the attitude it was computed with, and the datum that turns baro altitude into
//! height. The updates themselves are [`crate::Navigator`]'s `fuse_*` methods.

pub mod baro_datum;
pub mod camera_fix;

pub use baro_datum::BaroDatum;
pub use camera_fix::{
    SequenceSpan, camera_fix_attitude_jacobian, sequence_fix_jacobian, shared_error_count,
};
