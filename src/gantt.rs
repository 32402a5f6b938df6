//! Gantt charts as SVG, drawn from an event trace: one row per machine and per robot, a colour
//! per workpiece type. Machines: solid while processing, hatched while blocked. Robots: pale
//! while travelling empty, solid while loaded.

use std::collections::HashMap;
use std::fmt::Write as _;

use rmc_engine::trace::{TraceEvent, TraceKind};
use rmc_engine::{Scenario, StationKind, Tick, WpType};

pub const PALETTE: [&str; 8] =
    ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf"];

#[derive(Clone, Copy)]
enum Style {
    Solid,
    Pale,
    Hatched,
}

struct Bar {
    row: usize,
    from: Tick,
    to: Tick,
    ty: WpType,
    style: Style,
}

/// `s` as XML text or attribute content. Validation refuses unprintable names, but a title
/// or a name may come from elsewhere: control characters (which XML 1.0 does not allow even
/// as references) and invisible formatting ones are shown as `\u{..}`.
fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in rmc_engine::scenario::text::escaped(s).chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            // Not unprintable, but not XML either: lone surrogates cannot occur in a `str`.
            '\u{FFFE}' | '\u{FFFF}' => out.push('\u{FFFD}'),
            c => out.push(c),
        }
    }
    out
}

/// The chart of `events` (a trace of one episode) as an SVG document.
pub fn svg(sc: &Scenario, events: &[TraceEvent], title: &str) -> String {
    let machines: Vec<_> =
        sc.cell().station_ids().filter(|&s| sc.station(s).kind == StationKind::Machine).collect();
    let mut rows: Vec<String> = machines.iter().map(|&s| sc.station(s).name.clone()).collect();
    let machine_row: HashMap<_, _> = machines.iter().enumerate().map(|(i, &s)| (s, i)).collect();
    let robot_row = |r: rmc_engine::RobotId| machines.len() + r.index();
    rows.extend(sc.robots().iter().map(|r| r.name.clone()));

    let mut bars = Vec::new();
    let mut open_proc = HashMap::new();
    let mut open_block = HashMap::new();
    let mut open_move = HashMap::new();
    let mut open_load = HashMap::new();
    let mut end = 0;
    for e in events {
        end = end.max(e.t);
        match e.kind {
            TraceKind::ProcessStart { station, wp, .. } => {
                open_proc.insert(station, (e.t, wp.ty));
            }
            TraceKind::ProcessEnd { station, wp } => {
                if let Some((t0, ty)) = open_proc.remove(&station) {
                    bars.push(Bar { row: machine_row[&station], from: t0, to: e.t, ty, style: Style::Solid });
                }
                open_block.insert(station, (e.t, wp.ty));
            }
            TraceKind::MoveStart { robot, wp, .. } => {
                open_move.insert(robot, (e.t, wp.ty));
            }
            TraceKind::Pick { robot, station, .. } => {
                if let Some((t0, ty)) = open_move.remove(&robot) {
                    bars.push(Bar { row: robot_row(robot), from: t0, to: e.t, ty, style: Style::Pale });
                    open_load.insert(robot, (e.t, ty));
                }
                if let Some((t0, ty)) = open_block.remove(&station) {
                    bars.push(Bar {
                        row: machine_row[&station],
                        from: t0,
                        to: e.t,
                        ty,
                        style: Style::Hatched,
                    });
                }
            }
            TraceKind::Place { robot, .. } => {
                if let Some((t0, ty)) = open_load.remove(&robot) {
                    bars.push(Bar { row: robot_row(robot), from: t0, to: e.t, ty, style: Style::Solid });
                }
            }
            _ => {}
        }
    }
    // Still blocked at the end (e.g. a deadlock): draw to the end.
    for (s, (t0, ty)) in open_block {
        bars.push(Bar { row: machine_row[&s], from: t0, to: end, ty, style: Style::Hatched });
    }

    let (left, top, row_h, width) = (110.0, 40.0, 26.0, 1100.0);
    let plot_w = width - left - 20.0;
    let height = top + row_h * rows.len() as f64 + 60.0;
    let x = |t: Tick| left + plot_w * t as f64 / end.max(1) as f64;
    let mut o = String::new();
    let _ = writeln!(
        o,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="12">"#
    );
    o.push_str("<defs>");
    for (i, c) in PALETTE.iter().enumerate() {
        let _ = write!(
            o,
            r#"<pattern id="h{i}" width="6" height="6" patternUnits="userSpaceOnUse" patternTransform="rotate(45)"><rect width="6" height="6" fill="white"/><line x1="0" y1="0" x2="0" y2="6" stroke="{c}" stroke-width="3"/></pattern>"#
        );
    }
    o.push_str("</defs>\n");
    let _ = writeln!(o, r#"<rect width="{width}" height="{height}" fill="white"/>"#);
    let _ = writeln!(o, r#"<text x="{left}" y="22" font-size="14">{}</text>"#, esc(title));
    for (i, name) in rows.iter().enumerate() {
        let y = top + row_h * i as f64;
        let _ = writeln!(o, r#"<text x="8" y="{:.1}">{}</text>"#, y + row_h * 0.65, esc(name));
        let _ = writeln!(
            o,
            r##"<line x1="{left}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#eee"/>"##,
            left + plot_w
        );
    }
    for b in &bars {
        let y = top + row_h * b.row as f64 + 3.0;
        let c = PALETTE[b.ty.index() % PALETTE.len()];
        let fill = match b.style {
            Style::Solid => c.to_owned(),
            Style::Pale => c.to_owned(),
            Style::Hatched => format!("url(#h{})", b.ty.index() % PALETTE.len()),
        };
        let opacity = if matches!(b.style, Style::Pale) { 0.35 } else { 1.0 };
        let _ = writeln!(
            o,
            r#"<rect x="{:.2}" y="{y:.1}" width="{:.2}" height="{:.1}" fill="{fill}" fill-opacity="{opacity}"/>"#,
            x(b.from),
            (x(b.to) - x(b.from)).max(0.5),
            row_h - 6.0
        );
    }
    let axis_y = top + row_h * rows.len() as f64 + 14.0;
    for k in 0..=10 {
        let t = end * k / 10;
        let _ = writeln!(
            o,
            r#"<text x="{:.1}" y="{axis_y:.1}" text-anchor="middle">{:.0} s</text>"#,
            x(t),
            t as f64 / 1000.0
        );
    }
    let mut lx = left;
    for (i, t) in sc.types().iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        let _ = writeln!(o, r#"<rect x="{lx}" y="{:.1}" width="12" height="12" fill="{c}"/>"#, axis_y + 12.0);
        let _ = writeln!(o, r#"<text x="{}" y="{:.1}">{}</text>"#, lx + 16.0, axis_y + 22.0, esc(&t.name));
        lx += 90.0;
    }
    let _ = writeln!(
        o,
        r##"<text x="{lx}" y="{:.1}" fill="#555">solid: processing / loaded · hatched: blocked · pale: travelling empty</text>"##,
        axis_y + 22.0
    );
    o.push_str("</svg>\n");
    o
}

#[cfg(test)]
mod tests {
    use super::esc;

    #[test]
    fn esc_leaves_no_markup_and_no_control_characters() {
        assert_eq!(esc(r#"a<b>&"c"'d'"#), "a&lt;b&gt;&amp;&quot;c&quot;&apos;d&apos;");
        assert_eq!(esc("M\u{0}1\u{7}\u{202E}"), "M\\u{0}1\\u{7}\\u{202E}");
        assert_eq!(esc("\u{FFFF}"), "\u{FFFD}");
    }
}
