//! The platform of Vlachos & Papadopoulos (2015) as pure model code: Table 1, the geometry and
//! kinematics of §1.2, the rigid-body and added-mass model of §1.3, the allocation matrix of §2
//! and the static pump-jet curves of §1.4. No I/O, no time: the plant and the controller both
//! build on it, each with its own parameter set, so a model mismatch can be tested.
//!
//! Frames (see `ARCHITECTURE.md`): body frame {B} at the CM G, x_b toward vertex A along the
//! symmetry axis, y_b parallel to BC (toward B), z_b up. Inertial frame {I}: x east, y north,
//! z up; ψ is measured counter-clockwise from east. SI units and radians throughout.

#![warn(missing_docs)]

pub mod allocation_matrix;
pub mod geometry;
pub mod kinematics;
pub mod params;
pub mod pump_jet;
pub mod wind;

pub use allocation_matrix::{
    AllocationMatrix, allocation_matrix, condition_number, jet_force_body,
    normalized_allocation_matrix,
};
pub use geometry::{Geometry, GeometryError, JETS, Jet};
pub use kinematics::{point_acceleration, point_velocity, rotation, wrap_pi};
pub use params::{
    JetParams, PlatformParams, StationPose, compass_from_psi_deg, psi_deg_from_compass,
};
pub use pump_jet::PumpJet;

/// Standard gravity, m/s².
pub const GRAVITY: f64 = 9.80665;
/// One international knot in m/s.
pub const KNOT_MPS: f64 = 1852.0 / 3600.0;
