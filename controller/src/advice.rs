//! What the controller tells its user when a run goes nowhere: fixes without a heading, a
//! serial line whose every byte is garbled, a run that steered no fix at all. Each message
//! names what is missing and the setting or option that supplies it, because the counters
//! alone (`no_heading` growing, `malformed` growing) do not say what to do. Pure: built from
//! the counters and what the shell says of the links.

use links::LinkAddress;

use crate::config::ControllerConfig;
use crate::control_loop::{Counters, Input};

/// Bytes a link may send without one well-formed sentence before it is called garbled: a
/// sentence is at most 102 of them, so 512 hold four whole ones whatever the phase (≈ 1 s of a
/// 4800-baud line), while binary start-up chatter rarely runs this long.
pub const GARBLED_AFTER_BYTES: u64 = 512;

/// The baud rates NMEA 0183 receivers are sold at (4800 is the standard's own).
pub const COMMON_BAUDS: &str = "4800 (NMEA 0183's own), 9600, 19200, 38400, 57600 or 115200";

/// What the controller knows of one of its input links, for its messages.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct InputLink {
    /// The link's address as given (`serial:///dev/ttyUSB0?baud=4800`…).
    pub name: String,
    /// A serial link's configured baud rate.
    pub serial_baud: Option<u32>,
    /// A `gpsd://` link (JSON reports, or the NMEA gpsd relays).
    pub via_gpsd: bool,
}

impl InputLink {
    /// What `addr` says of itself.
    pub fn of(addr: &LinkAddress) -> Self {
        Self {
            name: addr.to_string(),
            serial_baud: match addr {
                LinkAddress::Serial { baud, .. } => Some(*baud),
                _ => None,
            },
            via_gpsd: matches!(addr, LinkAddress::Gpsd { .. }),
        }
    }
}

/// The position and heading links as the shell opened them (`None`: not known, or no heading
/// link).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct InputLinks {
    /// `--position`.
    pub position: Option<InputLink>,
    /// `--heading`, when given.
    pub heading: Option<InputLink>,
}

impl InputLinks {
    /// The links of `--position` and `--heading`.
    pub fn of(position: &LinkAddress, heading: Option<&LinkAddress>) -> Self {
        Self {
            position: Some(InputLink::of(position)),
            heading: heading.map(InputLink::of),
        }
    }

    fn get(&self, input: Input) -> Option<&InputLink> {
        match input {
            Input::Position => self.position.as_ref(),
            Input::Heading => self.heading.as_ref(),
        }
    }

    fn via_gpsd(&self) -> bool {
        [&self.position, &self.heading]
            .into_iter()
            .flatten()
            .any(|l| l.via_gpsd)
    }
}

fn which(input: Input) -> &'static str {
    match input {
        Input::Position => "position",
        Input::Heading => "heading",
    }
}

/// The warning for a link that sent `bytes` and not one well-formed sentence (`lines` of them
/// framed and refused: malformed, or failing their checksum).
pub fn garbled_link(links: &InputLinks, input: Input, bytes: u64, lines: u64) -> String {
    let link = links.get(input);
    let name = link.map_or_else(String::new, |l| format!(" {}", l.name));
    let head = format!(
        "{bytes} bytes from the {} link{name} and not one well-formed NMEA sentence ({lines} \
         lines malformed or failing their checksum, the rest outside any line)",
        which(input)
    );
    format!("{head}: {}", garbled_why(link))
}

/// What makes a link's every byte garbage: on a serial line, its baud rate (named).
fn garbled_why(link: Option<&InputLink>) -> String {
    match link {
        Some(InputLink {
            serial_baud: Some(baud),
            ..
        }) => format!(
            "the line's rate is likely not the {baud} baud configured. Receivers send at \
             {COMMON_BAUDS}: give the receiver's in the address, serial://PATH?baud=N"
        ),
        Some(_) => "is it NMEA 0183 at all (not a binary protocol such as UBX or RTCM, nor \
                    another device's port)?"
            .to_string(),
        None => format!(
            "on a serial line, a wrong baud rate (receivers send at {COMMON_BAUDS}: \
             serial://PATH?baud=N); elsewhere, not NMEA 0183 (a binary protocol, another port)"
        ),
    }
}

/// Why fixes arrive without a heading, and what gives the controller one: the sentences it
/// steers by, the links they may come on, and what this run saw instead (a magnetic heading,
/// a Trimble yaw of a quality not steered by, gpsd in the way of a gyrocompass).
pub fn missing_heading(c: &Counters, cfg: &ControllerConfig, links: &InputLinks) -> String {
    let mut s = if c.headings == 0 {
        format!(
            "fixes arrive but no heading to pair them with ({} refused as no_heading, not one \
             heading taken). The controller steers by a true heading: HDT or THS (any \
             talker), or Trimble's $PTNL,AVR",
            c.no_heading
        )
    } else {
        format!(
            "fixes arrive but the heading stopped ({} headings taken, then none for the \
             timeout; {} fixes refused as no_heading). The controller steers by a true \
             heading: HDT or THS (any talker), or Trimble's $PTNL,AVR",
            c.headings, c.no_heading
        )
    };
    match &links.heading {
        Some(h) => s.push_str(&format!(
            ", on the position link or on the heading link --heading {}: check that the \
             heading receiver is on that one",
            h.name
        )),
        None => s.push_str(
            ", on the position link or on a link of its own: give the heading receiver's \
             with --heading ADDRESS (e.g. --heading 'serial:///dev/ttyUSB1?baud=4800')",
        ),
    }
    if c.magnetic_heading > 0 {
        s.push_str(&format!(
            ". {} HDG/HDM sentences came: a magnetic heading (a compass's, before deviation \
             and variation), which is not steered by; a gyrocompass's or GNSS compass's HDT is",
            c.magnetic_heading
        ));
    }
    if c.refused_heading_quality > 0 {
        s.push_str(&format!(
            ". {} $PTNL,AVR headings were refused for their quality (accepted_avr_qualities = \
             {:?}; 3 is RTK fixed)",
            c.refused_heading_quality, cfg.accepted_avr_qualities
        ));
    }
    if links.via_gpsd() {
        s.push_str(
            ". Through gpsd 3.22 a gyrocompass's $HEHDT never arrives (gpsd drops the HE \
             talker: no ATT, nothing relayed); give the gyrocompass to the controller itself, \
             --heading 'serial:///dev/ttyUSB1?baud=4800', or have it talk as HC, GP or IN",
        );
    }
    s
}

/// Why a run ended without one fix steered: what the counters say went wrong, first the
/// likeliest, and what to do about it.
pub fn no_fix_steered(c: &Counters, cfg: &ControllerConfig, links: &InputLinks) -> String {
    let position = links
        .position
        .as_ref()
        .map_or_else(String::new, |l| format!(" {}", l.name));
    let garbled = c.malformed + c.bad_checksum + c.too_long;
    let why = if c.sentences == 0 && c.bytes_skipped == 0 {
        format!(
            "nothing arrived on the position link{position}: is the receiver sending to this \
             address?"
        )
    } else if c.no_heading > 0 {
        missing_heading(c, cfg, links)
    } else if c.outside_site > 0 {
        format!(
            "{} fixes were outside the site (see the outside_site warning): give the site with \
             --site LAT,LON, or [site] in --config FILE, or --site first-fix to keep station \
             where the first fix is",
            c.outside_site
        )
    } else if c.refused_quality > 0 {
        format!(
            "{} fixes were of a quality not steered by (accepted_gga_qualities = {:?})",
            c.refused_quality, cfg.accepted_gga_qualities
        )
    } else if c.no_fix > 0 {
        format!(
            "the receiver reported no fix ({} times): give it open sky and time",
            c.no_fix
        )
    } else if garbled > 0 && garbled + c.other_sentences == c.sentences && c.other_sentences == 0 {
        format!(
            "not one well-formed NMEA sentence ({garbled} lines malformed or failing their \
             checksum, {} bytes outside any line): {}",
            c.bytes_skipped,
            garbled_why(links.position.as_ref())
        )
    } else {
        format!(
            "no position sentence among {} ({} expected: position_sentence)",
            c.sentences,
            match cfg.position_sentence {
                crate::config::PositionSentence::Gga => "GGA",
                crate::config::PositionSentence::Rmc => "RMC",
            }
        )
    };
    let stop = if why.ends_with(['?', '.']) { "" } else { "." };
    format!(
        "no fix was steered in this run: {why}{stop} Counters: {}",
        c.human()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn links(position: &str, heading: Option<&str>) -> InputLinks {
        let p: LinkAddress = position.parse().unwrap();
        let h: Option<LinkAddress> = heading.map(|h| h.parse().unwrap());
        InputLinks::of(&p, h.as_ref())
    }

    #[test]
    fn a_garbled_serial_line_names_its_baud_and_the_usual_ones() {
        let l = links("serial:///dev/ttyUSB0?baud=9600", None);
        let w = garbled_link(&l, Input::Position, 600, 7);
        for says in [
            "600 bytes",
            "/dev/ttyUSB0",
            "not the 9600 baud",
            "4800",
            "?baud=N",
        ] {
            assert!(w.contains(says), "{says}: {w}");
        }
        let w = garbled_link(&links("udp://0.0.0.0:10110", None), Input::Position, 600, 0);
        assert!(w.contains("UBX") && !w.contains("baud configured"), "{w}");
    }

    #[test]
    fn a_missing_heading_names_the_sentences_and_the_option() {
        let cfg = ControllerConfig::default();
        let c = Counters {
            no_heading: 57,
            magnetic_heading: 12,
            ..Default::default()
        };
        let w = missing_heading(&c, &cfg, &links("serial:///dev/ttyUSB0?baud=4800", None));
        for says in [
            "57 refused",
            "HDT",
            "THS",
            "$PTNL,AVR",
            "--heading",
            "HDG/HDM",
            "magnetic",
        ] {
            assert!(w.contains(says), "{says}: {w}");
        }
        assert!(!w.contains("gpsd"), "{w}");
        // Through gpsd, the gyrocompass gpsd drops is named, and how to go around it.
        let c = Counters {
            no_heading: 12,
            refused_heading_quality: 3,
            ..Default::default()
        };
        let w = missing_heading(&c, &cfg, &links("gpsd://localhost", None));
        for says in [
            "$HEHDT",
            "gpsd 3.22",
            "--heading 'serial://",
            "accepted_avr_qualities",
        ] {
            assert!(w.contains(says), "{says}: {w}");
        }
        // A heading link given: it is named, not asked for.
        let w = missing_heading(&c, &cfg, &links("udp://0.0.0.0:1", Some("udp://0.0.0.0:2")));
        assert!(w.contains("--heading udp://0.0.0.0:2"), "{w}");
    }

    #[test]
    fn a_run_without_a_fix_says_the_likeliest_reason() {
        let cfg = ControllerConfig::default();
        let l = links("file://x.nmea", None);
        let says = |c: Counters| no_fix_steered(&c, &cfg, &l);
        assert!(says(Counters::default()).contains("nothing arrived on the position link"));
        let w = says(Counters {
            sentences: 30,
            no_heading: 12,
            ..Default::default()
        });
        assert!(
            w.contains("--heading") && w.contains("no_heading 12"),
            "{w}"
        );
        let w = says(Counters {
            sentences: 30,
            outside_site: 12,
            ..Default::default()
        });
        assert!(w.contains("--site"), "{w}");
        let w = says(Counters {
            sentences: 30,
            malformed: 30,
            bytes_skipped: 900,
            ..Default::default()
        });
        assert!(w.contains("not one well-formed NMEA sentence"), "{w}");
    }
}
