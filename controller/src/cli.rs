//! The `controller` command line: the DP controller process. Wiring only; the program is the library.

use std::io::Write as _;
use std::path::PathBuf;

use crate::ControllerConfig;
use crate::process::{Links, run_to_end};
use anyhow::{Context, Result};
use clap::Parser;
use links::LinkAddress;

/// The platform's dynamic-positioning controller (Vlachos & Papadopoulos 2015, §4 and §6.1).
///
/// Reads GPS position (GGA, or RMC) and true heading (HDT or THS of any talker, or Trimble's
/// $PTNL,AVR; never a magnetic HDG/HDM) as NMEA 0183 from one or two links, filters and
/// differentiates them, runs the model-based law and the thrust allocation, and sends one
/// jet-command frame (thrust and azimuth of jets A, B, C) per position fix. It takes its time
/// from the GPS sentences only, so it runs the same against the simulated plant, recorded data,
/// or real receivers. It exits non-zero when a run steered no fix at all, saying why.
#[derive(Parser, Debug)]
#[command(
    name = "controller",
    version,
    about,
    long_about,
    override_usage = "controller [OPTIONS] --position <POSITION> <--jets <JETS>|--jets-pty>",
    after_help = links::address::LINKS_HELP
)]
struct Cli {
    /// Position input (a link: see below): udp://HOST:PORT (bound and listened on),
    /// serial:///dev/PATH?baud=N, tcp://HOST:10110, tcp-server://HOST:PORT, gpsd://HOST (TPV,
    /// ATT, and the heading sentences gpsd relays) or file://LOG?rate=R (a replay; the
    /// controller stops at its end).
    #[arg(long)]
    position: LinkAddress,
    /// Heading input, when a second receiver (a gyrocompass, a GNSS compass) sends it on its
    /// own port; default: the position link carries HDT, THS or $PTNL,AVR too. Give a
    /// gyrocompass's $HEHDT here directly: gpsd 3.22 drops it.
    #[arg(long)]
    heading: Option<LinkAddress>,
    /// Jet-command output: udp://HOST:PORT (sent to), a serial device, or any link. With
    /// `--jets-format adam4024` the modules' replies are read back from it, with `trc` the
    /// drives' TRD responses, with `modbus` the server's responses (`tcp://HOST:PORT` for
    /// Modbus TCP, 502 on a real drive).
    #[arg(long, required_unless_present = "jets_pty")]
    jets: Option<LinkAddress>,
    /// Instead of --jets: create a pty pair and write the commands to it (its path on stderr,
    /// and in --ready-file as "jets_pty"), for a jets' side that opens a serial device (the
    /// plant emulating the ADAM-4024 modules: `plant --commands serial://PATH`).
    #[arg(long, conflicts_with = "jets")]
    jets_pty: bool,
    /// What goes on --jets: `frame` (the rig's jet-command frame), `adam4024` (ASCII
    /// commands to ADAM-4024 analog-output modules, as the paper's bench had on RS-485;
    /// channels, range and watchdog in the config's `[adam4024]`), `trc` (IEC 61162-1 TRC
    /// thruster demands, TRD responses read back; thruster numbers and talker in `[trc]`) or
    /// `modbus` (a Modbus client of the jets' server, unit `[modbus] unit_id`: Modbus TCP to
    /// `--jets tcp://HOST:PORT`, RTU on a serial device or `--jets-pty`); overrides the config.
    #[arg(long)]
    jets_format: Option<crate::config::JetsFormat>,
    /// Controller configuration (TOML): model, target, site, filter, antenna lever arm,
    /// timeouts. Defaults: the paper's platform and target, the NESTOR site.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Closed-loop natural frequency ω_n of (22), rad/s; overrides the config.
    #[arg(long)]
    omega_n: Option<f64>,
    /// Where the platform keeps station, `LAT,LON[,HEIGHT]` (degrees WGS84, north and east
    /// positive; height above the ellipsoid, m): the origin of the local frame the target is
    /// given in, and the centre of the `site_radius_m` check; overrides the config's `[site]`.
    /// `first-fix`: where the platform is (a DP console's "present position"): the first
    /// believed fix becomes the site, and the pose there, heading included, the target
    /// (`[site] capture = "first-fix"`).
    #[arg(long, value_name = "LAT,LON[,HEIGHT] | first-fix")]
    site: Option<SiteArg>,
    /// Write a CSV line per fix (measured, filtered, demanded and achieved force, commands).
    #[arg(long)]
    log: Option<PathBuf>,
    /// `pinv` (the paper's minimum-norm (23)) or `qp` (thrust, idle and azimuth-rate limits);
    /// overrides the config.
    #[arg(long)]
    allocation: Option<crate::config::AllocationKind>,
    /// A jet known lost from the start (A, B or C): the allocation uses the other two
    /// (`[failed_jet]` in the config can give a time too); overrides the config.
    #[arg(long)]
    failed_jet: Option<platform::Jet>,
    /// Feed the wind sensor's MWV forward past the law (`[wind_feedforward] enabled`; off by
    /// default: the paper's law has none). The controller reads MWV where the suite's sensors
    /// are given it; without a wind sensor the feed-forward stays zero.
    #[arg(long)]
    wind_feedforward: bool,
    /// Write the controller's part of an MCAP log here (Foxglove opens it): the sentences as
    /// received, each fix's estimate and demand, every command as written.
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// Send the alarms here as IEC 61162-1 ALR sentences (any link, typically
    /// udp://HOST:PORT for a bridge's alarm panel): each change, and every active alarm again
    /// every `[alarms] repeat_s`. Never waits on it: a link that does not take them loses
    /// them (counted as alerts_dropped), control goes on.
    #[arg(long, value_name = "ADDR")]
    alerts: Option<LinkAddress>,
    /// A further position reference's input, NAME=ADDR (repeatable): the GGA/RMC of the
    /// configuration's `[[voting.references]]` NAME (`gnss2`, …), voted with at the primary's
    /// next fix, e.g. gnss2=udp://127.0.0.1:10113 or a real receiver's
    /// gnss2=serial:///dev/ttyUSB1?baud=38400. What waits on it when a position fix comes is
    /// taken first.
    #[arg(long = "reference", value_name = "NAME=ADDR", value_parser = parse_reference)]
    references: Vec<(String, LinkAddress)>,
    /// The gyrocompass's input (HDT or THS, e.g. $HEHDT), cross-checked against the compass
    /// (`[voting] gyro = true`).
    #[arg(long, value_name = "ADDR")]
    gyro: Option<LinkAddress>,
    /// The wind sensor's input (MWV).
    #[arg(long, value_name = "ADDR")]
    wind: Option<LinkAddress>,
    /// Once the links are open, write {"ready": true} here (for a supervisor such as `hil`).
    #[arg(long)]
    ready_file: Option<PathBuf>,
    /// At the end, write the counters (JSON) here.
    #[arg(long)]
    summary_file: Option<PathBuf>,
    /// End the run, with an error naming the link, at the first write to the jets that misses
    /// its 250 ms deadline (for a supervisor such as `hil run`, for whom a jets line that does
    /// not drain has stopped the rig). Without it the controller keeps controlling and tries
    /// the link again every second.
    #[arg(long)]
    stop_on_jets_stall: bool,
    /// At the end, print the counters (what was taken and refused, and why) as one JSON object
    /// on stdout.
    #[arg(long)]
    json: bool,
}

/// `NAME=ADDR`: a further reference's name and its input link.
fn parse_reference(s: &str) -> Result<(String, LinkAddress), String> {
    let (name, addr) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?}: expected NAME=ADDR, e.g. gnss2=udp://127.0.0.1:10113"))?;
    if name.is_empty() || matches!(name, "gnss1" | "gyro" | "wind") {
        return Err(format!(
            "{name:?}: a further reference's name (gnss1 is --position's; the gyro and the \
             wind sensor have --gyro and --wind)"
        ));
    }
    let addr = addr
        .parse::<LinkAddress>()
        .map_err(|e| format!("{addr}: {e}"))?;
    Ok((name.to_string(), addr))
}

/// `--site LAT,LON[,HEIGHT]` or `--site first-fix`: a station-keeping site given on the
/// command line, or taken from the receivers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SiteArg {
    /// A site given.
    At {
        /// Latitude, degrees north (WGS84).
        lat_deg: f64,
        /// Longitude, degrees east (WGS84).
        lon_deg: f64,
        /// Height above the ellipsoid, m; the config's when not given.
        height_m: Option<f64>,
    },
    /// The first believed fix ([`crate::config::SiteCapture::FirstFix`]).
    FirstFix,
}

impl SiteArg {
    /// Moves `site` here (the geoid separation stays the config's), or has it captured.
    pub fn apply(self, site: &mut crate::config::Site) {
        match self {
            Self::At {
                lat_deg,
                lon_deg,
                height_m,
            } => {
                site.lat_deg = lat_deg;
                site.lon_deg = lon_deg;
                if let Some(h) = height_m {
                    site.height_m = h;
                }
                site.capture = crate::config::SiteCapture::None;
            }
            Self::FirstFix => site.capture = crate::config::SiteCapture::FirstFix,
        }
    }
}

impl std::str::FromStr for SiteArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s.trim() == "first-fix" {
            return Ok(Self::FirstFix);
        }
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        let num = |what: &str, t: &str| -> Result<f64, String> {
            t.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("{what} {t:?} is not a number"))
        };
        let (lat, lon, h) = match parts.as_slice() {
            [lat, lon] => (num("latitude", lat)?, num("longitude", lon)?, None),
            [lat, lon, h] => (
                num("latitude", lat)?,
                num("longitude", lon)?,
                Some(num("height", h)?),
            ),
            _ => {
                return Err(format!(
                    "{s:?}: expected LAT,LON or LAT,LON,HEIGHT, or first-fix"
                ));
            }
        };
        if lat.abs() > 90.0 || lon.abs() > 180.0 {
            return Err(format!(
                "{s:?}: latitude within ±90° and longitude within ±180°, degrees"
            ));
        }
        // Higher than aircraft fly or deeper than the sea goes is a typo.
        if h.is_some_and(|h| h.abs() > 20_000.0) {
            return Err(format!("{s:?}: height within ±20 km of the ellipsoid"));
        }
        Ok(Self::At {
            lat_deg: lat,
            lon_deg: lon,
            height_m: h,
        })
    }
}

/// Parses `args` (the program name first) as the `controller` program would, and does nothing
/// else: a supervisor that writes this program's command line as text (the `hil` launcher's
/// plan) checks it against the program's own parser, so the two cannot drift apart.
pub fn check_args<I, T>(args: I) -> Result<(), clap::Error>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    Cli::try_parse_from(args).map(|_| ())
}

/// Runs the `controller` program with `args` (the program name first), as its binary does and as
/// `hil controller …` does.
pub fn main_from<I, T>(args: I) -> Result<()>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    links::supervision::init_tracing("info");
    let cli = Cli::parse_from(args);
    links::supervision::exit_with_parent();
    // Checked before the run: an output that cannot be written is said now, not after.
    for (what, p) in [
        ("--summary-file", &cli.summary_file),
        ("--log", &cli.log),
        ("--mcap", &cli.mcap),
    ] {
        if let Some(p) = p {
            links::supervision::check_output_path(p)
                .with_context(|| format!("{what} {}: cannot be written", p.display()))?;
        }
    }
    let mut cfg = match &cli.config {
        Some(p) => ControllerConfig::load(p)?,
        None => ControllerConfig::default(),
    };
    if let Some(w) = cli.omega_n {
        cfg.omega_n = w;
    }
    if let Some(site) = cli.site {
        site.apply(&mut cfg.site);
    }
    if let Some(f) = cli.jets_format {
        cfg.jets_format = f;
    }
    if let Some(k) = cli.allocation {
        cfg.allocation = k;
    }
    if cli.wind_feedforward {
        cfg.wind_feedforward.enabled = true;
    }
    if let Some(jet) = cli.failed_jet {
        cfg.failed_jet = Some(crate::config::FailedJet {
            jet,
            from_time_s: 0.0,
        });
    }
    cfg.validate()?;
    let t = &cfg.target;
    tracing::info!(
        "station: x {} m, y {} m from the site, heading {:.1}° (compass; the paper's ψ {}°, \
         from east counter-clockwise)",
        t.x_m,
        t.y_m,
        t.heading_deg(),
        t.psi_deg
    );
    if cfg.jets_format == crate::config::JetsFormat::Adam4024 {
        let a = &cfg.adam4024;
        let load = a.line_load(cfg.estimator.fix_rate_hz);
        tracing::info!(
            "ADAM-4024 line: {} modules, {} channels, {} B a fix with replies: {:.0} % of {} baud at {} Hz",
            a.modules().len(),
            a.channels().len(),
            a.bytes_per_fix(),
            load * 100.0,
            a.baud,
            cfg.estimator.fix_rate_hz
        );
        if load > 1.0 {
            tracing::warn!(
                "the jets' line cannot carry a command a fix at {} baud: raise [adam4024] baud",
                a.baud
            );
        }
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    let result = rt.block_on(async {
        let links = Links::open_for(
            &cli.position,
            cli.heading.as_ref(),
            cli.jets.as_ref(),
            cfg.jets_format,
        )
        .await?;
        let pty: Vec<(&str, &str)> = links
            .jets_pty
            .as_ref()
            .map(|(_, p)| ("jets_pty", p.as_str()))
            .into_iter()
            .collect();
        if let Some((_, p)) = pty.first() {
            let _ = writeln!(std::io::stderr(), "jets pty: {p}");
        }
        links::supervision::announce_ready(cli.ready_file.as_deref(), &pty)
            .context("writing --ready-file")?;
        let opts = crate::process::ShellOptions {
            log: cli.log,
            mcap: cli.mcap,
            alerts: cli.alerts,
            stop_on_jets_stall: cli.stop_on_jets_stall,
            suite: cli
                .references
                .iter()
                .cloned()
                .chain(cli.gyro.map(|a| ("gyro".to_string(), a)))
                .chain(cli.wind.map(|a| ("wind".to_string(), a)))
                .collect(),
        };
        let end = run_to_end(cfg, links, opts, links::supervision::shutdown_signal()).await?;
        let json = serde_json::to_string(&end.summary())?;
        // stdout first: a summary file that cannot be written must not lose the summary.
        if cli.json {
            links::supervision::print_out(&(json.clone() + "\n"))
                .context("writing the counters to stdout")?;
        }
        if let Some(p) = &cli.summary_file {
            links::supervision::write_file_atomically(p, &json)
                .with_context(|| format!("writing {}", p.display()))?;
        }
        anyhow::ensure!(
            end.counters.jets_write_stalls == 0,
            "the jets link {} did not drain {} time(s) (a write took over 250 ms; said above): \
             {} write(s) for the jets dropped. Is anything reading it?",
            end.jets_link,
            end.counters.jets_write_stalls,
            end.counters.jets_writes_dropped
        );
        anyhow::ensure!(
            end.counters.jets_unanswered_escalations == 0,
            "the jets' modules on {} answered nothing for the safe state's timeout {} time(s) \
             (said above): the controller went to its safe state each time ({} command(s) \
             unanswered in all). Are the modules powered, addressed and wired?",
            end.jets_link,
            end.counters.jets_unanswered_escalations,
            end.counters.jets_timeouts
        );
        anyhow::ensure!(
            end.counters.log_write_failures == 0,
            "{} write(s) to --log or --mcap failed (said above): the log is incomplete",
            end.counters.log_write_failures
        );
        // A run that steered nothing failed, whatever stopped it: a supervisor or a script
        // must not take it for one that kept station.
        match end.no_fix_steered {
            Some(why) => anyhow::bail!(why),
            None => Ok(()),
        }
    });
    // Not waited for: a replay's read of a FIFO whose writer stays open blocks a thread of
    // the runtime's blocking pool for ever, and a runtime dropped waits for those.
    rt.shutdown_background();
    result
}

#[cfg(test)]
mod tests {
    use super::SiteArg;

    #[test]
    fn a_site_is_lat_lon_and_maybe_height_and_nothing_off_the_earth() {
        let s: SiteArg = "48.2, 16.37".parse().unwrap();
        let at = |lat_deg, lon_deg, height_m| SiteArg::At {
            lat_deg,
            lon_deg,
            height_m,
        };
        assert_eq!(s, at(48.2, 16.37, None));
        let s: SiteArg = "-45.88,170.5,12".parse().unwrap();
        assert_eq!(s, at(-45.88, 170.5, Some(12.0)));
        assert_eq!("first-fix".parse::<SiteArg>(), Ok(SiteArg::FirstFix));
        for bad in [
            "95,0", "0,181", "NaN,1", "1", "1,2,3,4", "a,b", "1,2,1e9", "first",
        ] {
            assert!(bad.parse::<SiteArg>().is_err(), "{bad}");
        }
        let mut site = crate::config::Site::default();
        let sep = site.geoid_separation_m;
        "48.2,16.37".parse::<SiteArg>().unwrap().apply(&mut site);
        assert_eq!(
            (site.lat_deg, site.lon_deg, site.geoid_separation_m),
            (48.2, 16.37, sep)
        );
        SiteArg::FirstFix.apply(&mut site);
        assert_eq!(site.capture, crate::config::SiteCapture::FirstFix);
    }
}
