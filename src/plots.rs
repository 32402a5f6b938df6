//! The paper's figures for a run, as PNG: parts output per type, combined / intrinsic /
//! extrinsic return, gradient-monitoring utilization, and (with a curriculum) the stage
//! targets, each against episodes (or updates), with the legend beside the chart.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{anyhow, Context, Result};

use plotters::prelude::*;

/// DejaVu Sans, embedded so that plots have text on any system (its licence, the Bitstream
/// Vera licence, is `src/assets/DejaVuSans-LICENSE.txt` beside it).
const FONT: &[u8] = include_bytes!("assets/DejaVuSans.ttf");

/// Registers the embedded font once; `false` only if it could not be read as a font (plots are
/// then drawn without text).
fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok())
}

/// A CSV with a header: columns by name.
struct Table {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    fn read(path: &Path) -> Result<Table> {
        let cannot = || format!("cannot read {}", path.display());
        let mut r = csv::ReaderBuilder::new().flexible(true).from_path(path).with_context(cannot)?;
        let header = r.headers().with_context(cannot)?.iter().map(str::to_owned).collect();
        let rows = r
            .records()
            .map(|rec| rec.map(|rec| rec.iter().map(str::to_owned).collect()))
            .collect::<std::result::Result<_, _>>()
            .with_context(cannot)?;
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
    // Drawn to a temporary file beside the target (created exclusively, unpredictable name),
    // then renamed: a kill leaves the old plot or the new one, never half of one. (The
    // temporary name ends in .png: the encoder goes by it.)
    let cannot = || format!("cannot write {}", path.display());
    let tmp = crate::output::temp_beside(path, ".png").with_context(cannot)?;
    draw_chart(tmp.path(), title, x_label, series)?;
    crate::output::persist(tmp, path).with_context(cannot)
}

/// Width of the chart; the legend has its own column to the right of it, so it never covers
/// a curve.
const CHART_WIDTH: u32 = 900;
const HEIGHT: u32 = 500;

fn draw_chart(path: &Path, title: &str, x_label: &str, series: &[(String, Vec<f64>)]) -> Result<()> {
    let text = font_ready();
    let longest = series.iter().map(|(n, _)| n.chars().count()).max().unwrap_or(0) as u32;
    let legend_width = if text { 50 + 8 * longest } else { 0 };
    let root = BitMapBackend::new(path, (CHART_WIDTH + legend_width, HEIGHT)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let (plot, legend) = root.split_horizontally(CHART_WIDTH);
    let n = series.iter().map(|(_, v)| v.len()).max().unwrap_or(0).max(2) as u64;
    let finite = series.iter().flat_map(|(_, v)| v.iter().copied()).filter(|x| x.is_finite());
    let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
    let (lo, hi) =
        if lo.is_finite() { (lo.min(0.0), if hi > lo { hi } else { lo + 1.0 }) } else { (0.0, 1.0) };
    let mut builder = ChartBuilder::on(&plot);
    builder.margin(15).x_label_area_size(if text { 40 } else { 5 }).y_label_area_size(if text {
        60
    } else {
        5
    });
    if text {
        builder.caption(title, ("sans-serif", 20));
    }
    // Episodes and updates are counted: whole numbers on the x axis.
    let mut chart = builder.build_cartesian_2d(0u64..n, lo..hi * 1.05).map_err(|e| anyhow!("{e}"))?;
    if text {
        chart
            .configure_mesh()
            .x_desc(x_label)
            .x_label_formatter(&|x| x.to_string())
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
    }
    for (i, (name, ys)) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(
                ys.iter().enumerate().filter(|(_, y)| y.is_finite()).map(|(x, &y)| (x as u64, y)),
                color.stroke_width(2),
            ))
            .map_err(|e| anyhow!("{e}"))?;
        if text {
            let y = 60 + 24 * i as i32;
            legend
                .draw(&PathElement::new(vec![(10, y), (35, y)], color.stroke_width(2)))
                .map_err(|e| anyhow!("{e}"))?;
            legend
                .draw(&Text::new(name.clone(), (42, y - 8), ("sans-serif", 15).into_font().color(&BLACK)))
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// Draws every figure of the run in `dir`; the curriculum's stage plot only when the run has
/// a curriculum.
pub fn draw_run(dir: &Path, curriculum: bool) -> Result<()> {
    let ep = Table::read(&dir.join("episodes.csv"))?;
    let up = Table::read(&dir.join("updates.csv"))?;
    let w = (ep.rows.len() / 50).max(5);
    let types: Vec<&str> = ep.header.iter().filter_map(|h| h.strip_prefix("parts_")).collect();
    let parts: Vec<(String, Vec<f64>)> = types
        .iter()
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
    if curriculum {
        let targets: Vec<(String, Vec<f64>)> =
            types.iter().map(|t| (format!("{t} target"), ep.col(&format!("target_{t}")))).collect();
        line_chart(&dir.join("stage.png"), "Curriculum target", "episode", &targets)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_font_registers() {
        assert!(font_ready());
    }

    #[test]
    fn a_type_name_with_a_comma_reads_back_as_one_column() {
        let d = std::env::temp_dir().join(format!("rmc-plots-csv-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("episodes.csv");
        std::fs::write(&p, "episode,\"parts_A,1\",parts_B\n0,3,4\n1,5,6\n").unwrap();
        let t = Table::read(&p).unwrap();
        assert_eq!(t.header, ["episode", "parts_A,1", "parts_B"]);
        assert_eq!(t.col("parts_A,1"), [3.0, 5.0]);
        assert_eq!(t.col("parts_B"), [4.0, 6.0]);
        std::fs::remove_dir_all(&d).unwrap();
    }
}
