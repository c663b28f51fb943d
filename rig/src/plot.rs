//! The report's panels as data, laid out before they are drawn. This module owns the panel
//! model ([`Panel`], [`Item`]), the sans-IO layout step ([`layout`]: the plot rectangle, the
//! pixel mapping (plotters' own `Cartesian2d`), long time series decimated to min/max
//! envelopes per pixel column, the legend in a measured empty corner or else in a strip beside
//! the plot, every plotted point in pixels) and the drawing of a laid-out panel with plotters
//! ([`draw`]), with the one tick formatter every axis uses.
//!
//! The layout is separate so that a test can hold every panel of every report to "no legend
//! box covers plotted data" without reading pixels back.

use std::cell::RefCell;

use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::coord::combinators::LogCoord;
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

/// Points (x, y) in data units.
pub type Curve = Vec<(f64, f64)>;
/// A drawing area of the bitmap backend.
pub type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// The palette of distinct series.
pub const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];
/// Grid and reference lines: data's furniture, never data.
pub const GREY: RGBColor = RGBColor(150, 150, 150);

const TITLE_PX: i32 = 30;
/// Between a panel's edge and its y axis's title.
const MARGIN_PX: i32 = 8;
const LEFT_PX: i32 = 66;
const BOTTOM_PX: i32 = 42;
const RIGHT_PX: i32 = 14;
const LEGEND_FONT: u32 = 13;
const LEGEND_ROW: i32 = 18;
const LEGEND_INSET: i32 = 6;
/// A legend is kept this far from any plotted point.
const CLEARANCE: i32 = 3;
/// More samples than this many per pixel column: drawn as an envelope.
const ENVELOPE_ABOVE: usize = 4;

/// An axis: its description, its range (fitted to the data when none), linear or log₁₀.
#[derive(Debug, Clone, Default)]
pub struct Axis {
    /// The axis title, with its unit.
    pub desc: String,
    /// The range shown; fitted to the data (with a margin on y) when none.
    pub range: Option<(f64, f64)>,
    /// A logarithmic axis (decades); the range must be positive.
    pub log: bool,
    /// At most this many labels (plotters' hint; 10 when none): counts want whole steps.
    pub labels: Option<usize>,
}

impl Axis {
    /// A linear axis fitted to the data.
    pub fn new(desc: &str) -> Self {
        Self {
            desc: desc.into(),
            ..Default::default()
        }
    }
    /// A linear axis over `lo..hi`.
    pub fn over(desc: &str, lo: f64, hi: f64) -> Self {
        Self {
            desc: desc.into(),
            range: Some((lo, hi)),
            ..Default::default()
        }
    }
    /// A logarithmic axis over `lo..hi` (both > 0).
    pub fn log(desc: &str, lo: f64, hi: f64) -> Self {
        Self {
            desc: desc.into(),
            range: Some((lo, hi)),
            log: true,
            ..Default::default()
        }
    }
}

/// What an item draws.
#[derive(Debug, Clone)]
pub enum Kind {
    /// A polyline; with `marked`, a marker at every sample (the sampled ω_n of a sweep).
    Line {
        /// The samples.
        pts: Curve,
        /// Stroke width, px.
        width: u32,
        /// A marker at each sample.
        marked: bool,
    },
    /// A time series: a line while it has few samples per pixel column, else its min/max
    /// envelope per column with the column means as a line over it.
    Trace {
        /// The samples, x increasing.
        pts: Curve,
        /// Stroke width of the line or of the means, px.
        width: u32,
    },
    /// Filled discs.
    Points {
        /// Where.
        pts: Curve,
        /// Radius, px.
        size: u32,
    },
    /// Crosses (a target, a design point).
    Crosses {
        /// Where.
        pts: Curve,
        /// Half size, px.
        size: u32,
    },
    /// A filled band between two curves sampled at the same x: (x, low, high).
    Band(Vec<(f64, f64, f64)>),
    /// Filled rectangles [corner, opposite corner].
    Bars(Vec<[(f64, f64); 2]>),
    /// A dashed vertical line across the plot.
    VLine(f64),
    /// A dashed horizontal line across the plot.
    HLine(f64),
    /// Text with its top-left corner `dx`, `dy` px from a data point, kept inside the plot.
    Text {
        /// The anchor, in data units.
        at: (f64, f64),
        /// Offset of the text's top-left corner from the anchor, px.
        offset: (i32, i32),
        /// What it says.
        text: String,
    },
}

/// One thing drawn in a panel.
#[derive(Debug, Clone)]
pub struct Item {
    /// Its legend entry, if any.
    pub label: Option<String>,
    /// Its colour.
    pub color: RGBColor,
    /// Data (a legend must not cover it) or furniture (grid rings, reference lines).
    pub data: bool,
    /// What it draws.
    pub kind: Kind,
}

impl Item {
    /// Data, in the legend as `label` (none when empty).
    pub fn data(label: &str, color: RGBColor, kind: Kind) -> Self {
        Self {
            label: (!label.is_empty()).then(|| label.to_string()),
            color,
            data: true,
            kind,
        }
    }
    /// Furniture: not data, not in the legend.
    pub fn furniture(color: RGBColor, kind: Kind) -> Self {
        Self {
            label: None,
            color,
            data: false,
            kind,
        }
    }
    /// A line through the samples with a marker at each.
    pub fn marked(label: &str, color: RGBColor, pts: Curve) -> Self {
        Self::data(
            label,
            color,
            Kind::Line {
                pts,
                width: 2,
                marked: true,
            },
        )
    }
    /// A time series (an envelope when long).
    pub fn trace(label: &str, color: RGBColor, pts: Curve) -> Self {
        Self::data(label, color, Kind::Trace { pts, width: 1 })
    }
}

/// A panel: a title, two axes, what is drawn.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    /// The panel's title (a paper figure's number first where it is one).
    pub title: String,
    /// The x axis.
    pub x: Axis,
    /// The y axis.
    pub y: Axis,
    /// Drawn in order, later over earlier.
    pub items: Vec<Item>,
    /// No grid, ticks or axes (a polar plot draws its own).
    pub no_mesh: bool,
    /// Equal scales on x and y (a path, a polar plot, an s-plane map): the ranges grow to fit.
    pub equal_aspect: bool,
    /// Title font size, px.
    pub title_px: u32,
}

impl Panel {
    /// A panel with a title and its axes.
    pub fn new(title: impl Into<String>, x: Axis, y: Axis) -> Self {
        Self {
            title: title.into(),
            x,
            y,
            title_px: 18,
            ..Default::default()
        }
    }
    /// With `item` drawn last.
    pub fn with(mut self, item: Item) -> Self {
        self.items.push(item);
        self
    }
}

/// A pixel rectangle, x0 ≤ x < x1, y0 ≤ y < y1, in the bitmap's coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    /// Left.
    pub x0: i32,
    /// Top.
    pub y0: i32,
    /// Right (exclusive).
    pub x1: i32,
    /// Bottom (exclusive).
    pub y1: i32,
}

impl Rect {
    /// Whether `p` is inside.
    pub fn contains(&self, p: (i32, i32)) -> bool {
        (self.x0..self.x1).contains(&p.0) && (self.y0..self.y1).contains(&p.1)
    }
    fn grown(&self, by: i32) -> Rect {
        Rect {
            x0: self.x0 - by,
            y0: self.y0 - by,
            x1: self.x1 + by,
            y1: self.y1 + by,
        }
    }
    /// Width, px.
    pub fn width(&self) -> i32 {
        self.x1 - self.x0
    }
    /// Height, px.
    pub fn height(&self) -> i32 {
        self.y1 - self.y0
    }
}

/// Where a panel's legend went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LegendPlace {
    /// Inside the plot, in the corner that holds no plotted point.
    Corner(&'static str),
    /// In a strip right of the plot (no corner was empty).
    Strip,
}

/// A legend entry's sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Glyph {
    /// A line of this width.
    Line(u32),
    /// A line with a marker (a curve through sampled points).
    MarkedLine,
    /// A disc.
    Disc,
    /// A cross.
    Cross,
    /// A filled swatch (a band, bars).
    Swatch,
    /// A light swatch under a line: a min/max envelope and its means.
    Envelope,
}

/// A panel laid out: what [`draw`] draws, and what a test checks.
#[derive(Debug, Clone)]
pub struct Layout {
    /// The panel's title.
    pub title: String,
    /// The data area, px.
    pub plot: Rect,
    /// The ranges shown (after fitting and equal scaling).
    pub x_range: (f64, f64),
    /// The y range shown.
    pub y_range: (f64, f64),
    /// A logarithmic x axis.
    pub x_log: bool,
    /// A logarithmic y axis.
    pub y_log: bool,
    /// The legend box, px, if the panel has a legend.
    pub legend: Option<Rect>,
    /// Where the legend went.
    pub legend_place: Option<LegendPlace>,
    /// Every plotted data point in px, lines sampled every few px, fills and text boxes by a
    /// lattice, clipped to the plot.
    pub points: Vec<(i32, i32)>,
    /// The tick labels as drawn (filled in by [`draw`]).
    pub tick_labels: Vec<String>,
    /// Whether some trace was drawn as an envelope.
    pub envelopes: usize,
    /// The legend's entries: label, colour, sample.
    pub legend_entries: Vec<(String, RGBColor, Glyph)>,
    panel: Panel,
    texts: Vec<(Rect, String, RGBColor)>,
}

enum Mapping {
    Lin(Cartesian2d<RangedCoordf64, RangedCoordf64>),
    LogX(Cartesian2d<LogCoord<f64>, RangedCoordf64>),
}

impl Mapping {
    fn new(l: &Layout) -> Self {
        // As plotters' ChartBuilder maps a plotting area: the last pixel is the range's end.
        let px = (l.plot.x0..l.plot.x1 - 1, l.plot.y1 - 1..l.plot.y0);
        let (x0, x1) = l.x_range;
        let (y0, y1) = l.y_range;
        if l.x_log {
            Mapping::LogX(Cartesian2d::new((x0..x1).log_scale(), y0..y1, px))
        } else {
            Mapping::Lin(Cartesian2d::new(x0..x1, y0..y1, px))
        }
    }
    fn px(&self, p: (f64, f64)) -> (i32, i32) {
        match self {
            Mapping::Lin(c) => c.translate(&p),
            Mapping::LogX(c) => c.translate(&p),
        }
    }
}

/// The text extent, px, in the embedded font.
fn text_size(text: &str, px: u32) -> (i32, i32) {
    ("sans-serif", px).into_font().box_size(text).map_or(
        (text.chars().count() as i32 * px as i32 * 6 / 10, px as i32),
        |(w, h)| (w as i32, h as i32),
    )
}

fn finite(p: &(f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

/// The data extent of the data items: (x0, x1, y0, y1).
fn extent(items: &[Item], x_log: bool) -> Option<(f64, f64, f64, f64)> {
    let mut e: Option<(f64, f64, f64, f64)> = None;
    let mut add = |x: f64, y: f64| {
        if !(x.is_finite() && y.is_finite()) || (x_log && x <= 0.0) {
            return;
        }
        e = Some(match e {
            None => (x, x, y, y),
            Some((a, b, c, d)) => (a.min(x), b.max(x), c.min(y), d.max(y)),
        });
    };
    for it in items.iter().filter(|i| i.data) {
        match &it.kind {
            Kind::Line { pts, .. }
            | Kind::Trace { pts, .. }
            | Kind::Points { pts, .. }
            | Kind::Crosses { pts, .. } => pts.iter().for_each(|&(x, y)| add(x, y)),
            Kind::Band(b) => b.iter().for_each(|&(x, lo, hi)| {
                add(x, lo);
                add(x, hi)
            }),
            Kind::Bars(r) => r.iter().flatten().for_each(|&(x, y)| add(x, y)),
            Kind::VLine(_) | Kind::HLine(_) | Kind::Text { .. } => {}
        }
    }
    e
}

fn fitted(axis: &Axis, lo: f64, hi: f64, pad: f64) -> (f64, f64) {
    if let Some(r) = axis.range {
        return r;
    }
    if axis.log {
        let (lo, hi) = (lo.max(f64::MIN_POSITIVE), hi.max(lo * 10.0));
        return (lo, hi);
    }
    let span = hi - lo;
    let pad = (span * pad).max(if span > 0.0 {
        0.0
    } else {
        1e-6_f64.max(lo.abs() * 0.05)
    });
    (lo - pad, hi + pad)
}

/// Per pixel column of `columns` over `x0..x1`: (x mid, min, max) and (x mid, mean).
fn envelope(pts: &[(f64, f64)], x0: f64, x1: f64, columns: usize) -> (Vec<(f64, f64, f64)>, Curve) {
    let mut acc: Vec<Option<(f64, f64, f64, usize)>> = vec![None; columns];
    let w = (x1 - x0) / columns as f64;
    for &(x, y) in pts.iter().filter(|p| finite(p)) {
        let c = (((x - x0) / w).floor().max(0.0) as usize).min(columns - 1);
        acc[c] = Some(match acc[c] {
            None => (y, y, y, 1),
            Some((lo, hi, s, n)) => (lo.min(y), hi.max(y), s + y, n + 1),
        });
    }
    let mut band = vec![];
    let mut mean = vec![];
    for (c, a) in acc.iter().enumerate() {
        if let Some((lo, hi, s, n)) = a {
            let x = x0 + (c as f64 + 0.5) * w;
            band.push((x, *lo, *hi));
            mean.push((x, s / *n as f64));
        }
    }
    (band, mean)
}

/// The plot rectangle of a panel in `area` (absolute px), leaving `strip` px on the right.
fn plot_rect(origin: (i32, i32), size: (u32, u32), p: &Panel, strip: i32) -> Rect {
    let (w, h) = (size.0 as i32, size.1 as i32);
    let title = if p.title.is_empty() {
        8
    } else {
        TITLE_PX.max(p.title_px as i32 + 12)
    };
    let (left, bottom) = if p.no_mesh {
        (10, 10)
    } else {
        (LEFT_PX, BOTTOM_PX)
    };
    Rect {
        x0: origin.0 + MARGIN_PX + left,
        y0: origin.1 + title,
        x1: origin.0 + w - RIGHT_PX - strip,
        y1: origin.1 + h - bottom,
    }
}

/// Lays a panel out in the area at `origin` of `size` px: see the module's notes.
pub fn layout(panel: &Panel, origin: (i32, i32), size: (u32, u32)) -> Layout {
    let mut p = panel.clone();
    let first = plot_rect(origin, size, &p, 0);
    let (ex0, ex1, ey0, ey1) = extent(&p.items, p.x.log).unwrap_or((0.0, 1.0, 0.0, 1.0));
    let x_range = fitted(&p.x, ex0, ex1, 0.0);
    let x_range = if x_range.1 > x_range.0 {
        x_range
    } else {
        (x_range.0, x_range.0 + 1.0)
    };
    let y_range = fitted(&p.y, ey0, ey1, 0.08);
    // Envelopes at the first pass's column count: a strip only narrows the plot a little.
    let columns = first.width().max(1) as usize;
    let mut envelopes = 0;
    let mut items = vec![];
    let mut entries = vec![];
    for it in p.items.drain(..) {
        let glyph = match &it.kind {
            Kind::Line { width, marked, .. } => {
                if *marked {
                    Glyph::MarkedLine
                } else {
                    Glyph::Line(*width)
                }
            }
            Kind::Trace { pts, .. } if pts.len() > ENVELOPE_ABOVE * columns => Glyph::Envelope,
            Kind::Trace { width, .. } => Glyph::Line(*width),
            Kind::Points { .. } => Glyph::Disc,
            Kind::Crosses { .. } => Glyph::Cross,
            Kind::Band(_) | Kind::Bars(_) => Glyph::Swatch,
            Kind::VLine(_) | Kind::HLine(_) | Kind::Text { .. } => Glyph::Line(1),
        };
        if let Some(l) = &it.label {
            entries.push((l.clone(), it.color, glyph));
        }
        match it.kind {
            Kind::Trace { pts, width } if pts.len() > ENVELOPE_ABOVE * columns => {
                envelopes += 1;
                let (band, mean) = envelope(&pts, x_range.0, x_range.1, columns);
                items.push(Item {
                    kind: Kind::Band(band),
                    label: it.label.clone(),
                    ..it
                });
                items.push(Item {
                    kind: Kind::Line {
                        pts: mean,
                        width: width + 1,
                        marked: false,
                    },
                    ..it
                });
            }
            Kind::Trace { pts, width } => items.push(Item {
                kind: Kind::Line {
                    pts,
                    width,
                    marked: false,
                },
                ..it
            }),
            _ => items.push(it),
        }
    }
    p.items = items;
    let legend_size = (!entries.is_empty()).then(|| {
        let tw = entries
            .iter()
            .map(|e| text_size(&e.0, LEGEND_FONT).0)
            .max()
            .unwrap_or(0);
        (tw + 44, entries.len() as i32 * LEGEND_ROW + 8)
    });
    let mut lay = Layout {
        title: p.title.clone(),
        plot: first,
        x_range,
        y_range,
        x_log: p.x.log,
        y_log: p.y.log,
        legend: None,
        legend_place: None,
        points: vec![],
        tick_labels: vec![],
        envelopes,
        panel: p,
        legend_entries: entries,
        texts: vec![],
    };
    lay.fix_aspect();
    lay.measure();
    let Some((lw, lh)) = legend_size else {
        return lay;
    };
    // The corner with no point near it, in this order of preference.
    let r = lay.plot;
    let i = LEGEND_INSET;
    let corners = [
        ("upper right", r.x1 - i - lw, r.y0 + i),
        ("upper left", r.x0 + i, r.y0 + i),
        ("lower right", r.x1 - i - lw, r.y1 - i - lh),
        ("lower left", r.x0 + i, r.y1 - i - lh),
    ];
    let fits = lw < r.width() / 2 && lh < r.height() * 6 / 10;
    let best = corners
        .iter()
        .map(|&(name, x, y)| {
            let b = Rect {
                x0: x,
                y0: y,
                x1: x + lw,
                y1: y + lh,
            };
            let g = b.grown(CLEARANCE);
            (
                lay.points.iter().filter(|&&q| g.contains(q)).count(),
                name,
                b,
            )
        })
        .min_by_key(|c| c.0);
    match best {
        Some((0, name, b)) if fits => {
            lay.legend = Some(b);
            lay.legend_place = Some(LegendPlace::Corner(name));
        }
        _ => {
            lay.plot = plot_rect(origin, size, &lay.panel, lw + 12);
            lay.fix_aspect();
            lay.measure();
            let x0 = lay.plot.x1 + 12;
            lay.legend = Some(Rect {
                x0,
                y0: lay.plot.y0,
                x1: x0 + lw,
                y1: lay.plot.y0 + lh,
            });
            lay.legend_place = Some(LegendPlace::Strip);
        }
    }
    lay
}

impl Layout {
    /// Equal scales: the range that is denser in px per unit grows about its middle.
    fn fix_aspect(&mut self) {
        if !self.panel.equal_aspect || self.x_log || self.y_log {
            return;
        }
        let (w, h) = (self.plot.width() as f64, self.plot.height() as f64);
        let (x0, x1) = self.panel.x.range.unwrap_or(self.x_range);
        let (y0, y1) = self.panel.y.range.unwrap_or(self.y_range);
        let upp = ((x1 - x0) / w).max((y1 - y0) / h);
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        self.x_range = (cx - upp * w / 2.0, cx + upp * w / 2.0);
        self.y_range = (cy - upp * h / 2.0, cy + upp * h / 2.0);
    }

    /// Every data point in px (and the text boxes' places).
    fn measure(&mut self) {
        let m = Mapping::new(self);
        let r = self.plot;
        let mut all = vec![];
        let line = |pts: &mut Vec<(i32, i32)>, a: (i32, i32), b: (i32, i32)| {
            let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()) / 3).max(1);
            for k in 0..=n {
                let f = k as f64 / n as f64;
                pts.push((
                    a.0 + ((b.0 - a.0) as f64 * f).round() as i32,
                    a.1 + ((b.1 - a.1) as f64 * f).round() as i32,
                ));
            }
        };
        let fill = |pts: &mut Vec<(i32, i32)>, q: Rect| {
            for x in (q.x0..=q.x1).step_by(3) {
                for y in (q.y0..=q.y1).step_by(3) {
                    pts.push((x, y));
                }
            }
        };
        let ok = |p: &&(f64, f64)| finite(p) && (!self.x_log || p.0 > 0.0);
        self.texts.clear();
        for it in self.panel.items.iter() {
            let mut own = vec![];
            let pts = &mut own;
            match &it.kind {
                Kind::Line {
                    pts: c,
                    width,
                    marked,
                } => {
                    let px: Vec<_> = c.iter().filter(ok).map(|&p| m.px(p)).collect();
                    for w in px.windows(2) {
                        line(pts, w[0], w[1]);
                    }
                    let s = if *marked { 4 } else { (*width as i32) / 2 };
                    for q in &px {
                        fill(
                            pts,
                            Rect {
                                x0: q.0 - s,
                                y0: q.1 - s,
                                x1: q.0 + s,
                                y1: q.1 + s,
                            },
                        );
                    }
                }
                Kind::Trace { .. } => unreachable!("traces are lines or envelopes by now"),
                Kind::Points { pts: c, size } | Kind::Crosses { pts: c, size } => {
                    let s = *size as i32;
                    for q in c.iter().filter(ok).map(|&p| m.px(p)) {
                        fill(
                            pts,
                            Rect {
                                x0: q.0 - s,
                                y0: q.1 - s,
                                x1: q.0 + s,
                                y1: q.1 + s,
                            },
                        );
                    }
                }
                Kind::Band(b) => {
                    // The fill between samples too: a sweep's band has a few columns only.
                    let cols: Vec<_> = b
                        .iter()
                        .filter(|s| finite(&(s.0, s.1)) && finite(&(s.0, s.2)))
                        .map(|&(x, lo, hi)| (m.px((x, lo)), m.px((x, hi))))
                        .collect();
                    for w in cols.windows(2) {
                        let ((a0, a1), (b0, b1)) = (w[0], w[1]);
                        let n = ((b0.0 - a0.0).abs() / 3).max(1);
                        for k in 0..=n {
                            let f = k as f64 / n as f64;
                            let at = |p: (i32, i32), q: (i32, i32)| {
                                (
                                    p.0 + ((q.0 - p.0) as f64 * f).round() as i32,
                                    p.1 + ((q.1 - p.1) as f64 * f).round() as i32,
                                )
                            };
                            line(pts, at(a0, b0), at(a1, b1));
                        }
                    }
                    if let [(lo, hi)] = cols[..] {
                        line(pts, lo, hi);
                    }
                }
                Kind::Bars(rs) => {
                    for q in rs {
                        let (a, b) = (m.px(q[0]), m.px(q[1]));
                        fill(
                            pts,
                            Rect {
                                x0: a.0.min(b.0),
                                y0: a.1.min(b.1),
                                x1: a.0.max(b.0),
                                y1: a.1.max(b.1),
                            },
                        );
                    }
                }
                Kind::VLine(x) => {
                    let px = m.px((*x, self.y_range.0)).0;
                    line(pts, (px, r.y0), (px, r.y1 - 1));
                }
                Kind::HLine(y) => {
                    let py = m.px((self.x_range.0, *y)).1;
                    line(pts, (r.x0, py), (r.x1 - 1, py));
                }
                Kind::Text { at, offset, text } => {
                    let a = m.px(*at);
                    let (tw, th) = text_size(text, LEGEND_FONT);
                    let x0 = (a.0 + offset.0).clamp(r.x0 + 2, (r.x1 - tw - 2).max(r.x0 + 2));
                    let y0 = (a.1 + offset.1).clamp(r.y0 + 2, (r.y1 - th - 2).max(r.y0 + 2));
                    let q = Rect {
                        x0,
                        y0,
                        x1: x0 + tw,
                        y1: y0 + th,
                    };
                    // Text matters whether it is data or not: a legend must not hide it.
                    fill(pts, q);
                    all.extend(own);
                    self.texts.push((q, text.clone(), it.color));
                    continue;
                }
            }
            if it.data {
                all.extend(own);
            }
        }
        all.retain(|&q| r.contains(q));
        self.points = all;
    }
}

/// A tick label: as many decimals as the tick step needs, and never "-0".
pub fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step > 0.0 && step.is_finite() && step < 1.0 {
        ((-step.log10()) - 1e-9).ceil().clamp(0.0, 8.0) as usize
    } else {
        0
    };
    signless_zero(format!("{v:.decimals$}"))
}

/// A tick label on a log axis: the decade or its multiple, as many decimals as it needs.
pub fn log_tick_label(v: f64) -> String {
    if !(v.is_finite() && v > 0.0) {
        return String::new();
    }
    let decimals = if v < 1.0 {
        // 0.02 needs 2, 0.001 needs 3; a little slack for the floats near 10⁻ᵏ.
        ((-v.log10()) - 1e-6).ceil().clamp(0.0, 8.0) as usize
    } else {
        0
    };
    signless_zero(format!("{v:.decimals$}"))
}

/// "-0", "-0.00" → "0", "0.00": a value rounded to zero has no sign.
fn signless_zero(s: String) -> String {
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => s,
    }
}

/// The step between plotters' labels on a linear range (what the formatter needs).
fn label_step(lo: f64, hi: f64, n: usize) -> f64 {
    let k = RangedCoordf64::from(lo..hi).key_points(n);
    k.windows(2)
        .map(|w| w[1] - w[0])
        .fold(f64::INFINITY, f64::min)
}

const X_LABELS: usize = 10;
const Y_LABELS: usize = 10;

/// Draws a laid-out panel on `area` (the area `layout` was given) and records its tick labels.
pub fn draw(area: &Area, lay: &mut Layout) -> Result<()> {
    let e = |e: &dyn std::fmt::Display| anyhow!("{e}");
    let base = area.get_base_pixel();
    let rel = |p: (i32, i32)| (p.0 - base.0, p.1 - base.1);
    let p = &lay.panel;
    if !p.title.is_empty() {
        let (tw, _) = text_size(&p.title, p.title_px);
        let (w, _) = area.dim_in_pixel();
        area.draw(&Text::new(
            p.title.clone(),
            ((w as i32 - tw) / 2, 6),
            ("sans-serif", p.title_px),
        ))
        .map_err(|x| e(&x))?;
    }
    let r = lay.plot;
    let (left, bottom) = if p.no_mesh {
        (0, 0)
    } else {
        (LEFT_PX, BOTTOM_PX)
    };
    // The chart's own area: the plot and its two label areas, nothing else, so plotters'
    // plotting area is exactly `lay.plot` (checked below).
    let (ox, oy) = rel((r.x0 - left, r.y0));
    let sub = area.clone().shrink(
        (ox, oy),
        ((r.width() + left) as u32, (r.height() + bottom) as u32),
    );
    let labels = if lay.x_log {
        let (x0, x1) = lay.x_range;
        let (y0, y1) = lay.y_range;
        let chart = ChartBuilder::on(&sub)
            .x_label_area_size(bottom as u32)
            .y_label_area_size(left as u32)
            .build_cartesian_2d((x0..x1).log_scale(), y0..y1)
            .map_err(|x| e(&x))?;
        draw_chart(chart, lay, &|v| log_tick_label(*v))?
    } else {
        let (x0, x1) = lay.x_range;
        let (y0, y1) = lay.y_range;
        let chart = ChartBuilder::on(&sub)
            .x_label_area_size(bottom as u32)
            .y_label_area_size(left as u32)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|x| e(&x))?;
        let step = label_step(x0, x1, lay.panel.x.labels.unwrap_or(X_LABELS));
        draw_chart(chart, lay, &|v| tick_label(*v, step))?
    };
    lay.tick_labels = labels;
    for (q, text, color) in &lay.texts {
        area.draw(&Text::new(
            text.clone(),
            rel((q.x0, q.y0)),
            ("sans-serif", LEGEND_FONT).into_font().color(color),
        ))
        .map_err(|x| e(&x))?;
    }
    if let Some(b) = lay.legend {
        draw_legend(area, rel, b, &lay.legend_entries)?;
    }
    Ok(())
}

fn draw_chart<X>(
    mut chart: ChartContext<'_, BitMapBackend<'_>, Cartesian2d<X, RangedCoordf64>>,
    lay: &Layout,
    x_fmt: &dyn Fn(&f64) -> String,
) -> Result<Vec<String>>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let e = |e: &dyn std::fmt::Display| anyhow!("{e}");
    let (xr, yr) = chart.plotting_area().get_pixel_range();
    let r = lay.plot;
    anyhow::ensure!(
        (xr.start, xr.end, yr.start, yr.end) == (r.x0, r.x1, r.y0, r.y1),
        "the chart's plotting area {xr:?} × {yr:?} is not the layout's {r:?}"
    );
    let m = Mapping::new(lay);
    for probe in [
        (lay.x_range.0, lay.y_range.0),
        (lay.x_range.1, lay.y_range.1),
    ] {
        anyhow::ensure!(
            chart.backend_coord(&probe) == m.px(probe),
            "the layout's pixel mapping is not the chart's"
        );
    }
    let seen = RefCell::new(vec![]);
    let (y0, y1) = lay.y_range;
    let (x_labels, y_labels) = (
        lay.panel.x.labels.unwrap_or(X_LABELS),
        lay.panel.y.labels.unwrap_or(Y_LABELS),
    );
    let y_step = label_step(y0, y1, y_labels);
    if !lay.panel.no_mesh {
        let xf = |v: &f64| {
            let s = x_fmt(v);
            seen.borrow_mut().push(s.clone());
            s
        };
        let yf = |v: &f64| {
            let s = tick_label(*v, y_step);
            seen.borrow_mut().push(s.clone());
            s
        };
        chart
            .configure_mesh()
            .x_desc(lay.panel.x.desc.as_str())
            .y_desc(lay.panel.y.desc.as_str())
            .x_labels(x_labels)
            .y_labels(y_labels)
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 14))
            .bold_line_style(RGBColor(205, 205, 205))
            .light_line_style(RGBColor(238, 238, 238))
            .draw()
            .map_err(|x| e(&x))?;
    }
    let ok = |p: &&(f64, f64)| finite(p) && (!lay.x_log || p.0 > 0.0);
    for it in &lay.panel.items {
        let c = it.color;
        match &it.kind {
            Kind::Line { pts, width, marked } => {
                let v: Curve = pts.iter().filter(ok).copied().collect();
                chart
                    .draw_series(LineSeries::new(v.iter().copied(), c.stroke_width(*width)))
                    .map_err(|x| e(&x))?;
                if *marked {
                    chart
                        .draw_series(v.iter().map(|&q| Circle::new(q, 4, c.filled())))
                        .map_err(|x| e(&x))?;
                }
            }
            Kind::Trace { .. } => unreachable!("traces are lines or envelopes by now"),
            Kind::Points { pts, size } => {
                chart
                    .draw_series(
                        pts.iter()
                            .filter(ok)
                            .map(|&q| Circle::new(q, *size, c.filled())),
                    )
                    .map_err(|x| e(&x))?;
            }
            Kind::Crosses { pts, size } => {
                chart
                    .draw_series(
                        pts.iter()
                            .filter(ok)
                            .map(|&q| Cross::new(q, *size, c.stroke_width(2))),
                    )
                    .map_err(|x| e(&x))?;
            }
            Kind::Band(b) => {
                let mut poly: Curve = b.iter().map(|&(x, _, hi)| (x, hi)).collect();
                poly.extend(b.iter().rev().map(|&(x, lo, _)| (x, lo)));
                chart
                    .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.28).filled())))
                    .map_err(|x| e(&x))?;
            }
            Kind::Bars(rs) => {
                chart
                    .draw_series(rs.iter().map(|q| Rectangle::new(*q, c.mix(0.7).filled())))
                    .map_err(|x| e(&x))?;
            }
            Kind::VLine(x) => {
                chart
                    .draw_series(DashedLineSeries::new(
                        [(*x, lay.y_range.0), (*x, lay.y_range.1)],
                        6,
                        4,
                        c.stroke_width(1),
                    ))
                    .map_err(|x| e(&x))?;
            }
            Kind::HLine(y) => {
                chart
                    .draw_series(DashedLineSeries::new(
                        [(lay.x_range.0, *y), (lay.x_range.1, *y)],
                        6,
                        4,
                        c.stroke_width(1),
                    ))
                    .map_err(|x| e(&x))?;
            }
            Kind::Text { .. } => {}
        }
    }
    Ok(seen.into_inner())
}

fn draw_legend(
    area: &Area,
    rel: impl Fn((i32, i32)) -> (i32, i32),
    b: Rect,
    entries: &[(String, RGBColor, Glyph)],
) -> Result<()> {
    let e = |e: &dyn std::fmt::Display| anyhow!("{e}");
    let (x0, y0) = rel((b.x0, b.y0));
    let (x1, y1) = rel((b.x1, b.y1));
    area.draw(&Rectangle::new([(x0, y0), (x1, y1)], WHITE.filled()))
        .map_err(|x| e(&x))?;
    area.draw(&Rectangle::new([(x0, y0), (x1, y1)], RGBColor(90, 90, 90)))
        .map_err(|x| e(&x))?;
    for (k, (name, c, glyph)) in entries.iter().enumerate() {
        let y = y0 + 4 + k as i32 * LEGEND_ROW + LEGEND_ROW / 2;
        let gx = x0 + 8;
        let line = |w: u32| PathElement::new(vec![(gx, y), (gx + 24, y)], c.stroke_width(w));
        match glyph {
            Glyph::Line(w) => area.draw(&line((*w).max(2))),
            Glyph::MarkedLine => area
                .draw(&line(2))
                .and_then(|_| area.draw(&Circle::new((gx + 12, y), 4, c.filled()))),
            Glyph::Disc => area.draw(&Circle::new((gx + 12, y), 4, c.filled())),
            Glyph::Cross => area.draw(&Cross::new((gx + 12, y), 5, c.stroke_width(2))),
            Glyph::Swatch => area.draw(&Rectangle::new(
                [(gx, y - 6), (gx + 24, y + 6)],
                c.mix(0.6).filled(),
            )),
            Glyph::Envelope => area
                .draw(&Rectangle::new(
                    [(gx, y - 6), (gx + 24, y + 6)],
                    c.mix(0.28).filled(),
                ))
                .and_then(|_| area.draw(&line(2))),
        }
        .map_err(|x| e(&x))?;
        area.draw(&Text::new(
            name.clone(),
            (gx + 32, y - LEGEND_FONT as i32 / 2 - 1),
            ("sans-serif", LEGEND_FONT),
        ))
        .map_err(|x| e(&x))?;
    }
    Ok(())
}

/// Lays out and draws `panel` on `area`; the layout is what was drawn.
pub fn panel(area: &Area, panel: &Panel) -> Result<Layout> {
    let (w, h) = area.dim_in_pixel();
    let mut lay = layout(panel, area.get_base_pixel(), (w, h));
    draw(area, &mut lay)?;
    Ok(lay)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_never_read_minus_zero() {
        assert_eq!(tick_label(-0.0, 1.0), "0");
        assert_eq!(tick_label(-1e-17, 0.1), "0.0");
        assert_eq!(tick_label(-0.30000000000000004, 0.1), "-0.3");
        assert_eq!(tick_label(2500.0, 500.0), "2500");
        assert_eq!(tick_label(0.025, 0.005), "0.025");
        assert_eq!(log_tick_label(0.001), "0.001");
        assert_eq!(log_tick_label(0.1), "0.1");
        assert_eq!(log_tick_label(10.0), "10");
    }

    #[test]
    fn an_envelope_keeps_each_columns_extremes_and_mean() {
        // A fast oscillation on a slow ramp: the band holds the oscillation, the means the ramp.
        let pts: Curve = (0..20_000)
            .map(|i| {
                let t = i as f64 * 0.05;
                (t, t / 100.0 + (t * 6.0).sin())
            })
            .collect();
        let (band, mean) = envelope(&pts, 0.0, 1000.0, 500);
        assert_eq!((band.len(), mean.len()), (500, 500));
        for ((x, lo, hi), (_, m)) in band.iter().zip(&mean) {
            assert!(
                *lo < x / 100.0 - 0.9 && *hi > x / 100.0 + 0.9,
                "{x}: {lo}..{hi}"
            );
            assert!((m - x / 100.0).abs() < 0.2, "{x}: mean {m}");
        }
    }

    fn legend_place(items: Vec<Item>) -> Layout {
        let mut p = Panel::new("t", Axis::over("x", 0.0, 1.0), Axis::over("y", 0.0, 1.0));
        p.items = items;
        layout(&p, (0, 0), (600, 300))
    }

    #[test]
    fn the_legend_takes_an_empty_corner_or_else_a_strip() {
        // A diagonal from lower left to upper right: the upper left is empty.
        let diag = Item::data(
            "diag",
            COLORS[0],
            Kind::Line {
                pts: vec![(0.0, 0.0), (1.0, 1.0)],
                width: 1,
                marked: false,
            },
        );
        let l = legend_place(vec![diag.clone()]);
        assert_eq!(l.legend_place, Some(LegendPlace::Corner("upper left")));
        // Data everywhere: beside the plot, outside it.
        let full = Item::data(
            "full",
            COLORS[1],
            Kind::Band(vec![(0.0, 0.0, 1.0), (1.0, 0.0, 1.0)]),
        );
        let l = legend_place(vec![diag, full]);
        assert_eq!(l.legend_place, Some(LegendPlace::Strip));
        let b = l.legend.unwrap();
        assert!(b.x0 >= l.plot.x1, "{b:?} beside {:?}", l.plot);
        assert!(!l.points.iter().any(|q| b.contains(*q)));
    }
}
