//! Verdicts for CI: acceptance criteria over any key of a run's summary (`settle_s<=300`,
//! `max_pos_error_second_half_m<=5`, `controller.resyncs==0`…), each judged to a pass or a
//! failure saying by how much, and the whole written as JUnit XML, which GitLab, Jenkins and
//! GitHub Actions all show. Sans-IO: criteria are text, summaries are JSON values, the report
//! is a string.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// How a summary value is compared with its limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Comparison {
    /// `<=`
    #[serde(rename = "<=")]
    AtMost,
    /// `<`
    #[serde(rename = "<")]
    Below,
    /// `>=`
    #[serde(rename = ">=")]
    AtLeast,
    /// `>`
    #[serde(rename = ">")]
    Above,
    /// `==`
    #[serde(rename = "==")]
    Equal,
}

impl Comparison {
    fn symbol(self) -> &'static str {
        match self {
            Comparison::AtMost => "<=",
            Comparison::Below => "<",
            Comparison::AtLeast => ">=",
            Comparison::Above => ">",
            Comparison::Equal => "==",
        }
    }

    fn holds(self, value: f64, limit: f64) -> bool {
        match self {
            Comparison::AtMost => value <= limit,
            Comparison::Below => value < limit,
            Comparison::AtLeast => value >= limit,
            Comparison::Above => value > limit,
            Comparison::Equal => value == limit,
        }
    }
}

/// One criterion: a summary key (dots reach into nested objects: `controller.resyncs`), a
/// comparison and a limit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Criterion {
    /// The summary key, as the `--json` summary names it.
    pub key: String,
    /// How the value is compared.
    pub comparison: Comparison,
    /// The limit, in the key's own unit.
    pub limit: f64,
}

impl std::fmt::Display for Criterion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}{}{}", self.key, self.comparison.symbol(), self.limit)
    }
}

/// A criterion that cannot be read.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CriterionError {
    /// No comparison in it.
    #[error("acceptance criterion {0:?}: no comparison (KEY<=LIMIT, <, >=, >, ==)")]
    NoComparison(String),
    /// The key is empty or not a key.
    #[error("acceptance criterion {0:?}: the key must be letters, digits, '_' and '.'")]
    BadKey(String),
    /// The limit is not a finite number.
    #[error("acceptance criterion {0:?}: the limit must be a finite number")]
    BadLimit(String),
}

/// Reads `KEY<=LIMIT` (or `<`, `>=`, `>`, `==`).
pub fn parse_criterion(text: &str) -> Result<Criterion, CriterionError> {
    let text = text.trim();
    // Two-character operators first, so `<=` is not read as `<` and `=…`.
    let ops = [
        ("<=", Comparison::AtMost),
        (">=", Comparison::AtLeast),
        ("==", Comparison::Equal),
        ("<", Comparison::Below),
        (">", Comparison::Above),
    ];
    let (at, op, comparison) = ops
        .iter()
        .filter_map(|&(op, c)| text.find(op).map(|i| (i, op, c)))
        .min_by_key(|&(i, op, _)| (i, std::cmp::Reverse(op.len())))
        .ok_or_else(|| CriterionError::NoComparison(text.into()))?;
    let key = text[..at].trim();
    let limit = text[at + op.len()..].trim();
    if key.is_empty()
        || !key
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'.')
    {
        return Err(CriterionError::BadKey(text.into()));
    }
    let limit: f64 = match limit.parse() {
        Ok(l) if f64::is_finite(l) => l,
        _ => return Err(CriterionError::BadLimit(text.into())),
    };
    Ok(Criterion {
        key: key.into(),
        comparison,
        limit,
    })
}

/// Reads a comma-separated list of criteria (`--accept a<=1,b>=2`).
pub fn parse_criteria(text: &str) -> Result<Vec<Criterion>, CriterionError> {
    text.split(',')
        .filter(|c| !c.trim().is_empty())
        .map(parse_criterion)
        .collect()
}

/// What one criterion found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Judgement {
    /// The criterion as written (`settle_s<=300`).
    pub criterion: String,
    /// The summary's value; None when the summary has no such number (a failure).
    pub value: Option<f64>,
    /// Whether it holds.
    pub passed: bool,
    /// How far past the limit, in the key's unit (0 when it holds; None when no value).
    pub by: Option<f64>,
}

/// All criteria judged against one summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    /// Whether every criterion holds.
    pub passed: bool,
    /// Each criterion, in the order given.
    pub judgements: Vec<Judgement>,
}

impl Verdict {
    /// The failures for a person: `settle_s = 412.6, not <= 300 (by 112.6)`, one a line.
    pub fn failures(&self) -> Vec<String> {
        self.judgements
            .iter()
            .filter(|j| !j.passed)
            .map(|j| match (j.value, j.by) {
                (Some(v), Some(by)) => format!("{}: {v} (by {by})", j.criterion),
                _ => format!("{}: the summary has no such number", j.criterion),
            })
            .collect()
    }
}

/// The number at `key` (dots reach into objects) in `summary`; booleans are 1 and 0.
pub fn lookup(summary: &serde_json::Value, key: &str) -> Option<f64> {
    let mut v = summary;
    for part in key.split('.') {
        v = v.get(part)?;
    }
    match v {
        serde_json::Value::Bool(b) => Some(f64::from(u8::from(*b))),
        v => v.as_f64(),
    }
}

/// Judges every criterion against `summary`.
pub fn judge(criteria: &[Criterion], summary: &serde_json::Value) -> Verdict {
    let judgements: Vec<Judgement> = criteria
        .iter()
        .map(|c| {
            let value = lookup(summary, &c.key).filter(|v| v.is_finite());
            let passed = value.is_some_and(|v| c.comparison.holds(v, c.limit));
            let by = value.map(|v| if passed { 0.0 } else { (v - c.limit).abs() });
            Judgement {
                criterion: c.to_string(),
                value,
                passed,
                by,
            }
        })
        .collect();
    Verdict {
        passed: judgements.iter().all(|j| j.passed),
        judgements,
    }
}

/// A run judged and found wanting: exit status 1 ([`exit_code`]).
#[derive(Debug, Error)]
#[error("acceptance not met: {}", .0.join("; "))]
pub struct NotMet(pub Vec<String>);

/// The rig itself failed while acceptance criteria were in force: exit status 2, so CI tells a
/// controller that missed its criteria from a rig that could not judge it.
#[derive(Debug, Error)]
#[error("the rig failed, so the acceptance criteria were not judged (exit status 2)")]
pub struct RigFailed;

/// Ok when `verdict` (if any) was met, else [`NotMet`] with what failed.
pub fn met(verdict: Option<&Verdict>) -> anyhow::Result<()> {
    match verdict {
        Some(v) if !v.passed => Err(NotMet(v.failures()).into()),
        _ => Ok(()),
    }
}

/// Ok when every suite (if any) met its criteria, else [`NotMet`] naming each failure with
/// its suite.
pub fn all_met(suites: Option<&[Suite]>) -> anyhow::Result<()> {
    let failures: Vec<String> = suites
        .unwrap_or_default()
        .iter()
        .flat_map(|s| {
            s.verdict
                .failures()
                .into_iter()
                .map(move |f| format!("{}: {f}", s.name))
        })
        .collect();
    if failures.is_empty() {
        Ok(())
    } else {
        Err(NotMet(failures).into())
    }
}

/// How many of `suites` met their criteria, and how many there are, for a summary line.
pub fn tally(suites: &[Suite]) -> serde_json::Value {
    let failed: Vec<&str> = suites
        .iter()
        .filter(|s| !s.verdict.passed)
        .map(|s| s.name.as_str())
        .collect();
    serde_json::json!({
        "passed": failed.is_empty(),
        "runs": suites.len(),
        "runs_failed": failed,
    })
}

/// Runs `f`; under acceptance (`judged`), an error other than [`NotMet`] is marked
/// [`RigFailed`].
pub fn under(judged: bool, f: impl FnOnce() -> anyhow::Result<()>) -> anyhow::Result<()> {
    match f() {
        Err(e) if judged && e.downcast_ref::<NotMet>().is_none() => Err(e.context(RigFailed)),
        r => r,
    }
}

/// The exit status for a command's result: 0, 1 (an error, or acceptance not met), 2 (the rig
/// failed under acceptance).
pub fn exit_code(result: &anyhow::Result<()>) -> u8 {
    match result {
        Ok(()) => 0,
        Err(e) if e.downcast_ref::<RigFailed>().is_some() => 2,
        Err(_) => 1,
    }
}

/// One suite of a JUnit report: a run (or a campaign seed, a sweep row) and its verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct Suite {
    /// The suite's name (the scenario, with the seed or row).
    pub name: String,
    /// Its verdict.
    pub verdict: Verdict,
    /// Seconds it took (the run's wall time).
    pub time_s: f64,
}

/// Escapes text for an XML attribute or element.
fn xml_escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            // XML 1.0 has no place for other control characters.
            c if (c as u32) < 0x20 && !matches!(c, '\n' | '\r' | '\t') => {}
            c => out.push(c),
        }
    }
    out
}

/// The JUnit XML report of `suites` (the de-facto schema Jenkins' and GitLab's readers take):
/// one `<testsuite>` per suite, one `<testcase>` per criterion, a `<failure>` saying the value
/// and by how much for each that does not hold.
pub fn junit_xml(name: &str, suites: &[Suite]) -> String {
    let total: usize = suites.iter().map(|s| s.verdict.judgements.len()).sum();
    let failed: usize = suites
        .iter()
        .map(|s| s.verdict.judgements.iter().filter(|j| !j.passed).count())
        .sum();
    let time: f64 = suites.iter().map(|s| s.time_s).sum();
    let mut x = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        x,
        "<testsuites name=\"{}\" tests=\"{total}\" failures=\"{failed}\" errors=\"0\" time=\"{time:.3}\">",
        xml_escape(name)
    );
    for s in suites {
        let n = s.verdict.judgements.len();
        let f = s.verdict.judgements.iter().filter(|j| !j.passed).count();
        let _ = writeln!(
            x,
            "  <testsuite name=\"{}\" tests=\"{n}\" failures=\"{f}\" errors=\"0\" skipped=\"0\" time=\"{:.3}\">",
            xml_escape(&s.name),
            s.time_s
        );
        for j in &s.verdict.judgements {
            let _ = write!(
                x,
                "    <testcase classname=\"{}\" name=\"{}\" time=\"0\"",
                xml_escape(&s.name),
                xml_escape(&j.criterion)
            );
            if j.passed {
                x.push_str("/>\n");
                continue;
            }
            let message = match (j.value, j.by) {
                (Some(v), Some(by)) => format!("{} is {v}, past the limit by {by}", j.criterion),
                _ => format!("{}: the summary has no such number", j.criterion),
            };
            let _ = writeln!(
                x,
                ">\n      <failure message=\"{0}\" type=\"acceptance\">{0}</failure>\n    </testcase>",
                xml_escape(&message)
            );
        }
        x.push_str("  </testsuite>\n");
    }
    x.push_str("</testsuites>\n");
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn criteria_read_with_every_comparison_and_refuse_what_is_not_one() {
        let c = parse_criteria("settle_s<=300, controller.resyncs==0,pi>1e3,x>=-2,y<4").unwrap();
        let shown: Vec<String> = c.iter().map(ToString::to_string).collect();
        assert_eq!(
            shown,
            [
                "settle_s<=300",
                "controller.resyncs==0",
                "pi>1000",
                "x>=-2",
                "y<4"
            ]
        );
        for bad in [
            "settle_s", "<=3", "a b<=3", "x<=nan", "x<=inf", "x<=", "x<=3kg",
        ] {
            assert!(parse_criterion(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_verdict_says_what_failed_and_by_how_much() {
        let summary = serde_json::json!({
            "settle_s": 412.5, "max_pos_error_second_half_m": 3.5,
            "interrupted": false, "controller": {"resyncs": 2}, "nothing": null
        });
        let c = parse_criteria(
            "settle_s<=300,max_pos_error_second_half_m<=5,interrupted==0,controller.resyncs==0,\
             nothing<=1,missing.key>0",
        )
        .unwrap();
        let v = judge(&c, &summary);
        assert!(!v.passed);
        let passed: Vec<bool> = v.judgements.iter().map(|j| j.passed).collect();
        assert_eq!(passed, [false, true, true, false, false, false]);
        assert_eq!(v.judgements[0].by, Some(112.5));
        assert_eq!(
            v.failures(),
            [
                "settle_s<=300: 412.5 (by 112.5)",
                "controller.resyncs==0: 2 (by 2)",
                "nothing<=1: the summary has no such number",
                "missing.key>0: the summary has no such number",
            ]
        );
        assert!(judge(&c[1..3], &summary).passed);
    }

    #[test]
    fn the_junit_report_has_a_case_per_criterion_and_escapes_names() {
        let summary = serde_json::json!({"settle_s": 412.5, "pi": 10.0});
        let c = parse_criteria("settle_s<=300,pi>5").unwrap();
        let suites = [Suite {
            name: "paper-fig16 <seed 16> & co".into(),
            verdict: judge(&c, &summary),
            time_s: 1.25,
        }];
        let x = junit_xml("hil sim", &suites);
        assert!(x.contains("tests=\"2\" failures=\"1\""), "{x}");
        assert!(
            x.contains("name=\"paper-fig16 &lt;seed 16&gt; &amp; co\""),
            "{x}"
        );
        assert!(x.contains("<testcase classname=\"paper-fig16 &lt;seed 16&gt; &amp; co\" name=\"pi&gt;5\" time=\"0\"/>"), "{x}");
        assert!(
            x.contains("<failure message=\"settle_s&lt;=300 is 412.5, past the limit by 112.5\""),
            "{x}"
        );
        assert_eq!(x.matches("<testcase").count(), 2);
    }
}
