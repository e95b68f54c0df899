//! `semloc likelihood`: eq. (8) for one pose and one detection set, by every
//! method, with timings, and the association marginals of `--method`.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};

use semloc::geometry::Pose2;
use semloc::likelihood::{LikelihoodConfig, LikelihoodMethod, Scratch, set_association_marginals, set_log_likelihood};
use semloc::model::{Detection, SensorModel, SensorModelParams};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Semantic map (JSON, see docs/recordings.md, "Map files").
    #[arg(long)]
    pub map: PathBuf,
    /// Robot pose as X,Y,YAW_DEG (metres, metres, degrees).
    #[arg(long, allow_hyphen_values = true)]
    pub pose: String,
    /// A detection as CLASS:SCORE:BEARING_DEG (bearing counter-clockwise, 0 ahead); repeat for several.
    #[arg(long, allow_hyphen_values = true)]
    pub detection: Vec<String>,
    /// Clutter rate lambda, mean false alarms per frame (default: the model's, 2).
    #[arg(long, allow_hyphen_values = true)]
    pub clutter_rate: Option<f64>,
    /// Method whose association marginals are printed.
    #[arg(long, default_value_t = LikelihoodMethod::Auto, value_parser = super::choice::<LikelihoodMethod>())]
    pub method: LikelihoodMethod,
}

/// A pose given as X,Y,YAW_DEG on the command line; `flag` names it in errors.
pub(crate) fn parse_pose(flag: &str, s: &str) -> anyhow::Result<Pose2> {
    let parts: Vec<&str> = s.split(',').collect();
    let [x, y, yaw] = parts.as_slice() else { bail!("{flag} {s:?}: expected X,Y,YAW_DEG") };
    let num = |v: &str, what: &str| {
        v.trim().parse::<f64>().with_context(|| format!("{flag} {s:?}: {what} {v:?} is not a number"))
    };
    let pose = Pose2::new(num(x, "X")?, num(y, "Y")?, num(yaw, "YAW_DEG")?.to_radians());
    if !pose.is_finite() {
        bail!("{flag} {s:?}: values must be finite");
    }
    Ok(pose)
}

fn parse_detection(s: &str, model: &SensorModel) -> anyhow::Result<Detection> {
    let parts: Vec<&str> = s.split(':').collect();
    let [class, score, bearing] = parts.as_slice() else {
        bail!("--detection {s:?}: expected CLASS:SCORE:BEARING_DEG")
    };
    let num = |v: &str, what: &str| {
        v.trim().parse::<f64>().with_context(|| format!("--detection {s:?}: {what} {v:?} is not a number"))
    };
    Ok(Detection {
        class: model.class_id(class).with_context(|| format!("--detection {s:?}"))?,
        score: num(score, "SCORE")?,
        bearing_rad: num(bearing, "BEARING_DEG")?.to_radians(),
    })
}

pub fn run(args: &Args, out: &mut dyn Write) -> anyhow::Result<()> {
    let map = semloc::io::map::read_map(&args.map)?;
    let mut params = SensorModelParams::for_classes(map.classes());
    let paper_classes = map.classes() == ["door", "chair"];
    if let Some(rate) = args.clutter_rate {
        params.clutter.rate = rate;
    }
    let model = SensorModel::new(params).context("sensor model")?;
    let pose = parse_pose("--pose", &args.pose)?;
    let detections = args.detection.iter().map(|d| parse_detection(d, &model)).collect::<anyhow::Result<Vec<_>>>()?;
    let frame = model.prepare(&detections).context("detections")?;
    let landmarks = map.landmarks();
    let mut scratch = Scratch::default();
    writeln!(
        out,
        "pose ({:.3} m, {:.3} m, {:.2} deg), {} detection(s), clutter rate {}{}",
        pose.x,
        pose.y,
        pose.theta.to_degrees(),
        detections.len(),
        model.clutter_rate(),
        if paper_classes { "" } else { ", identity confusion matrix (classes are not the paper's door, chair)" }
    )?;
    model.association_terms(&pose, landmarks, &frame, &mut scratch.terms)?;
    writeln!(
        out,
        "detectable objects: {}",
        scratch.terms.objects.iter().map(|&k| landmarks[k].id.to_string()).collect::<Vec<_>>().join(", ")
    )?;
    writeln!(out, "{:<16} {:>16} {:>12} {:>12}", "method", "log-likelihood", "error bound", "time")?;
    for method in LikelihoodMethod::ALL {
        let cfg = LikelihoodConfig::with_method(method);
        let start = Instant::now();
        let result = set_log_likelihood(&model, &pose, landmarks, &frame, &cfg, &mut scratch);
        let elapsed = start.elapsed();
        match result {
            Ok(r) => writeln!(
                out,
                "{:<16} {:>16.9} {:>12.1e} {:>9.1} us{}",
                method.name(),
                r.log_likelihood,
                r.log_error_bound(),
                elapsed.as_secs_f64() * 1e6,
                if r.approximate_components > 0 { " (approximate)" } else { "" }
            )?,
            Err(e) => writeln!(out, "{:<16} unavailable: {e}", method.name())?,
        }
    }
    let cfg = LikelihoodConfig::with_method(args.method);
    let mg = set_association_marginals(&model, &pose, landmarks, &frame, &cfg, &mut scratch)?;
    writeln!(out, "association marginals ({}):", args.method)?;
    for (j, d) in detections.iter().enumerate() {
        let (best, p) = mg.best_for_detection(j);
        let source = match best {
            Some(i) => format!("landmark {} p={p:.4}, clutter p={:.4}", landmarks[mg.objects[i]].id, mg.clutter[j]),
            None => format!("clutter p={p:.4}"),
        };
        writeln!(
            out,
            "  detection {j} ({} {:.2} at {:+.1} deg): {source}",
            model.classes()[d.class.0],
            d.score,
            d.bearing_rad.to_degrees(),
        )?;
    }
    for (i, &k) in mg.objects.iter().enumerate() {
        writeln!(out, "  landmark {} missed p={:.4}", landmarks[k].id, mg.missed[i])?;
    }
    Ok(())
}
