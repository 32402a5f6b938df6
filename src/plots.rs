//! The paper's figures for a run, as PNG: parts output per type, combined / intrinsic /
//! extrinsic return, gradient-monitoring utilization, and the curriculum stage, each against
//! episodes (or updates).

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{anyhow, Context, Result};
use plotters::prelude::*;

const FONTS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Registers a system sans-serif font once; `false` if none was found (plots are then drawn
/// without text).
fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        for f in FONTS {
            if let Ok(bytes) = std::fs::read(f) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// A CSV with a header: columns by name.
struct Table {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    fn read(path: &Path) -> Result<Table> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        let mut lines = text.lines();
        let header = lines.next().unwrap_or_default().split(',').map(str::to_owned).collect();
        let rows = lines.map(|l| l.split(',').map(str::to_owned).collect()).collect();
        Ok(Table { header, rows })
    }

    fn col(&self, name: &str) -> Vec<f64> {
        match self.header.iter().position(|h| h == name) {
            Some(i) => {
                self.rows.iter().map(|r| r.get(i).and_then(|x| x.parse().ok()).unwrap_or(f64::NAN)).collect()
            }
            None => Vec::new(),
        }
    }
}

/// Moving average over `w` points (the plots are noisy per episode).
fn smooth(xs: &[f64], w: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(xs.len());
    let mut sum = 0.0;
    for i in 0..xs.len() {
        sum += xs[i];
        if i >= w {
            sum -= xs[i - w];
        }
        out.push(sum / (i + 1).min(w) as f64);
    }
    out
}

fn line_chart(path: &Path, title: &str, x_label: &str, series: &[(String, Vec<f64>)]) -> Result<()> {
    // Drawn to a temporary file beside the target, then renamed: a kill leaves the old plot or
    // the new one, never half of one. (The temporary name ends in .png: the encoder goes by it.)
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".tmp{}-{name}", std::process::id()));
    let result = draw_chart(&tmp, title, x_label, series).and_then(|()| {
        std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn draw_chart(path: &Path, title: &str, x_label: &str, series: &[(String, Vec<f64>)]) -> Result<()> {
    let text = font_ready();
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let n = series.iter().map(|(_, v)| v.len()).max().unwrap_or(0).max(2);
    let finite = series.iter().flat_map(|(_, v)| v.iter().copied()).filter(|x| x.is_finite());
    let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
    let (lo, hi) =
        if lo.is_finite() { (lo.min(0.0), if hi > lo { hi } else { lo + 1.0 }) } else { (0.0, 1.0) };
    let mut builder = ChartBuilder::on(&root);
    builder.margin(15).x_label_area_size(if text { 40 } else { 5 }).y_label_area_size(if text {
        60
    } else {
        5
    });
    if text {
        builder.caption(title, ("sans-serif", 20));
    }
    let mut chart = builder.build_cartesian_2d(0f64..n as f64, lo..hi * 1.05).map_err(|e| anyhow!("{e}"))?;
    if text {
        chart.configure_mesh().x_desc(x_label).draw().map_err(|e| anyhow!("{e}"))?;
    }
    for (i, (name, ys)) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let s = chart
            .draw_series(LineSeries::new(
                ys.iter().enumerate().filter(|(_, y)| y.is_finite()).map(|(x, &y)| (x as f64, y)),
                color.stroke_width(2),
            ))
            .map_err(|e| anyhow!("{e}"))?;
        if text {
            s.label(name.clone()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
    }
    if text {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// Draws every figure of the run in `dir`.
pub fn draw_run(dir: &Path) -> Result<()> {
    let ep = Table::read(&dir.join("episodes.csv"))?;
    let up = Table::read(&dir.join("updates.csv"))?;
    let w = (ep.rows.len() / 50).max(5);
    let parts: Vec<(String, Vec<f64>)> = ep
        .header
        .iter()
        .filter_map(|h| h.strip_prefix("parts_"))
        .map(|t| (format!("{t} (moving mean of {w})"), smooth(&ep.col(&format!("parts_{t}")), w)))
        .collect();
    line_chart(&dir.join("parts.png"), "Parts output per type", "episode", &parts)?;
    let returns = ["combined_return", "int_return", "ext_return"]
        .iter()
        .map(|c| (c.replace('_', " "), smooth(&ep.col(c), w)))
        .collect::<Vec<_>>();
    line_chart(&dir.join("returns.png"), "Returns (combined, intrinsic, extrinsic)", "episode", &returns)?;
    let agents = up.col("agent");
    let n_agents = agents.iter().fold(0.0f64, |a, &b| a.max(b)) as usize + 1;
    let util = up.col("utilization");
    let series: Vec<(String, Vec<f64>)> = (0..n_agents)
        .map(|a| {
            let ys: Vec<f64> =
                agents.iter().zip(&util).filter(|(ag, _)| **ag as usize == a).map(|(_, &u)| u).collect();
            (format!("agent {a} utilization"), ys)
        })
        .collect();
    line_chart(&dir.join("gm.png"), "Gradient-monitoring utilization", "update of the agent", &series)?;
    line_chart(
        &dir.join("stage.png"),
        "Curriculum target",
        "episode",
        &[("target".to_string(), ep.col("target"))],
    )?;
    Ok(())
}
