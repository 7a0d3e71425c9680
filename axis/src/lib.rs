//! The three gimbal axes, one type for the whole harness: the physics (`plant-emulator`), the
//! wire (`transport`: every per-axis array is indexed by [`Axis::index`]), the faults, the
//! scenario document and the reports all name an axis with [`Axis`].
//!
//! In a scenario and in a report an axis is written `"A"`, `"R"` or `"P"`. It is deserialised
//! from a plain string (not as a serde enum) so that, as a map key, it stays in the field path
//! of an error message.
//!
//! [`AxisSample`] is the one per-axis record of the plant's state and sensors: the plant
//! emulator produces it, the wire's truth record carries it (`transport::wire::AxisTruth`),
//! the soak trace flattens it into each axis's record, the lockstep trace nests it.
//! [`RefSample`] and [`LawTerms`] are the law's side: the reference it followed and its
//! internal terms, produced by `controller` and carried as they are by the wire's telemetry
//! (`transport::wire::AxisTelemetry`).

use std::fmt;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Number of axes of the platform.
pub const AXIS_COUNT: usize = 3;

/// The three gimbal axes, in wire order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Axis {
    /// Azimuth (outer, about OZ, continuous).
    A = 0,
    /// Roll (about OX, +/-80 deg).
    R = 1,
    /// Pitch (inner, about OY, +/-45 deg).
    P = 2,
}

impl Axis {
    /// All axes in wire order.
    pub const ALL: [Axis; AXIS_COUNT] = [Axis::A, Axis::R, Axis::P];

    /// The names in wire order.
    pub const NAMES: [&'static str; AXIS_COUNT] = ["A", "R", "P"];

    /// Index in per-axis arrays (wire order).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The one-letter name used in scenarios and reports.
    pub fn name(self) -> &'static str {
        Self::NAMES[self.index()]
    }

    /// The same as [`Axis::name`].
    pub fn as_str(self) -> &'static str {
        self.name()
    }

    /// Parses `"A"`, `"R"` or `"P"`.
    pub fn from_name(name: &str) -> Option<Axis> {
        Self::ALL.into_iter().find(|a| a.name() == name)
    }
}

impl fmt::Display for Axis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Status bits of one axis sample ([`AxisSample::status`], also carried on the wire).
pub mod status {
    /// The axis is at a hard stop.
    pub const AT_STOP: u32 = 1 << 0;
    /// Friction is in its stick state (physical model).
    pub const STUCK: u32 = 1 << 1;
    /// The drive saturates: `|u| >= phi_max` or the current limit is reached.
    pub const SATURATED: u32 = 1 << 2;
}

/// What one axis looks like at a sample time `t_k`: its true state and what its sensors read.
///
/// Plain `repr(C)` data (no pointers), so the wire's truth record can carry it verbatim in
/// shared memory; its JSON form (the soak trace's per-axis fields) is its field names.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AxisSample {
    /// True (inertial) angle, rad.
    pub angle_rad: f64,
    /// True (inertial) rate, rad/s.
    pub rate_rad_s: f64,
    /// Armature current, A (0 for the reference model).
    pub current_a: f64,
    /// What the controller sees: the encoder angle, rad (exact when the encoder is off).
    pub measured_angle_rad: f64,
    /// What the controller sees: the gyro rate, rad/s (exact when the gyro is off).
    pub measured_rate_rad_s: f64,
    /// Encoder reading in counts: `round(theta / q)` (0 when the encoder is off).
    pub encoder_counts: i64,
    /// Gyro reading in LSB: `round(w_m / qw)` (0 when the gyro is off).
    pub gyro_lsb: i64,
    /// Bits of [`status`].
    pub status: u32,
}

/// theta_d, theta_d', theta_d'' at one time, rad, rad/s, rad/s^2: the reference a law follows
/// (`controller::reference`), as the wire's telemetry carries it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RefSample {
    pub pos_rad: f64,
    pub vel_rad_s: f64,
    pub acc_rad_s2: f64,
}

/// The internal terms of one step, for logs and plots. Terms a law does not have are 0.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LawTerms {
    /// e1 = theta - theta_d, rad.
    pub e1_rad: f64,
    /// e2 = theta' - theta_d', rad/s.
    pub e2_rad_s: f64,
    /// Sliding variable s.
    pub s: f64,
    /// Switching gain kbar in force (k for a constant gain).
    pub kbar: f64,
    /// The bound D = d0 + d1 |e1| + d2 e2^2 used in u_k (with the estimates for the adaptive laws).
    pub d_bound: f64,
    /// The estimates d0h, d1h, d2h used in u_k (the fixed d's for Method 2, 0 for PID).
    pub d_hat: [f64; 3],
    /// Equivalent part of u: `(1/B0)[theta_d'' + A0 theta' - (k0 + k1 alpha |e1|^(alpha-1)) |e2|^(2-beta) sgn(e2)/(k2 beta)]`.
    /// For PID: the proportional part `-Kp e1`.
    pub u_eq: f64,
    /// Switching part of u: `(1/B0)[-(D + eta) sgn(s) - kbar s]`. For PID: `-(Ki I + Kd e2)`.
    pub u_sw: f64,
    /// PID integral I, rad s (0 for the SMCs).
    pub integral: f64,
}

impl Serialize for Axis {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Axis {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Axis;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("an axis name: `A`, `R` or `P`")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Axis, E> {
                Axis::from_name(v)
                    .ok_or_else(|| E::invalid_value(serde::de::Unexpected::Str(v), &self))
            }
        }
        d.deserialize_str(V)
    }
}

impl schemars::JsonSchema for Axis {
    fn schema_name() -> String {
        "Axis".to_string()
    }

    fn json_schema(_: &mut schemars::gen::SchemaGenerator) -> schemars::schema::Schema {
        use schemars::schema::{InstanceType, Metadata, SchemaObject};
        SchemaObject {
            metadata: Some(Box::new(Metadata {
                description: Some("A gimbal axis: `A` azimuth, `R` roll, `P` pitch.".to_string()),
                ..Default::default()
            })),
            instance_type: Some(InstanceType::String.into()),
            enum_values: Some(Self::NAMES.iter().map(|n| (*n).into()).collect()),
            ..Default::default()
        }
        .into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_index_and_serde_agree() {
        for (i, a) in Axis::ALL.into_iter().enumerate() {
            assert_eq!(a.index(), i);
            assert_eq!(Axis::from_name(a.name()), Some(a));
            let json = serde_json::to_string(&a).unwrap();
            assert_eq!(json, format!("\"{}\"", a.name()));
            assert_eq!(serde_json::from_str::<Axis>(&json).unwrap(), a);
        }
        assert_eq!(Axis::from_name("X"), None);
    }

    #[test]
    fn a_wrong_name_says_what_is_expected() {
        let e = serde_json::from_str::<Axis>("\"Y\"")
            .unwrap_err()
            .to_string();
        assert!(e.contains("an axis name: `A`, `R` or `P`"), "{e}");
    }

    #[test]
    fn the_schema_lists_the_three_names() {
        let s = serde_json::to_value(schemars::schema_for!(Axis)).unwrap();
        assert_eq!(s["enum"], serde_json::json!(["A", "R", "P"]));
        assert_eq!(s["type"], "string");
    }
}
