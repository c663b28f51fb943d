//! Voting between position references (DP practice's "position reference handling"): the
//! primary receiver (`gnss1`, the intake's fix) and the further ones of `[[voting.references]]`
//! each give a position of G through its own lever arm; each is tested against the median of
//! the others (three or more), against the estimator's prediction, and for a frozen output;
//! a reference suspect for `reject_after_s` is rejected, one clear for `accept_after_s` is
//! taken back (hysteresis); the position steered by is the weighted mean of the accepted
//! ones, weights from each one's variance about the consensus. Two references cannot vote:
//! their disagreement is detected and reported, and the controller steers by their weighted
//! mean. The gyro's heading is cross-checked against the GNSS compass's. Sans-IO: fed lines,
//! times and the fix.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use protocol::LocalFrame;
use protocol::nmea::{Sentence, parse_sentence};

/// The primary reference's name: the intake's own position receiver.
pub const PRIMARY: &str = "gnss1";

/// Most events held between two [`Voting::drain_events_into`]: a few a minute in a fault,
/// none when all agree; past it they are counted ([`Voting::events_dropped`]), not held.
pub const MAX_VOTING_EVENTS: usize = 256;

/// `[[voting.references]]`: one further position reference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceConfig {
    /// Its name (`gnss2`, `gnss3`, …), as the plant's `[[sensors.gnss]]` and the link name it.
    pub name: String,
    /// Its antenna in {B} relative to G, m.
    pub antenna_x_m: f64,
    /// y of its antenna in {B}, m.
    pub antenna_y_m: f64,
}

/// `[voting]`: the references beyond the primary and the tests' limits. The limits are set
/// against the recorded noise (the ZED-F9P recording: σ 1.42 m horizontal, strongly
/// correlated over tens of seconds, so averaging over seconds does not shrink it) and the
/// fault to catch (a drift of 0.05 m/s rejected before the platform has moved 2 m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VotingConfig {
    /// Further references; none: the primary alone, no voting (today's controller).
    pub references: Vec<ReferenceConfig>,
    /// A gyrocompass's heading arrives on the `gyro` input, to be cross-checked against the
    /// compass's (the compass is steered by; the gyro is the check).
    pub gyro: bool,
    /// A reference farther than this from the median of the accepted ones (three or more) is
    /// suspect, m. 5 m: above the largest distance of a receiver from the median of three
    /// under the recorded noise (2.84 m over three-gnss.toml's hour, the README's table), and low enough that a 0.05 m/s drift, a third of the weighted mean until it is
    /// suspect, has pulled the platform by 5/3 = 1.7 m < 2 m when it is dropped.
    pub reject_m: f64,
    /// A rejected reference closer than this to the consensus is clear, m (hysteresis: half
    /// of `reject_m`, so a receiver at the edge does not flap).
    pub accept_m: f64,
    /// A reference farther than this from the estimator's prediction is suspect, m. 8 m: a
    /// receiver's distance from the prediction stays within 3.27 m over three-gnss.toml's hour
    /// (its noise; the prediction over one fix is good to centimetres); a 10 m jump goes
    /// through it, which isolates the jumper when two references cannot vote.
    pub prediction_gate_m: f64,
    /// Suspect this long in a row → rejected, s. 2 s (10 fixes at 5 Hz): one multipath spike
    /// does not reject; a 10 m jump is out within 2 s.
    pub reject_after_s: f64,
    /// Clear this long in a row → accepted again, s. 60 s: longer than the recorded noise's
    /// correlation time, so a receiver wandering at the limit is not taken back and dropped
    /// again every few seconds.
    pub accept_after_s: f64,
    /// Two accepted references farther apart than this disagree, m. 6 m: two receivers each within
    /// 2.84 m of the median (the recorded noise over an hour) are within 5.7 m of each other;
    /// a 0.05 m/s drift goes through it in two minutes (the README's table).
    pub disagreement_m: f64,
    /// A reference whose output repeats bit for bit this long while another's changes is
    /// frozen, s. 1 s: at 5 Hz five equal fixes; a live receiver's noise changes the last digit
    /// (1.9 mm) every fix.
    pub freeze_after_s: f64,
    /// A reference's sample older than this at the primary's fix is not voted with, s (1 s:
    /// a 1 Hz receiver's last sample still counts).
    pub max_age_s: f64,
    /// The floor of each reference's σ in the weights, m (1 m: the recording's per-axis σ),
    /// so a reference that agreed exactly for a while does not take all the weight.
    pub noise_floor_m: f64,
    /// Time constant of each reference's variance about the consensus, s (60 s: several of the
    /// noise's correlation times, so the weights follow a receiver that degrades, not its
    /// noise).
    pub variance_time_constant_s: f64,
    /// The gyro's heading and the compass's farther apart than this disagree, degrees. 3°:
    /// the compass's noise (Trimble's 0.46° σ) and the gyro's (0.05° and a bias within 0.3°)
    /// stay far below; a gyro gone wrong goes through it.
    pub heading_disagreement_deg: f64,
    /// For this long in a row, s (2 s, as `reject_after_s`).
    pub heading_disagreement_after_s: f64,
    /// Primary changeover: while the own receiver (`gnss1`, whose fixes the controller
    /// steps on) is silent, the first accepted further reference's fixes are taken in its
    /// place, through every check its own are, and voted with the rest; the own receiver takes
    /// over again at its next fix. On: DP practice keeps station on the references left when
    /// one fails; off, a silent `gnss1` is the safe state after `fix_timeout_s` however many
    /// references agree.
    pub changeover: bool,
    /// Heading changeover (with `gyro`): the gyro steers while the compass is isolated as
    /// silent, frozen or jumped, and the compass again once it has agreed with the gyro for
    /// `accept_after_s` (see [`crate::heading_changeover`]). On, for the same reason as
    /// `changeover`.
    pub heading_changeover: bool,
}

impl Default for VotingConfig {
    fn default() -> Self {
        Self {
            references: Vec::new(),
            gyro: false,
            reject_m: 5.0,
            accept_m: 2.5,
            prediction_gate_m: 8.0,
            reject_after_s: 2.0,
            accept_after_s: 60.0,
            disagreement_m: 6.0,
            freeze_after_s: 1.0,
            max_age_s: 1.0,
            noise_floor_m: 1.0,
            variance_time_constant_s: 60.0,
            heading_disagreement_deg: 3.0,
            heading_disagreement_after_s: 2.0,
            changeover: true,
            heading_changeover: true,
        }
    }
}

impl VotingConfig {
    /// Whether this is the default (nothing to vote; left out of a configuration's dump).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Whether there is anything to vote or cross-check (else the controller is today's).
    pub fn enabled(&self) -> bool {
        !self.references.is_empty() || self.gyro
    }

    /// Checks names and limits; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        let mut names = vec![PRIMARY, "gyro", "compass", "wind"];
        for r in &self.references {
            if r.name.is_empty() || r.name.len() > 16 || names.contains(&r.name.as_str()) {
                return Err(format!(
                    "voting.references: name {:?} must be 1 to 16 characters and unique (not \
                     gnss1, compass, gyro or wind)",
                    r.name
                ));
            }
            names.push(&r.name);
            if !(r.antenna_x_m.is_finite() && r.antenna_y_m.is_finite()) {
                return Err(format!(
                    "voting.references {}: antenna must be finite",
                    r.name
                ));
            }
        }
        if self.references.len() > 8 {
            return Err("voting.references: at most 8".into());
        }
        for (k, v) in [
            ("reject_m", self.reject_m),
            ("accept_m", self.accept_m),
            ("prediction_gate_m", self.prediction_gate_m),
            ("reject_after_s", self.reject_after_s),
            ("accept_after_s", self.accept_after_s),
            ("disagreement_m", self.disagreement_m),
            ("freeze_after_s", self.freeze_after_s),
            ("max_age_s", self.max_age_s),
            ("noise_floor_m", self.noise_floor_m),
            ("variance_time_constant_s", self.variance_time_constant_s),
            ("heading_disagreement_deg", self.heading_disagreement_deg),
            (
                "heading_disagreement_after_s",
                self.heading_disagreement_after_s,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("voting.{k} must be positive, got {v}"));
            }
        }
        if self.accept_m > self.reject_m {
            return Err(format!(
                "voting.accept_m = {} must not exceed reject_m = {} (the hysteresis)",
                self.accept_m, self.reject_m
            ));
        }
        Ok(())
    }
}

/// What happened to a reference or between them, for an alarm monitor and the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VotingEvent {
    /// The fix's time on the fixes' clock, s.
    pub t_s: f64,
    /// The reference (or `gyro` for the heading cross-check; empty for the pair's
    /// disagreement).
    pub reference: String,
    /// What happened.
    pub kind: VotingEventKind,
}

/// The kinds of [`VotingEvent`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VotingEventKind {
    /// Rejected: suspect for `reject_after_s`.
    Rejected,
    /// Accepted again: clear for `accept_after_s`.
    Reaccepted,
    /// The two accepted references disagree (cannot isolate).
    Disagreement,
    /// They agree again.
    DisagreementCleared,
    /// The gyro and the compass disagree.
    HeadingDisagreement,
    /// They agree again.
    HeadingDisagreementCleared,
}

/// Why a reference was suspect at its last fix.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Suspicion {
    /// Not suspect.
    #[default]
    None,
    /// Too far from the median of the others.
    Median,
    /// Too far from the estimator's prediction.
    Prediction,
    /// Its output repeats while another's changes.
    Frozen,
}

/// One reference's record, as the summary reports it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ReferenceReport {
    /// The reference's name.
    pub name: String,
    /// Rejected now (at the last fix).
    pub rejected: bool,
    /// Fixes it voted in (accepted and fresh).
    pub accepted_fixes: u64,
    /// Fixes it was rejected at.
    pub rejected_fixes: u64,
    /// Fixes it had no fresh sample at.
    pub stale_fixes: u64,
    /// Times it was rejected.
    pub rejections: u64,
    /// Times it was accepted again.
    pub reacceptances: u64,
    /// When it was first rejected, s of the fixes' clock.
    pub first_rejected_at_s: Option<f64>,
    /// Why it was last suspect: while rejected, by the re-acceptance test (the others'
    /// consensus), whatever rejected it.
    pub last_suspicion: Suspicion,
    /// What rejected it, at its last rejection (none before one).
    pub rejected_for: Option<Suspicion>,
    /// Its σ about the consensus as the weights use it, m (while rejected, about the
    /// consensus it is judged against for re-acceptance; its weight is then nothing).
    pub sigma_m: f64,
    /// The largest distance from the median it was judged against while accepted, m (what
    /// `reject_m` must stay above without a fault). 0 with two references: an accepted one
    /// needs two others to be judged against a median, so it is judged by the prediction.
    pub max_residual_m: f64,
    /// The largest distance from the estimator's prediction while accepted, m (what
    /// `prediction_gate_m` must stay above).
    pub max_prediction_error_m: f64,
}

/// The voting's record of a run, as the rig's summary carries it (key `references`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ReferencesSummary {
    /// Each reference, the primary (`gnss1`) first.
    pub references: Vec<ReferenceReport>,
    /// The two accepted references disagree at the end.
    pub disagreement: bool,
    /// Times they were found disagreeing.
    pub disagreements: u64,
    /// The gyro and the compass disagree at the end.
    pub heading_disagreement: bool,
    /// Times they were found disagreeing.
    pub heading_disagreements: u64,
    /// What the further references' and the gyro's lines carried.
    pub lines: ReferenceLineCounters,
    /// Every rejection, re-acceptance and disagreement, in order (the first
    /// [`MAX_VOTING_EVENTS`] not drained by a log).
    pub events: Vec<VotingEvent>,
}

impl ReferencesSummary {
    /// One line for a person: each reference's state and its rejections.
    pub fn human(&self) -> String {
        let refs: Vec<String> = self
            .references
            .iter()
            .map(|r| {
                let first = r
                    .first_rejected_at_s
                    .map_or(String::new(), |t| format!(", first at {t:.1} s"));
                format!(
                    "{} {} ({} rejections{first})",
                    r.name,
                    if r.rejected { "REJECTED" } else { "accepted" },
                    r.rejections
                )
            })
            .collect();
        let mut line = format!("position references: {}", refs.join("; "));
        if self.disagreements > 0 {
            line += &format!("; two references disagreed {} times", self.disagreements);
        }
        if self.heading_disagreements > 0 {
            line += &format!(
                "; gyro and compass disagreed {} times",
                self.heading_disagreements
            );
        }
        line
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    time_of_day_s: f64,
    antenna: Vector2<f64>,
    lat_lon: (f64, f64),
}

#[derive(Debug, Clone)]
struct Reference {
    arm: Vector2<f64>,
    /// The last sample (the primary's is set at each fix).
    sample: Option<Sample>,
    /// The time of the sample the freeze test last looked at, and its lat/lon.
    judged_s: Option<f64>,
    prev_lat_lon: Option<(f64, f64)>,
    /// Since when its output has repeated (a new sample equal to the one before).
    same_since: Option<f64>,
    /// Changed at its last new sample.
    moved: bool,
    suspect_since: Option<f64>,
    clear_since: Option<f64>,
    /// Since when (fixes' clock) it has had no fresh sample at a vote.
    stale_since: Option<f64>,
    var_m2: f64,
    report: ReferenceReport,
}

/// The gyro's last heading.
#[derive(Debug, Clone, Copy, Default)]
struct Gyro {
    heading_deg: Option<(f64, f64)>,
    since: Option<f64>,
    clear_since: Option<f64>,
    disagreement: bool,
    /// Since when (monotonic) its heading has kept its bits.
    unchanged: crate::alarms::Unchanged,
}

/// What a gyro's line gave (see [`Voting::on_gyro_line`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroHeading {
    /// True heading, degrees clockwise from north.
    pub heading_deg: f64,
}

/// The counters of what the reference lines carried.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ReferenceLineCounters {
    /// Lines read on the further references' and the gyro's inputs.
    pub lines: u64,
    /// Of them, refused: bad checksum, garbage, no fix, a quality not steered by.
    pub refused: u64,
}

/// The voting between position references, and the gyro's cross-check.
#[derive(Debug, Clone)]
pub struct Voting {
    cfg: VotingConfig,
    names: Vec<String>,
    refs: Vec<Reference>,
    accepted_qualities: Vec<u8>,
    disagree_since: Option<f64>,
    agree_since: Option<f64>,
    disagreement: bool,
    /// Times the two references were found disagreeing.
    pub disagreements: u64,
    gyro: Gyro,
    /// Times the gyro and the compass were found disagreeing.
    pub heading_disagreements: u64,
    /// What the reference lines carried.
    pub lines: ReferenceLineCounters,
    events: Vec<VotingEvent>,
    /// Events not held because [`MAX_VOTING_EVENTS`] were waiting.
    pub events_dropped: u64,
    last_t_s: Option<f64>,
}

/// An angle difference in degrees, wrapped to [−180, 180).
pub(crate) fn wrap_deg(d: f64) -> f64 {
    (d + 180.0).rem_euclid(360.0) - 180.0
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

impl Voting {
    /// The voting of `cfg` (validated) with the primary's lever arm `primary_arm`; GGA (and
    /// RMC) qualities steered by are `accepted_qualities`, as for the primary.
    pub fn new(cfg: &VotingConfig, primary_arm: Vector2<f64>, accepted_qualities: &[u8]) -> Self {
        let mk = |name: &str, arm| Reference {
            arm,
            sample: None,
            judged_s: None,
            prev_lat_lon: None,
            same_since: None,
            moved: false,
            suspect_since: None,
            clear_since: None,
            stale_since: None,
            var_m2: cfg.noise_floor_m * cfg.noise_floor_m,
            report: ReferenceReport {
                name: name.into(),
                sigma_m: cfg.noise_floor_m,
                ..Default::default()
            },
        };
        let mut names = vec![PRIMARY.to_string()];
        let mut refs = vec![mk(PRIMARY, primary_arm)];
        for r in &cfg.references {
            names.push(r.name.clone());
            refs.push(mk(&r.name, Vector2::new(r.antenna_x_m, r.antenna_y_m)));
        }
        Self {
            cfg: cfg.clone(),
            names,
            refs,
            accepted_qualities: accepted_qualities.to_vec(),
            disagree_since: None,
            agree_since: None,
            disagreement: false,
            disagreements: 0,
            gyro: Gyro::default(),
            heading_disagreements: 0,
            lines: ReferenceLineCounters::default(),
            events: Vec::new(),
            events_dropped: 0,
            last_t_s: None,
        }
    }

    /// The references' names, the primary first.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The index of reference `name` (0: the primary), if it is one.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Whether reference `name` is rejected now (false for a name that is none).
    pub fn rejected(&self, name: &str) -> bool {
        self.index(name)
            .is_some_and(|i| self.refs[i].report.rejected)
    }

    /// Whether the two accepted references disagree now (two cannot vote).
    pub fn disagreement(&self) -> bool {
        self.disagreement
    }

    /// The first reference rejected now, by name (alarm 204).
    pub fn first_rejected(&self) -> Option<&str> {
        self.refs
            .iter()
            .find(|r| r.report.rejected)
            .map(|r| r.report.name.as_str())
    }

    /// The first reference that has had no fresh sample at any vote for longer than `for_s`
    /// before fix time `t_s`: a receiver or its link gone silent (alarm 205).
    pub fn first_silent(&self, t_s: f64, for_s: f64) -> Option<&str> {
        self.refs
            .iter()
            .find(|r| r.stale_since.is_some_and(|since| t_s - since > for_s))
            .map(|r| r.report.name.as_str())
    }

    /// Whether the gyro's heading has been bit-identical for more than `for_s` up to
    /// monotonic `now_s` (a gyrocompass's 0.05° noise written to 0.001° (HDT's h.hhh) never
    /// repeats a value for seconds: a frozen gyro, or its interface stuck).
    pub fn gyro_frozen(&self, now_s: f64, for_s: f64) -> bool {
        self.gyro.unchanged.held_at(now_s) > for_s
            && self
                .gyro
                .heading_deg
                .is_some_and(|(_, at)| now_s - at <= self.cfg.max_age_s)
    }

    /// Whether the gyro and the compass disagree now.
    pub fn heading_disagreement(&self) -> bool {
        self.gyro.disagreement
    }

    /// Each reference's record, the primary first.
    pub fn reports(&self) -> Vec<ReferenceReport> {
        self.refs.iter().map(|r| r.report.clone()).collect()
    }

    /// The run's record so far, with the events not yet drained.
    pub fn summary(&self) -> ReferencesSummary {
        ReferencesSummary {
            references: self.reports(),
            disagreement: self.disagreement,
            disagreements: self.disagreements,
            heading_disagreement: self.gyro.disagreement,
            heading_disagreements: self.heading_disagreements,
            lines: self.lines,
            events: self.events.clone(),
        }
    }

    /// Appends the events since the last call to `buf`, in order, and forgets them.
    pub fn drain_events_into(&mut self, buf: &mut Vec<VotingEvent>) {
        buf.append(&mut self.events);
    }

    fn event(&mut self, t_s: f64, reference: &str, kind: VotingEventKind) {
        match kind {
            VotingEventKind::Rejected
            | VotingEventKind::Disagreement
            | VotingEventKind::HeadingDisagreement => {
                tracing::warn!("t = {t_s:.1} s: position references: {reference} {kind:?}")
            }
            _ => tracing::info!("t = {t_s:.1} s: position references: {reference} {kind:?}"),
        }
        if self.events.len() < MAX_VOTING_EVENTS {
            self.events.push(VotingEvent {
                t_s,
                reference: reference.into(),
                kind,
            });
        } else {
            self.events_dropped += 1;
        }
    }

    /// The further reference to take the own receiver's place at a sample of time of day
    /// `time_of_day_s`: the first (in `[[voting.references]]`'s order) not rejected whose last
    /// sample is within `within_s` of it.
    pub fn substitute(&self, time_of_day_s: f64, within_s: f64) -> Option<usize> {
        (1..self.refs.len()).find(|&i| {
            let r = &self.refs[i];
            !r.report.rejected
                && r.sample.is_some_and(|smp| {
                    (-0.001..=within_s).contains(&wrap_day(time_of_day_s - smp.time_of_day_s))
                })
        })
    }

    /// Reference `index`'s antenna in {B} relative to G, m (zero for a name that is none).
    pub fn arm(&self, index: usize) -> Vector2<f64> {
        self.refs.get(index).map_or(Vector2::zeros(), |r| r.arm)
    }

    /// One line (without its line end) from further reference `index` (≥ 1), in the site's
    /// frame `local`: a GGA or RMC with a fix of a steered quality becomes its sample, which
    /// is returned when it is new (the fix the own receiver's place may be taken by).
    pub(crate) fn on_reference_line(
        &mut self,
        index: usize,
        line: &[u8],
        local: &LocalFrame,
    ) -> Option<crate::intake::ReportedFix> {
        self.lines.lines += 1;
        let r = self.refs.get_mut(index).filter(|_| index > 0)?;
        let fix = match parse_sentence(line) {
            Ok(Sentence::Gga { gga, .. }) if gga.has_fix() => (
                gga.quality,
                gga.time,
                gga.lat_deg,
                gga.lon_deg,
                gga.altitude_m,
            ),
            Ok(Sentence::Rmc { rmc, .. }) => {
                (rmc.quality(), rmc.time, rmc.lat_deg, rmc.lon_deg, None)
            }
            Ok(_) => return None,
            Err(_) => {
                self.lines.refused += 1;
                return None;
            }
        };
        let (q, Some(t), Some(lat), Some(lon), altitude_m) = fix else {
            self.lines.refused += 1;
            return None;
        };
        if !(self.accepted_qualities.contains(&q) && lat.is_finite() && lon.is_finite()) {
            self.lines.refused += 1;
            return None;
        }
        // GGA and RMC of one epoch give one sample.
        if r.sample.is_some_and(|s| s.time_of_day_s == t.0) {
            return None;
        }
        let [e, n, _] = local.to_local(lat, lon, 0.0);
        r.sample = Some(Sample {
            time_of_day_s: t.0,
            antenna: Vector2::new(e, n),
            lat_lon: (lat, lon),
        });
        Some(crate::intake::ReportedFix {
            time_of_day_s: t.0,
            time_ms: t.millis(),
            lat,
            lon,
            altitude_m,
        })
    }

    /// One line from the gyro: an HDT or a valid THS is its heading now.
    pub fn on_gyro_line(&mut self, line: &[u8], now_s: f64) -> Option<GyroHeading> {
        self.lines.lines += 1;
        let h = match parse_sentence(line) {
            Ok(Sentence::Hdt { heading, .. }) | Ok(Sentence::Ths { heading, .. })
                if heading.mode != b'V' =>
            {
                heading.heading_deg
            }
            Ok(_) => None,
            Err(_) => None,
        };
        match h.filter(|h| h.is_finite()) {
            Some(h) => {
                self.gyro.heading_deg = Some((h, now_s));
                self.gyro.unchanged.observe(h, now_s);
                Some(GyroHeading { heading_deg: h })
            }
            None => {
                self.lines.refused += 1;
                None
            }
        }
    }

    /// The vote at the primary's fix: `t_s` on the fixes' clock, its time of day, the
    /// primary's position of G in {I} (the intake's, through its lever arm) and its lat/lon, the heading ψ (rad, counter-clockwise
    /// from east) the lever arms turn by, the estimator's prediction of G (None after a gap or
    /// a resync) and the monotonic time (the gyro's age). Returns the position of G to steer
    /// by.
    #[allow(clippy::too_many_arguments)]
    pub fn vote(
        &mut self,
        source: usize,
        t_s: f64,
        time_of_day_s: f64,
        primary_g: Vector2<f64>,
        primary_lat_lon: (f64, f64),
        psi_rad: f64,
        predicted: Option<Vector2<f64>>,
        now_s: f64,
    ) -> Vector2<f64> {
        let cfg = self.cfg.clone();
        let dt = self.last_t_s.map_or(0.0, |p| (t_s - p).clamp(0.0, 10.0));
        self.last_t_s = Some(t_s);
        let (s, c) = psi_rad.sin_cos();
        let rot = |a: Vector2<f64>| Vector2::new(c * a.x - s * a.y, s * a.x + c * a.y);
        // A substitute's sample is in already (its line's); the own receiver's is this fix.
        if source == 0 {
            self.refs[0].sample = Some(Sample {
                time_of_day_s,
                antenna: primary_g + rot(self.refs[0].arm),
                lat_lon: primary_lat_lon,
            });
        }
        // Each fresh reference's G, and whether its output changed.
        let mut g: Vec<Option<Vector2<f64>>> = Vec::with_capacity(self.refs.len());
        for r in &mut self.refs {
            let fresh = r.sample.filter(|smp| {
                let age = wrap_day(time_of_day_s - smp.time_of_day_s);
                (-0.001..=cfg.max_age_s).contains(&age)
            });
            match fresh {
                Some(smp) => {
                    if r.judged_s != Some(smp.time_of_day_s) {
                        // A new sample: the freeze test's step.
                        r.moved = r.prev_lat_lon != Some(smp.lat_lon);
                        r.judged_s = Some(smp.time_of_day_s);
                        r.prev_lat_lon = Some(smp.lat_lon);
                        if r.moved {
                            r.same_since = None;
                        } else {
                            r.same_since.get_or_insert(t_s);
                        }
                    }
                    r.stale_since = None;
                    g.push(Some(smp.antenna - rot(r.arm)));
                }
                None => {
                    r.report.stale_fixes += 1;
                    r.stale_since.get_or_insert(t_s);
                    g.push(None);
                }
            }
        }
        let any_moved = self
            .refs
            .iter()
            .zip(&g)
            .any(|(r, p)| p.is_some() && r.moved);
        let accepted: Vec<usize> = (0..self.refs.len())
            .filter(|&i| g[i].is_some() && !self.refs[i].report.rejected)
            .collect();
        let consensus = |set: &[usize]| -> Option<Vector2<f64>> {
            match set.len() {
                0 => None,
                1 | 2 => Some(
                    set.iter()
                        .map(|&i| g[i].unwrap_or_default())
                        .sum::<Vector2<f64>>()
                        / set.len() as f64,
                ),
                _ => {
                    let mut xs: Vec<f64> =
                        set.iter().map(|&i| g[i].unwrap_or_default().x).collect();
                    let mut ys: Vec<f64> =
                        set.iter().map(|&i| g[i].unwrap_or_default().y).collect();
                    Some(Vector2::new(median(&mut xs), median(&mut ys)))
                }
            }
        };
        let all = consensus(&accepted);
        // The tests, each reference against the others.
        let mut suspect = vec![Suspicion::None; self.refs.len()];
        let mut clear = vec![false; self.refs.len()];
        for i in 0..self.refs.len() {
            let Some(p) = g[i] else { continue };
            let others: Vec<usize> = accepted.iter().copied().filter(|&j| j != i).collect();
            let rejected = self.refs[i].report.rejected;
            // Against the median: an accepted reference needs two others to be judged (three
            // in all: the median of all, a robust centre it pulls little); a rejected one is
            // judged against the consensus of the accepted ones, even one (re-acceptance).
            let residual = match (rejected, others.len()) {
                (false, n) if n >= 2 => all.map(|c| (p - c).norm()),
                (true, n) if n >= 1 => consensus(&others).map(|c| (p - c).norm()),
                _ => None,
            };
            let pred = predicted.map(|q| (p - q).norm());
            let frozen = self.refs[i]
                .same_since
                .is_some_and(|since| t_s - since >= cfg.freeze_after_s - 1e-9)
                && any_moved
                && !self.refs[i].moved;
            suspect[i] = if frozen {
                Suspicion::Frozen
            } else if residual.is_some_and(|r| r > cfg.reject_m) {
                Suspicion::Median
            } else if pred.is_some_and(|e| e > cfg.prediction_gate_m) {
                Suspicion::Prediction
            } else {
                Suspicion::None
            };
            clear[i] = !frozen
                && residual.is_some_and(|r| r < cfg.accept_m)
                && pred.is_none_or(|e| e < 0.5 * cfg.prediction_gate_m);
            if !rejected {
                let rep = &mut self.refs[i].report;
                rep.max_residual_m = rep.max_residual_m.max(residual.unwrap_or(0.0));
                rep.max_prediction_error_m = rep.max_prediction_error_m.max(pred.unwrap_or(0.0));
            }
            // The variance about the consensus, for the weights.
            if let (Some(r), true) = (residual, dt > 0.0) {
                let a = (dt / cfg.variance_time_constant_s).min(1.0);
                let rr = &mut self.refs[i];
                rr.var_m2 += a * (r * r - rr.var_m2);
                rr.report.sigma_m = rr.var_m2.sqrt().max(cfg.noise_floor_m);
            }
        }
        // Hysteresis: rejection and re-acceptance by time in a row.
        for i in 0..self.refs.len() {
            if g[i].is_none() {
                continue;
            }
            let r = &mut self.refs[i];
            if suspect[i] != Suspicion::None {
                r.report.last_suspicion = suspect[i];
            }
            if !r.report.rejected {
                if suspect[i] == Suspicion::None {
                    r.suspect_since = None;
                    continue;
                }
                let since = *r.suspect_since.get_or_insert(t_s);
                let left = self
                    .refs
                    .iter()
                    .enumerate()
                    .filter(|(j, o)| *j != i && g[*j].is_some() && !o.report.rejected)
                    .count();
                // Never the last one: a platform with one reference still steers by it.
                if t_s - since >= cfg.reject_after_s - 1e-9 && left >= 1 {
                    let r = &mut self.refs[i];
                    r.report.rejected = true;
                    r.report.rejected_for = Some(suspect[i]);
                    r.report.rejections += 1;
                    r.report.first_rejected_at_s.get_or_insert(t_s);
                    r.clear_since = None;
                    let name = self.names[i].clone();
                    self.event(t_s, &name, VotingEventKind::Rejected);
                }
            } else {
                if !clear[i] {
                    r.clear_since = None;
                    continue;
                }
                let since = *r.clear_since.get_or_insert(t_s);
                if t_s - since >= cfg.accept_after_s - 1e-9 {
                    r.report.rejected = false;
                    r.report.reacceptances += 1;
                    r.suspect_since = None;
                    let name = self.names[i].clone();
                    self.event(t_s, &name, VotingEventKind::Reaccepted);
                }
            }
        }
        let accepted: Vec<usize> = (0..self.refs.len())
            .filter(|&i| g[i].is_some() && !self.refs[i].report.rejected)
            .collect();
        for i in 0..self.refs.len() {
            if g[i].is_some() {
                if self.refs[i].report.rejected {
                    self.refs[i].report.rejected_fixes += 1;
                } else {
                    self.refs[i].report.accepted_fixes += 1;
                }
            }
        }
        self.judge_pair(t_s, &accepted, &g);
        self.judge_heading(t_s, psi_rad, now_s);
        // The weighted mean of the accepted ones, a suspect one weighted out at once while
        // others are not (its rejection, the alarm, waits for `reject_after_s`).
        let unsuspected: Vec<usize> = accepted
            .iter()
            .copied()
            .filter(|&i| suspect[i] == Suspicion::None)
            .collect();
        let set = if unsuspected.is_empty() {
            &accepted
        } else {
            &unsuspected
        };
        let (mut sum, mut w) = (Vector2::zeros(), 0.0);
        for &i in set {
            let wi = 1.0
                / self.refs[i]
                    .var_m2
                    .max(cfg.noise_floor_m * cfg.noise_floor_m);
            sum += g[i].unwrap_or_default() * wi;
            w += wi;
        }
        if w > 0.0 {
            sum / w
        } else {
            // Nothing fresh: the fix's own position (the primary is always fresh at its own
            // fix, a substitute at its).
            primary_g
        }
    }

    /// Two accepted references: their disagreement, with the same hysteresis.
    fn judge_pair(&mut self, t_s: f64, accepted: &[usize], g: &[Option<Vector2<f64>>]) {
        let apart = match accepted {
            [a, b] => match (g[*a], g[*b]) {
                (Some(p), Some(q)) => Some((p - q).norm()),
                _ => None,
            },
            _ => None,
        };
        let cfg = &self.cfg;
        let (lim, clear_lim) = (cfg.disagreement_m, 0.5 * cfg.disagreement_m);
        let (after, clear_after) = (cfg.reject_after_s, cfg.accept_after_s);
        match apart {
            Some(d) if !self.disagreement && d > lim => {
                let since = *self.disagree_since.get_or_insert(t_s);
                if t_s - since >= after - 1e-9 {
                    self.disagreement = true;
                    self.disagreements += 1;
                    self.agree_since = None;
                    self.event(t_s, "", VotingEventKind::Disagreement);
                }
            }
            Some(d) if self.disagreement && d < clear_lim => {
                let since = *self.agree_since.get_or_insert(t_s);
                if t_s - since >= clear_after - 1e-9 {
                    self.disagreement = false;
                    self.disagree_since = None;
                    self.event(t_s, "", VotingEventKind::DisagreementCleared);
                }
            }
            Some(_) if self.disagreement => self.agree_since = None,
            Some(_) => self.disagree_since = None,
            // Not a pair any more (a third is back, or one went stale): the disagreement, if
            // any, is reported until the pair agrees again.
            None => {}
        }
    }

    /// The gyro against the compass's ψ.
    fn judge_heading(&mut self, t_s: f64, psi_rad: f64, now_s: f64) {
        let Some((h, at)) = self.gyro.heading_deg else {
            return;
        };
        if now_s - at > self.cfg.max_age_s {
            return;
        }
        let compass = 90.0 - psi_rad.to_degrees();
        let off = wrap_deg(h - compass).abs();
        let cfg = &self.cfg;
        let (lim, after, clear_after) = (
            cfg.heading_disagreement_deg,
            cfg.heading_disagreement_after_s,
            cfg.accept_after_s,
        );
        if !self.gyro.disagreement {
            if off > lim {
                let since = *self.gyro.since.get_or_insert(t_s);
                if t_s - since >= after - 1e-9 {
                    self.gyro.disagreement = true;
                    self.gyro.clear_since = None;
                    self.heading_disagreements += 1;
                    self.event(t_s, "gyro", VotingEventKind::HeadingDisagreement);
                }
            } else {
                self.gyro.since = None;
            }
        } else if off < 0.5 * lim {
            let since = *self.gyro.clear_since.get_or_insert(t_s);
            if t_s - since >= clear_after - 1e-9 {
                self.gyro.disagreement = false;
                self.gyro.since = None;
                self.event(t_s, "gyro", VotingEventKind::HeadingDisagreementCleared);
            }
        } else {
            self.gyro.clear_since = None;
        }
    }
}

/// A difference of times of day into (−12 h, 12 h].
fn wrap_day(d: f64) -> f64 {
    let h = 43_200.0;
    h - (h - d).rem_euclid(2.0 * h)
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::nmea::{GgaFields, TimeOfDay, write_gga};

    const SITE: (f64, f64) = (36.62, 21.58);

    fn cfg() -> VotingConfig {
        VotingConfig {
            references: ["gnss2", "gnss3"]
                .iter()
                .map(|n| ReferenceConfig {
                    name: (*n).into(),
                    antenna_x_m: 0.0,
                    antenna_y_m: 0.0,
                })
                .collect(),
            ..Default::default()
        }
    }

    /// A GGA of reference `i` at (east, north) m from the site at time of day `tod`.
    fn feed(v: &mut Voting, local: &LocalFrame, i: usize, tod: f64, e: f64, n: f64) {
        let (lat, lon, _) = local.to_geodetic(e, n, 0.0);
        let line = write_gga(
            "GP",
            &GgaFields {
                time: TimeOfDay(tod),
                lat_deg: lat,
                lon_deg: lon,
                quality: 1,
                satellites: 12,
                hdop: 0.8,
                altitude_m: 3.0,
                geoid_separation_m: 0.0,
            },
        );
        v.on_reference_line(i, line.trim_end().as_bytes(), local);
    }

    /// Runs `fixes` fixes at 5 Hz: the primary at `p(k)`, gnss2 at `q(k)`, gnss3 at `r(k)`.
    fn run(
        v: &mut Voting,
        fixes: usize,
        p: impl Fn(usize) -> f64,
        q: impl Fn(usize) -> f64,
        r: impl Fn(usize) -> f64,
    ) {
        let local = LocalFrame::new(SITE.0, SITE.1, 0.0);
        for k in 0..fixes {
            let tod = 43_200.0 + k as f64 * 0.2;
            feed(v, &local, 1, tod, q(k), 0.0);
            feed(v, &local, 2, tod, r(k), 0.0);
            let (lat, lon, _) = local.to_geodetic(p(k), 0.0, 0.0);
            v.vote(
                0,
                tod,
                tod,
                Vector2::new(p(k), 0.0),
                (lat, lon),
                0.0,
                None,
                tod,
            );
        }
    }

    /// A live receiver's noise: a different value every fix.
    fn wiggle(k: usize) -> f64 {
        0.3 * ((k * 7919) % 13) as f64 / 13.0
    }

    #[test]
    fn a_receiver_repeating_itself_while_the_others_move_is_frozen_and_rejected() {
        let mut v = Voting::new(&cfg(), Vector2::zeros(), &[1, 2, 4, 5]);
        run(&mut v, 50, wiggle, wiggle, |k| wiggle(k.min(10)));
        assert!(v.rejected("gnss3") && !v.rejected("gnss1") && !v.rejected("gnss2"));
        let r = &v.reports()[2];
        assert_eq!(r.last_suspicion, Suspicion::Frozen);
        assert_eq!(r.rejected_for, Some(Suspicion::Frozen));
        // Frozen from fix 11: suspect 1 s later, rejected 2 s after that, at fix 26.
        assert_eq!(r.first_rejected_at_s, Some(43_200.0 + 26.0 * 0.2));
        let mut events = Vec::new();
        v.drain_events_into(&mut events);
        assert_eq!(events.len(), 1);
        assert_eq!(events[0].kind, VotingEventKind::Rejected);
    }

    #[test]
    fn receivers_all_still_are_not_frozen_and_the_mean_is_steered_by() {
        let mut v = Voting::new(&cfg(), Vector2::zeros(), &[1]);
        let local = LocalFrame::new(SITE.0, SITE.1, 0.0);
        let (lat, lon, _) = local.to_geodetic(1.0, 0.0, 0.0);
        for k in 0..50 {
            let tod = 43_200.0 + k as f64 * 0.2;
            feed(&mut v, &local, 1, tod, 2.0, 0.0);
            feed(&mut v, &local, 2, tod, 3.0, 0.0);
            let g = v.vote(
                0,
                tod,
                tod,
                Vector2::new(1.0, 0.0),
                (lat, lon),
                0.0,
                None,
                tod,
            );
            // Equal weights (each σ at the floor): the mean of the three.
            assert!((g.x - 2.0).abs() < 1e-3 && g.y.abs() < 1e-3, "{k}: {g}");
        }
        assert!(
            v.reports()
                .iter()
                .all(|r| !r.rejected && r.last_suspicion == Suspicion::None)
        );
    }

    #[test]
    fn one_far_from_the_median_is_weighted_out_at_once_and_rejected_after_two_seconds() {
        let mut v = Voting::new(&cfg(), Vector2::zeros(), &[1]);
        let local = LocalFrame::new(SITE.0, SITE.1, 0.0);
        let mut steered = Vec::new();
        for k in 0..20 {
            let tod = 43_200.0 + k as f64 * 0.2;
            feed(&mut v, &local, 1, tod, wiggle(k), 0.0);
            feed(
                &mut v,
                &local,
                2,
                tod,
                wiggle(k) + if k >= 5 { 10.0 } else { 0.0 },
                0.0,
            );
            steered.push(v.vote(
                0,
                tod,
                tod,
                Vector2::new(wiggle(k), 0.0),
                (k as f64, 0.0),
                0.0,
                None,
                tod,
            ));
        }
        assert!(
            steered[5].x < 1.0,
            "a suspect is out of the mean at once: {}",
            steered[5]
        );
        let r = &v.reports()[2];
        assert_eq!(r.first_rejected_at_s, Some(43_200.0 + 15.0 * 0.2));
        assert_eq!(r.last_suspicion, Suspicion::Median);
        assert_eq!(r.rejected_for, Some(Suspicion::Median));
        assert_eq!(v.reports()[1].rejected_for, None, "never rejected");
    }

    #[test]
    fn limits_are_checked_and_names_unique() {
        assert!(cfg().validate().is_ok());
        let mut c = cfg();
        c.references[1].name = "gnss2".into();
        assert!(c.validate().unwrap_err().contains("unique"));
        let mut c = cfg();
        c.accept_m = 6.0;
        assert!(c.validate().unwrap_err().contains("hysteresis"));
        let mut c = cfg();
        c.reject_after_s = f64::NAN;
        assert!(c.validate().unwrap_err().contains("reject_after_s"));
        assert!(VotingConfig::default().is_default() && !cfg().is_default());
    }

    #[test]
    fn garbage_on_a_reference_line_is_counted_never_a_sample() {
        let mut v = Voting::new(&cfg(), Vector2::zeros(), &[1]);
        let local = LocalFrame::new(SITE.0, SITE.1, 0.0);
        for line in [
            &b"$GPGGA,garbage*00"[..],
            b"\xff\xfe",
            b"",
            b"$GPGGA,,,,,,0,,,,,,,,*66",
        ] {
            v.on_reference_line(1, line, &local);
        }
        v.on_reference_line(99, b"$GPHDT,1.0,T*00", &local);
        assert_eq!(v.lines.lines, 5);
        assert!(v.refs[1].sample.is_none());
        assert!(v.on_gyro_line(b"$HEHDT,nan,T*00", 0.0).is_none());
    }
}
