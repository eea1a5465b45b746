//! Many recordings: one row each in `fundamental.csv`, the (k, q) and
//! (k, v_s) fundamental diagrams with one curve per parameter set, and the
//! paper's density-resolved histograms of v, g_s and g_t.
//!
//! Recordings are analysed in parallel (rayon); results are collected in
//! input order, so the outputs do not depend on scheduling.

use std::collections::BTreeMap;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde_json::Value;

use crate::hist::{JointHistogram, class_of};
use crate::output::AtomicFile;
use crate::plot::{self, Curve, HeatMap, Lines};
use crate::report::{self, AnalyseError, CELL_METRES, RunOptions, RunReport, SECONDS_PER_HOUR};

/// Options of a batch.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchOptions {
    /// Window and class options applied to every recording (its space-time
    /// diagram, order parameters and detectors are not used in a batch).
    pub run: RunOptions,
    /// Space-gap classes shown in the heat map: `0..n - 1`, then `>= n - 1`
    /// (the paper shows 0..9 and ">= 10").
    pub gap_rows: u32,
    /// Largest finite time gap shown in the heat map, in s; larger finite
    /// values share one class, and +infinity has its own row on top.
    pub time_max: f64,
}

impl Default for BatchOptions {
    fn default() -> Self {
        Self {
            run: RunOptions::default(),
            gap_rows: 11,
            time_max: 10.0,
        }
    }
}

/// The recordings named: files as given, directories expanded to their
/// `.mcap` files in name order.
pub fn expand_inputs(inputs: &[PathBuf]) -> io::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", p.display())))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "mcap") && f.is_file())
                .collect();
            found.sort();
            out.extend(found);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

/// A parameter set: everything in the configuration but N and the seed.
fn set_key(cfg: Option<&Value>) -> (String, String) {
    let Some(Value::Object(c)) = cfg else {
        return ("unknown".into(), "unknown parameters".into());
    };
    let mut key = c.clone();
    key.remove("vehicles");
    key.remove("seed");
    let text = |k: &str| c.get(k).map(value_label).unwrap_or_else(|| "?".into());
    let mut label = format!(
        "{} K={} vmax={}",
        text("model"),
        text("cells"),
        text("vmax")
    );
    if c.get("model")
        .and_then(Value::as_str)
        .is_none_or(|m| m.starts_with("vdr"))
    {
        label.push_str(&format!(" p0={}", text("p0")));
    }
    label.push_str(&format!(" p={}", text("p")));
    (Value::Object(key).to_string(), label)
}

/// A short label for a parameter value: numbers and strings as they are,
/// schedules as their value or `from->to`.
fn value_label(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Object(o) => match (o.get("value"), o.get("from"), o.get("to")) {
            (Some(x), _, _) => x.to_string(),
            (None, Some(a), Some(b)) => format!("{a}->{b}"),
            _ => v.to_string(),
        },
        other => other.to_string(),
    }
}

/// Outcome of a batch.
#[derive(Debug)]
pub struct BatchReport {
    /// Per recording, in input order.
    pub runs: Vec<RunReport>,
    /// Parameter set labels, in order of first appearance.
    pub sets: Vec<String>,
}

/// Analyses every recording and writes the batch outputs into `out`.
pub fn batch(
    inputs: &[PathBuf],
    out: &Path,
    opts: &BatchOptions,
) -> Result<BatchReport, AnalyseError> {
    let files = expand_inputs(inputs).map_err(|e| AnalyseError::Usage(e.to_string()))?;
    if files.is_empty() {
        return Err(AnalyseError::Usage(
            "--batch: no .mcap recordings found".into(),
        ));
    }
    let run_opts = RunOptions {
        spacetime: None,
        order: None,
        detectors: Vec::new(),
        plots: false,
        // Recordings already run in parallel.
        pipeline: false,
        ..opts.run.clone()
    };
    let results: Vec<Result<RunReport, AnalyseError>> = files
        .par_iter()
        .map(|f| report::analyse(f, &run_opts, None))
        .collect();
    let runs = results.into_iter().collect::<Result<Vec<_>, _>>()?;
    std::fs::create_dir_all(out).map_err(|source| AnalyseError::Output {
        path: out.to_path_buf(),
        cause: source,
    })?;

    // Parameter sets in order of first appearance.
    let mut set_of: BTreeMap<String, usize> = BTreeMap::new();
    let mut sets: Vec<String> = Vec::new();
    let mut run_set = Vec::new();
    for r in &runs {
        let (key, label) = set_key(r.run.config.as_ref());
        let next = sets.len();
        let i = *set_of.entry(key).or_insert(next);
        if i == next {
            sets.push(label);
        }
        run_set.push(i);
    }

    let fpath = out.join("fundamental.csv");
    write_fundamental(&fpath, &runs, &run_set).map_err(|source| AnalyseError::Output {
        path: fpath.clone(),
        cause: source,
    })?;

    let curves = |y: &dyn Fn(&RunReport) -> f64| -> Vec<Curve> {
        sets.iter()
            .enumerate()
            .map(|(s, label)| {
                let mut pts: Vec<(f64, f64)> = runs
                    .iter()
                    .zip(&run_set)
                    .filter(|(_, i)| **i == s)
                    .map(|(r, _)| (r.result.global.density, y(r)))
                    .collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                Curve {
                    label: label.clone(),
                    points: pts,
                }
            })
            .collect()
    };
    let kq = Lines {
        title: "Fundamental diagram (k, q)".into(),
        x_label: "Global density k [vehicles/cell]".into(),
        y_label: "Flow q [vehicles/h]".into(),
        curves: curves(&|r| r.result.global.flow * SECONDS_PER_HOUR),
    };
    let kv = Lines {
        title: "Fundamental diagram (k, v_s)".into(),
        x_label: "Global density k [vehicles/cell]".into(),
        y_label: "Space-mean speed v_s [cells/s]".into(),
        curves: curves(&|r| r.result.global.mean_speed),
    };
    let io_out = |name: &str| {
        let path = out.join(name);
        move |source| AnalyseError::Output {
            path,
            cause: source,
        }
    };
    plot::lines_png_svg(out, "fundamental_kq", &kq).map_err(io_out("fundamental_kq.png"))?;
    plot::lines_png_svg(out, "fundamental_kv", &kv).map_err(io_out("fundamental_kv.png"))?;

    for (s, label) in sets.iter().enumerate() {
        let suffix = if sets.len() == 1 {
            String::new()
        } else {
            format!("_set{}", s + 1)
        };
        let members: Vec<&RunReport> = runs
            .iter()
            .zip(&run_set)
            .filter(|(_, i)| **i == s)
            .map(|(r, _)| r)
            .collect();
        for (name, hm) in heatmaps(&members, label, opts) {
            let file = format!("heatmap_{name}{suffix}.png");
            plot::heatmap_png(&out.join(&file), &hm).map_err(io_out(&file))?;
        }
    }
    Ok(BatchReport { runs, sets })
}

fn write_fundamental(path: &Path, runs: &[RunReport], run_set: &[usize]) -> io::Result<()> {
    let mut f = AtomicFile::create(path)?;
    writeln!(
        f,
        "recording,set,model,cells,vehicles,vmax,p0,p,seed,steps,density,flow,flow_std,mean_speed,mean_speed_std,flow_vph,density_vpkm,stopped_fraction,mean_space_gap,median_time_gap"
    )?;
    for (r, s) in runs.iter().zip(run_set) {
        let cfg = r.run.config.as_ref();
        let field = |k: &str| {
            cfg.and_then(|c| c.get(k))
                .map(value_label)
                .unwrap_or_default()
        };
        let g = &r.result.global;
        let median = r.result.hist.time_stats(0).median;
        let name = r
            .path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        writeln!(
            f,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            csv_text(&name),
            s + 1,
            field("model"),
            r.result.cells,
            r.result.vehicles,
            field("vmax"),
            csv_text(&field("p0")),
            csv_text(&field("p")),
            field("seed"),
            g.steps,
            g.density,
            g.flow,
            g.flow_std,
            g.mean_speed,
            g.mean_speed_std,
            g.flow * SECONDS_PER_HOUR,
            g.density * 1000.0 / CELL_METRES,
            g.stopped_fraction,
            r.result.hist.gap_stats(0).mean,
            match median {
                None => String::new(),
                Some(m) if m.is_infinite() => "+inf".into(),
                Some(m) => m.to_string(),
            }
        )?;
    }
    f.commit()
}

/// Quotes a CSV field if it needs it.
fn csv_text(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.into()
    }
}

/// The three density-resolved histograms of one parameter set. Recordings
/// of the same N are merged into one column.
fn heatmaps(
    members: &[&RunReport],
    label: &str,
    opts: &BatchOptions,
) -> Vec<(&'static str, HeatMap)> {
    let mut by_n: BTreeMap<u64, (f64, JointHistogram)> = BTreeMap::new();
    for r in members {
        let e = by_n.entry(r.result.vehicles).or_insert_with(|| {
            (
                r.result.global.density,
                JointHistogram::with_cap(r.result.hist.cap()),
            )
        });
        e.1.merge(&r.result.hist);
    }
    let cols: Vec<(f64, &JointHistogram)> = by_n.values().map(|(k, h)| (*k, h)).collect();

    // Speed: rows 0..=vmax.
    let vmax = cols.iter().map(|c| c.1.max_speed()).max().unwrap_or(0) as usize;
    let speed = HeatMap {
        title: format!("Speed distribution vs density ({label})"),
        y_label: "Speed v [cells/s]".into(),
        rows: vmax + 1,
        row_labels: (0..=vmax).map(|v| v.to_string()).collect(),
        columns: cols
            .iter()
            .map(|(k, h)| {
                let c = h.speed_counts();
                (*k, normalise(&c, 0))
            })
            .collect(),
        centre: cols.iter().map(|c| c.1.speed_stats().mean).collect(),
        centre_label: "space-mean speed".into(),
        spread: Some(cols.iter().map(|c| c.1.speed_stats().std).collect()),
    };

    // Space gap: rows 0..n-1 and ">= n-1".
    let n = opts.gap_rows.max(2) as usize;
    let gap = HeatMap {
        title: format!("Space gap distribution vs density ({label})"),
        y_label: "Space gap g_s [cells]".into(),
        rows: n,
        row_labels: (0..n)
            .map(|g| {
                if g + 1 == n {
                    format!(">={g}")
                } else {
                    g.to_string()
                }
            })
            .collect(),
        columns: cols
            .iter()
            .map(|(k, h)| {
                let mut c = h.gap_counts();
                if c.len() > n {
                    let tail: u64 = c[n - 1..].iter().sum();
                    c.truncate(n);
                    c[n - 1] = tail;
                }
                (*k, normalise(&c, 0))
            })
            .collect(),
        centre: cols.iter().map(|c| c.1.gap_stats(0).mean).collect(),
        centre_label: "mean space gap".into(),
        spread: Some(cols.iter().map(|c| c.1.gap_stats(0).std).collect()),
    };

    // Time gap: classes of the run's width (or time_max / 40 if wider) up
    // to time_max, one ">= max"
    // class, then +infinity on top. Row j is centred on y = j, so a value t
    // sits at t / w - 0.5.
    // At most 40 finite rows, so each (and the +infinity row) stays tall
    // enough to see.
    let w = opts.run.time_class.max(opts.time_max / 40.0);
    let finite_rows = class_of(opts.time_max, w).max(1);
    let rows = finite_rows + 2;
    let mut labels: Vec<String> = (0..finite_rows).map(|j| short(j as f64 * w)).collect();
    labels.push(format!(">={}", short(finite_rows as f64 * w)));
    labels.push("+inf".into());
    let time = HeatMap {
        title: format!("Time gap distribution vs density ({label})"),
        y_label: "Time gap g_t [s]".into(),
        rows,
        row_labels: labels,
        columns: cols
            .iter()
            .map(|(k, h)| {
                let (classes, inf) = h.time_counts(0, w);
                let mut c = vec![0u64; rows];
                for (j, &x) in classes.iter().enumerate() {
                    c[j.min(finite_rows)] += x;
                }
                c[rows - 1] = inf;
                (*k, normalise(&c, 0))
            })
            .collect(),
        centre: cols
            .iter()
            .map(|c| match c.1.time_stats(0).median {
                Some(m) if m.is_finite() => (m / w - 0.5).min(finite_rows as f64),
                Some(_) => (rows - 1) as f64,
                None => 0.0,
            })
            .collect(),
        centre_label: "median time gap".into(),
        spread: None,
    };
    vec![("speed", speed), ("space_gap", gap), ("time_gap", time)]
}

fn short(x: f64) -> String {
    let s = format!("{x:.2}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

fn normalise(c: &[u64], extra: u64) -> Vec<f64> {
    let t = c.iter().sum::<u64>() + extra;
    c.iter()
        .map(|&x| if t == 0 { 0.0 } else { x as f64 / t as f64 })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn parameter_sets_ignore_n_and_seed() {
        let a = json!({"model":"vdr","cells":300,"vehicles":40,"vmax":5,
            "p0":{"kind":"constant","value":0.5},"p":{"kind":"constant","value":0.01},"seed":1});
        let mut b = a.clone();
        b["vehicles"] = json!(80);
        b["seed"] = json!(9);
        let (ka, la) = set_key(Some(&a));
        assert_eq!(ka, set_key(Some(&b)).0);
        assert_eq!(la, "vdr K=300 vmax=5 p0=0.5 p=0.01");
        b["p"] = json!({"kind":"ramp","from":0.0,"to":1.0,"start":0,"end":580});
        assert_ne!(ka, set_key(Some(&b)).0);
        assert_eq!(set_key(Some(&b)).1, "vdr K=300 vmax=5 p0=0.5 p=0.0->1.0");
        assert_eq!(csv_text("a,b"), "\"a,b\"");
    }
}
