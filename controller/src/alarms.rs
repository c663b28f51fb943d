//! The controller's alarm monitor, sans-IO: what a DP operator is alarmed of (position and
//! heading excursions, loss of position, a position reference rejected, references that
//! disagree, a heading lost or frozen, a thruster fault), each condition judged with
//! hysteresis, and each change written as an IEC 61162-1 ALR (`protocol::nmea::alert`),
//! repeated while active. It observes and never acts: nothing it decides reaches the law, the
//! allocation or the jets.
//!
//! Fed per believed fix ([`AlarmMonitor::on_fix`]) and per watchdog tick
//! ([`AlarmMonitor::on_tick`]); another stage (the voting between position references) sets
//! its own conditions with [`AlarmMonitor::set_condition`]. Its timers run on the monotonic
//! time the loop is given (`now_s`); the ALR's time field is the receivers' UTC (the last
//! fix's time of day, moved on by the monotonic clock since), so `hil sim` and `hil run`
//! report the same times.
//!
//! States modelled: normal and active-unacknowledged. The rig has no operator, so nothing
//! acknowledges: every ALR says `V` (unacknowledged) in its acknowledge field, a cleared
//! alarm is sent once with condition `V`, and an active one again every
//! [`AlarmConfig::repeat_s`] with the time of its last change (as the standard's field 1 is).

use serde::{Deserialize, Serialize};

use protocol::nmea::TimeOfDay;
use protocol::nmea::alert::{Alr, write_alr};

/// The alarms, with their stable numbers (the ALR's field 2; README's table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AlarmId {
    /// 101: the estimated position is farther than `position_warning_m` from the target.
    PositionWarning,
    /// 102: … farther than `position_alarm_m` (the station-keeping limit).
    PositionAlarm,
    /// 111: the estimated heading is more than `heading_warning_deg` off the target's.
    HeadingWarning,
    /// 112: … more than `heading_alarm_deg` off.
    HeadingAlarm,
    /// 201: no position fix for the fix timeout (the safe state's `NoFix`).
    LossOfPosition,
    /// 202: the position reference's reports are being refused (quality, outside the site,
    /// implausible, from the future).
    PositionReferenceRejected,
    /// 203: the position references disagree (set by the voting between them).
    ReferencesDisagree,
    /// 204: the voting has rejected a position reference (it is out of the vote: isolated).
    ReferenceVotedOut,
    /// 205: a position reference has sent nothing fresh for the fix timeout (its receiver or
    /// its link gone; the others steer).
    ReferenceLost,
    /// 301: no heading for the fix timeout (the safe state's `NoHeading`).
    HeadingLost,
    /// 302: the heading is bit-identical for `heading_frozen_s` while fixes advance.
    HeadingFrozen,
    /// 303: the gyrocompass and the GNSS compass disagree (set by the voting's cross-check;
    /// the compass is still steered by).
    HeadingReferencesDisagree,
    /// 304: the gyrocompass's heading bit-identical for `heading_frozen_s` (a frozen gyro).
    GyroFrozen,
    /// 305: the GNSS compass is isolated (silent, frozen or jumped): the gyro is steered by
    /// (`[voting] heading_changeover`).
    CompassIsolated,
    /// 401: jet A's drive does not follow its demand (TRD feedback), or the jet is lost.
    ThrusterA,
    /// 402: jet B likewise.
    ThrusterB,
    /// 403: jet C likewise.
    ThrusterC,
    /// 404: the jets' ADAM-4024 modules (or Modbus server) answer nothing (`JetsUnanswered`).
    JetsUnanswered,
}

/// How many alarms there are.
pub const ALARM_COUNT: usize = 18;

impl AlarmId {
    /// Every alarm, in number order.
    pub const ALL: [AlarmId; ALARM_COUNT] = [
        Self::PositionWarning,
        Self::PositionAlarm,
        Self::HeadingWarning,
        Self::HeadingAlarm,
        Self::LossOfPosition,
        Self::PositionReferenceRejected,
        Self::ReferencesDisagree,
        Self::ReferenceVotedOut,
        Self::ReferenceLost,
        Self::HeadingLost,
        Self::HeadingFrozen,
        Self::HeadingReferencesDisagree,
        Self::GyroFrozen,
        Self::CompassIsolated,
        Self::ThrusterA,
        Self::ThrusterB,
        Self::ThrusterC,
        Self::JetsUnanswered,
    ];

    /// Its ALR number (stable: README's table, and what a console is configured with).
    pub fn number(self) -> u16 {
        match self {
            Self::PositionWarning => 101,
            Self::PositionAlarm => 102,
            Self::HeadingWarning => 111,
            Self::HeadingAlarm => 112,
            Self::LossOfPosition => 201,
            Self::PositionReferenceRejected => 202,
            Self::ReferencesDisagree => 203,
            Self::ReferenceVotedOut => 204,
            Self::ReferenceLost => 205,
            Self::HeadingLost => 301,
            Self::HeadingFrozen => 302,
            Self::HeadingReferencesDisagree => 303,
            Self::GyroFrozen => 304,
            Self::CompassIsolated => 305,
            Self::ThrusterA => 401,
            Self::ThrusterB => 402,
            Self::ThrusterC => 403,
            Self::JetsUnanswered => 404,
        }
    }

    /// Its name in summaries (snake case).
    pub fn name(self) -> &'static str {
        match self {
            Self::PositionWarning => "position_warning",
            Self::PositionAlarm => "position_alarm",
            Self::HeadingWarning => "heading_warning",
            Self::HeadingAlarm => "heading_alarm",
            Self::LossOfPosition => "loss_of_position",
            Self::PositionReferenceRejected => "position_reference_rejected",
            Self::ReferencesDisagree => "references_disagree",
            Self::ReferenceVotedOut => "position_reference_voted_out",
            Self::ReferenceLost => "position_reference_lost",
            Self::HeadingLost => "heading_lost",
            Self::HeadingFrozen => "heading_frozen",
            Self::HeadingReferencesDisagree => "heading_references_disagree",
            Self::GyroFrozen => "gyro_frozen",
            Self::CompassIsolated => "compass_isolated",
            Self::ThrusterA => "thruster_fault_a",
            Self::ThrusterB => "thruster_fault_b",
            Self::ThrusterC => "thruster_fault_c",
            Self::JetsUnanswered => "jets_unanswered",
        }
    }

    /// The alarm of a name (see [`AlarmId::name`]) or number.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|a| a.name() == s || s.parse::<u16>().is_ok_and(|n| n == a.number()))
    }

    /// The thruster fault of jet `jet` (0 A, 1 B, 2 C).
    pub fn thruster(jet: usize) -> Option<Self> {
        [Self::ThrusterA, Self::ThrusterB, Self::ThrusterC]
            .get(jet)
            .copied()
    }

    fn index(self) -> usize {
        Self::ALL.iter().position(|a| *a == self).unwrap_or(0)
    }
}

/// `[alarms]`: the limits and timings the monitor judges by.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AlarmConfig {
    /// The position warning's limit, m from the target (estimated position): 3 m, two metres
    /// inside the alarm's so the operator is told while there is room to act.
    pub position_warning_m: f64,
    /// The position alarm's limit, m: 5 m, the station-keeping limit (the summary's
    /// "station keeping (5 m, ±10°)").
    pub position_alarm_m: f64,
    /// How far back inside a position limit the estimate must come to clear it, m: 0.5 m,
    /// so a platform hovering at a limit under the recorded receivers' noise raises it once,
    /// not at every other fix (no shipped scenario raises an alarm more than 3 times in a
    /// run: README's table).
    pub position_clear_margin_m: f64,
    /// The heading warning's limit, degrees off the target's heading: 5°, half the alarm's.
    pub heading_warning_deg: f64,
    /// The heading alarm's limit, degrees: 10°, the summary's station-keeping ±10°.
    pub heading_alarm_deg: f64,
    /// How far back inside a heading limit to clear it, degrees: 1°, over twice the
    /// recorded dual-antenna heading noise (σ 0.46°) the estimate smooths.
    pub heading_clear_margin_deg: f64,
    /// A rejected position reference clears this long after its last refused report, s:
    /// 10 s, so a burst of refusals (a jump, bad reports until the reference is believed
    /// again) is one alarm, not one a report; shorter than `repeat_s`, so an episode over is
    /// not repeated as active.
    pub rejected_clear_s: f64,
    /// A heading bit-identical for this long while fixes advance is frozen, s: 5 s, 25 fixes
    /// at 5 Hz. The recorded receivers' headings (σ 0.46° written to 0.001°) never repeat for
    /// more than a fix or two even with the platform at rest (no shipped scenario raises it),
    /// and 5 s is still well inside the time a gyro stuck on a turning platform would take to
    /// make a heading excursion.
    pub heading_frozen_s: f64,
    /// An active alarm's ALR is sent again every this long, s: 30 s, the cycle of bridge
    /// alert management's ALC list and within the 60 s an alarm source must repeat its
    /// active alarms at (IEC 61162-1 practice; README cites it).
    pub repeat_s: f64,
    /// The ALR's talker: `DP` (a dynamic-positioning system's).
    pub talker: String,
}

impl Default for AlarmConfig {
    fn default() -> Self {
        Self {
            position_warning_m: 3.0,
            position_alarm_m: 5.0,
            position_clear_margin_m: 0.5,
            heading_warning_deg: 5.0,
            heading_alarm_deg: 10.0,
            heading_clear_margin_deg: 1.0,
            rejected_clear_s: 10.0,
            heading_frozen_s: 5.0,
            repeat_s: 30.0,
            talker: "DP".into(),
        }
    }
}

impl AlarmConfig {
    /// Checks every limit is positive and finite, a warning inside its alarm, each clear
    /// margin inside its warning, and the talker two upper-case letters or digits.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("position_warning_m", self.position_warning_m),
            ("position_alarm_m", self.position_alarm_m),
            ("heading_warning_deg", self.heading_warning_deg),
            ("heading_alarm_deg", self.heading_alarm_deg),
            ("rejected_clear_s", self.rejected_clear_s),
            ("heading_frozen_s", self.heading_frozen_s),
            ("repeat_s", self.repeat_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("alarms.{name} must be positive, got {v}"));
            }
        }
        if self.position_warning_m > self.position_alarm_m {
            return Err(format!(
                "alarms.position_warning_m = {} is beyond position_alarm_m = {}: a warning comes before its alarm",
                self.position_warning_m, self.position_alarm_m
            ));
        }
        if self.heading_warning_deg > self.heading_alarm_deg {
            return Err(format!(
                "alarms.heading_warning_deg = {} is beyond heading_alarm_deg = {}: a warning comes before its alarm",
                self.heading_warning_deg, self.heading_alarm_deg
            ));
        }
        for (name, m, limit) in [
            (
                "position_clear_margin_m",
                self.position_clear_margin_m,
                self.position_warning_m,
            ),
            (
                "heading_clear_margin_deg",
                self.heading_clear_margin_deg,
                self.heading_warning_deg,
            ),
        ] {
            if !(m.is_finite() && (0.0..limit).contains(&m)) {
                return Err(format!(
                    "alarms.{name} = {m}: must be at least 0 and less than the warning's limit {limit} (an alarm that can never clear)"
                ));
            }
        }
        if !(self.talker.len() == 2
            && self
                .talker
                .bytes()
                .all(|b| b.is_ascii_uppercase() || b.is_ascii_digit()))
        {
            return Err(format!(
                "alarms.talker = {:?}: two upper-case letters or digits (DP)",
                self.talker
            ));
        }
        Ok(())
    }
}

/// When an alarm was first raised in a run, and how often.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Raised {
    /// The receivers' UTC time of day it was first raised at, s.
    pub first_time_of_day_s: Option<f64>,
    /// The same, s after the first fix (None: raised before any fix).
    pub first_after_first_fix_s: Option<f64>,
    /// Times it was raised (normal → active).
    pub times: u64,
}

/// Every alarm raised in a run: the summary's `alarms` list (only those raised, in number
/// order), kept in a fixed array so the counters stay `Copy`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AlarmsRaised(pub [Raised; ALARM_COUNT]);

/// One entry of the summary's `alarms` list.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RaisedEntry {
    id: u16,
    name: String,
    /// Rounded to 0.01 s, as the ALR's time field.
    first_time_of_day_s: Option<f64>,
    first_after_first_fix_s: Option<f64>,
    times: u64,
}

impl AlarmsRaised {
    /// What was raised about `id`.
    pub fn get(&self, id: AlarmId) -> Raised {
        self.0[id.index()]
    }

    /// The alarms raised at least once, in number order.
    pub fn ids(&self) -> Vec<AlarmId> {
        AlarmId::ALL
            .into_iter()
            .filter(|a| self.get(*a).times > 0)
            .collect()
    }
}

fn centi(v: Option<f64>) -> Option<f64> {
    v.map(|v| (v * 100.0).round() / 100.0)
}

impl Serialize for AlarmsRaised {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let entries: Vec<RaisedEntry> = self
            .ids()
            .into_iter()
            .map(|a| {
                let r = self.get(a);
                RaisedEntry {
                    id: a.number(),
                    name: a.name().into(),
                    first_time_of_day_s: centi(r.first_time_of_day_s),
                    first_after_first_fix_s: centi(r.first_after_first_fix_s),
                    times: r.times,
                }
            })
            .collect();
        entries.serialize(s)
    }
}

impl<'de> Deserialize<'de> for AlarmsRaised {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let entries = Vec::<RaisedEntry>::deserialize(d)?;
        let mut out = AlarmsRaised::default();
        // An id this build does not know (a newer controller's) is passed over.
        for e in entries {
            if let Some(a) = AlarmId::parse(&e.id.to_string()) {
                out.0[a.index()] = Raised {
                    first_time_of_day_s: e.first_time_of_day_s,
                    first_after_first_fix_s: e.first_after_first_fix_s,
                    times: e.times,
                };
            }
        }
        Ok(out)
    }
}

/// What a believed fix tells the monitor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixObservation {
    /// The fix's time on the receivers' unwrapped clock, s.
    pub t_s: f64,
    /// Its UTC time of day, s.
    pub time_of_day_s: f64,
    /// The estimated position's distance from the target, m.
    pub position_error_m: f64,
    /// The estimated heading's distance from the target's, degrees (0–180).
    pub heading_error_deg: f64,
    /// The measured heading as received (its bits are what "frozen" compares), rad.
    pub measured_heading_rad: f64,
}

/// What a watchdog tick tells the monitor.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickObservation {
    /// In the safe state for want of fixes.
    pub no_fix: bool,
    /// In the safe state for want of a heading, or the heading older than the fix timeout
    /// (with the position, when both are lost on one link).
    pub no_heading: bool,
    /// In the safe state because the jets' modules answer nothing.
    pub jets_unanswered: bool,
    /// Position reports refused so far (a running count: quality, outside the site,
    /// implausible, from the future).
    pub position_refusals: u64,
    /// Per jet: its drive's feedback has alarmed, or the allocation has lost it.
    pub thruster_fault: [bool; 3],
}

/// Most ALR lines held between two drains: every alarm changing twice and repeating between
/// two ticks is 39; past the bound they are counted and not held (a bound, not a leak).
pub const MAX_PENDING_ALERTS: usize = 64;

#[derive(Debug, Clone, Default)]
struct State {
    active: bool,
    /// Monotonic time of the last change, and the receivers' time of day then.
    changed_at: Option<(f64, Option<f64>)>,
    last_sent_s: f64,
    text: String,
}

/// The alarm monitor: conditions in, ALR sentences out.
#[derive(Debug)]
pub struct AlarmMonitor {
    cfg: AlarmConfig,
    states: Vec<State>,
    raised: AlarmsRaised,
    raised_count: u64,
    pending: Vec<String>,
    dropped: u64,
    /// The last fix's time of day and the monotonic time it came at.
    clock: Option<(f64, f64)>,
    first_fix_time_of_day_s: Option<f64>,
    /// The measured heading's bits, and since when (fix time) they have not changed.
    heading_unchanged: Unchanged,
    last_refusals: u64,
    last_refusal_at_s: Option<f64>,
}

impl AlarmMonitor {
    /// A monitor judging by `cfg` (validated by the configuration's own check).
    pub fn new(cfg: AlarmConfig) -> Self {
        Self {
            cfg,
            states: vec![State::default(); ALARM_COUNT],
            raised: AlarmsRaised::default(),
            raised_count: 0,
            pending: Vec::new(),
            dropped: 0,
            clock: None,
            first_fix_time_of_day_s: None,
            heading_unchanged: Unchanged::default(),
            last_refusals: 0,
            last_refusal_at_s: None,
        }
    }

    /// Whether `id` is active.
    pub fn is_active(&self, id: AlarmId) -> bool {
        self.states[id.index()].active
    }

    /// Every alarm raised so far, first time and count.
    pub fn raised(&self) -> AlarmsRaised {
        self.raised
    }

    /// Times any alarm was raised (normal → active).
    pub fn raised_count(&self) -> u64 {
        self.raised_count
    }

    /// ALR lines left out because [`MAX_PENDING_ALERTS`] were waiting.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// The receivers' time of day at monotonic `now_s`: the last fix's, moved on since.
    fn time_of_day(&self, now_s: f64) -> Option<f64> {
        self.clock
            .map(|(tod, at)| (tod + (now_s - at).max(0.0)).rem_euclid(86_400.0))
    }

    /// A condition judged elsewhere (the voting between position references:
    /// [`AlarmId::ReferencesDisagree`]), or any condition forced by a test: raised or cleared
    /// at monotonic `now_s`. `detail` goes after the alarm's title in the ALR's text.
    pub fn set_condition(&mut self, id: AlarmId, active: bool, now_s: f64, detail: &str) {
        let i = id.index();
        if self.states[i].active == active {
            return;
        }
        let tod = self.time_of_day(now_s);
        let st = &mut self.states[i];
        st.active = active;
        st.changed_at = Some((now_s, tod));
        st.text = if detail.is_empty() {
            title(id).to_string()
        } else {
            format!("{}: {detail}", title(id))
        };
        if active {
            self.raised_count += 1;
            let r = &mut self.raised.0[i];
            r.times += 1;
            if r.first_time_of_day_s.is_none() && r.first_after_first_fix_s.is_none() {
                // To 0.01 s, as the ALR's time field: what the summary says is what was sent.
                r.first_time_of_day_s = centi(tod);
                r.first_after_first_fix_s = centi(
                    tod.zip(self.first_fix_time_of_day_s)
                        .map(|(t, first)| (t - first).rem_euclid(86_400.0)),
                );
            }
            tracing::warn!("alarm {:03} raised: {}", id.number(), st.text);
        } else {
            tracing::info!("alarm {:03} cleared: {}", id.number(), st.text);
        }
        self.send(i, now_s);
    }

    /// Queues the ALR of alarm `i` as it stands.
    fn send(&mut self, i: usize, now_s: f64) {
        let id = AlarmId::ALL[i];
        let st = &mut self.states[i];
        st.last_sent_s = now_s;
        let time = st.changed_at.and_then(|(_, tod)| tod).map(TimeOfDay);
        let line = write_alr(
            &self.cfg.talker,
            &Alr {
                time,
                alarm: id.number(),
                active: st.active,
                acknowledged: false,
                text: &st.text,
            },
        );
        if self.pending.len() < MAX_PENDING_ALERTS {
            self.pending.push(line);
        } else {
            self.dropped += 1;
        }
    }

    /// Raises `id` when `value` passes `limit`, clears it when back under `limit - margin`.
    fn hysteresis(
        &mut self,
        id: AlarmId,
        value: f64,
        limit: f64,
        margin: f64,
        now_s: f64,
        detail: &str,
    ) {
        let active = self.is_active(id);
        if !active && value > limit {
            self.set_condition(id, true, now_s, detail);
        } else if active && value < limit - margin {
            self.set_condition(id, false, now_s, detail);
        }
    }

    /// A fix believed at monotonic `now_s`: the excursions and the frozen heading.
    pub fn on_fix(&mut self, fix: &FixObservation, now_s: f64) {
        self.clock = Some((fix.time_of_day_s, now_s));
        self.first_fix_time_of_day_s
            .get_or_insert(fix.time_of_day_s);
        let c = self.cfg.clone();
        let (e, h) = (fix.position_error_m, fix.heading_error_deg);
        // NaN compares false both ways: a non-finite estimate neither raises nor clears.
        let pos = format!("{e:.1} m from target");
        self.hysteresis(
            AlarmId::PositionWarning,
            e,
            c.position_warning_m,
            c.position_clear_margin_m,
            now_s,
            &pos,
        );
        self.hysteresis(
            AlarmId::PositionAlarm,
            e,
            c.position_alarm_m,
            c.position_clear_margin_m,
            now_s,
            &pos,
        );
        let head = format!("{h:.1} deg off target");
        self.hysteresis(
            AlarmId::HeadingWarning,
            h,
            c.heading_warning_deg,
            c.heading_clear_margin_deg,
            now_s,
            &head,
        );
        self.hysteresis(
            AlarmId::HeadingAlarm,
            h,
            c.heading_alarm_deg,
            c.heading_clear_margin_deg,
            now_s,
            &head,
        );
        match self
            .heading_unchanged
            .observe(fix.measured_heading_rad, fix.t_s)
        {
            Some(held) if held >= c.heading_frozen_s => {
                let detail = format!("unchanged for {held:.0} s");
                self.set_condition(AlarmId::HeadingFrozen, true, now_s, &detail);
            }
            Some(_) => {}
            None => self.set_condition(AlarmId::HeadingFrozen, false, now_s, ""),
        }
    }

    /// A watchdog tick at monotonic `now_s`: the safe state's reasons, refusals, the jets;
    /// then the repeats of the active alarms.
    pub fn on_tick(&mut self, tick: &TickObservation, now_s: f64) {
        self.set_condition(AlarmId::LossOfPosition, tick.no_fix, now_s, "");
        self.set_condition(AlarmId::HeadingLost, tick.no_heading, now_s, "");
        self.set_condition(AlarmId::JetsUnanswered, tick.jets_unanswered, now_s, "");
        if tick.position_refusals > self.last_refusals {
            let n = tick.position_refusals - self.last_refusals;
            self.last_refusals = tick.position_refusals;
            self.last_refusal_at_s = Some(now_s);
            let detail = format!("{n} report(s) refused");
            self.set_condition(AlarmId::PositionReferenceRejected, true, now_s, &detail);
        } else if self
            .last_refusal_at_s
            .is_some_and(|t| now_s - t >= self.cfg.rejected_clear_s)
        {
            self.last_refusal_at_s = None;
            self.set_condition(AlarmId::PositionReferenceRejected, false, now_s, "");
        }
        for (jet, fault) in tick.thruster_fault.iter().enumerate() {
            if let Some(id) = AlarmId::thruster(jet) {
                self.set_condition(id, *fault, now_s, "");
            }
        }
        for i in 0..ALARM_COUNT {
            let st = &self.states[i];
            if st.active && now_s - st.last_sent_s >= self.cfg.repeat_s {
                self.send(i, now_s);
            }
        }
    }

    /// Appends the ALR lines (CRLF-ended) queued since the last call to `out`, in order.
    pub fn drain_into(&mut self, out: &mut Vec<String>) {
        out.append(&mut self.pending);
    }
}

/// Since when a sensor's value has kept its bits: the frozen-sensor test (302 on the heading
/// steered by, 304 on the gyro's). A receiver's noise changes its last written digit at every
/// sentence, so bits that hold for seconds mean a sensor or its interface stuck.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Unchanged(Option<(u64, f64)>);

impl Unchanged {
    /// Takes `value` at time `t_s`: how long its bits have held, or None when they changed
    /// (the first value included).
    pub fn observe(&mut self, value: f64, t_s: f64) -> Option<f64> {
        let bits = value.to_bits();
        match self.0 {
            Some((b, since)) if b == bits => Some(t_s - since),
            _ => {
                self.0 = Some((bits, t_s));
                None
            }
        }
    }

    /// How long the last value has held at `t_s` (0 before any).
    pub fn held_at(&self, t_s: f64) -> f64 {
        self.0.map_or(0.0, |(_, since)| t_s - since)
    }
}

/// An alarm's title, the start of its ALR text.
fn title(id: AlarmId) -> &'static str {
    match id {
        AlarmId::PositionWarning => "DP position warning",
        AlarmId::PositionAlarm => "DP position alarm",
        AlarmId::HeadingWarning => "DP heading warning",
        AlarmId::HeadingAlarm => "DP heading alarm",
        AlarmId::LossOfPosition => "DP loss of position",
        AlarmId::PositionReferenceRejected => "DP position ref rejected",
        AlarmId::ReferencesDisagree => "DP position references disagree",
        AlarmId::ReferenceVotedOut => "DP position ref voted out",
        AlarmId::ReferenceLost => "DP position ref lost",
        AlarmId::HeadingLost => "DP heading lost",
        AlarmId::HeadingFrozen => "DP heading frozen",
        AlarmId::HeadingReferencesDisagree => "DP gyro and compass disagree",
        AlarmId::GyroFrozen => "DP gyro frozen",
        AlarmId::CompassIsolated => "DP compass failed, gyro steers",
        AlarmId::ThrusterA => "DP thruster fault jet A",
        AlarmId::ThrusterB => "DP thruster fault jet B",
        AlarmId::ThrusterC => "DP thruster fault jet C",
        AlarmId::JetsUnanswered => "DP jets unanswered",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::nmea::{Sentence, parse_sentence};

    fn fix(t: f64, e: f64, h: f64, heading: f64) -> FixObservation {
        FixObservation {
            t_s: t,
            time_of_day_s: 43_200.0 + t,
            position_error_m: e,
            heading_error_deg: h,
            measured_heading_rad: heading,
        }
    }

    /// (number, active, time of day in centiseconds) of each ALR line drained.
    fn drained(m: &mut AlarmMonitor) -> Vec<(u16, bool, Option<i64>)> {
        let mut lines = Vec::new();
        m.drain_into(&mut lines);
        lines
            .iter()
            .map(|l| match parse_sentence(l.trim_end().as_bytes()).unwrap() {
                Sentence::Alr { talker, alr } => {
                    assert_eq!(talker, "DP");
                    assert!(!alr.acknowledged, "nothing acknowledges on the rig");
                    (
                        alr.alarm,
                        alr.active,
                        alr.time.map(|t| (t.0 * 100.0).round() as i64),
                    )
                }
                other => panic!("{other:?}"),
            })
            .collect()
    }

    #[test]
    fn an_excursion_raises_the_warning_then_the_alarm_and_clears_only_back_inside_the_margin() {
        let mut m = AlarmMonitor::new(AlarmConfig::default());
        let mut t = 0.0;
        let mut step = |m: &mut AlarmMonitor, e: f64| {
            // A heading that changes at every fix: never frozen.
            m.on_fix(&fix(t, e, 0.0, t), t);
            t += 0.2;
        };
        step(&mut m, 2.9);
        assert!(drained(&mut m).is_empty());
        step(&mut m, 3.1);
        assert_eq!(drained(&mut m), vec![(101, true, Some(4320020))]);
        step(&mut m, 5.2);
        assert_eq!(drained(&mut m), vec![(102, true, Some(4320040))]);
        // Hovering just under the alarm's limit, and back over: no chatter.
        for e in [4.8, 5.1, 4.6, 5.05] {
            step(&mut m, e);
        }
        assert!(drained(&mut m).is_empty(), "within the 0.5 m margin");
        step(&mut m, 4.4);
        assert_eq!(drained(&mut m), vec![(102, false, Some(4320140))]);
        step(&mut m, 2.6);
        assert!(drained(&mut m).is_empty(), "2.6 m is within 0.5 m of 3 m");
        step(&mut m, 2.4);
        assert_eq!(drained(&mut m), vec![(101, false, Some(4320180))]);
        let r = m.raised();
        assert_eq!(
            r.ids(),
            vec![AlarmId::PositionWarning, AlarmId::PositionAlarm]
        );
        let after = r
            .get(AlarmId::PositionAlarm)
            .first_after_first_fix_s
            .unwrap();
        assert!((after - 0.4).abs() < 1e-6, "{after}");
        assert_eq!(m.raised_count(), 2);
        // A NaN estimate neither raises nor clears.
        step(&mut m, f64::NAN);
        assert!(drained(&mut m).is_empty());
    }

    #[test]
    fn an_active_alarm_repeats_every_30_s_with_its_time_of_change_and_a_cleared_one_never() {
        let mut m = AlarmMonitor::new(AlarmConfig::default());
        m.on_fix(&fix(0.0, 0.0, 0.0, 0.0), 0.0);
        // Fixes stop at t = 0: the loop's safe state (NoFix) from 2 s.
        let tick = |no_fix| TickObservation {
            no_fix,
            ..Default::default()
        };
        let mut lines = Vec::new();
        let mut now = 0.1;
        while now < 70.0 {
            m.on_tick(&tick(now >= 2.0), now);
            lines.extend(drained(&mut m).into_iter().map(|l| (now, l)));
            now += 0.1;
        }
        let times: Vec<f64> = lines
            .iter()
            .map(|(t, _)| (t * 10.0).round() / 10.0)
            .collect();
        assert_eq!(times, vec![2.0, 32.0, 62.0], "raised, then every 30 s");
        for (_, l) in &lines {
            assert_eq!(l.0, 201);
            assert!(l.1);
            // The time of the change (the last fix's time of day moved on), every time.
            assert!((l.2.unwrap() - 4_320_200).abs() <= 5, "{l:?}");
        }
        m.on_tick(&tick(false), 70.0);
        assert_eq!(drained(&mut m), vec![(201, false, Some(4327000))]);
        m.on_tick(&tick(false), 110.0);
        assert!(drained(&mut m).is_empty(), "a cleared alarm is sent once");
    }

    #[test]
    fn a_frozen_heading_is_told_from_one_at_rest_by_its_bits_over_5_s_of_fixes() {
        let mut m = AlarmMonitor::new(AlarmConfig::default());
        // At rest: the recorded noise moves the heading by thousandths of a degree a fix.
        let mut t = 0.0;
        for k in 0..100 {
            let noise = if k % 2 == 0 { 0.0 } else { 1e-5 };
            m.on_fix(&fix(t, 0.5, 0.1, 1.0 + noise), t);
            t += 0.2;
        }
        assert!(!m.is_active(AlarmId::HeadingFrozen));
        // Frozen: the same bits from t = 20 s while the fixes advance; raised after 5 s.
        let frozen_from = t;
        while !m.is_active(AlarmId::HeadingFrozen) {
            m.on_fix(&fix(t, 0.5, 0.1, 0.75), t);
            t += 0.2;
            assert!(t < 40.0);
        }
        let raised_after = t - 0.2 - frozen_from;
        assert!((raised_after - 5.0).abs() < 0.21, "{raised_after}");
        assert_eq!(
            drained(&mut m).last().map(|l| (l.0, l.1)),
            Some((302, true))
        );
        // The first different heading clears it.
        m.on_fix(&fix(t, 0.5, 0.1, 0.7501), t);
        assert!(!m.is_active(AlarmId::HeadingFrozen));
        let cleared = drained(&mut m);
        assert_eq!(cleared.len(), 1);
        assert_eq!((cleared[0].0, cleared[0].1), (302, false));
        assert_eq!(cleared[0].2, Some(((43_200.0 + t) * 100.0).round() as i64));
    }

    #[test]
    fn refusals_raise_a_rejected_reference_that_clears_10_s_after_the_last() {
        let mut m = AlarmMonitor::new(AlarmConfig::default());
        let tick = |n| TickObservation {
            position_refusals: n,
            ..Default::default()
        };
        m.on_tick(&tick(0), 0.0);
        m.on_tick(&tick(3), 1.0);
        m.on_tick(&tick(5), 6.0);
        assert_eq!(
            drained(&mut m),
            vec![(202, true, None)],
            "no fix yet: no time"
        );
        m.on_tick(&tick(5), 15.9);
        assert!(m.is_active(AlarmId::PositionReferenceRejected));
        m.on_tick(&tick(5), 16.0);
        assert!(!m.is_active(AlarmId::PositionReferenceRejected));
        assert_eq!(m.raised().get(AlarmId::PositionReferenceRejected).times, 1);
    }

    #[test]
    fn thruster_faults_and_conditions_set_elsewhere_are_raised_once_and_counted() {
        let mut m = AlarmMonitor::new(AlarmConfig::default());
        m.on_fix(&fix(0.0, 0.0, 0.0, 0.0), 0.0);
        let t = TickObservation {
            thruster_fault: [false, true, false],
            ..Default::default()
        };
        m.on_tick(&t, 0.1);
        m.on_tick(&t, 0.2);
        m.set_condition(AlarmId::ReferencesDisagree, true, 0.3, "gnss2 4.2 m off");
        m.set_condition(AlarmId::ReferencesDisagree, true, 0.4, "again");
        let mut lines = Vec::new();
        m.drain_into(&mut lines);
        assert_eq!(lines.len(), 2, "{lines:?}");
        assert!(lines[0].starts_with("$DPALR,120000.10,402,A,V,DP thruster fault jet B*"));
        assert!(lines[1].contains(",203,A,V,DP position references disagree: gnss2 4.2 m off*"));
        assert_eq!(m.raised_count(), 2);
        // The summary's list: raised ones only, by number, and it reads back.
        let json = serde_json::to_value(m.raised()).unwrap();
        assert_eq!(json[0]["id"], 203);
        assert_eq!(json[1]["name"], "thruster_fault_b");
        assert_eq!(json[1]["first_time_of_day_s"], 43_200.1);
        let back: AlarmsRaised = serde_json::from_value(json).unwrap();
        assert_eq!(back, m.raised());
    }

    #[test]
    fn limits_are_validated_with_the_key_named() {
        assert_eq!(AlarmConfig::default().validate(), Ok(()));
        for (c, key) in [
            (
                AlarmConfig {
                    position_alarm_m: f64::NAN,
                    ..Default::default()
                },
                "position_alarm_m",
            ),
            (
                AlarmConfig {
                    position_warning_m: 6.0,
                    ..Default::default()
                },
                "position_warning_m",
            ),
            (
                AlarmConfig {
                    heading_clear_margin_deg: 5.0,
                    ..Default::default()
                },
                "heading_clear_margin_deg",
            ),
            (
                AlarmConfig {
                    repeat_s: 0.0,
                    ..Default::default()
                },
                "repeat_s",
            ),
            (
                AlarmConfig {
                    talker: "dp".into(),
                    ..Default::default()
                },
                "talker",
            ),
        ] {
            let e = c.validate().unwrap_err();
            assert!(e.contains(key), "{e}");
        }
        assert_eq!(AlarmId::parse("402"), Some(AlarmId::ThrusterB));
        assert_eq!(
            AlarmId::parse("loss_of_position"),
            Some(AlarmId::LossOfPosition)
        );
        let numbers: std::collections::HashSet<u16> =
            AlarmId::ALL.iter().map(|a| a.number()).collect();
        assert_eq!(numbers.len(), ALARM_COUNT, "numbers are unique");
    }
}
