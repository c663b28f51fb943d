//! The controller's configuration (TOML): its own nominal platform model, gains, filter, site,
//! target, antenna lever arm and timeouts. Separate from the plant's "true" platform, so a
//! model mismatch can be tested.

use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

use platform::{JetParams, PlatformParams};
pub use protocol::Site;
pub use protocol::geodesy::SiteCapture;

/// Why a controller configuration could not be had.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read controller config {path}: {source}")]
    Io {
        /// The file's path.
        path: String,
        /// What reading it said.
        source: std::io::Error,
    },
    /// The file is not a valid controller configuration (TOML, or its fields).
    #[error("controller config {path}: {source}")]
    Parse {
        /// The file's path.
        path: String,
        /// What the TOML parser said.
        source: toml::de::Error,
    },
    /// A value out of its range, or values that contradict each other.
    #[error("controller config: {0}")]
    Invalid(String),
}

/// The station to keep, in {I}.
pub use platform::StationPose as Target;

/// Position of the GPS antenna relative to the CM, in {B}.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LeverArm {
    /// Forward of the CM (x of {B}), m.
    pub x_m: f64,
    /// Sideways of the CM (y of {B}), m.
    pub y_m: f64,
}

/// Which estimator turns fixes into the pose and rate the law feeds back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EstimatorKind {
    /// The fixes themselves, rate by backward difference (§5's noise-free simulations).
    None,
    /// §6.1: Butterworth low-pass, rate by backward difference.
    Butterworth,
    /// Kalman filter on position, velocity and force bias with the commanded thrust as input.
    Kalman,
    /// The Kalman filter's LF states plus a wave-frequency resonator per axis (Fossen): the
    /// law fed the low-frequency estimate only (see [`crate::wave_filter`]).
    #[serde(rename = "wave-filter")]
    WaveFilter,
}

impl EstimatorKind {
    /// Its name in configurations and reports (`none`, `butterworth`, `kalman`,
    /// `wave-filter`).
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Butterworth => "butterworth",
            Self::Kalman => "kalman",
            Self::WaveFilter => "wave-filter",
        }
    }
}

impl std::str::FromStr for EstimatorKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(Self::None),
            "butterworth" => Ok(Self::Butterworth),
            "kalman" => Ok(Self::Kalman),
            "wave-filter" => Ok(Self::WaveFilter),
            _ => Err(format!(
                "unknown estimator {s:?}: none, butterworth, kalman or wave-filter"
            )),
        }
    }
}

/// §6.1's Butterworth low-pass on x, y and unwrapped ψ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ButterworthConfig {
    /// 1 to 8.
    pub order: usize,
    /// A fixed cutoff, Hz. Absent: `cutoff_per_crossover` × the loop's crossover.
    pub cutoff_hz: Option<f64>,
    /// The rule: the cutoff as a multiple of the loop's gain crossover ω_c = 3.06 ω_n.
    pub cutoff_per_crossover: f64,
}

impl Default for ButterworthConfig {
    /// Second order at 8 × ω_c: 10° of lag at the crossover, where the loop's phase margin
    /// is decided (at ω_n = 0.04: ω_c = 0.122 rad/s, cutoff 0.98 rad/s = 0.156 Hz). The old
    /// 0.05 Hz (10° at ω_n, 32° at ω_c) left ζ ≈ 0.2; see README "The closed loop".
    fn default() -> Self {
        Self {
            order: 2,
            cutoff_hz: None,
            cutoff_per_crossover: 8.0,
        }
    }
}

/// The Kalman filter of [`crate::estimator::KalmanAxis`], one per axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KalmanConfig {
    /// The position receiver's σ per axis, m (measurement variance σ²). Default: the ZED-F9P
    /// recording's 1.42 m.
    pub position_sigma_m: f64,
    /// The heading receiver's σ, degrees. Default: the Trimble recording's 0.46°.
    pub heading_sigma_deg: f64,
    /// The position/velocity estimate's bandwidth ω_e as a multiple of the loop's crossover
    /// ω_c = 3.06 ω_n: the white-acceleration density is q = σ² ω_e⁴ (a double integrator's
    /// steady-state Kalman filter has its poles at ω_e (−1 ± j)/√2 for that q).
    pub bandwidth_per_crossover: f64,
    /// The force bias's bandwidth as a multiple of ω_n: bias random-walk density σ² ω_b⁶.
    pub bias_bandwidth_per_omega_n: f64,
    /// The jets' lag as the filter models it, s. Absent: the thrust chain's equivalent lag
    /// I_r / (b + K_m) from `[jets]` (0.50 s at the defaults). The analysis prefers it to the
    /// 1 s azimuth lag: ζ 0.719 vs 0.688 at ω_n = 0.04, 0.586 vs 0.551 at 0.11.
    pub actuator_lag_s: Option<f64>,
}

impl Default for KalmanConfig {
    fn default() -> Self {
        Self {
            position_sigma_m: 1.42,
            heading_sigma_deg: 0.46,
            bandwidth_per_crossover: 2.0,
            bias_bandwidth_per_omega_n: 4.0,
            actuator_lag_s: None,
        }
    }
}

/// The wave-filtering observer of [`crate::wave_filter`] (`[estimator.wave_filter]`): its
/// resonator and its LF part's bandwidths (the receivers' σ and the jets' lag are
/// `[estimator.kalman]`'s: they are the receivers' and the jets', not a filter's).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WaveFilterConfig {
    /// ω₀, the resonator's frequency: the sea's spectral peak, rad/s. The rig gives it from
    /// the scenario's sea (`SeaState::peak_frequency`); the default is the peak of the
    /// paper's sea, Pierson–Moskowitz fully developed at 15 kn (T_z 4.40 s, ω_p 1.013 rad/s).
    /// Not estimated online: the wave motion in the fixes (σ 0.08–0.09 m in x and y on
    /// paper-fig16, README) is 16 times below the ZED-F9P's 1.42 m, so its frequency cannot
    /// be told from the fixes; a sea-state estimate needs a motion sensor, and the rig knows
    /// the sea it makes.
    pub peak_frequency_radps: f64,
    /// λ, the resonator's relative damping: 0.1, Fossen's usual value (a spectral peak as
    /// broad as a Pierson–Moskowitz sea's, with the notch it makes in the LF estimate deep at
    /// ω₀ and ±λω₀ wide).
    pub relative_damping: f64,
    /// d, the notch: the LF velocity's answer to a sine at ω₀ in the fixes as a fraction of
    /// the Kalman filter's. 0.1 (−20 dB). It sets the resonator's intensity against the fixes'
    /// noise: the steady-state (causal) filter keeps the square root of Wiener's ratio
    /// 1/(1 + S_w(ω₀)/R) (the module's test measures it within 10 % for d = 0.1–0.5), so
    /// S_w(ω₀) = σ_w²/(λω₀) = (1/d² − 1) r T, r the receiver's variance, T the fix interval:
    /// σ_w = 2.0 m in x and y. That is a design intensity, not the sea's: the real wave motion
    /// is 0.08–0.09 m on paper-fig16 without noise (README), and a resonator that small would
    /// hide under the 1.42 m noise and notch almost nothing (d = 0.91). At the crossover
    /// ω_c = 0.12 rad/s (ω_n 0.04) the resonator's density is 6 % of the noise's, so the LF
    /// estimate there is within 3 % of the Kalman filter's and the loop keeps its margins
    /// (README's analysis table: the test `the_wave_filter_keeps_the_loops_damping`).
    pub notch_depth: f64,
    /// The LF position/velocity bandwidth as a multiple of the loop's crossover, as
    /// [`KalmanConfig::bandwidth_per_crossover`]. 1.0 (the Kalman filter's 2.0 halved): the
    /// receivers' wander inside the crossover is what turns the jets once the waves are
    /// filtered out (README, "Azimuth travel"), and the LF estimate's bandwidth is where it gets
    /// in. On paper-fig16 with the ZED-F9P noise (`hil sim --estimator wave-filter`, the other
    /// keys at their defaults): 2.0 → 12 289 °/h, 1.5 → 9 932, 1.0 → 7 221, 0.9 → 6 604, with
    /// the second-half maximum error 3.47, 3.63, 3.96, 4.07 m; 1.0 is the lowest within
    /// 0.5 m of the Kalman filter's 3.53 m (issue 25's bound), and it damps the loop more, not
    /// less (ζ 0.72 at ω_n 0.04 against 0.68 at 2.0: `hil analyze --estimator wave-filter`).
    pub bandwidth_per_crossover: f64,
    /// The LF bias bandwidth as a multiple of ω_n, as
    /// [`KalmanConfig::bias_bandwidth_per_omega_n`]. 0.5: ω_b = 0.02 rad/s at ω_n 0.04, a sixth
    /// of the crossover ω_c = 0.12 rad/s. The Kalman filter's 4.0 puts the bias at 0.16 rad/s,
    /// above the crossover, where it passes the receivers' noise into the demand as the law's
    /// integral would: with 2.0 above, 4.0 → 0.5 alone takes the azimuth travel from 15 602 to
    /// 12 289 °/h, the energy from 191 807 to 187 873 kJ and the second-half maximum from 3.64
    /// to 3.47 m; below 0.5 nothing more moves (0.25: 12 288 °/h).
    pub bias_bandwidth_per_omega_n: f64,
    /// The yaw axis's LF bandwidth as a multiple of the crossover (x and y have
    /// `bandwidth_per_crossover`). 0.7: the heading receiver's noise (the
    /// Trimble's 0.46°, 30 m from each jet) turns the jets by differential thrust; without it
    /// the travel is 6 384 °/h against 7 221. 0.7 → 6 656 °/h at ζ 0.694 (ω_n 0.04); 0.5 →
    /// 6 427 at ζ 0.625, 0.2 → 6 171: below 0.7 the yaw loop's damping goes faster than the
    /// travel. The second-half heading error 2.09° (station limit 10°).
    pub yaw_bandwidth_per_crossover: f64,
}

impl Default for WaveFilterConfig {
    fn default() -> Self {
        Self {
            peak_frequency_radps: 1.013,
            relative_damping: 0.1,
            notch_depth: 0.1,
            bandwidth_per_crossover: 1.0,
            bias_bandwidth_per_omega_n: 0.5,
            yaw_bandwidth_per_crossover: 0.7,
        }
    }
}

/// The estimator between the receivers and the law (`[estimator]`), and its tuning.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Which estimator (the Kalman filter by default).
    pub kind: EstimatorKind,
    /// The fix rate expected of the receivers (the paper's 5 Hz): what the estimators are
    /// designed for until the rate is measured. A receiver measured at another rate (more than
    /// 5 % off, from three intervals on) is steered at its own: the Butterworth is designed
    /// again for it, the gap, timeout and azimuth step follow it, and one warning says what it
    /// costs (see [`crate::fix_rate`]).
    pub fix_rate_hz: f64,
    /// §6.1's Butterworth, when `kind = "butterworth"`.
    pub butterworth: ButterworthConfig,
    /// The Kalman filter's tuning, when `kind = "kalman"` (and the receivers' σ and the
    /// jets' lag for `kind = "wave-filter"`).
    pub kalman: KalmanConfig,
    /// The wave-filtering observer's tuning, when `kind = "wave-filter"`.
    pub wave_filter: WaveFilterConfig,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            kind: EstimatorKind::Kalman,
            fix_rate_hz: 5.0,
            butterworth: ButterworthConfig::default(),
            kalman: KalmanConfig::default(),
            wave_filter: WaveFilterConfig::default(),
        }
    }
}

impl EstimatorConfig {
    /// The Butterworth's cutoff at ω_n, Hz: the fixed one, or the rule's.
    pub fn butterworth_cutoff_hz(&self, omega_n: f64) -> f64 {
        self.butterworth.cutoff_hz.unwrap_or(
            self.butterworth.cutoff_per_crossover
                * crate::estimator::CROSSOVER_PER_OMEGA_N
                * omega_n
                / (2.0 * std::f64::consts::PI),
        )
    }
}

/// What a receiver may say before it is believed. Each refusal is counted and logged; a run of
/// refusals of one kind that agree among themselves, at least [`Plausibility::resync_after`]
/// of them over at least [`Plausibility::resync_after_s`] (on the receivers' clock, and
/// arriving over half as long: see [`crate::reacceptance`]), means the world, not the sentence,
/// changed (the receiver's clock jumped, the platform really moved while fixes were away, the
/// dual-antenna heading really is the other way): the run's last fix or heading is then taken
/// and the estimator starts again from it, so no lie can lock the controller out, and no burst
/// of lies written in a moment can take it over.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Plausibility {
    /// Fixes farther than this from the site (the origin of {I}) are refused, m. 10 km: a DP
    /// platform keeps station within metres of its site; a fix at 90° N is 5 900 km away.
    pub site_radius_m: f64,
    /// A fix farther than this from where the estimator puts the platform (last pose + rate ×
    /// elapsed time) is refused, m. 25 m is 18 σ of the ZED-F9P's 1.42 m, above the drift of a
    /// 10 s outage in set B (≤ 5 m), far below a 1 km lie.
    pub position_gate_m: f64,
    /// A fix dated more than this after the last one, beyond the wall-clock time between them,
    /// is refused, s. 30 s: three times the longest outage the rig's scenarios inject, while a
    /// receiver's clock gone wrong is off by hours, a day or a GPS week rollover.
    pub max_fix_lead_s: f64,
    /// The platform's fastest yaw rate, °/s; a heading that moved faster (plus
    /// `heading_noise_margin_deg`) is refused. 5 °/s: the jets' largest yaw moment, 3 × 20 kN at
    /// the vertices' 24.2 m, gives I_zz = 2.49e8 kg m² at most 0.33 °/s² (less with added
    /// inertia and drag), so 5 °/s takes 15 s of full moment unopposed.
    pub max_yaw_rate_dps: f64,
    /// Allowance for heading noise in that check, °: 10 σ of the 0.46 ° heading noise.
    pub heading_noise_margin_deg: f64,
    /// Agreeing refusals of one kind in a row before they are taken as the new truth (with
    /// `resync_after_s`). 5: one second of fixes at 5 Hz; a single lying sentence never
    /// reaches it.
    pub resync_after: u32,
    /// The receivers' time such a run must cover before it is believed, each report standing
    /// for one fix interval, s; and it must have arrived over half as long. 1 s: five
    /// intervals at 5 Hz (the count rules there, as before), ten at 10 Hz; longer than any
    /// one interval of a 1 Hz receiver, so a burst written inside one interval, with whatever
    /// times in it, is never believed. A real change costs this long of refused fixes (the
    /// safe-state timeout, 2 s, is longer: the jets hold their last command meanwhile).
    pub resync_after_s: f64,
}

impl Default for Plausibility {
    fn default() -> Self {
        Self {
            site_radius_m: 10_000.0,
            position_gate_m: 25.0,
            max_fix_lead_s: 30.0,
            max_yaw_rate_dps: 5.0,
            heading_noise_margin_deg: 5.0,
            resync_after: 5,
            resync_after_s: 1.0,
        }
    }
}

/// A jet known lost (no fault detection: the operator, or the rig, says so): from
/// `from_time_s` on, the allocation is re-derived for the two jets left (see
/// [`crate::allocation::Allocator::without_jet`]) and the lost one is told no thrust, its
/// azimuth held.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FailedJet {
    /// The jet lost (A, B or C).
    pub jet: platform::Jet,
    /// The receivers' time from which it is lost, s after midnight of the first fix's day (UTC
    /// time of day, and beyond it across midnight); 0: lost from the start.
    #[serde(default)]
    pub from_time_s: f64,
}

/// How a demand becomes thrusts and azimuths.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum AllocationKind {
    /// The minimum-norm pseudo-inverse (23) with the saturation scale and the idle floor.
    #[default]
    Pinv,
    /// The constrained QP (see `crate::qp_allocation`): thrust limits, idle, the azimuth-rate
    /// limit over one fix interval, the demand as a penalty.
    Qp,
}

impl AllocationKind {
    /// Its name in configurations and reports (`pinv`, `qp`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Pinv => "pinv",
            Self::Qp => "qp",
        }
    }
}

impl std::str::FromStr for AllocationKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "pinv" => Ok(Self::Pinv),
            "qp" => Ok(Self::Qp),
            _ => Err(format!("unknown allocation {s:?}: pinv or qp")),
        }
    }
}

/// What the controller writes on its jets link (see `protocol::jets::JetsFormat`).
pub use protocol::jets::JetsFormat;

/// Which sentence is the position fix (one command frame per such fix).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PositionSentence {
    /// GGA: time, position and fix quality.
    #[serde(rename = "GGA")]
    Gga,
    /// RMC: time, position, date and mode (its mode judged as a GGA quality).
    #[serde(rename = "RMC")]
    Rmc,
}

/// The controller's whole configuration (its TOML file): the law's ω_n (22), the sentences
/// steered by and their plausibility, the estimator, the allocation, the jets line, and the
/// controller's own nominal model of the platform and its jets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// ω_n of (22), rad/s.
    pub omega_n: f64,
    /// No valid fix (or heading) for this long → safe state, s; the floor of the timeout: a
    /// receiver measured slower than 0.8 Hz gets 2.5 of its intervals (see
    /// [`crate::fix_rate`]; at 0.5 Hz, 5 s).
    pub fix_timeout_s: f64,
    /// A fix interval longer than this resets the differentiator, s; the floor of the gap: a
    /// receiver measured slower than 5 Hz gets 2.5 of its intervals (at 1 Hz, 2.5 s).
    pub gap_s: f64,
    /// Longest sentence accepted, characters with CRLF. Default 102, gpsd's limit, because the
    /// receivers a DP platform carries write up to 94 (NMEA 0183 says 82; those longer are
    /// taken and counted as `longer_than_82`). `strict_nmea` brings it down to 82.
    pub max_sentence_chars: usize,
    /// Refuse every sentence over NMEA 0183's 82 characters, whatever `max_sentence_chars` says.
    pub strict_nmea: bool,
    /// GGA fix qualities steered by: 1 GPS, 2 DGPS, 3 PPS, 4 RTK fixed, 5 RTK float. Not 6
    /// (dead reckoning), 7 (manual input) or 8 (simulator): those are refused and counted. With
    /// `position_sentence = "RMC"` the RMC's mode is judged by the same list (A 1, D 2, P 3,
    /// R 4, F 5, E 6, M 7, S 8).
    pub accepted_gga_qualities: Vec<u8>,
    /// Trimble `$PTNL,AVR` qualities whose yaw is steered by: 3 (RTK fixed) alone by default.
    /// The yaw is the direction of a baseline of a metre or less between two antennas: only a
    /// carrier-phase fixed solution gives it to a fraction of a degree (1 autonomous, 2 RTK
    /// float and 4 DGPS err by centimetres to metres along it, tens of degrees of yaw). Others
    /// are refused and counted (`refused_heading_quality`); an AVR without a yaw is `no_fix`.
    pub accepted_avr_qualities: Vec<u8>,
    /// Which sentence is the position fix (GGA by default).
    pub position_sentence: PositionSentence,
    /// Add (19)'s −M Rᵀ Ṙ Rᵀ ẋ term as the paper writes it. Off by default: for the plant's
    /// rigid-body equations, which keep the transport term (3) leaves out, that term is already
    /// accounted for (see `platform::Geometry::transport_q`).
    pub paper_rdot_term: bool,
    /// Keep every jet at or above its idle thrust through the null space of J (see
    /// [`crate::allocation`]); off = plain minimum norm.
    pub idle_null_space: bool,
    /// Hold the law's integral while the allocation saturates (conditional integration, see
    /// [`crate::law::control_law`]). The paper's law (20) has none; off = the paper's.
    pub anti_windup: bool,
    /// A file holding the key shared with the jets' side (at least 16 bytes): every command
    /// frame then carries an HMAC-SHA-256 tag (frame version 2) and the plant or jet controller
    /// applies nothing it cannot verify. Without it, frames are version 1 (CRC only).
    pub auth_key_file: Option<std::path::PathBuf>,
    /// `frame` (the default), `adam4024` (`[adam4024]` says which channel carries what),
    /// `trc` (IEC 61162-1 TRC demands, TRD read back; `[trc]` numbers the thrusters) or
    /// `modbus` (`[modbus]`: the jets' Modbus server).
    pub jets_format: JetsFormat,
    /// A jet lost (`[failed_jet]`); none by default.
    pub failed_jet: Option<FailedJet>,
    /// `pinv` (the paper's (23), the default) or `qp`.
    pub allocation: AllocationKind,
    /// The ADAM-4024 modules' channels and scaling, with `jets_format = "adam4024"`.
    pub adam4024: protocol::adam4024::Adam4024Config,
    /// The thruster numbers, talker and watchdog of a TRC/TRD line, with `jets_format = "trc"`.
    pub trc: protocol::trc::TrcConfig,
    /// The jets' Modbus server (unit id, watchdog, reply timeout), with `jets_format =
    /// "modbus"`.
    pub modbus: protocol::modbus::ModbusConfig,
    /// The site's origin (latitude, longitude, height): the local frame {I} fixes are taken to.
    pub site: Site,
    /// The station to keep, η_d in {I}: its heading as a compass gives it (`heading_deg`), or
    /// as the paper's ψ (`psi_deg`, counter-clockwise from east); see [`Target`].
    pub target: Target,
    /// Where the GPS antenna sits relative to the CM, in {B}: its lever arm r.
    pub antenna: LeverArm,
    /// The estimator turning fixes into the pose and rate the law feeds back.
    pub estimator: EstimatorConfig,
    /// The rules a fix or heading is judged by before it is believed.
    pub plausibility: Plausibility,
    /// The controller's own nominal platform model.
    pub model: PlatformParams,
    /// The controller's model of its jets (limits, lags): the allocation's limits, the Kalman
    /// filter's thrust lag and the analysis's jet dynamics.
    pub jets: JetParams,
    /// Further position references and the gyro, and the voting between them (none by
    /// default: the primary receiver alone, as the paper's).
    #[serde(skip_serializing_if = "crate::voting::VotingConfig::is_default")]
    pub voting: crate::voting::VotingConfig,
    /// The alarm monitor's limits and timings (see [`crate::alarms`]): observed, never acted
    /// on.
    pub alarms: crate::alarms::AlarmConfig,
    /// The wind sensor's MWV fed forward past the law (`[wind_feedforward]`; off by default:
    /// the paper's law has no disturbance feed-forward; see [`crate::wind_feedforward`]).
    #[serde(skip_serializing_if = "crate::wind_feedforward::WindFeedforwardConfig::is_default")]
    pub wind_feedforward: crate::wind_feedforward::WindFeedforwardConfig,
}

/// The ω_n a configuration may give, rad/s.
pub const OMEGA_N_RANGE: std::ops::RangeInclusive<f64> = 0.001..=2.0;

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            omega_n: 0.04,
            fix_timeout_s: 2.0,
            gap_s: 0.5,
            max_sentence_chars: protocol::nmea::MAX_RECEIVER_SENTENCE_CHARS,
            strict_nmea: false,
            accepted_gga_qualities: vec![1, 2, 3, 4, 5],
            accepted_avr_qualities: vec![protocol::nmea::Avr::RTK_FIXED],
            position_sentence: PositionSentence::Gga,
            paper_rdot_term: false,
            idle_null_space: true,
            anti_windup: true,
            auth_key_file: None,
            jets_format: JetsFormat::Frame,
            failed_jet: None,
            allocation: AllocationKind::Pinv,
            adam4024: Default::default(),
            trc: Default::default(),
            modbus: Default::default(),
            site: Site::default(),
            target: Target::default(),
            antenna: LeverArm::default(),
            estimator: EstimatorConfig::default(),
            plausibility: Plausibility::default(),
            model: PlatformParams::default(),
            jets: JetParams::default(),
            voting: crate::voting::VotingConfig::default(),
            alarms: crate::alarms::AlarmConfig::default(),
            wind_feedforward: Default::default(),
        }
    }
}

impl ControllerConfig {
    /// The sentence length limit in force (characters with CRLF).
    pub fn sentence_limit(&self) -> usize {
        if self.strict_nmea {
            self.max_sentence_chars
                .min(protocol::nmea::MAX_SENTENCE_CHARS)
        } else {
            self.max_sentence_chars
        }
    }

    /// Parses and validates a configuration; `path` names it in errors.
    pub fn from_toml_str(text: &str, path: &str) -> Result<Self, ConfigError> {
        let c: Self = toml::from_str(text).map_err(|source| ConfigError::Parse {
            path: path.into(),
            source,
        })?;
        c.validate()?;
        Ok(c)
    }

    /// Reads, parses and validates the configuration file at `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let shown = path.display().to_string();
        let text =
            links::supervision::read_text_bounded(path, links::supervision::MAX_CONFIG_FILE_BYTES)
                .map_err(|source| ConfigError::Io {
                    path: shown.clone(),
                    source,
                })?;
        Self::from_toml_str(&text, &shown)
    }

    /// Checks every value is in its range and the values agree with each other.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::Invalid(format!(
                    "{name} must be positive, got {v}"
                )))
            }
        };
        // The loop is analysed stable for ω_n 0.02–0.11 (README); past 2 rad/s its crossover
        // (3.06 ω_n) is beyond the jets' 1 s lags many times over, and at 1e300 the gains are
        // infinite: one constant command for ever.
        if !(OMEGA_N_RANGE.contains(&self.omega_n)) {
            return Err(ConfigError::Invalid(format!(
                "omega_n = {}: must lie in {:?} rad/s (the loop is analysed stable from 0.02 to 0.11)",
                self.omega_n, OMEGA_N_RANGE
            )));
        }
        pos("fix_timeout_s", self.fix_timeout_s)?;
        self.alarms.validate().map_err(ConfigError::Invalid)?;
        self.jets.validate().map_err(ConfigError::Invalid)?;
        pos(
            "jets.bollard_thrust_at_max_speed_n (the allocation's full thrust)",
            self.jets.bollard_thrust_at_max_speed_n,
        )?;
        // The station is kept where fixes are believed: within the site's radius.
        let t = &self.target;
        if !(t.x_m.hypot(t.y_m) <= self.plausibility.site_radius_m && t.psi_deg.is_finite()) {
            return Err(ConfigError::Invalid(format!(
                "target ({}, {}) m, psi_deg {}: the station must be finite and within \
                 plausibility.site_radius_m = {} m of the site (fixes farther are refused)",
                t.x_m, t.y_m, t.psi_deg, self.plausibility.site_radius_m
            )));
        }
        let arm = (self.antenna.x_m, self.antenna.y_m);
        if !(arm.0.abs() <= 200.0 && arm.1.abs() <= 200.0) {
            return Err(ConfigError::Invalid(format!(
                "antenna ({}, {}) m: the lever arm must be finite and within 200 m of the CM",
                arm.0, arm.1
            )));
        }
        let site = &self.site;
        if !(site.lat_deg.abs() <= 90.0
            && site.lon_deg.abs() <= 180.0
            && site.height_m.abs() <= 20_000.0
            && site.geoid_separation_m.abs() < 200.0)
        {
            return Err(ConfigError::Invalid(format!(
                "site ({}, {}, height {} m, geoid {} m): latitude within ±90°, longitude within \
                 ±180°, height within ±20 km and geoid separation within ±200 m",
                site.lat_deg, site.lon_deg, site.height_m, site.geoid_separation_m
            )));
        }
        // A jets format without room for a MAC, its table's own checks, and its far end's
        // watchdog: that is for a dead controller, so it must outlast a live one without fixes
        // (safe after fix_timeout_s, writing idle every 0.1 s tick).
        let far_end: Option<(&str, Result<(), String>, f64, &str)> = match self.jets_format {
            JetsFormat::Frame => None,
            JetsFormat::Adam4024 => Some((
                "adam4024",
                self.adam4024.validate().map_err(|e| e.to_string()),
                self.adam4024.watchdog_s,
                "the modules",
            )),
            JetsFormat::Trc => Some((
                "trc",
                self.trc.validate().map_err(|e| e.to_string()),
                self.trc.watchdog_s,
                "the drives",
            )),
            JetsFormat::Modbus => Some((
                "modbus",
                self.modbus.validate().map_err(|e| e.to_string()),
                self.modbus.watchdog_s,
                "the server",
            )),
        };
        if self.auth_key_file.is_some()
            && let Some(why) = self.jets_format.refuses_a_key()
        {
            return Err(ConfigError::Invalid(why.into()));
        }
        if let Some((table, valid, watchdog_s, who)) = far_end {
            valid.map_err(ConfigError::Invalid)?;
            if watchdog_s <= self.fix_timeout_s + 0.1 {
                return Err(ConfigError::Invalid(format!(
                    "[{table}] watchdog_s {watchdog_s} must exceed fix_timeout_s + the 0.1 s tick ({} s): {who} would idle the jets before the controller's own safe state",
                    self.fix_timeout_s + 0.1
                )));
            }
        }
        pos("gap_s", self.gap_s)?;
        let e = &self.estimator;
        pos("estimator.fix_rate_hz", e.fix_rate_hz)?;
        if !(1..=8).contains(&e.butterworth.order) {
            return Err(ConfigError::Invalid(format!(
                "estimator.butterworth.order {} is not within 1..=8",
                e.butterworth.order
            )));
        }
        pos(
            "estimator.butterworth.cutoff_per_crossover",
            e.butterworth.cutoff_per_crossover,
        )?;
        if e.kind == EstimatorKind::Butterworth {
            let fc = e.butterworth_cutoff_hz(self.omega_n);
            if !(fc > 0.0 && fc < e.fix_rate_hz / 2.0) {
                return Err(ConfigError::Invalid(format!(
                    "estimator.butterworth: the cutoff {fc} Hz (cutoff_hz, or cutoff_per_crossover × 3.06 ω_n) must lie between 0 and half the fix rate"
                )));
            }
        }
        let k = &e.kalman;
        pos("estimator.kalman.position_sigma_m", k.position_sigma_m)?;
        pos("estimator.kalman.heading_sigma_deg", k.heading_sigma_deg)?;
        pos(
            "estimator.kalman.bandwidth_per_crossover",
            k.bandwidth_per_crossover,
        )?;
        pos(
            "estimator.kalman.bias_bandwidth_per_omega_n",
            k.bias_bandwidth_per_omega_n,
        )?;
        if let Some(l) = k.actuator_lag_s
            && !(l.is_finite() && l >= 0.0)
        {
            return Err(ConfigError::Invalid(format!(
                "estimator.kalman.actuator_lag_s must be 0 or more, got {l}"
            )));
        }
        let w = &e.wave_filter;
        pos(
            "estimator.wave_filter.peak_frequency_radps",
            w.peak_frequency_radps,
        )?;
        pos(
            "estimator.wave_filter.bandwidth_per_crossover",
            w.bandwidth_per_crossover,
        )?;
        pos(
            "estimator.wave_filter.bias_bandwidth_per_omega_n",
            w.bias_bandwidth_per_omega_n,
        )?;
        pos(
            "estimator.wave_filter.yaw_bandwidth_per_crossover",
            w.yaw_bandwidth_per_crossover,
        )?;
        if !(w.notch_depth.is_finite() && w.notch_depth > 0.0 && w.notch_depth < 1.0) {
            return Err(ConfigError::Invalid(format!(
                "estimator.wave_filter.notch_depth {} is not within (0, 1): the fraction of the Kalman filter's answer at the waves' peak the LF estimate keeps",
                w.notch_depth
            )));
        }
        if !(w.relative_damping.is_finite() && w.relative_damping > 0.0 && w.relative_damping < 1.0)
        {
            return Err(ConfigError::Invalid(format!(
                "estimator.wave_filter.relative_damping {} is not within (0, 1): the resonator must be underdamped to have a peak",
                w.relative_damping
            )));
        }
        // The resonator must sit between the loop's crossover and the fixes' Nyquist rate: at
        // or below the crossover it would take the platform's own motion for waves; above
        // Nyquist the fixes cannot show it.
        let wc = crate::estimator::CROSSOVER_PER_OMEGA_N * self.omega_n;
        let nyquist = std::f64::consts::PI * e.fix_rate_hz;
        if e.kind == EstimatorKind::WaveFilter
            && !(w.peak_frequency_radps > 2.0 * wc && w.peak_frequency_radps < nyquist)
        {
            return Err(ConfigError::Invalid(format!(
                "estimator.wave_filter.peak_frequency_radps {} must lie between twice the loop's crossover ({:.3} rad/s at omega_n {}) and the fixes' Nyquist frequency ({:.2} rad/s)",
                w.peak_frequency_radps,
                2.0 * wc,
                self.omega_n,
                nyquist
            )));
        }
        if !(12..=protocol::nmea::MAX_LINE_BYTES).contains(&self.max_sentence_chars) {
            return Err(ConfigError::Invalid(format!(
                "max_sentence_chars {} is not within 12..=128",
                self.max_sentence_chars
            )));
        }
        let pl = &self.plausibility;
        // 100 m: 14 times paper-fig16's largest excursion (7.1 m), so a platform keeping station
        // is never refused its own fixes; 1 000 km: beyond it the site's tangent plane, in which
        // the law steers, is no longer flat to within the fixes' noise.
        if !(pl.site_radius_m.is_finite() && (100.0..=1e6).contains(&pl.site_radius_m)) {
            return Err(ConfigError::Invalid(format!(
                "plausibility.site_radius_m {} is not within 100..=1000000 m",
                pl.site_radius_m
            )));
        }
        pos("plausibility.position_gate_m", pl.position_gate_m)?;
        self.voting.validate().map_err(ConfigError::Invalid)?;
        self.wind_feedforward
            .validate()
            .map_err(ConfigError::Invalid)?;
        pos("plausibility.max_fix_lead_s", pl.max_fix_lead_s)?;
        pos("plausibility.max_yaw_rate_dps", pl.max_yaw_rate_dps)?;
        pos(
            "plausibility.heading_noise_margin_deg",
            pl.heading_noise_margin_deg,
        )?;
        if !(1..=1000).contains(&pl.resync_after) {
            return Err(ConfigError::Invalid(format!(
                "plausibility.resync_after {} is not within 1..=1000",
                pl.resync_after
            )));
        }
        // Up to a minute: beyond it a real change (a clock jump, antennas swapped) would keep
        // the platform in the safe state for longer than any outage the rig rides out.
        if !(pl.resync_after_s.is_finite() && (0.0..=60.0).contains(&pl.resync_after_s)) {
            return Err(ConfigError::Invalid(format!(
                "plausibility.resync_after_s {} is not within 0..=60 s",
                pl.resync_after_s
            )));
        }
        platform::Geometry::new(&self.model)
            .map_err(|e| ConfigError::Invalid(format!("model: {e}")))?;
        Ok(())
    }
}
